"""A session's recorded files: finding them, checking them, reading them back.

A session is named ``{condition}__{experiment:03d}``. Its files sit in a run folder's
``sessions/`` (batch runs) or in a session folder of its own (live sessions): the Rerun
recording ``NAME.rrd``, and the event table ``NAME.events.parquet`` - or, for a session that
was cut short, the journal ``NAME.events.arrows`` it left. ``study replay`` and
``study export`` take any of: one of these files, a session folder, or a run folder (with
``--session NAME``, or its first recorded session).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow.compute as pc

from study.atomic import is_stream, out_file, write_out
from study.display import missing_display
from study.errors import RunFolderError
from study.recording.table import JOURNAL_SUFFIX, TABLE_SUFFIX, EventLog, check_columns, read_events

if TYPE_CHECKING:
    import pandas as pd

RRD_MAGIC = b"RRF2"
_MESSAGE_HEADER = 16  # bytes before each message payload of an .rrd (kind, length)


@dataclass(frozen=True)
class SessionFiles:
    """The files of one recorded session."""

    name: str
    rrd: Path | None
    events: Path | None
    others: tuple[str, ...] = field(default=())
    """Other sessions found beside it (when a run folder was given)."""


def _session_of(path: Path) -> str:
    name = path.name
    for suffix in (TABLE_SUFFIX, JOURNAL_SUFFIX, ".rrd"):
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return path.stem


def _session_folder(path: Path) -> Path:
    """Where a folder's sessions are: a run folder's in its sessions/."""
    return path / "sessions" if (path / "sessions").is_dir() else path


def _recorded_files(folder: Path) -> list[Path]:
    """The session files in ``folder`` (hidden ones - copies, temporaries - left out)."""
    return [p for p in folder.iterdir() if p.name.endswith((".rrd", TABLE_SUFFIX, JOURNAL_SUFFIX))
            and not p.name.startswith(".")]


def event_tables(path: Path) -> list[Path]:
    """The event table of every session in a folder (a run folder's in its sessions/), by
    session name, a journal standing for a session without its whole table; a file, or a
    folder holding none, as it is (for :func:`locate` to say what it finds there)."""
    if not path.is_dir():
        return [path]
    tables: dict[str, Path] = {}
    for file in _recorded_files(_session_folder(path)):
        if not file.name.endswith(".rrd") and (file.name.endswith(TABLE_SUFFIX)
                                               or _session_of(file) not in tables):
            tables[_session_of(file)] = file  # (a whole table replaces its journal)
    return [tables[name] for name in sorted(tables)] or [path]


def _files_in(folder: Path, name: str) -> SessionFiles:
    rrd = folder / f"{name}.rrd"
    table = folder / f"{name}{TABLE_SUFFIX}"
    journal = folder / f"{name}{JOURNAL_SUFFIX}"
    events = table if table.is_file() else journal if journal.is_file() else None
    return SessionFiles(name, rrd if rrd.is_file() else None, events)


def locate(path: Path, session: str | None = None) -> SessionFiles:
    """The session that ``path`` (and ``--session``) designates; a clear error otherwise."""
    path = Path(path)
    if not path.exists():
        raise RunFolderError(f"{path}: expected a session (an .rrd or event table, a session "
                             f"folder or a run folder), found nothing there")
    if path.is_file():
        if not path.name.endswith((".rrd", TABLE_SUFFIX, JOURNAL_SUFFIX)):
            raise RunFolderError(f"{path}: expected a Rerun recording (.rrd) or an event table "
                                 f"({TABLE_SUFFIX}, {JOURNAL_SUFFIX}), found a file of neither "
                                 f"kind")
        name = _session_of(path)
        if session is not None and session != name:
            # (a file is one session: another asked for beside it was quietly left unread)
            raise RunFolderError(f"{path}: a file of session '{name}', and --session asks for "
                                 f"'{session}'; give its folder to choose a session, or leave "
                                 f"--session out")
        return _files_in(path.parent, name)
    folder = _session_folder(path)
    run_folder = folder.parent if folder.name == "sessions" else folder
    order = _condition_order(run_folder / "protocol.toml")
    names = sorted({_session_of(p) for p in _recorded_files(folder)},
                   key=lambda name: (order.get(name.rpartition("__")[0], len(order)), name))
    recorded = [n for n in names if (folder / f"{n}.rrd").is_file()] or names
    if session is not None:
        if session not in names:
            raise RunFolderError(f"{path}: no recorded session '{session}'; recorded: "
                                 f"{', '.join(recorded) or 'none'}")
        return _files_in(folder, session)
    if not recorded:
        inner = sorted(p.name for p in folder.iterdir()
                       if p.is_dir() and ((p / "session.json").is_file() or is_run_folder(p)))
        if inner:  # (study live's folder holds a folder per session: the sessions are in them)
            raise RunFolderError(f"{path}: expected recorded sessions (.rrd or event tables), "
                                 f"found a folder of {len(inner)} session or run folder(s) "
                                 f"({', '.join(inner[:3])}{' ...' if len(inner) > 3 else ''}); "
                                 f"give them, e.g. {path / (inner[0].split('__')[0] + '__*')}/")
        raise RunFolderError(f"{path}: expected recorded sessions (.rrd or event tables), "
                             f"found none")
    files = _files_in(folder, recorded[0])
    return SessionFiles(files.name, files.rrd, files.events, tuple(recorded[1:]))


def _condition_order(protocol: Path) -> dict[str, int]:
    """A run folder's conditions in the order of its protocol (the first session a replay
    opens is the first condition's); none for a folder without one."""
    try:
        conditions = tomllib.loads(protocol.read_text()).get("conditions", [])
        return {str(c.get("name")): i for i, c in enumerate(conditions) if isinstance(c, dict)}
    except (OSError, ValueError, TypeError, AttributeError):  # (not a protocol we can read)
        return {}


@dataclass(frozen=True)
class RrdSummary:
    """What a Rerun recording holds."""

    path: Path
    readable: Path
    """The file to open: ``path`` itself, or a copy cut at the last complete message."""
    events: dict[str, int]
    """Rows per event kind (the ``/events/<kind>`` entities)."""
    truncated: bool
    trials: int = 0
    """Of the ``problem_end`` events, those of pre-teaching trials."""
    footer: bool = True
    """The file ends with Rerun's footer, written as the recording is closed: without it the
    writer stopped before it closed the file (killed), and readers scan it whole."""

    @property
    def complete(self) -> bool:
        """The session wrote its ``session_end`` event."""
        return self.events.get("session_end", 0) > 0

    def discard_copy(self) -> None:
        """Remove the cut copy made to read a truncated recording (when nothing will open it)."""
        _remove_cut_copy(self.path, self.readable)


def read_rrd(path: Path) -> RrdSummary:
    """Read a Rerun recording with Rerun's own reader; a file cut mid-message (a killed
    session) is read up to its last complete message, from a copy beside it."""
    from rerun.chunk import RrdReader

    path = Path(path)
    if not path.is_file():
        raise RunFolderError(f"{path}: expected a Rerun recording, found no such file")
    with open(path, "rb") as file:
        magic = file.read(4)
    if magic != RRD_MAGIC:
        raise RunFolderError(f"{path}: expected a Rerun recording (.rrd, starting 'RRF2'), found "
                             f"a file that is not one")
    readable = path
    truncated = False
    for _ in range(8):
        try:
            # (a file without footer is read by a full scan, with a warning that says so)
            with warnings.catch_warnings(record=True) as warned:
                warnings.simplefilter("always")
                counts: dict[str, int] = {}
                trials = 0
                for chunk in RrdReader(readable).stream():
                    entity = chunk.entity_path
                    if entity.startswith("/events/") and not chunk.is_static:
                        kind = entity.removeprefix("/events/")
                        counts[kind] = counts.get(kind, 0) + chunk.num_rows
                        if kind == "problem_end":  # (pre-teaching's trials end as problems)
                            details = chunk.to_record_batch().column("detail").to_pylist()
                            trials += sum(detail == ["teach"] for detail in details)
            footer = not any("no footer" in str(warning.message) for warning in warned)
            return RrdSummary(path, readable, counts, truncated, trials, footer)
        except ValueError as exc:  # Rerun's reader found no recording in what was read
            _remove_cut_copy(path, readable)
            if truncated:
                raise RunFolderError(f"{path}: a Rerun recording cut short before any of the "
                                     f"session's data was complete: nothing to read") from None
            raise RunFolderError(f"{path}: not a readable Rerun recording ({exc})") from None
        except RuntimeError as exc:
            found = re.search(r"start (\d+), length \d+\) exceeds file size", str(exc))
            if not found:
                _remove_cut_copy(path, readable)
                raise RunFolderError(f"{path}: not a readable Rerun recording ({exc})") from None
            cut = int(found.group(1)) - _MESSAGE_HEADER
            data = path.read_bytes()[:cut]
            # hidden beside it (the viewer reads it after this returns): not another session
            readable = path.with_name(f".{path.stem}.cut.rrd")
            readable.write_bytes(data)
            truncated = True
    _remove_cut_copy(path, readable)
    raise RunFolderError(f"{path}: a damaged Rerun recording that could not be read back")


def _remove_cut_copy(path: Path, readable: Path) -> None:
    """Remove the cut copy of ``path`` that :func:`read_rrd` made, when nothing came of it."""
    if readable != path:
        readable.unlink(missing_ok=True)


#: The key-value metadata that marks a Parquet file as an export (a copy of a recorded event
#: table has the same columns, and must not pass for one).
EXPORT_MARK = {b"ics_study": b"export"}


def _is_an_export(path: Path, fmt: str, columns: list[str], default: bool = False) -> bool:
    """Whether ``path`` holds an event table export: a Parquet file marked as one (or, at the
    ``default`` export name, with the events' columns), a CSV file with the events' header."""
    try:
        if fmt == "parquet":
            import pyarrow.parquet as pq

            schema = pq.read_schema(path)
            metadata = schema.metadata or {}
            marked = all(metadata.get(k) == v for k, v in EXPORT_MARK.items())
            return marked or (default and schema.names == columns)
        with open(path, encoding="utf-8") as file:
            return file.readline().rstrip("\r\n") == ",".join(columns)
    except (OSError, UnicodeDecodeError, ValueError):  # (unreadable, or not Parquet at all)
        return False


def live_session_record(folder: Path) -> dict | None:
    """A live session's ``session.json`` (None: none to read, or a damaged one - what it
    would say is then told otherwise, from the events)."""
    try:
        record = json.loads((folder / "session.json").read_text())
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) else None


SPEED_TOLERANCE = 0.05
"""How far a live session's clock speed may be from 1 (measurement noise of the wall clock)."""


def clock_speed(events_path: Path, events: pd.DataFrame) -> float:
    """The clock speed a session ran at: 1 for a simulated session (no wall clock); for a live
    one, what its ``session.json`` says, or else the rate of its session clock against its
    wall clock over the person's part (the rest runs unpaced)."""
    # (a damaged or hand-made file that says no speed: the clocks tell, as without one)
    speed = (live_session_record(events_path.parent) or {}).get("speed")
    if isinstance(speed, (int, float)):
        return float(speed)
    stamped = events[events["wall_time"].notna()]
    gone = events.loc[events["kind"] == "teacher_gone", "sim_time"]
    if len(gone):
        stamped = stamped[stamped["sim_time"] <= float(gone.iloc[0])]
    wall, sim = stamped["wall_time"].to_numpy(float), stamped["sim_time"].to_numpy(float)
    if len(stamped) < 2 or np.ptp(wall) < 0.5:  # too short to tell from a frame's lag
        return 1.0
    return float(np.polyfit(wall, sim, 1)[0])


def speed_off_real_time(events_path: Path, events: pd.DataFrame) -> float | None:
    """The clock speed a session was recorded at when it was not real time (further from 1
    than :data:`SPEED_TOLERANCE`), else None: what a person's recorded reactions and attention
    can be taken from (calibration, a replay teacher) only at 1."""
    speed = clock_speed(events_path, events)
    return speed if abs(speed - 1.0) > SPEED_TOLERANCE else None


def live_session_status(folder: Path) -> str | None:
    """A live session's status, as its ``session.json`` says (None: none to read, or a file
    that holds no status)."""
    status = (live_session_record(folder) or {}).get("status")
    return status if isinstance(status, str) else None


def _problems_counted(ends: int, trials: int, word: str) -> str:
    """``N <word>`` of ``ends`` problem ends, the teaching trials said apart (pre-teaching's
    trials are problems -T..-1 of the tables)."""
    return f"{ends - trials} {word}" + (f" and {trials} teaching trial(s)" if trials else "")


def session_status(files: SessionFiles, summary: RrdSummary | None = None) -> str:
    """How far the session's record goes, in a line: from its event table; from its Rerun
    recording when it has no table, or one that cannot be read. With the recording's
    ``summary`` (what a replay opens), a second line says where the two differ (see
    :func:`_differs`); the table is read once for both."""
    damaged = ""
    log = None
    if files.events is not None:
        try:
            log = read_events(files.events)
        except RunFolderError as exc:
            if files.rrd is None:
                raise
            # (the recording is whole or readable on its own: a damaged table beside it must
            # not make it unviewable)
            damaged = f" (its event table is not readable - {exc} - so this is from the .rrd)"
    if log is not None:
        line = _table_status(files.name, log)
        differs = _differs(log, summary) if summary is not None else None
        return line if differs is None else f"{line}\n{differs}"
    if summary is None:
        summary = read_rrd(files.rrd)
        summary.discard_copy()  # (only its counts are needed here)
    ends = summary.events.get("problem_end", 0)
    if summary.complete:
        return (f"{files.name}: {_problems_counted(ends, summary.trials, 'problems')}; the "
                f"session ended normally{damaged}")
    return (f"{files.name}: the session was cut short - its recording holds "
            f"{_problems_counted(ends, summary.trials, 'finished problem(s)')}{damaged}")


def _table_status(name: str, log: EventLog) -> str:
    check_columns(log.path, log.table.column_names, ("detail",), "what its summary counts")
    ends = log.table.filter(pc.equal(log.table.column("kind"), "problem_end"))
    trials = pc.sum(pc.equal(ends.column("detail"), "teach")).as_py() or 0
    steps = log.count("step")
    if ends.num_rows == 0 and steps == 0 and log.table.num_rows > 2:
        # an interactions-detail session: its problems are in the run's problems table
        kept = (f"{name}: the teacher's events only ({log.table.num_rows} events; steps and "
                f"problems are recorded in full sessions, see [recording])")
        return f"{kept}; the session ended normally" if log.complete else \
            f"{kept}; the session was cut short"
    if log.complete:
        return (f"{name}: {_problems_counted(ends.num_rows, trials, 'problems')}, {steps} "
                f"steps; the session ended normally")
    return (f"{name}: the session was cut short - its record holds "
            f"{_problems_counted(ends.num_rows, trials, 'finished problem(s)')} and {steps} "
            f"step(s)")


def _differs(log: EventLog, summary: RrdSummary) -> str | None:
    """How a session's Rerun recording differs from its event table in steps and problem
    ends, in words (None: the same counts). A session killed mid-write leaves them at most a
    problem apart, which is not said; more says the two are not of one session's recording."""
    counts = [(kind, summary.events.get(kind, 0), log.count(kind))
              for kind in ("step", "problem_end")]
    if all(in_rrd == in_table for _, in_rrd, in_table in counts):
        return None
    ends_apart = abs(counts[1][1] - counts[1][2])
    if not (summary.complete and log.complete) and ends_apart <= 1:
        return None  # (a session killed between its two logs' writes: as documented)
    said = {"step": "steps", "problem_end": "problem ends"}
    return ("its recording and its event table differ: " + "; ".join(
        f"{in_rrd} {said[kind]} in the .rrd, {in_table} in the table"
        for kind, in_rrd, in_table in counts if in_rrd != in_table))


def viewer_command() -> list[str]:
    """How to start the Rerun viewer installed with the package."""
    beside = Path(sys.executable).parent / "rerun"
    if beside.is_file():
        return [str(beside)]
    found = shutil.which("rerun")
    return [found] if found else [sys.executable, "-m", "rerun"]


#: How long a viewer just started is watched for failing at once (no window, no display).
VIEWER_START_S = 3.0


def open_viewer(rrd: Path) -> subprocess.Popen:
    """Open a recording in the Rerun viewer (a separate window).

    Returns once the viewer has shown it: it handed the recording to a viewer already open
    (and ended), or is still running after :data:`VIEWER_START_S`; a viewer that fails at once
    (a display it cannot reach, say) is an error.
    """
    why = missing_display()
    if why is not None:
        raise RunFolderError(f"{why}: the Rerun viewer cannot open a window for {rrd}; render "
                             f"it headless with --screenshot FILE.png (xvfb-run), check it with "
                             f"--check, or open it on a machine with a display: rerun {rrd.name}")
    viewer = subprocess.Popen([*viewer_command(), str(rrd)])
    try:
        code = viewer.wait(timeout=VIEWER_START_S)
    except subprocess.TimeoutExpired:
        return viewer  # (its window is open)
    if code != 0:
        raise RunFolderError(f"the Rerun viewer could not open {rrd} (it ended with exit code "
                             f"{code}, its own message above); render it headless with "
                             f"--screenshot FILE.png, or check it with --check")
    return viewer


def screenshot(rrd: Path, png: Path, *, size: str = "1200x760", timeout_s: float = 180.0) -> Path:
    """Render a recording once in the real Rerun viewer and save a screenshot.

    Where no window can be shown (:func:`study.display.missing_display`: an X11 or Wayland
    system with neither display set) it runs under ``xvfb-run`` (Debian's ``xvfb``; Vulkan
    from ``mesa-vulkan-drivers``); elsewhere on the display there is, X11, Wayland, macOS or
    Windows. Either way with a private ``XDG_RUNTIME_DIR``.
    """
    # A viewer of its own on a free port: on the default port (9876) a viewer already open, or
    # anything else listening there, would be handed the recording and nothing rendered here.
    command = [*viewer_command(), "--port", "auto", "--window-size", size, "--screenshot-to",
               str(png), str(rrd)]
    env = dict(os.environ)
    if missing_display() is not None:
        xvfb = shutil.which("xvfb-run")
        if xvfb is None:
            raise RunFolderError("a screenshot needs a display or xvfb-run (Debian: apt-get "
                                 "install xvfb mesa-vulkan-drivers); found neither")
        # (the pointer rests at the screen's centre, over the map, whose hover tooltip shows in
        # the picture; a screen that puts it elsewhere lets the viewer's start-up notices
        # show instead, over the teacher's lane: the tooltip is the lesser evil)
        command = [xvfb, "-a", "-s", "-screen 0 1280x800x24", *command]
    runtime = tempfile.mkdtemp(prefix="ics-rerun-")
    os.chmod(runtime, 0o700)
    env["XDG_RUNTIME_DIR"] = runtime
    png.parent.mkdir(parents=True, exist_ok=True)
    try:
        done = subprocess.run(command, env=env, capture_output=True, text=True,
                              timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise RunFolderError(f"the Rerun viewer did not render {rrd} within {timeout_s:.0f} s"
                             ) from None
    finally:
        shutil.rmtree(runtime, ignore_errors=True)
    if done.returncode != 0 or not png.is_file():
        raise RunFolderError(f"the Rerun viewer could not render {rrd}: "
                             f"{_viewer_failure(done.stderr or done.stdout)}")
    return png


_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def _viewer_failure(output: str) -> str:
    """What a failed viewer said: its error lines (its log's colours taken out), else the last
    lines of its output - not the warnings it prints on every start."""
    lines = [line.strip() for line in _ANSI.sub("", output).strip().splitlines() if line.strip()]
    errors = [line for line in lines if line.startswith("Error") or " ERROR " in line]
    return " / ".join(errors or lines[-3:]) or "no output"


#: What export writes beside a session by default, by format (never a file of the recording).
_EXPORT_SUFFIXES = {"csv": ".events.csv", "parquet": ".export.parquet"}

#: What a run folder holds besides its sessions/ (analysis/ is made again by study analyze);
#: the names study.sweep writes (the recording layer cannot ask it: sweep depends on it).
_RUN_FILES = ("protocol.toml", "run.json", "problems.parquet", "events.parquet", "load.parquet",
              "summary.md", "summary.csv")


#: Endings of the files a recording is made of, wherever they are.
_RECORD_SUFFIXES = (TABLE_SUFFIX, JOURNAL_SUFFIX, ".rrd")


def holds_a_record(target: Path) -> bool:
    """Whether ``target`` is a file that holds something recorded: an event table, journal or
    Rerun recording anywhere; a run folder's or a live session's own files; the tables and
    recordings in a run folder's ``sessions/``. What a link points at is what is checked.
    Export's own default outputs are not records (an export may replace an earlier one)."""
    if not target.is_file():
        return False
    target = target.resolve()
    name = target.name
    if name.endswith(tuple(_EXPORT_SUFFIXES.values())):
        return False
    if name.endswith(_RECORD_SUFFIXES):
        return True
    if target.parent.name == "sessions" and is_run_folder(target.parent.parent):
        return name.endswith((".parquet", ".rrd", ".arrows"))
    # (a live session's folder has a protocol.toml too, and its session.json)
    return is_run_folder(target.parent) and name in (*_RUN_FILES, "session.json")


def _overwrites_a_record(files: SessionFiles, target: Path) -> bool:
    """Whether writing ``target`` would replace something recorded (:func:`holds_a_record`)
    or a file of this session (``NAME.*``), export's own default outputs excepted."""
    if holds_a_record(target):
        return True
    if not target.is_file() or target.name.endswith(tuple(_EXPORT_SUFFIXES.values())):
        return False
    folder = next(path.parent for path in (files.events, files.rrd) if path is not None)
    target = target.resolve()
    return target.parent == folder.resolve() and target.name.startswith(f"{files.name}.")


def is_run_folder(folder: Path) -> bool:
    """A run folder of study run or a live session's folder (a folder of one's own protocol
    files is neither): its protocol.toml, with its record, sessions or lock beside it, or
    itself the resolved protocol a run writes first (a run stopped before anything else)."""
    protocol = folder / "protocol.toml"
    if not protocol.is_file():
        return False
    if any((folder / name).exists()
           for name in ("run.json", "session.json", "sessions", ".study-run.lock")):
        return True
    try:
        with open(protocol, encoding="utf-8", errors="replace") as file:
            return file.read(10) == "# Resolved"  # (what study.protocol.dump_protocol writes)
    except OSError:
        return False


#: the file name ending of each export format
_FORMAT_SUFFIXES = {"csv": ".csv", "parquet": ".parquet"}


def export_events(files: SessionFiles, fmt: str | None = None, out: Path | None = None, *,
                  force: bool = False) -> Path:
    """Write the session's event table as CSV or Parquet; return where.

    By default beside the session as ``NAME.events.csv`` or, since ``NAME.events.parquet`` is
    the recording itself, ``NAME.export.parquet``; never over a recorded file, and over another
    existing file only if it is an earlier export (of any session) or with ``force``. Without
    ``fmt`` the format follows the name of ``out`` (``.parquet``), else CSV; an ``out`` named
    for another format is refused (a CSV written as ``x.parquet`` would pass for a table).
    """
    if files.events is None:
        raise RunFolderError(f"session {files.name}: expected an event table "
                             f"({files.name}{TABLE_SUFFIX}), found none")
    if fmt is None:
        fmt = "parquet" if out is not None and out.suffix.lower() == ".parquet" else "csv"
    default_target = files.events.with_name(files.name + _EXPORT_SUFFIXES[fmt])
    target = out or default_target
    try:
        written = out_file(target)
    except ValueError as exc:
        raise RunFolderError(f"--out {target}: {exc}") from None
    if _overwrites_a_record(files, target):
        raise RunFolderError(f"--out {target}: that file holds what was recorded; expected a "
                             f"new file or an earlier export (nothing was written)")
    # (a device or pipe, /dev/stdout say, is no file name to be misread)
    if not is_stream(target) and target.suffix.lower() != _FORMAT_SUFFIXES[fmt]:
        raise RunFolderError(f"--out {target}: expected a name ending {_FORMAT_SUFFIXES[fmt]} "
                             f"for --format {fmt}, found '{target.name}' (nothing was written)")
    log = read_events(files.events)
    # (at the default name, an unmarked table of the events' columns is an export made before
    # exports were marked)
    if (not force and not is_stream(target) and target.exists()
            and not _is_an_export(target, fmt, log.table.column_names,
                                  default=target == default_target)):
        raise RunFolderError(f"--out {target}: expected a new file or an earlier export, found "
                             f"another file there (nothing was written; --force writes over it)")
    if fmt == "parquet":
        import pyarrow.parquet as pq

        table = log.table.replace_schema_metadata({**(log.table.schema.metadata or {}),
                                                   **EXPORT_MARK})

        def write(file) -> None:
            pq.write_table(table, file, compression="zstd")
    else:
        import pandas as pd
        import pyarrow as pa

        # (integer columns with gaps kept as integers: plain to_pandas makes them floats, and
        # a CSV of cells, actions and 24-bit observations would read 304.0, 3.0, 106496.0)
        frame = log.table.to_pandas(
            types_mapper=lambda kind: pd.Int64Dtype() if pa.types.is_integer(kind) else None)
        # (in full, as every other number of the file: "nan" for an action without a rule)
        if "prediction" in frame:
            frame["prediction"] = frame["prediction"].map(
                lambda v: "" if v is None else " ".join(repr(float(x)) for x in v))

        def write(file) -> None:
            frame.to_csv(file, index=False)
    write_out(written, write)  # (a symbolic link's own target is what is replaced)
    return target
