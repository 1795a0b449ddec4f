"""The timing of teaching against the teacher's load: the load model's part of ``study analyze``.

For a run whose conditions differ in timing (none, pre, passive, anytime), budget or teacher,
passive or anytime teaching among them:

* learning on the session clock: steps to food against simulated minutes;
* load against performance, physical and mental separately;
* the Pareto frontier of the load index against early performance;
* for a target early performance, the cheapest timing and budget that reached it - the
  "appropriate point" the paper calls hard to find.

Early performance is steps to food over the first 50 exploit problems, as in the Table 1
analysis; load figures are means over experiments of the per-session metrics in
``load.parquet`` (docs/load-model.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from analysis import claims as C
from analysis import figures
from analysis.runs import WINDOW, Run, band, per_experiment
from study.teaching import Timing

TIMING_ORDER = ("none", "pre", "passive", "anytime")
TIMING_COLORS = {"none": "black", "pre": "tab:blue", "passive": "tab:orange",
                 "anytime": "tab:green"}
TEACHER_MARKERS = ("o", "s", "^", "D", "v", "P")
#: Default target: early steps to food 25% below no teaching's.
DEFAULT_TARGET_SHARE = 0.75
#: Width of the session-clock bins of the learning curves (simulated minutes).
BIN_MINUTES = 2.0
#: Metrics averaged over experiments into the per-condition table.
LOAD_COLUMNS = ("teach_count", "teaching_trials", "input_events", "teaching_s", "waiting_s",
                "vigilance_s", "requests", "answered", "missed", "interventions",
                "latency_mean_s", "latency_p95_s", "physical", "mental", "load_index")


def applies(run: Run, load: pd.DataFrame | None) -> bool:
    """Whether the run compares conditions of teaching on the clock: passive or anytime
    teaching beside other timings, budgets or teachers (not a Table 1 run of pre-teaching)."""
    timings = {c.teaching.timing for c in run.protocol.conditions if c.name in run.conditions}
    return load is not None and not load.empty and len(run.conditions) > 1 and bool(
        timings & {Timing.PASSIVE, Timing.ANYTIME})


def condition_table(run: Run, load: pd.DataFrame) -> pd.DataFrame:
    """One row per condition: timing, budget, teacher, performance and mean load."""
    rows = []
    for condition in run.protocol.conditions:
        if condition.name not in run.conditions:
            continue
        teaching = condition.teaching
        timing = teaching.timing.value
        # (no teaching uses no budget, whatever the protocol's top level set for the others)
        budget = (0 if teaching.timing is Timing.NONE else
                  teaching.trials if teaching.timing is Timing.PRE else teaching.budget)
        early = per_experiment(run.problems, condition.name, "steps", first=WINDOW,
                               planned=run.planned_exploit)
        # The same early window without the problems the teacher taught in: passive and
        # anytime teaching teach within exploit problems, so the plain figure includes the
        # teacher's own driving.
        own = per_experiment(run.problems, condition.name, "steps", first=WINDOW, untaught=True,
                             planned=run.planned_exploit)
        last = per_experiment(run.problems, condition.name, "steps", last=WINDOW,
                              planned=run.planned_exploit)
        # The teacher's part: exploit problems that ended before the teacher left - when their
        # time ran out, or before it when the trials were done or the budget used.
        mine = run.problems[(run.problems["condition"] == condition.name)
                            & (run.problems["phase"] == "exploit")]
        left = mine["experiment"].map(
            lambda e: run.teacher_left.get((condition.name, int(e)), condition.clock.available_s))
        part = mine[mine["end_s"] <= left].groupby("experiment")["steps"].mean()
        sessions = load[load["condition"] == condition.name]
        row = {"condition": condition.name, "timing": timing, "budget": budget,
               "teacher": "-" if teaching.timing is Timing.NONE else teaching.teacher.name,
               "available_s": condition.clock.available_s,
               "w_physical": condition.load.w_physical, "w_mental": condition.load.w_mental,
               "early_steps": float(early.mean()),
               "early_ci": C.ci95(early.to_numpy(dtype=float)),
               "early_own_steps": float(own.mean()) if len(own) else math.nan,
               "part_steps": float(part.mean()) if len(part) else math.nan,
               "last_steps": float(last.mean())}
        for column in LOAD_COLUMNS:
            row[column] = float(sessions[column].mean())
        row["load_index_ci"] = C.ci95(sessions["load_index"].to_numpy(dtype=float))
        rows.append(row)
    return pd.DataFrame(rows)


def pareto(table: pd.DataFrame, x: str = "load_index", y: str = "early_steps") -> pd.DataFrame:
    """Conditions that no other beats on both lower load and fewer early steps (a condition
    without one of the two - a run too short for an exploit problem - is on no frontier)."""
    table = table.dropna(subset=[x, y])
    keep = []
    for i, row in table.iterrows():
        dominated = ((table[x] <= row[x]) & (table[y] <= row[y])
                     & ((table[x] < row[x]) | (table[y] < row[y]))).any()
        if not dominated:
            keep.append(i)
    return table.loc[keep].sort_values(x)


@dataclass(frozen=True)
class Target:
    """A target early performance and the cheapest condition that reached it."""

    steps: float
    how: str
    cheapest: pd.Series | None
    reached: int
    set_by: str  #: what set the target, in plain words (for target.csv)


def cheapest(table: pd.DataFrame, target_steps: float | None) -> Target:
    """The reaching condition with the lowest load index, of two at one load the one with fewer
    early steps (the default target: 25% below no teaching's early steps)."""
    if target_steps is None:
        set_by = f"default: {1 - DEFAULT_TARGET_SHARE:.0%} fewer early steps than no teaching"
        baseline = table[table["timing"] == "none"]
        if baseline.empty:
            return Target(math.nan, "no no-teaching condition to set the default target by",
                          None, 0, "none: no no-teaching condition to set the default by")
        target_steps = DEFAULT_TARGET_SHARE * float(baseline["early_steps"].iloc[0])
        if math.isnan(target_steps):  # (a run too short for an exploit problem)
            return Target(math.nan, "no teaching has no early steps to set the default target "
                          "by", None, 0, "none: no teaching has no early steps")
        how = (f"{set_by.removeprefix('default: ')} "
               f"(`study analyze --target-steps X` sets another)")
    else:
        set_by = "--target-steps"
        how = "given with --target-steps"
    reaching = table[(table["timing"] != "none") & (table["early_steps"] <= target_steps)]
    if reaching.empty:
        return Target(target_steps, how, None, 0, set_by)
    # (of two at one load, the one with fewer early steps; a stable sort keeps the table's
    # order beyond that)
    best = reaching.sort_values(["load_index", "early_steps"], kind="stable").iloc[0]
    return Target(target_steps, how, best, len(reaching), set_by)


def target_table(target: Target, table: pd.DataFrame) -> pd.DataFrame:
    """The appropriate point as one row: the target (``target_steps``, ``set_by``), how many
    teaching conditions reached it, and the cheapest one's row of the condition table (its
    columns empty where none did, or where the run has no target)."""
    row = {"target_steps": target.steps, "set_by": target.set_by, "reached": target.reached}
    cheapest_row = target.cheapest if target.cheapest is not None else \
        pd.Series(index=table.columns, dtype=object)
    return pd.DataFrame([{**row, **cheapest_row.to_dict()}])


# ------------------------------------------------------------------------------------------
# figures


def _teachers(table: pd.DataFrame) -> list[str]:
    return [t for t in dict.fromkeys(table["teacher"]) if t != "-"]


def _weights_words(table: pd.DataFrame) -> str:
    """The load index's weights, in words (conditions may set their own)."""
    weights = set(zip(table["w_physical"], table["w_mental"]))
    if len(weights) != 1:
        return "each condition's [load] weights"
    ((physical, mental),) = weights
    return f"{physical:g} physical + {mental:g} mental"


def _window_words(table: pd.DataFrame) -> str:
    """What the load shares divide by, in words: the teacher's available time."""
    windows = set(table.loc[table["timing"] != "none", "available_s"])
    if len(windows) != 1:
        return "the teacher's available time"
    (window,) = windows
    return ("the session (the teacher's time is endless)" if math.isinf(window)
            else f"the teacher's {window / 60:g} min")


def clock_budget(table: pd.DataFrame, teacher: str) -> int:
    """The budget a teacher's panel of the clock figure shows: 20, or else the teacher's
    largest (trials for pre-teaching)."""
    budgets = table.loc[(table["teacher"] == teacher) & (table["timing"] != "none"), "budget"]
    return 20 if (budgets == 20).any() else (int(budgets.max()) if len(budgets) else 0)


def clock_curves(run: Run, table: pd.DataFrame, path: Path, minutes: float = 120.0) -> Path:
    """Steps to food against the session clock, one panel per teacher, one curve per condition
    of that teacher at its :func:`clock_budget`, beside no teaching."""
    plt = figures.plt
    teachers = _teachers(table) or ["-"]
    grid = np.arange(0.0, minutes + BIN_MINUTES, BIN_MINUTES)
    fig, axes = plt.subplots(1, len(teachers), figsize=(6.5 * len(teachers), 5), sharey=True,
                             squeeze=False)
    highest = 30.0  # (the top of the axis: early bins of a slow condition go far above)
    for ax, teacher in zip(axes[0], teachers):
        budget = clock_budget(table, teacher)
        chosen = table[(table["timing"] == "none")
                       | ((table["teacher"] == teacher) & (table["budget"] == budget))]
        labels = ["none" if row.timing == "none" else f"{row.timing} ({row.budget})"
                  for row in chosen.itertuples()]
        for row, label in zip(chosen.itertuples(), labels):
            if labels.count(label) > 1:  # (two conditions alike but for other settings)
                label = row.condition
            curve = band(_clock_matrix(run.problems, row.condition, grid))
            figures._plot_band(ax, curve, label, TIMING_COLORS[row.timing])
            highest = max(highest, float(np.nanmax(curve.mean, initial=0.0)) * 1.15)
        # when this teacher's time runs out (conditions may differ; never, for an endless one);
        # the policy may let them go sooner (the report's "teacher's part" ends there)
        leaves = sorted({a for a in chosen.loc[chosen["timing"] != "none", "available_s"]
                         if math.isfinite(a)})
        for i, available in enumerate(leaves):
            ax.axvline(available / 60.0, color="grey", ls="--", lw=1,
                       label="teacher's time ends" if i == 0 else None)
        ax.set_xlabel("session clock (simulated minutes)")
        ax.set_title(f"teacher: {teacher}, budget {budget}")
        ax.set_xlim(0, minutes)
        figures._legend(ax, "upper right")
    for ax in axes[0]:  # (shared: the same top for every panel)
        ax.set_ylim(1.4, highest)
        figures._log_axis(ax, (1.5, 2, 2.5, 3, 4, 5, 7, 10, 15, 20, 30, 50, 70, 100))
    axes[0][0].set_ylabel(f"steps to food\n(exploit problems ending in each "
                          f"{BIN_MINUTES:g}-minute bin)")
    fig.suptitle(f"{run.protocol.name}: learning on the session clock, mean over experiments, "
                 f"95% band", fontsize=12)
    return figures._save(fig, path)


def _clock_matrix(problems: pd.DataFrame, condition: str, grid: np.ndarray) -> pd.DataFrame:
    """Per experiment, mean steps to food of the exploit problems that ended in each time bin
    (bins of the grid's spacing, labelled by their end)."""
    rows = problems[(problems["condition"] == condition) & (problems["phase"] == "exploit")]
    width = grid[1] - grid[0]
    bins = np.floor(rows["end_s"].to_numpy() / 60.0 / width).astype(np.int64)
    binned = rows.assign(bin=bins).groupby(["bin", "experiment"])["steps"].mean()
    wide = binned.unstack("experiment")
    wide.index = (wide.index.to_numpy() + 1) * width
    return wide.reindex(grid[1:])


def load_vs_performance(table: pd.DataFrame, path: Path, title: str) -> Path:
    """Early steps to food against physical and against mental load, per condition."""
    plt = figures.plt
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.5), sharey=True)
    markers = dict(zip(_teachers(table), TEACHER_MARKERS))
    window = _window_words(table)
    panels = (("physical", f"physical load: time operating (% of {window})"),
              ("mental", f"mental load: time vigilant or waiting (% of {window})"))
    names = _point_names(table)
    for ax, (column, label) in zip(axes, panels):
        for row, name in zip(table.itertuples(), names):
            marker = markers.get(row.teacher, "*")
            ax.errorbar(100 * getattr(row, column), row.early_steps, yerr=row.early_ci,
                        fmt=marker, color=TIMING_COLORS[row.timing], capsize=2, ms=7,
                        alpha=0.85)
            if row.timing != "none":
                ax.annotate(name, (100 * getattr(row, column), row.early_steps),
                            textcoords="offset points", xytext=(5, 4), fontsize=8)
        ax.set_xlabel(label)
    axes[0].set_ylabel(f"steps to food, first {WINDOW} exploit problems")
    axes[0].set_ylim(bottom=0)  # (an interval of few experiments reaches below: no steps < 0)
    handles = _legend_handles(plt, table, markers)
    axes[1].legend(handles=handles, loc="upper right")
    fig.suptitle(f"{title} (labels: budget, or the condition where budgets coincide; bars: 95% "
                 f"CI over experiments)", fontsize=12)
    return figures._save(fig, path)


def _point_names(table: pd.DataFrame) -> list[str]:
    """What a point is labelled with: its budget, or its condition's name where conditions of
    one timing, budget and teacher differ in other settings (budget alone would not tell)."""
    keys = list(zip(table["timing"], table["budget"], table["teacher"]))
    return [str(row.budget) if keys.count(key) == 1 else row.condition
            for row, key in zip(table.itertuples(), keys)]


def _legend_handles(plt, table: pd.DataFrame, markers: dict[str, str]) -> list:
    """Legend entries of the timings present, by colour, each with the marker no teaching is
    drawn with (a star) or a circle for the teachers'; then the teachers, by marker."""
    return [plt.Line2D([], [], color=c, marker="*" if t == "none" else "o", ls="", label=t)
            for t, c in TIMING_COLORS.items() if (table["timing"] == t).any()] + [
        plt.Line2D([], [], color="grey", marker=m, ls="", label=f"teacher: {t}")
        for t, m in markers.items()]


def pareto_figure(table: pd.DataFrame, frontier: pd.DataFrame, target: Target, path: Path,
                  title: str) -> Path:
    """Load index against early performance, the frontier, the target and the cheapest."""
    plt = figures.plt
    fig, ax = plt.subplots(figsize=(10, 6))
    markers = dict(zip(_teachers(table), TEACHER_MARKERS))
    for row in table.itertuples():
        ax.plot(100 * row.load_index, row.early_steps, markers.get(row.teacher, "*"),
                color=TIMING_COLORS[row.timing], ms=7, alpha=0.85)
    ax.plot(100 * frontier["load_index"], frontier["early_steps"], "-", color="tab:red", lw=1.5,
            label="Pareto frontier")
    if not math.isnan(target.steps):
        ax.axhline(target.steps, color="grey", ls=":", label=f"target {target.steps:.2f} steps")
    if target.cheapest is not None:
        c = target.cheapest
        ax.plot(100 * c["load_index"], c["early_steps"], "o", ms=16, mfc="none", color="tab:red",
                label=f"cheapest to target: {c['condition']}")
    for r in frontier.itertuples():  # (the frontier's points by name: the ones to read)
        ax.annotate(r.condition, (100 * r.load_index, r.early_steps), textcoords="offset points",
                    xytext=(5, 4), fontsize=8)
    handles, _ = ax.get_legend_handles_labels()
    handles += _legend_handles(plt, table, markers)
    ax.legend(handles=handles, loc="best")  # (upper right hid a condition of timing.toml)
    ax.set_xlabel(f"load index (% of {_window_words(table)}; {_weights_words(table)})")
    ax.set_ylabel(f"steps to food, first {WINDOW} exploit problems")
    ax.set_title(title)
    return figures._save(fig, path)


# ------------------------------------------------------------------------------------------
# report section


def section(run: Run, load: pd.DataFrame, out: Path, target_steps: float | None
            ) -> tuple[list[str], list[Path]]:
    """The Markdown lines and figures of the timing analysis (tables written as CSV)."""
    table = condition_table(run, load)
    table.to_csv(out / "load_by_condition.csv", index=False)
    frontier = pareto(table)
    frontier.to_csv(out / "pareto.csv", index=False)
    target = cheapest(table, target_steps)
    target_table(target, table).to_csv(out / "target.csv", index=False)
    made = [
        clock_curves(run, table, out / "clock_steps_to_food.png"),
        load_vs_performance(table, out / "load_vs_performance.png",
                            f"{run.protocol.name}: teacher's load against early performance"),
        pareto_figure(table, frontier, target, out / "pareto.png",
                      f"{run.protocol.name}: load index against early performance"),
    ]
    lines = ["## The timing of teaching and the teacher's load", "",
             "Per condition, means over experiments. Early: steps to food over the first "
             f"{WINDOW} exploit problems; teacher's part: exploit problems that ended before the "
             "teacher left (their time up, the trials done or the budget used); physical: share "
             "of the teacher's available time spent operating; early, untaught problems: the "
             "same window without the exploit problems the teacher taught in (passive and "
             "anytime teaching teach inside them); mental: "
             "share spent vigilant (watching or responding while needed) or "
             f"waiting; index: {_weights_words(table)} (docs/load-model.md). Latency: request "
             "to answer (passive) or wrong move seen to intervention (anytime).", "",
             "| condition | early steps | early, untaught problems | teacher's part | last 50 | "
             "taught | requests (missed) | interventions | latency mean / p95 s | physical | "
             "mental | index |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in table.itertuples():
        lines.append(
            f"| {r.condition} | {r.early_steps:.2f} ± {_na(r.early_ci)} | "
            f"{_na(r.early_own_steps)} | {_na(r.part_steps)} | "
            f"{r.last_steps:.3f} | {r.teach_count:.1f} | {r.requests:.1f} ({r.missed:.1f}) | "
            f"{r.interventions:.1f} | {_na(r.latency_mean_s)} / {_na(r.latency_p95_s)} | "
            f"{r.physical:.1%} | {r.mental:.1%} | {r.load_index:.1%} |")
    lines += ["", "### Pareto frontier (load index against early steps)", "",
              "| condition | load index | early steps |", "|---|---:|---:|"]
    for r in frontier.itertuples():
        lines.append(f"| {r.condition} | {r.load_index:.1%} | {r.early_steps:.2f} |")
    lines += ["", "### The appropriate point: cheapest timing and budget for a target", ""]
    if math.isnan(target.steps):
        lines.append(f"No target ({target.how}; `study analyze --target-steps X` sets "
                     f"one).")
    elif target.cheapest is None:
        lines.append(f"Target: early steps at most {target.steps:.2f} ({target.how}): no "
                     f"teaching condition reached it.")
    else:
        c = target.cheapest
        lines.append(f"Target: early steps at most {target.steps:.2f} ({target.how}). "
                     f"{target.reached} teaching condition(s) reached it; the cheapest is "
                     f"**{c['condition']}** ({c['timing']} teaching, budget {c['budget']}, "
                     f"teacher {c['teacher']}): {c['early_steps']:.2f} early steps at a load "
                     f"index of {c['load_index']:.1%} ({c['teach_count']:.1f} taught steps, "
                     f"{c['vigilance_s'] / 60:.1f} min vigilant).")
    lines += [""]
    for path in made:
        lines += [f"![{path.stem}]({path.relative_to(out)})", ""]
    lines += ["Tables: `load_by_condition.csv`, `pareto.csv`, `target.csv` (the appropriate "
              "point); per session: the run folder's "
              "`load.parquet`, and every event in `events.parquet`.", ""]
    return lines, made


def _na(value: float, digits: int = 2) -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else \
        f"{value:.{digits}f}"
