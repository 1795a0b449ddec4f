"""Figures of a run: the paper's Figures 6-8 and early performance against the amount of teaching.

Every curve is the mean over experiments with its 95% interval as a shaded band.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, no screen needed

import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402
import numpy as np  # noqa: E402

from analysis.runs import WINDOW, Band, Run, band, exploit_curve, taught_share  # noqa: E402

plt.rcParams.update({
    "figure.dpi": 110,
    "savefig.dpi": 150,
    "font.size": 11,
    "axes.titlesize": 12,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "legend.fontsize": 10,
})


def _plot_band(ax, curve: Band, label: str, color) -> None:
    if not len(curve.x):
        return
    ax.plot(curve.x, curve.mean, color=color, lw=1.6, label=label)
    ax.fill_between(curve.x, curve.low, curve.high, color=color, alpha=0.18, lw=0)


def _log_axis(ax, ticks) -> None:
    """A log y axis labelled with plain numbers; a note instead when nothing was plotted."""
    if not any(np.any(np.asarray(line.get_ydata(), dtype=float) > 0)
               for line in ax.get_lines()):  # (NaN compares False: an all-NaN line is empty)
        ax.text(0.5, 0.5, f"too few exploit problems for a {WINDOW}-problem moving average",
                transform=ax.transAxes, ha="center", va="center")
        return
    ax.set_yscale("log")
    low, high = ax.get_ylim()
    shown = [t for t in ticks if low <= t <= high] or list(ticks)
    ax.set_yticks(shown)
    ax.yaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}"))
    ax.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())


def _legend(ax, loc: str) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc=loc)


def _colors(n: int):
    return plt.cm.viridis(np.linspace(0.0, 0.85, max(n, 1)))


#: The problem axis: pre-teaching's trials come before problem 0; passive and anytime teaching
#: teach within the problems (so "counted from the end of teaching" held for pre-teaching only).
PROBLEM_AXIS = "problem (explore and exploit; pre-teaching's trials come before problem 0)"


def steps_to_food(run: Run, path: Path, optimum: float | None) -> Path:
    """Figure 6: steps to food on exploit problems (moving average of 50), whole run and start."""
    fig, axes = plt.subplots(1, 2, figsize=(13, 5), gridspec_kw={"width_ratios": [3, 2]})
    for color, condition in zip(_colors(len(run.conditions)), run.conditions):
        curve = band(exploit_curve(run.problems, condition, "steps"))
        for ax in axes:
            _plot_band(ax, curve, condition, color)
    # the start, zoomed: the first 1000 problems of a run of 5000 or more, a fifth of one of
    # 500-5000, 100 of a shorter one (a 300-problem run's panel of 1000 was two-thirds empty)
    start = min(1000, max(100, run.protocol.problems // 5))
    for ax, (title, right) in zip(axes, (("whole run", None), (f"first {start} problems", start))):
        if optimum is not None:
            if ax.get_lines():
                ax.set_ylim(bottom=optimum * 0.85)
            ax.axhline(optimum, color="black", ls=":", lw=1, label=f"optimum {optimum:.4g}")
        _log_axis(ax, (1.5, 1.75, 2, 2.5, 3, 4, 5, 7, 10, 15, 20, 30, 50))
        ax.set_xlabel(PROBLEM_AXIS)
        ax.set_ylabel(f"steps to food (moving average of {WINDOW} exploit problems)")
        ax.set_title(f"Steps to food, {title}")
        if right:
            ax.set_xlim(0, right)
    _legend(axes[0], "upper right")
    fig.suptitle(f"{run.protocol.name}: mean over experiments, 95% band", fontsize=12)
    return _save(fig, path)


def system_error(run: Run, path: Path) -> Path:
    """Figure 7: system error on exploit problems (moving average of 50)."""
    fig, ax = plt.subplots(figsize=(10, 5))
    lowest = np.inf
    for color, condition in zip(_colors(len(run.conditions)), run.conditions):
        curve = band(exploit_curve(run.problems, condition, "system_error"))
        _plot_band(ax, curve, condition, color)
        lowest = min(lowest, np.nanmin(curve.mean[curve.mean > 0], initial=np.inf))
    if np.isfinite(lowest):
        ax.set_ylim(bottom=lowest / 2)  # a band reaching 0 would stretch a log axis to nothing
    _log_axis(ax, (0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0))
    ax.set_xlabel(PROBLEM_AXIS)
    ax.set_ylabel(f"system error (share of the 1000 payoff range,\nmoving average of {WINDOW} "
                  f"exploit problems)")
    ax.set_title(f"{run.protocol.name}: system error, mean over experiments, 95% band")
    _legend(ax, "upper right")
    return _save(fig, path)


def taught_spread(run: Run, path: Path, conditions: list[str]) -> Path:
    """Figure 8: share of taught and taught-descended classifiers, by macroclassifier and by
    numerosity."""
    fig, axes = plt.subplots(1, 2, figsize=(13, 5), sharey=True)
    colors = _colors(len(conditions))
    for ax, by, title in zip(axes, ("macro", "micro"), ("macroclassifiers", "numerosity")):
        for color, condition in zip(colors, conditions):
            share = taught_share(run.problems, condition, by)
            thinned = share.iloc[:: max(1, len(share) // 1000)]
            curve = band(thinned * 100.0)
            _plot_band(ax, curve, condition, color)
        ax.set_ylim(0, 100)
        ax.set_xlabel(PROBLEM_AXIS)
        ax.set_title(f"Taught and taught-descended, by {title}")
    axes[0].set_ylabel("share of the population (%)")
    _legend(axes[0], "lower right")
    fig.suptitle(f"{run.protocol.name}: spread of taught rules, mean over experiments, 95% band",
                 fontsize=12)
    return _save(fig, path)


def teaching_amount(early: list[tuple[str, int, float, float, str]], path: Path,
                    title: str) -> Path:
    """Early steps to food (first 50 exploit problems) against the number of teaching trials:
    rows of (condition, trials, mean, 95% half-width, teacher), no teaching's (teacher "")
    first; one line per teacher, each from no teaching (two teachers' conditions on one line
    zig-zagged between them)."""
    fig, ax = plt.subplots(figsize=(8, 5))
    base = [row for row in early if not row[4]]
    teachers = list(dict.fromkeys(row[4] for row in early if row[4])) or [""]
    colors = plt.cm.tab10(np.arange(len(teachers)) % 10)
    for color, teacher in zip(colors, teachers):
        rows = base + sorted((row for row in early if row[4] == teacher and teacher),
                             key=lambda row: row[1])
        trials = np.array([row[1] for row in rows], dtype=float)
        means = np.array([row[2] for row in rows])
        halves = np.nan_to_num(np.array([row[3] for row in rows]))
        ax.errorbar(trials, means, yerr=halves, fmt="o-", capsize=4, color=color,
                    label=teacher or None)
    several = len(teachers) > 1
    for name, t, m, _, teacher in early:
        if not (several and teacher):  # (the legend and the axis name them: labels would clash)
            ax.annotate(name, (t, m), textcoords="offset points", xytext=(6, 6), fontsize=9)
    if several:
        ax.legend(title="teacher", loc="upper right")
    ax.set_xlabel("teaching trials before autonomous learning")
    ax.set_ylabel(f"steps to food, first {WINDOW} exploit problems")
    ax.set_title(title)
    ax.set_ylim(bottom=0)
    return _save(fig, path)


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
