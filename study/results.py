"""The per-problem results table: its schema, atomic writing, and the run summary.

One row per problem of every session. Columns (documented in ``docs/results.md``):

=================  =======  =====================================================================
column             type     meaning
=================  =======  =====================================================================
condition          string   the condition's name
experiment         int32    experiment (seed) index, 0-based
problem            int32    problem index within the experiment, 0-based; teaching trials
                            before autonomous learning are numbered -T..-1
phase              string   ``teach`` (a teaching trial), ``explore`` (even problems) or
                            ``exploit`` (odd problems)
steps              int32    steps taken (to food, or to the cut at ``max_steps``)
food               bool     whether the problem ended on food
taught             int32    taught steps in the problem
requests           int32    passive teaching: requests the robot raised in the problem
answered           int32    ... of which answered in time
missed             int32    ... of which missed (the robot explored alone)
interventions      int32    anytime teaching: interventions in the problem
system_error       float64  mean over the problem's steps of the normalised prediction error
start_s            float64  session clock when the problem started (after the reset)
end_s              float64  session clock when it ended
macro              int32    macroclassifiers in the population after the problem
micro              int32    microclassifiers (sum of numerosities) after the problem
taught_macro       int32    macroclassifiers made or rewritten by instruction
descended_macro    int32    macroclassifiers descended from taught ones through the GA
taught_micro       int32    numerosity of the taught macroclassifiers
descended_micro    int32    numerosity of the descended macroclassifiers
=================  =======  =====================================================================

Moving averages are an analysis step; the table holds raw values only.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from study.atomic import replace_atomically

PROBLEM_SCHEMA = pa.schema(
    [
        ("condition", pa.string()),
        ("experiment", pa.int32()),
        ("problem", pa.int32()),
        ("phase", pa.string()),
        ("steps", pa.int32()),
        ("food", pa.bool_()),
        ("taught", pa.int32()),
        ("requests", pa.int32()),
        ("answered", pa.int32()),
        ("missed", pa.int32()),
        ("interventions", pa.int32()),
        ("system_error", pa.float64()),
        ("start_s", pa.float64()),
        ("end_s", pa.float64()),
        ("macro", pa.int32()),
        ("micro", pa.int32()),
        ("taught_macro", pa.int32()),
        ("descended_macro", pa.int32()),
        ("taught_micro", pa.int32()),
        ("descended_micro", pa.int32()),
    ]
)

#: One row per session: the teacher's load (study.load_model.LoadMetrics; docs/load-model.md).
LOAD_SCHEMA = pa.schema(
    [("condition", pa.string()), ("experiment", pa.int32()), ("session_end_s", pa.float64())]
    + [(name, pa.int64()) for name in ("teach_count", "teaching_trials", "input_events",
                                       "requests", "answered", "missed", "interventions")]
    + [(name, pa.float64()) for name in ("window_s", "teaching_s", "waiting_s", "vigilance_s",
                                         "responding_s", "watching_s", "latency_mean_s",
                                         "latency_p95_s", "physical", "mental", "load_index")]
)

#: Problems at each end of the run that the summary averages over.
WINDOW = 50


def to_table(frame: pd.DataFrame, schema: pa.Schema = PROBLEM_SCHEMA) -> pa.Table:
    """A pyarrow table with exactly the schema's columns and types."""
    return pa.Table.from_pandas(frame[schema.names], schema=schema, preserve_index=False)


def write_atomic(table: pa.Table, path: Path) -> None:
    """Write a Parquet file so that it is either complete or absent (temp file, then rename:
    :func:`study.atomic.replace_atomically`)."""
    replace_atomically(path, lambda temporary: pq.write_table(table, temporary,
                                                               compression="zstd"))


def read_table(path: Path) -> pd.DataFrame:
    """Read a results table into pandas."""
    return pq.read_table(path).to_pandas()


def t_quantile_975(dof):
    """Student's t 97.5% quantile (two-sided 95% intervals) for ``dof`` degrees of freedom, an
    integer or an array of them (NaN below 1): every interval the summary and the analysis
    give uses this one."""
    from scipy import stats  # (only where an interval is made: a session never needs it)

    dof = np.asarray(dof, dtype=np.float64)
    quantile = np.where(dof >= 1, stats.t.ppf(0.975, np.maximum(dof, 1.0)), np.nan)
    return float(quantile) if quantile.ndim == 0 else quantile


def mean_ci95(values) -> tuple[float, float]:
    """Mean and half-width of its 95% confidence interval (t-based; NaN for one value)."""
    array = np.asarray(values, dtype=np.float64)
    array = array[~np.isnan(array)]
    if array.size == 0:
        return math.nan, math.nan
    mean = float(array.mean())
    if array.size == 1:
        return mean, math.nan
    sem = float(array.std(ddof=1)) / math.sqrt(array.size)
    return mean, t_quantile_975(array.size - 1) * sem


def windowed(exploit: pd.DataFrame, first: int | None, last: int | None,
             planned: int | None) -> pd.DataFrame:
    """The first or last N rows of each experiment's exploit problems (in table order; neither:
    all of them), of the experiments that have them: with the exploit problems ``planned`` per
    experiment, one cut short is left out of "last N" and of "all" (its last problems are not
    the run's), and out of "first N" when it has fewer than N of the run's (a run shorter than
    N: all it planned)."""
    if planned is not None:
        counts = exploit.groupby("experiment").size()
        need = min(first, planned) if first is not None else planned
        exploit = exploit[exploit["experiment"].isin(counts.index[counts >= need])]
    if first is None and last is None:
        return exploit
    groups = exploit.groupby("experiment", sort=True)
    return groups.head(first) if first is not None else groups.tail(last)


def summarize(problems: pd.DataFrame, conditions: list[str] | None = None,
              planned: int | None = None) -> pd.DataFrame:
    """Per condition: early and late exploit steps to food and system error, population size.

    Each figure is the mean over experiments (with a 95% interval) of a per-experiment mean over
    the first or last :data:`WINDOW` exploit problems; with the exploit problems ``planned`` per
    experiment, of the experiments that have them (see :func:`windowed`).
    """
    exploit = problems[problems["phase"] == "exploit"]
    order = conditions or list(dict.fromkeys(problems["condition"]))
    rows = []
    for condition in order:
        runs = exploit[exploit["condition"] == condition]
        if runs.empty:
            continue
        first = windowed(runs, WINDOW, None, planned).groupby("experiment")
        last = windowed(runs, None, WINDOW, planned).groupby("experiment")
        row = {"condition": condition, "experiments": int(runs["experiment"].nunique())}
        for label, group, column in (("steps_first50", first, "steps"),
                                     ("steps_last50", last, "steps"),
                                     ("error_last50", last, "system_error")):
            mean, half = mean_ci95(group[column].mean().to_numpy())
            row[label] = mean
            row[f"{label}_ci95"] = half
        final = problems[problems["condition"] == condition].groupby("experiment").tail(1)
        row["macro_final"] = float(final["macro"].mean())
        rows.append(row)
    return pd.DataFrame(rows)


def format_summary(summary: pd.DataFrame) -> str:
    """The summary as an aligned Markdown table (printed by ``study run``, kept as summary.md)."""
    header = ("| condition | experiments | steps to food, first 50 exploit | "
              "steps to food, last 50 exploit | system error, last 50 | macroclassifiers |")
    lines = [header, "|---|---:|---:|---:|---:|---:|"]
    if summary.empty:
        # (problems alternate explore, exploit from problem 0: a run of one has no exploit one)
        return "\n".join(lines + ["", "(no exploit problem yet: the summary is of the exploit "
                                       "problems, every second one from problem 1)"])
    for row in summary.itertuples(index=False):
        lines.append(
            f"| {row.condition} | {row.experiments} | "
            f"{_pm(row.steps_first50, row.steps_first50_ci95, 2)} | "
            f"{_pm(row.steps_last50, row.steps_last50_ci95, 3)} | "
            f"{_pm(row.error_last50, row.error_last50_ci95, 4)} | {row.macro_final:.0f} |"
        )
    lines += ["", ("(mean over experiments ± the half-width of its 95% confidence interval; "
                   "macroclassifiers at the end)")]
    return "\n".join(lines)


def _pm(mean: float, half: float, digits: int) -> str:
    if math.isnan(half):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {half:.{digits}f}"
