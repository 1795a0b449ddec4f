"""Run every condition x experiment of a protocol into one run folder, on any backend.

A run folder, named ``{protocol}__seed{seed}__{YYYYmmdd-HHMMSS}`` (or the one given as
``run_dir``), holds:

* ``protocol.toml``: the resolved protocol (every default filled in), written first;
* ``sessions/{condition}__{experiment:03d}.parquet`` (problems), ``.events.parquet`` (every
  recorded event) and ``.load.parquet`` (the teacher's load): each finished session, written
  atomically the moment it finishes - the problems file last, so its presence marks a finished
  session - so an interrupted run keeps everything it completed;
* ``problems.parquet``, ``events.parquet``, ``load.parquet``: all sessions in protocol order;
* ``summary.md`` and ``summary.csv``: the summary table that ``study run`` prints;
* ``run.json``: what ran, where, when, how long, with which package versions, whether it
  finished, the sessions that failed, and digests of the map files and replayed sessions used;
* ``maps/``: a copy of each map file the sessions ran on (:func:`stored_protocol` reads them).

The sessions go to an executor (:mod:`study.backends`: in-process, a process pool or a Dask
cluster); each depends only on its own seeds, so the tables are byte-identical whatever ran
them and in whatever order they completed. Running again into the same folder skips the
finished sessions and runs the rest.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import datetime as dt
import errno
import hashlib
import itertools
import json
import os
import platform
import shutil
import sys
import tempfile
import time
import tomllib
import traceback
import typing
from collections import Counter, deque
from collections.abc import Iterator
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field, replace
from importlib import metadata
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm import tqdm

from study.atomic import replace_atomically, write_bytes_atomic
from study.backends import Backend, BackendLost, BackendSpec, open_backend, raise_pending_interrupt
from study.display import missing_display
from study.errors import (
    MapError,
    ProtocolError,
    RunFolderError,
    StudyError,
    os_error_text,
    study_hint,
    traceback_wanted,
)
from study.protocol import Protocol, dump_protocol, load_protocol
from study.recording.files import is_run_folder
from study.recording.table import JOURNAL_SUFFIX, in_order
from study.results import (
    LOAD_SCHEMA,
    format_summary,
    read_table,
    summarize,
    to_table,
    write_atomic,
)
from study.session import RecordingPlan, run_session, session_name
from study.world import builtin_maps, grid_tables, load_map

try:
    import fcntl
except ImportError:  # (Windows: run folders are not locked)
    fcntl = None

#: The lock file a ``study run`` holds while it writes into a run folder.
LOCK_FILE = ".study-run.lock"
#: Tries at the lock, 0.1 s apart, before a run is refused as another's.
LOCK_TRIES = 5
#: How often a session may lose its worker (a crash, a kill) before it counts as failed.
MAX_WORKER_DEATHS = 3
#: Seconds between updates of run.json while a sweep runs (``study status`` reads it).
RECORD_INTERVAL_S = 2.0


@dataclass(frozen=True, slots=True)
class Job:
    """One session of a sweep."""

    condition: int
    experiment: int


@dataclass(frozen=True, slots=True)
class SessionFailure:
    """A session that raised: where, with which seed, and what."""

    session: str
    condition: str
    experiment: int
    seed: int
    error: str
    traceback: str

    def line(self) -> str:
        """One line for the terminal."""
        return (f"{self.session} (condition '{self.condition}', experiment {self.experiment}, "
                f"seed {self.seed}): {self.error}")


class SweepFailed(StudyError):
    """Sessions of a sweep raised; the others are in the run folder (exit code 1)."""

    exit_code = 1

    def __init__(self, message: str, failures: list[SessionFailure], folder: Path) -> None:
        super().__init__(message)
        self.failures = failures
        self.folder = folder


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C during a sweep; ``folder`` keeps the finished sessions."""

    def __init__(self, folder: Path, done: int, total: int) -> None:
        super().__init__(f"stopped after {done} of {total} sessions")
        self.folder = folder
        self.done = done
        self.total = total


@dataclass(frozen=True, slots=True)
class RunResult:
    """Where a run landed and its summary."""

    folder: Path
    summary: pd.DataFrame
    seconds: float
    skipped: int = 0
    """Sessions already finished in the folder, so not run again."""


def jobs(protocol: Protocol) -> list[Job]:
    """Every session of the protocol, in table order (conditions, then experiments)."""
    return [Job(c, e) for c in range(len(protocol.conditions))
            for e in range(protocol.experiments)]


#: The tables of a session, by file suffix; the problems table is written last.
TABLES = ("events", "load", "problems")


def session_file(folder: Path, name: str, table: str = "problems") -> Path:
    """Where one of the tables of the session ``name`` is written."""
    suffix = "" if table == "problems" else f".{table}"
    return folder / "sessions" / f"{name}{suffix}.parquet"


def job_name(protocol: Protocol, job: Job) -> str:
    """The session name of a job (its condition and experiment)."""
    return session_name(protocol.conditions[job.condition].name, job.experiment)


def session_path(folder: Path, protocol: Protocol, job: Job, table: str = "problems") -> Path:
    """Where one of a session's tables is written."""
    return session_file(folder, job_name(protocol, job), table)


def finished(folder: Path, name: str) -> bool:
    """Whether the session ``name`` finished in ``folder`` (its tables are all there)."""
    return all(session_file(folder, name, table).is_file() for table in TABLES)


def is_done(folder: Path, protocol: Protocol, job: Job) -> bool:
    """Whether the session finished in ``folder`` (its tables are all there)."""
    return finished(folder, job_name(protocol, job))


def readable(folder: Path, name: str) -> bool:
    """Whether a finished session's tables can be read (their Parquet footers): a resume runs
    again a session whose file was cut or damaged since.

    A table this process may not read is no damage (a resume would replace what may be
    whole): that is raised, as the PermissionError of the file.
    """
    for table in TABLES:
        path = session_file(folder, name, table)
        try:
            pq.read_metadata(path)
        except PermissionError as exc:  # (pyarrow's carries no filename: the path is given)
            raise PermissionError(exc.errno, os.strerror(exc.errno or errno.EACCES),
                                  str(path)) from None
        except (OSError, pa.ArrowException):
            return False
    return True


def recording_plan(protocol: Protocol, job: Job, folder: Path,
                   viewer: str | None = None) -> RecordingPlan:
    """What a session of the sweep records (``[recording]``), and where its files go."""
    recording = protocol.recording
    if not recording.is_full(job.experiment):
        return RecordingPlan()
    name = job_name(protocol, job)
    return RecordingPlan.full(folder / "sessions", name, rerun=recording.rerun, viewer=viewer,
                              flush_interval_s=recording.flush_interval_s)


def run_job(protocol: Protocol, job: Job, plan: RecordingPlan | None = None,
            ship_files: bool = False) -> dict:
    """Run one session (in a worker or in-process) and return its tables.

    With ``ship_files`` (a worker that may not share this machine's disk) the session's Rerun
    recording is written to a temporary folder and returned as bytes under ``"files"``.
    """
    plan = plan or RecordingPlan()
    scratch = None
    if ship_files and plan.rrd is not None:
        scratch = Path(tempfile.mkdtemp(prefix="study-session-"))
        plan = replace(plan, rrd=scratch / plan.rrd.name,
                       journal=scratch / plan.journal.name if plan.journal else None)
    try:
        result = run_session(protocol.conditions[job.condition], job.experiment,
                             run_seed=protocol.seed, problems=protocol.problems, plan=plan)
        tables = {"problems": to_table(result.problems), "events": in_order(result.events),
                  "load": pa.Table.from_pylist([result.load], schema=LOAD_SCHEMA)}
        if scratch is not None:
            tables["files"] = {plan.rrd.name: plan.rrd.read_bytes()}
        return tables
    finally:
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)


def new_run_folder(out: Path, protocol: Protocol) -> Path:
    """A fresh folder named after what runs and when."""
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = f"{protocol.name}__seed{protocol.seed}__{stamp}"
    folder = out / base
    suffix = 2
    while folder.exists():
        folder = out / f"{base}-{suffix}"
        suffix += 1
    folder.mkdir(parents=True)
    return folder


def finish_hint(folder: Path) -> str:
    """The command that finishes (resumes) the sweep in a run folder, as hints print it."""
    return study_hint("run", folder / "protocol.toml", "--run-dir", folder)


def open_run_folder(folder: Path, protocol: Protocol) -> None:
    """Make ``folder`` ready for ``protocol``: new, or holding an earlier run of the same one.

    A folder holding a different protocol (or seed, or any setting) is refused, naming the
    settings that differ: its sessions would not belong to this sweep.
    """
    resolved = dump_protocol(protocol)
    existing = folder / "protocol.toml"
    if existing.is_file():
        try:
            text = existing.read_text()
            held = tomllib.loads(text)
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise RunFolderError(f"{existing}: expected the run's resolved protocol (TOML), "
                                 f"found a damaged file ({exc}); run into a new folder") from None
        differences = _differences(held, tomllib.loads(resolved))
        if differences:
            # the broadest first (the protocol's name before one condition's learner setting)
            differences.sort(key=lambda text: text.split(":")[0].count(".") +
                             text.split(":")[0].count("["))
            # (a first run may fail before run.json: its resolved protocol tells it)
            if not is_run_folder(folder):
                raise RunFolderError(f"{existing}: expected a run folder's resolved protocol, "
                                     f"found a protocol file of one's own; run into a new "
                                     f"folder")
            shown = "; ".join(differences[:5]) + (" ..." if len(differences) > 5 else "")
            raise RunFolderError(
                f"{existing}: this run folder holds another sweep ({shown}); run into a new "
                f"folder, or with the settings it was started with")
        return
    if folder.exists() and not folder.is_dir():
        raise RunFolderError(f"{folder}: expected a run folder, found a file")
    if folder.is_dir() and any(folder.iterdir()):
        raise RunFolderError(f"{folder}: expected an empty folder or a run folder (with "
                             f"protocol.toml), found other files")
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "protocol.toml").write_text(resolved)


def _differences(before, after, key: str = "") -> list[str]:
    """The dotted keys whose values differ between two parsed protocols."""
    if isinstance(before, dict) and isinstance(after, dict):
        found = []
        for name in sorted(set(before) | set(after), key=str):
            found += _differences(before.get(name), after.get(name),
                                  f"{key}.{name}" if key else str(name))
        return found
    if (isinstance(before, list) and isinstance(after, list) and len(before) == len(after)
            and all(isinstance(item, dict) for item in before + after)):
        found = []
        for index, (one, other) in enumerate(zip(before, after)):
            found += _differences(one, other, f"{key}[{index}]")
        return found
    if before == after:
        return []
    if (isinstance(before, list) and isinstance(after, list)
            and all(isinstance(item, dict) for item in before + after)):
        def names(items: list) -> str:
            return ", ".join(str(item.get("name", "?")) for item in items)
        return [f"{key}: {len(before)} ({_short(names(before))}) there, "
                f"{len(after)} ({_short(names(after))}) here"]
    return [f"{key}: {_short(repr(before))} there, {_short(repr(after))} here"]


def _short(text: str, limit: int = 60) -> str:
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _replayed_digests(replayed: dict[str, tuple]) -> dict[str, str]:
    """A SHA-256 of what each replay teacher replays (its recorded session's taught steps,
    reaction times and share of requests answered, as _check_batch read them), by path."""
    return {spec: hashlib.sha256(repr(what).encode()).hexdigest()
            for spec, what in replayed.items()}


def _map_copy(folder: Path, digest: str) -> Path:
    """Where a run folder keeps the map file whose cells have ``digest``."""
    return folder / "maps" / f"{digest[:16]}.txt"


def _keep_map_copies(folder: Path, current: dict[str, str], started_with: dict[str, str]
                     ) -> None:
    """Copy each map file the run uses into the run folder, once: its analysis must not
    depend on files outside it (moved, changed, or on another machine)."""
    for spec, digest in current.items():
        copy = _map_copy(folder, digest)
        if started_with.get(spec, digest) != digest or copy.is_file():
            continue  # (a map changed since the run started is not what it ran on)
        write_bytes_atomic(copy, Path(spec).read_bytes())


def stored_protocol(folder: Path) -> Protocol:
    """A run folder's protocol.toml, its map files read from the copies the run kept (the
    maps as the sessions had them). A run made before copies were kept reads the original
    files, and is refused when one no longer has the cells the run started with."""
    copies = {}
    for spec, digest in read_record(folder).get("maps", {}).items():
        copy = _map_copy(folder, digest)
        if copy.is_file():
            copies[spec] = copy
        elif (now := _cells_digest(spec)) is not None and now != digest:
            raise ProtocolError(f"{folder / 'protocol.toml'}: map file {spec}: expected the "
                                f"cells this run started with (run.json), found others and no "
                                f"copy in {folder / 'maps'}; put the map back as it was")
    return load_protocol(folder / "protocol.toml", map_copies=copies, recorded=True)


def _cells_digest(spec: str) -> str | None:
    """A SHA-256 of a map file's cells and wrap (comments do not count); None when it does not
    load."""
    try:
        grid = load_map(spec)
    except MapError:
        return None
    return hashlib.sha256(repr((grid.rows, grid.wrap)).encode()).hexdigest()


def _map_digests(protocol: Protocol) -> dict[str, str]:
    """A SHA-256 of the cells (and wrap) of each readable map file the conditions use; built-in
    maps go by the package version, and comments do not count."""
    digests = {}
    for spec in {condition.world.map for condition in protocol.conditions}:
        if spec in builtin_maps():
            continue
        # (gone or broken: left out, the sessions that need it fail and say why)
        if (digest := _cells_digest(spec)) is not None:
            digests[spec] = digest
    return digests


#: The packages whose version can change a session's results (a resume says when one did).
_RESULT_PACKAGES = ("ics-study", "numpy", "numba", "simpy", "python")


def _versions() -> dict[str, str]:
    names = ("ics-study", "numpy", "numba", "pandas", "pyarrow", "simpy", "rerun-sdk",
             "distributed")
    found = {"python": platform.python_version()}
    for name in names:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = "not installed"
    return found


@dataclass
class _Outcome:
    """A completed session: its tables, or the exception it raised."""

    job: Job
    tables: dict | None = None
    error: BaseException | None = None


def stream_sessions(protocol: Protocol, todo: list[Job], folder: Path, backend: Backend,
                    viewer: str | None = None) -> Iterator[_Outcome]:
    """Submit ``todo`` to the backend and yield each session as it completes.

    At most a few sessions per worker are in flight, so neither this process nor the cluster
    holds the sweep: a result is dropped (its future released) once it is yielded. Sessions
    whose process-pool worker died are submitted again on a fresh pool, up to
    ``MAX_WORKER_DEATHS`` times each (Dask re-runs them by itself).
    """
    queue = deque(todo)
    pending: dict[cf.Future, Job] = {}
    deaths: Counter[Job] = Counter()
    submitted: dict[Job, int] = {}  # when each session in flight was handed to the backend
    order = itertools.count()

    def submit_more() -> Job | None:
        """Fill the window; return the session the pool refused because it broke meanwhile
        (a worker died between two results), put back at the front of the queue."""
        # (queued beyond the workers, so that none waits for the next; run at submission, a
        # session queued would finish unwritten - an interrupt lost it)
        window = 1 if backend.eager else 2 * backend.slots() + 2
        while queue and len(pending) < window:
            job = queue.popleft()
            plan = recording_plan(protocol, job, folder, viewer)
            try:
                future = backend.executor.submit(run_job, protocol, job, plan,
                                                 backend.ships_files)
            except Exception:
                # A pool broken a moment earlier fails here in more ways than BrokenProcessPool
                # (its closed wake-up pipe: OSError "handle is closed"; a replacement worker
                # spawned with its closed pipes: ValueError "bad value(s) in fds_to_keep"): it
                # is restarted as broken - the deaths counted bound the retries. Any other
                # backend's error is its own.
                if backend.restart is None:
                    _raise_if_lost(backend)
                    raise
                queue.appendleft(job)
                return job
            submitted[job] = next(order)
            pending[future] = job
        return None

    try:
        refused = submit_more()
        while pending or refused is not None:
            lost: list[Job] = []
            if pending:
                done, _ = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
                for future in sorted(done, key=lambda f: _order(pending[f])):
                    job = pending.pop(future)
                    try:
                        outcome = _Outcome(job, tables=future.result())
                    except BrokenProcessPool:
                        lost.append(job)
                        continue
                    except Exception as exc:  # noqa: BLE001 - reported with its session
                        # (a Dask client that lost its scheduler cancels every session it
                        # held: the sweep's loss, not theirs)
                        _raise_if_lost(backend)
                        outcome = _Outcome(job, error=exc)
                    yield outcome
            if (lost or refused is not None) and backend.restart is not None:
                # every session in flight on the broken pool is lost with it; a death counts
                # against those a worker had taken - the pool hands sessions out in the order
                # they were submitted, so the oldest, one a worker - not against those still
                # queued, which never ran (a pool that broke with none in flight: against
                # the next, so that workers that die as they start end the sweep)
                lost += list(pending.values())
                pending.clear()
                if not lost:
                    lost = [queue.popleft()]
                    submitted[lost[0]] = next(order)
                backend.restart()
                running = set(sorted(lost, key=submitted.__getitem__)[:backend.slots()])
                for job in sorted(lost, key=_order, reverse=True):
                    if job not in running:
                        queue.appendleft(job)
                        continue
                    deaths[job] += 1
                    if deaths[job] >= MAX_WORKER_DEATHS:
                        yield _Outcome(job, error=RuntimeError(
                            f"its worker process died {deaths[job]} times"))
                    else:
                        queue.appendleft(job)
            refused = submit_more()
    finally:
        for future in pending:
            future.cancel()


def _raise_if_lost(backend: Backend) -> None:
    if (why := backend.lost()) is not None:
        raise BackendLost(why) from None


def run_protocol(protocol: Protocol, *, out: Path = Path("runs"), run_dir: Path | None = None,
                 workers: int | None = None, cluster: str | None = None,
                 progress: bool = True, viewer: str | None = None) -> RunResult:
    """Run the whole protocol into a run folder and return its summary.

    ``run_dir`` names the folder (resuming the sweep already there); otherwise a new one is
    made under ``out``. ``workers`` and ``cluster`` choose the backend
    (:class:`study.backends.BackendSpec`); ``viewer`` (``"spawn"`` or a Rerun gRPC URL) also
    streams the full sessions to a Rerun viewer, and needs them run in this process.
    Raises :class:`SweepFailed` when sessions raised (the others are written),
    :class:`SweepInterrupted` on Ctrl-C.
    """
    spec = BackendSpec.resolve(workers, cluster)
    replayed = _check_batch(protocol)
    if viewer is not None and not spec.in_process:
        raise StudyError("--viewer streams sessions to one viewer: it needs --workers 1 and "
                         "no --cluster")
    if viewer == "spawn" and (why := missing_display()) is not None:
        raise StudyError(f"{why}: --viewer cannot open a Rerun viewer window; give the gRPC URL "
                         f"of a viewer running elsewhere (--viewer URL), or replay the .rrd "
                         f"sessions later")
    started = time.perf_counter()
    made = run_dir is None or not Path(run_dir).exists()
    folder = new_run_folder(out, protocol) if run_dir is None else Path(run_dir)
    open_run_folder(folder, protocol)
    try:
        with _run_lock(folder):
            return _run_into(folder, protocol, spec, replayed, progress=progress,
                             viewer=viewer, started=started)
    except BaseException:
        # A run stopped before it wrote its record (no scheduler at the address, Ctrl-C while
        # a cluster starts) leaves nothing in a folder it made: no empty run folder is left to
        # be taken for the newest run.
        if made and not (folder / "run.json").exists():
            shutil.rmtree(folder, ignore_errors=True)
        raise


@contextlib.contextmanager
def _run_lock(folder: Path) -> Iterator[None]:
    """Hold the run folder's lock while a run writes into it.

    A second ``study run`` into the same folder is refused instead of running the same sessions
    again beside the first (and clearing its temporaries); :func:`sweep_status` tells a run in
    progress from one whose process was killed. Where there is no ``fcntl`` (Windows), there
    is no lock.
    """
    if fcntl is None:
        yield
        return
    with open(folder / LOCK_FILE, "a+") as handle:
        if _lock(handle, folder):
            handle.seek(0)
            handle.truncate()
            handle.write(f"pid {os.getpid()} on {platform.node()}, since {_now()}\n")
            handle.flush()
        yield  # (closing the file releases the lock)


def _lock(handle, folder: Path) -> bool:
    """Take the run folder's lock; False where its file system has none (the run goes on)."""
    # (a few tries: a `study status` looking at the lock holds it for an instant)
    for attempt in range(LOCK_TRIES):
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            if attempt + 1 < LOCK_TRIES:
                time.sleep(0.1)
        except OSError as exc:  # a file system without locks (ENOLCK, ENOSYS, EOPNOTSUPP)
            print(f"study: {folder / LOCK_FILE}: cannot lock it here ({exc.strerror or exc}); "
                  f"running without the lock: a second run into this folder would not be "
                  f"refused", file=sys.stderr)
            return False
    handle.seek(0)
    holder = handle.read().strip() or "another process"
    raise RunFolderError(f"{folder}: another study run is writing into this run folder "
                         f"({holder}); wait for it to finish or stop it, then run again")


def _run_in_progress(folder: Path) -> bool | None:
    """Whether a ``study run`` holds the folder's lock now (None: no lock to tell by)."""
    if fcntl is None:
        return None
    if not (folder / LOCK_FILE).is_file():
        return None  # (a folder from before the lock, or from a machine without one)
    with open(folder / LOCK_FILE) as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        except OSError:  # a file system without locks: cannot tell
            return None
        return False


def _run_into(folder: Path, protocol: Protocol, spec: BackendSpec, replayed: dict[str, tuple],
              *, progress: bool, viewer: str | None, started: float) -> RunResult:
    """The body of :func:`run_protocol`, in an opened and locked run folder."""
    _clean_temporaries(folder)
    everything = jobs(protocol)
    # (a session whose tables are all there but one cannot be read is run again)
    todo = [job for job in everything if not readable(folder, job_name(protocol, job))]
    damaged = [job for job in todo if is_done(folder, protocol, job)]
    skipped = len(everything) - len(todo)
    record = read_record(folder)
    # protocol.toml holds the paths of map files and replayed sessions, not what they hold:
    # that is compared here, before anything more runs into the folder (a finished sweep is
    # left as it is). What the run started with is kept, also through a resume without them,
    # and each map file is copied into the folder's maps/ (its analysis reads the copy).
    current = {"maps": _map_digests(protocol), "replayed": _replayed_digests(replayed)}
    waiting = [protocol.conditions[index] for index in {job.condition for job in todo}]
    still_used = {"maps": {condition.world.map for condition in waiting},
                  "replayed": {condition.teaching.teacher.session for condition in waiting}}
    for key, what, mixed, thing in (
            ("maps", "the cells of map file {}", "mix two maps", "map"),
            ("replayed", "what recorded session {} replays (its taught steps, reaction times "
                         "or share of requests answered)", "replay two teachers", "session")):
        started_with = record.get(key, {})
        # (a file only the finished sessions used may have changed: nothing more reads it)
        changed = [spec for spec, digest in started_with.items() if spec in still_used[key]
                   and current[key].get(spec, digest) != digest]
        if changed:
            raise RunFolderError(f"{folder}: {what.format(changed[0])} changed since this run "
                                 f"started (its sessions would {mixed}); run into a new "
                                 f"folder, or with the {thing} as it was")
    _keep_map_copies(folder, current["maps"], record.get("maps", {}))
    if damaged:
        names = ", ".join(job_name(protocol, job) for job in damaged[:5]) + (
            " ..." if len(damaged) > 5 else "")
        print(f"{protocol.name}: {len(damaged)} finished session(s) with an unreadable table, "
              f"run again: {names}", file=sys.stderr)
    # (a finished session whose table is damaged is run again too, but it was not cut short:
    # its recording is whole, and the new run writes the same)
    cut = _keep_cut_recordings(folder, [job_name(protocol, job) for job in todo
                                        if job not in damaged])
    if cut and progress:
        print(f"{protocol.name}: {len(cut)} session(s) cut short run again from their start; "
              f"what they recorded is kept in {folder / 'sessions' / CUT_FOLDER} until they "
              f"are whole", file=sys.stderr)
    first_source = record.get("source")
    # The failures of an earlier attempt stay on record until their sessions run again (a
    # resume stopped before them had erased them and their tracebacks).
    waiting_names = {job_name(protocol, job) for job in todo}
    earlier_failures = {f["session"]: f for f in record.get("failures", [])
                        if f["session"] in waiting_names}
    # (over every attempt: each resume starts a pool of its own, counting from 0)
    earlier_restarts = record.get("pool_restarts", 0)
    versions, started_with = _versions(), record.get("versions")
    if started_with is not None and skipped and todo:
        changed = [f"{name} {started_with.get(name)} -> {version}"
                   for name, version in versions.items() if name in _RESULT_PACKAGES
                   and started_with.get(name, version) != version]
        if changed and progress:
            print(f"{protocol.name}: this run started with other versions ({', '.join(changed)}); "
                  f"its sessions may not all give what one version would", file=sys.stderr)
        if changed:
            record.setdefault("versions_before", started_with)
    record.update({
        "protocol": protocol.name,
        # (a resume from the run folder's own protocol.toml: the file the run began with)
        "source": first_source if isinstance(first_source, str) else protocol.source,
        "seed": protocol.seed,
        "sessions_total": len(everything),
        "sessions_done": skipped,
        "status": "running",
        "failures": list(earlier_failures.values()),
        "versions": versions,
        **{key: {**digests, **record.get(key, {})} for key, digests in current.items()},
    })
    record.setdefault("started", _now())
    if skipped:
        record["resumed"] = record.get("resumed", 0) + 1
    failed: dict[Job, SessionFailure] = {}
    failures: list[SessionFailure] = []
    with open_backend(spec) as backend:
        record.update(backend=backend.name, workers=backend.slots())
        _write_record(folder, record)
        if progress and todo:
            print(f"{protocol.name}: {len(todo)} session(s) to run on {backend.name}"
                  + (f" ({skipped} already done in {folder})" if skipped else ""),
                  file=sys.stderr)
        bar = tqdm(total=len(everything), initial=skipped, unit="session", desc=protocol.name,
                   disable=not progress, dynamic_ncols=True, smoothing=0.1)
        written_at = time.monotonic()
        try:
            for outcome in stream_sessions(protocol, todo, folder, backend, viewer):
                earlier_failures.pop(job_name(protocol, outcome.job), None)
                if outcome.error is not None:
                    failed[outcome.job] = _failure(protocol, outcome.job, outcome.error)
                    failures = [failed[job] for job in sorted(failed, key=_order)]
                    bar.set_postfix(failed=len(failures))
                else:
                    _write_session(folder, protocol, outcome.job, outcome.tables)
                    record["sessions_done"] += 1
                record["failures"] = [*earlier_failures.values(),
                                      *(_as_dict(f) for f in failures)]
                bar.update(1)
                if time.monotonic() - written_at >= RECORD_INTERVAL_S:
                    record["updated"] = _now()
                    _write_record(folder, record)
                    written_at = time.monotonic()
                raise_pending_interrupt()  # (once the session that finished is written)
        except KeyboardInterrupt:
            _record_stopped(folder, record, pool_restarts=earlier_restarts + backend.restarts)
            raise SweepInterrupted(folder, record["sessions_done"], len(everything)) from None
        except BackendLost as exc:
            _record_stopped(folder, record)
            raise StudyError(f"{exc}; the {record['sessions_done']} finished session(s) are "
                             f"kept in {folder}; to finish, once it runs again: "
                             f"{finish_hint(folder)}") from None
        except OSError as exc:  # the run folder's disk full or gone, say: the rest is kept
            with contextlib.suppress(OSError):
                _record_stopped(folder, record)
            if traceback_wanted():
                raise
            raise RunFolderError(
                f"{os_error_text(exc)}; the {record['sessions_done']} finished session(s) are "
                f"kept in {folder}; to finish: "
                f"{finish_hint(folder)}") from None
        except BaseException:
            _record_stopped(folder, record)
            raise
        finally:
            bar.close()
        record["pool_restarts"] = earlier_restarts + backend.restarts
    if failures:
        record.update(status="failed", updated=_now())
        _write_record(folder, record)
        shown = "\n  ".join(f.line() for f in failures[:10])
        more = f"\n  ... and {len(failures) - 10} more" if len(failures) > 10 else ""
        raise SweepFailed(
            f"{len(failures)} of {len(everything)} sessions failed:\n  {shown}{more}\n"
            f"the other {record['sessions_done']} are in {folder} (tracebacks in run.json); "
            f"to retry the failed ones: "
            f"{finish_hint(folder)}", failures, folder)
    try:
        summary = _combine(folder, protocol)
    except KeyboardInterrupt:  # (Ctrl-C or SIGTERM while the tables are combined)
        _record_stopped(folder, record)
        raise SweepInterrupted(folder, record["sessions_done"], len(everything)) from None
    except RunFolderError:  # a session table damaged inside: the run is not complete
        _record_stopped(folder, record)
        raise
    seconds = time.perf_counter() - started
    record.update(status="complete", seconds=round(seconds, 3), finished=_now(), updated=_now())
    _write_record(folder, record)
    return RunResult(folder=folder, summary=summary, seconds=seconds, skipped=skipped)


def _record_stopped(folder: Path, record: dict, **more) -> None:
    """run.json says the run stopped before it was complete (a resume finishes it)."""
    record.update(status="interrupted", updated=_now(), **more)
    _write_record(folder, record)


def _check_batch(protocol: Protocol) -> dict[str, tuple]:
    """Refuse, before anything runs, conditions that need a person (``study live``) or replay
    a recorded session that cannot be replayed: not there (as loading a protocol file found
    already, at its line; a protocol made in code is checked here alone), nothing taught in
    it, or recorded on another map. Checked here rather than when a protocol loads: a finished
    run's protocol must still load for its analysis after the session has moved. Returns what
    each replayed session holds, by its path."""
    from study.teachers.replay import ReplayTeacher
    from study.teaching import TeacherKind, Timing

    replayed = {}
    for index, condition in enumerate(protocol.conditions):
        teaching = condition.teaching
        where = f"{protocol.source or protocol.name}: conditions[{index}] ('{condition.name}')"
        if teaching.timing is Timing.NONE:
            continue
        if teaching.teacher.kind is TeacherKind.JOYSTICK:
            raise StudyError(
                f"{where} is taught by teacher kind 'joystick', a person at the controls: run "
                f"this protocol with 'study live', not 'study run'")
        if teaching.teacher.kind is TeacherKind.REPLAY:
            try:
                held = replayed[teaching.teacher.session] = ReplayTeacher.read_session(
                    Path(teaching.teacher.session))
                ReplayTeacher.check_map(held[0], grid_tables(load_map(condition.world.map)),
                                        condition.world.map)
            except StudyError as exc:
                # a named teacher's session may be set in its [teachers.NAME] table (or in the
                # teacher file that table names) rather than in the condition: say which
                label = teaching.teacher.label
                named = f" (teacher '{label}')" if label else ""
                raise StudyError(f"{where}: teaching.teacher.session{named}: {exc}") from None
    return replayed


def _write_session(folder: Path, protocol: Protocol, job: Job, tables: dict) -> None:
    """Land one finished session in the run folder; the problems file last."""
    for name, content in tables.get("files", {}).items():
        write_bytes_atomic(folder / "sessions" / name, content)
    for table in TABLES:
        write_atomic(tables[table], session_path(folder, protocol, job, table))
    # its journal: its Parquet table now stands for it; a cut run's kept aside: it holds them
    name = job_name(protocol, job)
    for stale in (folder / "sessions" / f"{name}{JOURNAL_SUFFIX}", *_cut_copies(folder, name)):
        stale.unlink(missing_ok=True)


#: Where a resume keeps the recording of a session that was cut short, until the session has run
#: to its end again (sessions/cut/).
CUT_FOLDER = "cut"


#: The files of a session's recording that a resume keeps when the session was cut short.
_RECORDING_SUFFIXES = (JOURNAL_SUFFIX, ".rrd")


def _recording_files(folder: Path, name: str) -> list[Path]:
    return [folder / f"{name}{suffix}" for suffix in _RECORDING_SUFFIXES]


def _cut_copies(folder: Path, name: str) -> list[Path]:
    return _recording_files(folder / "sessions" / CUT_FOLDER, name)


def _keep_cut_recordings(folder: Path, names: list[str]) -> list[str]:
    """Move the recordings of the sessions ``names`` that were cut short (a journal or a .rrd
    without the session's tables) into ``sessions/cut/``; return those moved.

    A resume runs a cut session again from its start, which would write over what it recorded:
    the new run records the same (the same seeds), but may be cut sooner. Of two cut recordings
    of one session the longer is kept; both go once the session is whole. (``study analyze``
    reads the longer journal of the two places, so a resume cut before the session ran again
    hides nothing.)
    """
    kept = []
    for name in names:
        present = [path for path in _recording_files(folder / "sessions", name) if path.exists()]
        if not present:
            continue
        earlier = [path for path in _cut_copies(folder, name) if path.exists()]
        # (the same settings record the same files, which grow as the session goes on)
        if sum(p.stat().st_size for p in earlier) >= sum(p.stat().st_size for p in present):
            for path in present:  # the earlier cut got further: it stays
                path.unlink()
        else:
            for path in earlier:
                path.unlink()
            aside = folder / "sessions" / CUT_FOLDER
            aside.mkdir(exist_ok=True)
            for path in present:
                os.replace(path, aside / path.name)
        kept.append(name)
    return kept


def _combine(folder: Path, protocol: Protocol) -> pd.DataFrame:
    """Write the run's tables in protocol order and its summary; return the summary.

    A session table whose footer reads (so the resume took it as whole) but whose content
    does not, or whose columns are not those of the others, is named, with how to run that
    session again."""
    for table in TABLES:
        named = {session_path(folder, protocol, job, table): job_name(protocol, job)
                 for job in jobs(protocol)}
        parts = []
        for path, name in named.items():
            try:
                parts.append(pq.read_table(path))
            except (OSError, pa.ArrowException) as exc:
                _damaged_table(folder, path, name, f"its content cannot be read ({exc})")
        # (the schema most of them have, its metadata aside: a Schema's hash counts it, ==
        # does not)
        schemas = Counter(part.schema.remove_metadata() for part in parts)
        usual = schemas.most_common(1)[0][0] if schemas else None
        for (path, name), part in zip(named.items(), parts):
            if not part.schema.equals(usual):
                _damaged_table(folder, path, name, "its columns are not those of the other "
                                                   "sessions' tables")
        write_atomic(pa.concat_tables(parts), folder / f"{table}.parquet")
    problems = read_table(folder / "problems.parquet")
    summary = summarize(problems, [c.name for c in protocol.conditions])
    (folder / "summary.md").write_text(
        f"# {protocol.name}\n\n{protocol.description}\n\n{format_summary(summary)}\n"
    )
    summary.to_csv(folder / "summary.csv", index=False)
    return summary


def _damaged_table(folder: Path, path: Path, name: str, why: str) -> typing.NoReturn:
    """Refuse session ``name``'s damaged table at ``path``, saying how to run it again (its
    name, not the file's up to a dot: a condition's name may hold one)."""
    raise RunFolderError(f"{path}: a damaged session table: {' '.join(why.split())}; delete "
                         f"{path.parent / name}.*parquet to run that session again: "
                         f"{finish_hint(folder)}")


def _failure(protocol: Protocol, job: Job, error: BaseException) -> SessionFailure:
    condition = protocol.conditions[job.condition].name
    return SessionFailure(
        session=session_name(condition, job.experiment), condition=condition,
        experiment=job.experiment, seed=protocol.seed,
        error=f"{type(error).__name__}: {error}",
        traceback="".join(traceback.format_exception(error)))


def _order(job: Job) -> tuple[int, int]:
    return job.condition, job.experiment


def _as_dict(failure: SessionFailure) -> dict:
    return {name: getattr(failure, name) for name in SessionFailure.__slots__}


def _clean_temporaries(folder: Path) -> None:
    """Remove the half-written files of a run that was killed mid-write."""
    for where, pattern in ((folder / "sessions", ".*.tmp-*"), (folder / "maps", ".*.tmp-*"),
                           (folder, ".*.tmp*")):
        for temporary in where.glob(pattern):
            temporary.unlink(missing_ok=True)


def _now() -> str:
    return dt.datetime.now().isoformat(timespec="seconds")


#: What the keys of run.json that are read back hold (a key may be absent).
_RECORD_KEYS = {"status": (str,), "failures": (list,), "maps": (dict,), "replayed": (dict,),
                "resumed": (int,), "sessions_done": (int,), "updated": (str, type(None)),
                "backend": (str, type(None)), "pool_restarts": (int,), "versions": (dict,)}


def read_record(folder: Path) -> dict:
    """A run folder's ``run.json`` ({} for a folder without one: its first run stopped before
    writing it).

    A damaged one is refused, naming the file: a resume would otherwise take it for none and
    lose what it holds - the failures, and what the maps and replayed sessions were when the
    run started, which keep a resume from mixing two of them.
    """
    path = folder / "run.json"
    if not path.is_file():
        return {}
    try:
        record = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        found = f"a damaged file ({exc})"
    else:
        if not isinstance(record, dict):
            found = f"a JSON {type(record).__name__}"
        else:
            wrong = [key for key, kinds in _RECORD_KEYS.items()
                     if key in record and not isinstance(record[key], kinds)]
            # (what status and a resume read inside them: each failure's session, seed and
            # error; the digests, by file)
            failures = record.get("failures", [])
            if "failures" not in wrong and not all(
                    isinstance(f, dict) and {"session", "seed", "error"} <= f.keys()
                    for f in failures):
                wrong.append("failures")
            wrong += [key for key in ("maps", "replayed") if key not in wrong and not all(
                isinstance(v, str) for v in record.get(key, {}).values())]
            if not wrong:
                return record
            found = ", ".join(f"'{key}' = {json.dumps(record[key])[:40]}" for key in wrong)
    raise RunFolderError(f"{path}: expected the record study run keeps (a JSON object: status, "
                         f"failures, the maps' digests, ...), found {found}; put back the "
                         f"file the run wrote (a resume, study status and analyze read it), or "
                         f"run the protocol into a new folder")


def _write_record(folder: Path, record: dict) -> None:
    text = json.dumps(record, indent=2) + "\n"
    replace_atomically(folder / "run.json", lambda temporary: temporary.write_text(text))


@dataclass(frozen=True)
class SweepStatus:
    """How far the sweep in a run folder is (``study status``)."""

    folder: Path
    protocol: str
    status: str
    total: int
    done: int
    by_condition: dict[str, tuple[int, int]]
    """Condition name -> (finished, total)."""
    failures: list[dict] = field(default_factory=list)
    updated: str | None = None
    backend: str | None = None
    damaged: list[str] = field(default_factory=list)
    """Sessions written once whose tables can no longer be read (a resume runs them again)."""
    in_progress: bool | None = None
    """A ``study run`` writes into the folder now (None: not known, a folder without a lock)."""

    def report(self) -> str:
        """Lines for the terminal."""
        share = self.done / self.total if self.total else 1.0
        lines = [f"{self.folder}: {self.protocol}, {self.status}",
                 f"sessions   {self.done} of {self.total} finished ({share:.0%})"]
        if self.backend:
            lines.append(f"backend    {self.backend}")
        if self.updated:
            lines.append(f"updated    {self.updated}")
        width = max((len(name) for name in self.by_condition), default=0)
        for name, (done, total) in self.by_condition.items():
            lines.append(f"  {name:<{width}}  {done:>4} / {total}")
        for failure in self.failures:
            lines.append(f"failed     {failure['session']} (seed {failure['seed']}): "
                         f"{failure['error']}")
        if self.damaged:
            lines.append(f"damaged    {', '.join(self.damaged)}: a table can no longer be read; "
                         f"a resume runs them again")
        # (all sessions done but not combined - interrupted then, or its process gone - is
        # finished by the same command, which combines them)
        unfinished = self.done < self.total or not self.status.startswith("complete")
        if unfinished and not self.in_progress:
            lines.append("to finish: " + finish_hint(self.folder))
        return "\n".join(lines)


def sweep_status(folder: Path) -> SweepStatus:
    """Count the finished sessions in a run folder; raise RunFolderError if it is not one.

    Reads only the names in its protocol.toml, not the whole protocol: a sweep whose map or
    teacher file has gone since it ran still says how far it got.
    """
    folder = Path(folder)
    protocol_file = folder / "protocol.toml"
    if not protocol_file.is_file():
        found = ("no such folder" if not folder.exists() else
                 "a file" if not folder.is_dir() else "no protocol.toml in it")
        raise RunFolderError(f"{folder}: expected a run folder with protocol.toml, found "
                             f"{found}")
    if (folder / "session.json").is_file() and not (folder / "run.json").is_file():
        raise RunFolderError(f"{folder}: expected a run folder of 'study run', found a live "
                             f"session's folder (session.json: its status is there); study "
                             f"replay, export and analyze take it, and 'study live ... "
                             f"--from-part N' goes on with a participant's run")
    try:
        resolved = tomllib.loads(protocol_file.read_text())
        name = str(resolved["name"])
        experiments = int(resolved["experiments"])
        conditions = [str(condition["name"]) for condition in resolved["conditions"]]
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, KeyError, TypeError,
            ValueError) as exc:
        found = (f"no key {exc}" if isinstance(exc, KeyError) else
                 f"a damaged file ({exc})")
        raise RunFolderError(f"{protocol_file}: expected the resolved protocol of a run "
                             f"(name, experiments, conditions), found {found}") from None
    record = read_record(folder)
    by_condition: dict[str, tuple[int, int]] = {}
    damaged = []
    for condition in conditions:
        names = [session_name(condition, e) for e in range(experiments)]
        there = [name for name in names if finished(folder, name)]
        broken = [name for name in there if not readable(folder, name)]
        damaged += broken
        by_condition[condition] = (len(there) - len(broken), experiments)
    done = sum(count for count, _ in by_condition.values())
    total = len(conditions) * experiments
    status = record.get("status", "unknown")
    in_progress = _run_in_progress(folder)
    if status == "running" and in_progress is False:
        # its run.json says running, but no process holds the folder: killed, or lost its host
        status = ("stopped (its process is gone: killed?)" if done < total else
                  "finished, not yet combined (its process is gone)")
    elif status == "running" and done == total:
        status = "finished, not yet combined"
    elif status == "complete" and done < total:
        status = "incomplete (sessions were removed or damaged after it completed)"
    return SweepStatus(folder=folder, protocol=name, status=status, total=total,
                       done=done, by_condition=by_condition,
                       failures=record.get("failures", []), updated=record.get("updated"),
                       backend=record.get("backend"), damaged=damaged,
                       in_progress=in_progress)
