"""Reading run folders, and the curves every figure is made of.

Analysis reads run folders only (never live objects), so any run - old, cut short, from another
machine - is analysed the same way. A run that did not finish has no ``problems.parquet``; its
finished sessions under ``sessions/`` are read instead and the run is marked incomplete.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from study.errors import RunFolderError, StudyError
from study.protocol import Protocol
from study.recording.files import live_session_status
from study.recording.table import JOURNAL_SUFFIX, TABLE_SUFFIX, read_events
from study.results import PROBLEM_SCHEMA, t_quantile_975, windowed
from study.sweep import CUT_FOLDER, read_record, stored_protocol

#: Moving-average window of the literature's learning curves (exploit problems).
WINDOW = 50
#: Exploit problems at which the learning curve is tabulated (``curve.csv``).
CHECKPOINTS = (50, 100, 250, 500, 1000, 1500, 2000, 2500)


@dataclass(frozen=True)
class Run:
    """A run folder's protocol, per-problem table and record."""

    folder: Path
    protocol: Protocol
    problems: pd.DataFrame
    record: dict
    complete: bool
    load: pd.DataFrame | None = None
    """Per-session load metrics (``load.parquet``), when the run has them."""

    @cached_property
    def teacher_left(self) -> dict[tuple[str, int], float]:
        """When the teacher left each session, by (condition, experiment): the session clock
        time of its ``teacher_gone`` event (their time up, the trials done or the budget used).
        Sessions without one - no teacher, or cut short before - are absent."""
        return teacher_left_times(self.folder)

    @property
    def planned_exploit(self) -> int:
        """The exploit problems of a whole experiment (the odd problems)."""
        return self.protocol.problems // 2

    @cached_property
    def conditions(self) -> list[str]:
        """Condition names in protocol order, those present in the table."""
        present = set(self.problems["condition"].unique())
        return [c.name for c in self.protocol.conditions if c.name in present]


def load_run(folder: Path) -> Run:
    """Load a run folder; raise :class:`RunFolderError` saying what is missing or wrong."""
    folder = Path(folder)
    if not folder.is_dir():
        raise RunFolderError(f"{folder}: expected a run folder (made by 'study run'), found "
                             f"{'a file' if folder.exists() else 'nothing'}")
    protocol_file = folder / "protocol.toml"
    if not protocol_file.is_file():
        raise RunFolderError(f"{folder}: expected protocol.toml in a run folder, found none "
                             f"(is this a run folder made by 'study run'?)")
    try:
        protocol = stored_protocol(folder)  # (its map files as the run had them)
    except RunFolderError:  # (its run.json, which names itself)
        raise
    except StudyError as exc:
        raise RunFolderError(f"{folder}: its protocol.toml does not load: {exc}") from None
    record_file = folder / "run.json"
    record = read_record(folder)
    table_file = folder / "problems.parquet"
    if table_file.is_file():
        problems = _read(table_file)
        complete = record.get("status", "complete") == "complete"
        if not record_file.is_file() and (folder / "session.json").is_file():
            # a live session's folder: its own status
            complete = live_session_status(folder) == "complete"
    else:
        # a session's problems file is written last: it marks the session as finished; a
        # session cut short left a journal, whose problem_end events give its finished problems
        sessions = folder / "sessions"
        parts = [_read(p) for p in sorted(sessions.glob("*.parquet")) if p.name.count(".") == 1]
        parts += [cut_session_problems(p) for p in cut_journals(sessions)]
        live_journal = folder / f"session{JOURNAL_SUFFIX}"  # a live session's folder
        if live_journal.is_file():
            parts.append(cut_session_problems(live_journal))
        parts = [p for p in parts if len(p)]
        if not parts:
            raise RunFolderError(f"{folder}: expected problems.parquet or finished problems in "
                                 f"sessions/, found neither (the run stopped before any problem "
                                 f"was recorded)")
        problems = pd.concat(parts, ignore_index=True)
        complete = False
    missing = [c for c in PROBLEM_SCHEMA.names if c not in problems.columns]
    if missing:
        raise RunFolderError(f"{table_file}: expected the columns of a results table, missing "
                             f"{', '.join(missing)}")
    load_file = folder / "load.parquet"
    if load_file.is_file():
        load = _read(load_file)
    else:
        parts = sorted((folder / "sessions").glob("*.load.parquet"))
        load = pd.concat([_read(p) for p in parts], ignore_index=True) if parts else None
    return Run(folder=folder, protocol=protocol, problems=problems, record=record,
               complete=complete, load=load)


def cut_journals(sessions: Path) -> list[Path]:
    """The journals of a run's sessions cut short: in ``sessions/``, or where a resume keeps
    them until the session is whole (``sessions/cut/``); of two of one session the longer (the
    one that got further: a resume cut in turn may have recorded less)."""
    longest: dict[str, Path] = {}
    for journal in [*sessions.glob(f"*{JOURNAL_SUFFIX}"),
                    *(sessions / CUT_FOLDER).glob(f"*{JOURNAL_SUFFIX}")]:
        name = journal.name.removesuffix(JOURNAL_SUFFIX)
        if name not in longest or journal.stat().st_size > longest[name].stat().st_size:
            longest[name] = journal
    return [longest[name] for name in sorted(longest)]


def teacher_left_times(folder: Path) -> dict[tuple[str, int], float]:
    """The ``teacher_gone`` times of the sessions recorded in a run folder (see
    :attr:`Run.teacher_left`): from its event table, or for a run cut short from its sessions'
    tables and journals, or a live session's own (one that cannot be read is left out)."""
    combined = folder / "events.parquet"
    if combined.is_file():
        paths = [combined]
    else:
        sessions = folder / "sessions"
        paths = sorted(sessions.glob(f"*{TABLE_SUFFIX}")) + cut_journals(sessions)
        paths += [path for path in (folder / f"session{TABLE_SUFFIX}",
                                    folder / f"session{JOURNAL_SUFFIX}") if path.is_file()]
    left: dict[tuple[str, int], float] = {}
    for path in paths:
        if path.suffix == ".parquet":  # (only the rows wanted: a run's table is large)
            try:
                table = pq.read_table(path, columns=["session", "kind", "sim_time"],
                                      filters=[("kind", "==", "teacher_gone")])
            except Exception:  # (damaged: its session's part ends at available_s, as unknown)
                continue
        else:
            try:
                table = read_events(path).table.select(["session", "kind", "sim_time"])
            except RunFolderError:
                continue
        gone = table.to_pandas()
        for session, time in zip(gone.loc[gone["kind"] == "teacher_gone", "session"],
                                 gone.loc[gone["kind"] == "teacher_gone", "sim_time"]):
            condition, _, number = str(session).rpartition("__")
            if number.isdigit():
                left.setdefault((condition, int(number)), float(time))
    return left


def cut_session_problems(journal: Path) -> pd.DataFrame:
    """The finished problems of a session cut short, re-derived from its journal's
    ``problem_end`` events (the same columns as a problems table). The condition and experiment
    come from the session the events are stamped with (``CONDITION__EXP``: a live session's
    journal is named ``session``), else from the journal's name."""
    events = read_events(journal).table.to_pandas()
    stamped = events["session"].dropna().unique()
    name = str(stamped[0]) if len(stamped) == 1 else journal.name.removesuffix(JOURNAL_SUFFIX)
    condition, _, number = name.rpartition("__")
    experiment = int(number)
    ends = events[events["kind"] == "problem_end"]
    frame = pd.DataFrame({
        "condition": condition,
        "experiment": np.full(len(ends), experiment, dtype=np.int32),
        "problem": ends["problem"].to_numpy(np.int32),
        "phase": ends["detail"].to_numpy(),
        "steps": ends["steps"].to_numpy(np.int32),
        "food": ends["food"].to_numpy(bool),
        "system_error": ends["value"].to_numpy(np.float64),
        "start_s": ends["start_s"].to_numpy(np.float64),
        "end_s": ends["sim_time"].to_numpy(np.float64),
    })
    for column in ("taught", "requests", "answered", "missed", "interventions", "macro", "micro",
                   "taught_macro", "descended_macro", "taught_micro", "descended_micro"):
        frame[column] = ends[column].to_numpy(np.int32)
    return frame[PROBLEM_SCHEMA.names]


def _read(path: Path) -> pd.DataFrame:
    try:
        return pq.read_table(path).to_pandas()
    except Exception as exc:  # pyarrow raises several types for a damaged file
        raise RunFolderError(f"{path}: not a readable Parquet table ({exc})") from None


@dataclass(frozen=True)
class Band:
    """A curve over experiments: x, mean, and the 95% interval around it."""

    x: np.ndarray
    mean: np.ndarray
    low: np.ndarray
    high: np.ndarray
    experiments: int


def band(matrix: pd.DataFrame) -> Band:
    """Mean and t-based 95% interval across columns (experiments) for every row (x)."""
    values = matrix.to_numpy(dtype=np.float64)
    count = np.sum(~np.isnan(values), axis=1)
    with warnings.catch_warnings():  # rows with no (or one) value give NaN, which is right
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(values, axis=1)
        sd = (np.nanstd(values, axis=1, ddof=1) if values.shape[1] > 1
              else np.full(len(mean), np.nan))
    t = t_quantile_975(count - 1)
    half = t * sd / np.sqrt(np.maximum(count, 1))
    return Band(x=matrix.index.to_numpy(), mean=mean, low=mean - half, high=mean + half,
                experiments=int(values.shape[1]))


def exploit_curve(problems: pd.DataFrame, condition: str, column: str,
                  window: int = WINDOW, by: str = "problem") -> pd.DataFrame:
    """Moving average over ``window`` exploit problems, one column per experiment, indexed by
    the problem number at the end of each window (``by="problem"``) or by the number of exploit
    problems up to and including it (``by="exploit"``: ``window`` for the first window)."""
    rows = problems[(problems["condition"] == condition) & (problems["phase"] == "exploit")]
    if by == "exploit":
        rows = rows.sort_values(["experiment", "problem"])
        rows = rows.assign(exploit=rows.groupby("experiment").cumcount() + 1)
    elif by != "problem":
        raise ValueError(f"by: expected 'problem' or 'exploit', got {by!r}")
    wide = rows.pivot(index=by, columns="experiment", values=column).sort_index()
    return wide.rolling(window, min_periods=window).mean().dropna(how="all")


def learning_curve(problems: pd.DataFrame, conditions: list[str],
                   checkpoints: tuple[int, ...] = CHECKPOINTS,
                   window: int = WINDOW) -> pd.DataFrame:
    """Steps to food and system error at exploit-problem checkpoints, one row per condition and
    checkpoint: the moving average over ``window`` exploit problems ending at the checkpoint's
    exploit problem, per experiment, then the mean and the standard deviation (``ddof=1``)
    across the experiments that reached it. Checkpoints that no experiment of a condition
    reached are left out."""
    rows = []
    for condition in conditions:
        curves = {column: exploit_curve(problems, condition, column, window, by="exploit")
                  for column in ("steps", "system_error")}
        for checkpoint in checkpoints:
            if checkpoint not in curves["steps"].index:
                continue
            row = {"condition": condition, "exploit_problems": checkpoint,
                   "experiments": int(curves["steps"].loc[checkpoint].notna().sum())}
            for column, curve in curves.items():
                # (a curve with NaN in every window at the checkpoint - a system error with no
                # term - lacks the row: its mean is NaN, not an error)
                values = (curve.loc[checkpoint].dropna() if checkpoint in curve.index
                          else pd.Series(dtype=float))
                row[f"{column}_mean"] = float(values.mean())
                row[f"{column}_sd"] = float(values.std(ddof=1)) if len(values) > 1 else np.nan
            rows.append(row)
    columns = ["condition", "exploit_problems", "experiments", "steps_mean", "steps_sd",
               "system_error_mean", "system_error_sd"]
    return pd.DataFrame(rows, columns=columns)


def taught_share(problems: pd.DataFrame, condition: str, by: str) -> pd.DataFrame:
    """Share of taught and taught-descended classifiers after each problem (``by`` = ``macro``
    or ``micro``), one column per experiment; teaching trials are left out."""
    rows = problems[(problems["condition"] == condition) & (problems["problem"] >= 0)]
    share = (rows[f"taught_{by}"] + rows[f"descended_{by}"]) / rows[by].where(rows[by] > 0)
    frame = rows.assign(share=share)
    return frame.pivot(index="problem", columns="experiment", values="share").sort_index()


def per_experiment(problems: pd.DataFrame, condition: str, column: str, first: int | None = None,
                   last: int | None = None, untaught: bool = False,
                   planned: int | None = None) -> pd.Series:
    """Per experiment, the mean of ``column`` over its first or last N exploit problems (or all);
    ``untaught``: over those of them the teacher taught no step in (the window stays the same);
    ``planned``: the exploit problems an experiment has when whole - one cut short is left out
    of a window it does not fill (:func:`study.results.windowed`), and of "all"."""
    rows = problems[(problems["condition"] == condition) & (problems["phase"] == "exploit")]
    rows = rows.sort_values(["experiment", "problem"])
    rows = windowed(rows, first, last, planned)
    if untaught:
        rows = rows[rows["taught"] == 0]
    return rows.groupby("experiment")[column].mean()
