"""``study analyze RUN_DIR``: figures, tables and a Markdown report from a run folder.

Writes into ``RUN_DIR/analysis/`` (or ``--out``):

* ``fig6_steps_to_food.png``, ``fig7_system_error.png``, ``fig8_taught_share.png``,
  ``teaching_amount.png``;
* ``summary.csv``, ``curve.csv`` (steps to food and system error at exploit-problem
  checkpoints), ``early.csv`` (first 50 exploit problems per condition), ``spread.csv`` (share
  of taught and descended classifiers), ``claims.csv``;
* ``report.md``: all of the above, with the paper's claims beside what the run measured.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from analysis import claims as C
from analysis import figures, timing
from analysis.runs import WINDOW, Run, learning_curve, load_run
from study.results import format_summary, summarize
from study.teaching import Timing
from study.world import MapInfo, grid_tables, load_map


@dataclass(frozen=True)
class Analysis:
    """Where an analysis landed."""

    folder: Path
    report: Path
    figures: list[Path]
    claims: list[C.Claim]
    cut_short: str | None = None
    """How much of a run cut short - or with failed sessions - the analysis covers (None: the
    whole run)."""


def analyze(run_folder: Path, out: Path | None = None,
            target_steps: float | None = None) -> Analysis:
    """Analyse a run folder; return where the report and figures are.

    ``target_steps`` is the early performance the timing analysis looks for the cheapest way
    to (default: 25% fewer early steps than no teaching).
    """
    run = load_run(run_folder)
    out = Path(out) if out is not None else run.folder / "analysis"
    out.mkdir(parents=True, exist_ok=True)
    grid = load_map(run.protocol.conditions[0].world.map)
    tables = grid_tables(grid)
    optimum = MapInfo.of(grid).optimal_steps
    sensor_strings = len(set(tables.sensors[tables.free_cells].tolist()))
    notes = _notes(run)
    if len({c.world.map for c in run.protocol.conditions if c.name in run.conditions}) > 1:
        optimum = None  # (one line would be one map's optimum only)

    baseline, teaching = C.baseline_and_teaching(run)
    summary = summarize(run.problems, run.conditions, planned=run.planned_exploit)
    summary.to_csv(out / "summary.csv", index=False)
    curve = learning_curve(run.problems, run.conditions)
    curve.to_csv(out / "curve.csv", index=False)
    early = C.early_rows(run)
    pd.DataFrame([dataclasses.asdict(r) for r in early]).to_csv(out / "early.csv", index=False)
    spread = C.spread_rows(run, teaching)
    spread.to_csv(out / "spread.csv", index=False)
    verdicts = C.evaluate(run, sensor_strings)
    pd.DataFrame([dataclasses.asdict(c) for c in verdicts]).to_csv(out / "claims.csv",
                                                                   index=False)

    made = [
        figures.steps_to_food(run, out / "fig6_steps_to_food.png", optimum),
        figures.system_error(run, out / "fig7_system_error.png"),
    ]
    if teaching:
        made.append(figures.taught_spread(run, out / "fig8_taught_share.png",
                                          [name for name, _ in teaching]))
    if early:
        made.append(figures.teaching_amount(
            [(r.condition, r.trials, r.mean, r.ci95, r.teacher) for r in early],
            out / "teaching_amount.png",
            f"{run.protocol.name}: early performance against the amount of teaching"))
    extra: list[str] = []
    timing_figures: list[Path] = []  # (linked inside the timing section)
    if timing.applies(run, run.load):
        extra, timing_figures = timing.section(run, run.load, out, target_steps)
    report = out / "report.md"
    report.write_text(_markdown(run, summary, curve, early, spread, verdicts, made, out, extra,
                                notes))
    made += timing_figures
    return Analysis(folder=out, report=report, figures=made, claims=verdicts,
                    cut_short=None if run.complete else _cut_short(run))


def _notes(run: Run) -> list[str]:
    """What the analysis chose that a reader of the report would not see otherwise."""
    conditions = [c for c in run.protocol.conditions if c.name in run.conditions]
    notes = []
    untaught = [c.name for c in conditions if c.teaching.timing is Timing.NONE]
    if len(untaught) > 1:
        notes.append(f"{', '.join(untaught[1:])}: no teaching too; the paper's comparison takes "
                     f"the first, {untaught[0]}, as the baseline (the summary and the timing "
                     f"tables show all)")
    maps = dict.fromkeys(c.world.map for c in conditions)
    if len(maps) > 1:
        notes.append(f"the conditions ran on {len(maps)} maps ({', '.join(maps)}): Figure 6 "
                     f"draws no optimum line, and the number of sensor strings in the claims is "
                     f"the first map's")
    exploit = run.problems[run.problems["phase"] == "exploit"]
    fewest = int(exploit.groupby(["condition", "experiment"]).size().min()) if len(exploit) else 0
    if fewest < 2 * WINDOW:
        notes.append(f"the run has as few as {fewest} exploit problems per session, so its first "
                     f"and last {WINDOW} exploit problems overlap (or are the same problems)")
    return notes


def _cut_short(run: Run, bold: bool = False) -> str:
    done, total = run.record.get("sessions_done"), run.record.get("sessions_total")
    # (a live session's folder has no run.json to count sessions by)
    counted = f" ({done} of {total} sessions finished)" if None not in (done, total) else ""
    if run.record.get("status") == "failed":  # (it ran to its end: some sessions raised)
        what = f"This run had {len(run.record.get('failures', []))} failed session(s)"
    else:
        what = "This run was cut short"
    what = f"**{what}**" if bold else what
    return (f"{what}{counted}: the figures and numbers cover the finished sessions and "
            f"problems only.")


def _fmt(value: float, digits: int = 2) -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else \
        f"{value:.{digits}f}"


def _curve_lines(curve: pd.DataFrame, experiments: int) -> list[str]:
    """The learning-curve section: one table for steps to food, one for system error (a
    checkpoint only some of the ``experiments`` reached says how many did)."""
    checkpoints = sorted(curve["exploit_problems"].unique())
    lines = ["## Learning curve", "",
             f"Moving average over {WINDOW} exploit problems per experiment, at the exploit "
             f"problem each column names (the window ends there), then the mean over "
             f"experiments with the standard deviation across experiments in brackets (and "
             f"how many reached a checkpoint, where not all did). Table: `curve.csv`.", ""]
    cells = curve.set_index(["condition", "exploit_problems"])
    for title, column, digits in (("steps to food", "steps", 2),
                                  ("system error", "system_error", 3)):
        lines += [f"| {title}, exploit problems | " + " | ".join(map(str, checkpoints)) + " |",
                  "|---|" + "---:|" * len(checkpoints)]
        for condition in dict.fromkeys(curve["condition"]):
            row = []
            for checkpoint in checkpoints:
                if (condition, checkpoint) not in cells.index:
                    row.append("-")  # (not reached by this condition's experiments)
                    continue
                at = cells.loc[(condition, checkpoint)]
                sd = at[f"{column}_sd"]
                spread = [] if math.isnan(sd) else [_fmt(sd, digits)]
                if at["experiments"] < experiments:
                    spread.append(f"{int(at['experiments'])} of {experiments}")
                row.append(_fmt(at[f"{column}_mean"], digits)
                           + (f" ({'; '.join(spread)})" if spread else ""))
            lines.append(f"| {condition} | " + " | ".join(row) + " |")
        lines += [""]
    return lines


def _markdown(run: Run, summary: pd.DataFrame, curve: pd.DataFrame, early: list[C.EarlyRow],
              spread: pd.DataFrame, verdicts: list[C.Claim], made: list[Path], out: Path,
              extra: list[str], notes: list[str]) -> str:
    p = run.protocol
    lines = [f"# Analysis of {p.name}", ""]
    if p.description:
        lines += [p.description, ""]
    lines += [f"Run folder: `{run.folder}`. {len(run.conditions)} condition(s), "
              f"{run.problems['experiment'].nunique()} experiment(s), {p.problems} problems each "
              f"(explore and exploit alternating; teaching trials before problem 0)."]
    if not run.complete:
        lines += ["", _cut_short(run, bold=True)]
    if notes:
        lines += ["", "Note: " + "; ".join(notes) + "."]
    lines += ["", "## Summary", "", format_summary(summary), ""]
    if not curve.empty:
        lines += _curve_lines(curve, run.protocol.experiments)
    lines += ["## Early performance (first 50 exploit problems)", "",
              "| condition | teaching trials | steps to food | 95% CI ± | no teaching / this | "
              "p (better than no teaching) |", "|---|---:|---:|---:|---:|---:|"]
    for r in early:
        # (a run cut short: the ratio and p pair fewer experiments than the mean is over)
        pairs = (f" ({r.paired} paired)" if not math.isnan(r.ratio)
                 and r.paired < max(r.experiments, early[0].experiments) else "")
        lines.append(f"| {r.condition} | {r.trials} | {_fmt(r.mean)} | {_fmt(r.ci95)} | "
                     f"{_fmt(r.ratio)}{pairs} | {_fmt(r.p_better, 4)} |")
    lines += ["", "## The paper's claims", "",
              "| claim | measured here | verdict |", "|---|---|---|"]
    for c in verdicts:
        lines.append(f"| {c.claim} | {c.measured} | **{c.verdict}** |")
    lines += [""]
    for c in verdicts:
        lines += [f"- **{c.claim}** {c.why}"]
    lines += ["", f"Verdict thresholds (in `analysis/claims.py`; the values fixed before looking "
              f"at runs, three rules added after, towards caution, as it says): about twice = "
              f"ratio in {list(C.TWICE_RANGE)} with p < {C.SIGNIFICANCE}; a visible effect "
              f"on system error = a change of at least {C.VISIBLE_ERROR_CHANGE:.0%} with p < "
              f"{C.SIGNIFICANCE} (one as large without it: not testable with the run); about "
              f"80% = at least {C.SPREAD_AT_500:.0%}, about 100% = at least "
              f"{C.SPREAD_BEYOND_1000:.0%} (both by macroclassifiers and by numerosity; partly: "
              f"at least {C.SPREAD_PARTLY_BEYOND_1000:.0%} beyond 1000 and more than at problem "
              f"100); more teaching helps more = early steps lower with every added amount of "
              f"teaching, teacher by teacher (partly: Spearman rho < 0 for every teacher). "
              f"Never tuned towards the paper.", ""]
    if not spread.empty:
        lines += ["## Spread of taught rules (share of the population)", "",
                  "| condition | by | problem 0 | 100 | 500 | 1000 | beyond 1000 |",
                  "|---|---|---:|---:|---:|---:|---:|"]
        for r in spread.itertuples():
            by = "macroclassifiers" if r.by == "macro" else "numerosity"
            shares = (r.at_0, r.at_100, r.at_500, r.at_1000, r.beyond_1000)
            # (a run shorter than a column's problem has no share there)
            cells = " | ".join("-" if math.isnan(share) else f"{share:.0%}" for share in shares)
            lines.append(f"| {r.condition} | {by} | {cells} |")
        lines += [""]
    lines += extra
    lines += ["## Figures", ""]
    for path in made:
        lines += [f"![{path.stem}]({path.relative_to(out)})", ""]
    lines += [f"Curves: moving average over {WINDOW} exploit problems per experiment, then the "
              f"mean over experiments with a t-based 95% band. Tables: `summary.csv`, "
              f"`curve.csv`, `early.csv`, `spread.csv`, `claims.csv`.", ""]
    return "\n".join(lines)
