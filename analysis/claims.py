"""The ICS paper's claims (section 4.2) set beside what a run measured, with a plain verdict.

The thresholds that turn a measurement into a verdict are fixed here, before any run is looked
at, and are printed in the report beside the numbers; they are never adjusted to a result.
Conditions are compared experiment by experiment (every condition of an experiment sees the
same start cells), with one-sided or two-sided paired t-tests where a test is needed.

Two reading rules were added after runs had been looked at (2026-12-15), towards caution, and
changed no verdict of the runs in the README: a change of system error as large as a visible
one that is not significant makes "no visible effect" not testable with the run, where before it
counted as no effect (a quickstart run of 3 experiments read -26% at p = 0.38 as "reproduced");
and an early ratio of about twice counts for "about twice as good" only when it is significant
(two ratios in range at p = 0.14 and 0.16 read as "reproduced"). One reading was corrected: the
amount of teaching is compared teacher by teacher (two teachers at one amount of trials read as
two amounts). A third rule towards caution (2026-12-24, after an audit; the README's runs have
10 experiments and keep their verdicts): "more teaching helps more" needs two experiments of
every condition, as the other claims' tests do (one experiment read "reproduced" from single
values while the other three claims were not testable).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats

from analysis.runs import WINDOW, Run, per_experiment, taught_share
from study.results import mean_ci95
from study.teaching import Timing

REPRODUCED = "reproduced"
PARTLY = "partly reproduced"
NOT_REPRODUCED = "not reproduced"
NOT_TESTABLE = "not testable with this run"

#: "about twice as good": the no-teaching/teaching ratio of early steps to food in this range.
TWICE_RANGE = (1.5, 3.0)
#: "no visible effect" on system error: relative difference of means below this.
VISIBLE_ERROR_CHANGE = 0.15
#: Early window of system error (exploit problems).
EARLY_ERROR_WINDOW = 250
#: "about 80% after 500 problems" and "about 100% beyond 1000 problems".
SPREAD_AT_500 = 0.65
SPREAD_BEYOND_1000 = 0.95
#: "partly": short of those, but taught rules hold at least this share beyond 1000 problems,
#: more than at problem 100 (they spread, if not as far).
SPREAD_PARTLY_BEYOND_1000 = 0.5
SIGNIFICANCE = 0.05


@dataclass(frozen=True)
class Claim:
    """One claim of the paper and what this run says about it."""

    key: str
    claim: str
    measured: str
    verdict: str
    why: str


@dataclass(frozen=True)
class EarlyRow:
    """Early steps to food of one condition, beside the baseline, experiment by experiment."""

    condition: str
    trials: int
    mean: float
    ci95: float
    ratio: float
    p_better: float
    teacher: str = ""
    """Who taught (the teacher's name; '' for no teaching): amounts compare within a teacher."""
    experiments: int = 0
    """The experiments ``mean`` and ``ci95`` are over."""
    paired: int = 0
    """Of them, those no teaching has too: ``ratio`` and ``p_better`` are over these (fewer
    than ``experiments`` in a run cut short)."""


def ci95(values: np.ndarray) -> float:
    """Half-width of the t-based 95% interval of the mean (NaNs left out): the summary's
    (:func:`study.results.mean_ci95`), so that one number has one interval."""
    return mean_ci95(values)[1]


def _teacher_names(run: Run) -> dict[str, str]:
    """Each taught condition's teacher by name; two different teachers of one name are
    numbered (an untaught condition's default teacher teaches nobody: it is not counted)."""
    names: dict[str, str] = {}
    seen: dict[str, list] = {}
    for condition in run.protocol.conditions:
        if condition.teaching.timing is Timing.NONE:
            continue
        config = condition.teaching.teacher
        same_name = seen.setdefault(config.name, [])
        if config not in same_name:
            same_name.append(config)
        number = same_name.index(config)
        names[condition.name] = config.name + (f" #{number + 1}" if number else "")
    return names


def baseline_and_teaching(run: Run) -> tuple[str | None, list[tuple[str, int]]]:
    """The no-teaching condition, and the pre-teaching ones with their trial counts."""
    baseline = None
    teaching = []
    for condition in run.protocol.conditions:
        if condition.name not in run.conditions:
            continue
        if condition.teaching.timing is Timing.NONE and baseline is None:
            baseline = condition.name
        elif condition.teaching.timing is Timing.PRE:
            teaching.append((condition.name, condition.teaching.trials))
    return baseline, sorted(teaching, key=lambda item: item[1])


def early_rows(run: Run) -> list[EarlyRow]:
    """Steps to food over the first 50 exploit problems: baseline first, then by trials."""
    baseline, teaching = baseline_and_teaching(run)
    teachers = _teacher_names(run)
    rows = []
    base = per_experiment(run.problems, baseline, "steps", first=WINDOW,
                          planned=run.planned_exploit) if baseline else None
    for name, trials in ([(baseline, 0)] if baseline else []) + teaching:
        values = per_experiment(run.problems, name, "steps", first=WINDOW,
                                planned=run.planned_exploit).dropna()
        ratio = p_better = math.nan
        paired = pd.DataFrame()
        if base is not None and name != baseline:
            paired = pd.concat([base, values], axis=1, join="inner").dropna()
            ratio = float(paired.iloc[:, 0].mean() / paired.iloc[:, 1].mean())
            if len(paired) >= 2:
                p_better = float(stats.ttest_rel(paired.iloc[:, 0], paired.iloc[:, 1],
                                                 alternative="greater").pvalue)
        rows.append(EarlyRow(name, trials, float(values.mean()), ci95(values.to_numpy()),
                             ratio, p_better, "" if name == baseline else teachers[name],
                             experiments=len(values), paired=len(paired)))
    return rows


def evaluate(run: Run, sensor_strings: int) -> list[Claim]:
    """All four claims; ``sensor_strings`` is the number of distinct states of the map."""
    baseline, teaching = baseline_and_teaching(run)
    if baseline is None or not teaching:
        why = "the run needs a no-teaching condition and at least one pre-teaching condition"
        return [Claim(key, text, "-", NOT_TESTABLE, why) for key, text in _TEXTS.items()]
    early = early_rows(run)
    return [
        _early_claim(run, early, sensor_strings),
        _error_claim(run, baseline, teaching),
        _spread_claim(run, teaching),
        _amount_claim(early),
    ]


_TEXTS = {
    "early": "Early in learning (the first 50 problems) teaching is about twice as good as no "
             "teaching in steps to food.",
    "error": "Teaching has no visible effect on system error.",
    "spread": "With 10 pre-teachings, taught rules and their descendants reach about 80% of the "
              "population after 500 problems and about 100% beyond 1000 problems.",
    "amount": "More teaching helps more, with no obvious best point.",
}


def _taught_rules_at_start(run: Run, condition: str) -> float:
    rows = run.problems[(run.problems["condition"] == condition) & (run.problems["problem"] == 0)]
    return float(rows["taught_macro"].mean())


def _early_claim(run: Run, early: list[EarlyRow], sensor_strings: int) -> Claim:
    base = early[0]
    taught = early[1:]
    low, high = TWICE_RANGE
    better = [r for r in taught if r.p_better < SIGNIFICANCE]
    in_range = [r for r in better if low <= r.ratio <= high]  # about twice, and significant
    about_twice = [r for r in taught if low <= r.ratio <= high]
    unconfirmed = [r.condition for r in about_twice if r.p_better >= SIGNIFICANCE]
    untested = [r.condition for r in about_twice if math.isnan(r.p_better)]  # (one experiment)
    measured = (f"no teaching {base.mean:.2f} steps; " + "; ".join(
        f"{r.condition} {r.mean:.2f} (x{r.ratio:.2f}, p={r.p_better:.3g})" for r in taught))
    if len(in_range) == len(taught):
        verdict = REPRODUCED
    elif in_range or better:
        verdict = PARTLY
    elif unconfirmed or untested:
        verdict = NOT_TESTABLE  # about twice, but this run cannot tell it from no effect
    else:
        verdict = NOT_REPRODUCED
    coverage = "; ".join(f"{r.condition}: {_taught_rules_at_start(run, r.condition):.1f}"
                         for r in taught)
    why = (f"'About twice' is read as a ratio of no-teaching to teaching steps in "
           f"[{low}, {high}] over the first {WINDOW} exploit problems (problems 0-"
           f"{2 * WINDOW - 1}) and significantly better than no teaching (paired t-test, "
           f"one-sided, p < {SIGNIFICANCE}): {len(in_range)} of {len(taught)} teaching "
           f"conditions are both, {len(better)} significantly better at all"
           + (f"; in that range but not significant, so not confirmed by this run: "
              f"{', '.join(unconfirmed)}" if unconfirmed else "")
           + (f"; in that range but not tested (fewer than two experiments pair up): "
              f"{', '.join(untested)}" if untested else "")
           + f". Taught rules at the end of teaching (mean over "
           f"experiments) - {coverage} - against {sensor_strings} distinct sensor strings of the "
           f"map: a taught rule is the exact sensed state by default, so early problems that "
           f"start where nothing was taught get no help from teaching.")
    return Claim("early", _TEXTS["early"], measured, verdict, why)


def _error_claim(run: Run, baseline: str, teaching: list[tuple[str, int]]) -> Claim:
    parts = []
    large = []
    unconfirmed = []  # changes as large as a visible one that the test cannot confirm
    untested = []  # fewer than two experiments to test with
    exploit = run.problems[(run.problems["condition"] == baseline)
                           & (run.problems["phase"] == "exploit")]
    if exploit.empty:
        return Claim("error", _TEXTS["error"], "-", NOT_TESTABLE,
                     f"the run has no exploit problem of {baseline} to compare with")
    early = min(EARLY_ERROR_WINDOW, run.planned_exploit)
    for window, label in ((EARLY_ERROR_WINDOW, f"first {early} exploit problems"),
                          (None, "whole run")):
        base = per_experiment(run.problems, baseline, "system_error", first=window,
                              planned=run.planned_exploit)
        for name, _ in teaching:
            values = per_experiment(run.problems, name, "system_error", first=window,
                                    planned=run.planned_exploit)
            paired = pd.concat([base, values], axis=1, join="inner").dropna()
            relative = float(paired.iloc[:, 1].mean() / paired.iloc[:, 0].mean() - 1.0)
            p = (float(stats.ttest_rel(paired.iloc[:, 1], paired.iloc[:, 0]).pvalue)
                 if len(paired) >= 2 else math.nan)
            parts.append(f"{name} {label}: {relative:+.1%} (p={p:.2g})")
            if len(paired) < 2:
                untested.append((name, label, relative))
            elif abs(relative) >= VISIBLE_ERROR_CHANGE:
                (large if p < SIGNIFICANCE else unconfirmed).append((name, label, relative))
    def listed(changes: list[tuple[str, str, float]]) -> str:
        return ", ".join(f"{n} over the {w} ({r:+.0%})" for n, w, r in changes)

    whole_large = [x for x in large if x[1] == "whole run"]
    if whole_large:
        verdict = NOT_REPRODUCED
    elif large:
        verdict = PARTLY
    elif unconfirmed or untested:
        # "no visible effect" is not shown by a large change that is merely not significant
        # (a run of a few experiments tests nothing), nor by no test: the run cannot tell
        verdict = NOT_TESTABLE
    else:
        verdict = REPRODUCED
    why = (f"A visible effect is read as a relative change of the mean system error of at least "
           f"{VISIBLE_ERROR_CHANGE:.0%} that is also significant (paired t-test, two-sided, "
           f"p < {SIGNIFICANCE}), against no teaching; a change as large that is not "
           f"significant is one this run can neither confirm nor rule out. "
           + ("No condition shows one." if not large else f"Visible: {listed(large)}.")
           + (f" As large, not confirmed: {listed(unconfirmed)}." if unconfirmed else "")
           + (f" Not tested (fewer than two experiments): {listed(untested)}." if untested
              else ""))
    return Claim("error", _TEXTS["error"], "; ".join(parts), verdict, why)


def spread_rows(run: Run, teaching: list[tuple[str, int]]) -> pd.DataFrame:
    """Share of taught and descended classifiers at problems 0, 100, 500, 1000 and beyond 1000."""
    rows = []
    for name, trials in teaching:
        for by in ("macro", "micro"):
            share = taught_share(run.problems, name, by).mean(axis=1)
            row = {"condition": name, "trials": trials, "by": by}
            for problem in (0, 100, 500, 1000):
                row[f"at_{problem}"] = float(share.get(problem, math.nan))
            row["beyond_1000"] = float(share[share.index > 1000].mean())
            rows.append(row)
    return pd.DataFrame(rows)


def _spread_claim(run: Run, teaching: list[tuple[str, int]]) -> Claim:
    # every condition of the amount closest to 10 trials (one per teacher, say): each must hold
    trials = min(teaching, key=lambda item: abs(item[1] - 10))[1]
    chosen = [item for item in teaching if item[1] == trials]
    rows = spread_rows(run, chosen)
    if rows.empty or rows["beyond_1000"].isna().any():
        return Claim("spread", _TEXTS["spread"], "-", NOT_TESTABLE,
                     "the run is shorter than 1000 problems")
    measured = "; ".join(
        f"{r.condition} by {'macroclassifiers' if r.by == 'macro' else 'numerosity'}: "
        f"{r.at_0:.0%} at problem 0, {r.at_100:.0%} at 100, {r.at_500:.0%} at 500, "
        f"{r.at_1000:.0%} at 1000, {r.beyond_1000:.0%} beyond 1000"
        for r in rows.itertuples())
    at_500 = rows["at_500"].min()
    beyond = rows["beyond_1000"].min()
    grows = (rows["beyond_1000"] > rows["at_100"]).all()
    if at_500 >= SPREAD_AT_500 and beyond >= SPREAD_BEYOND_1000:
        verdict = REPRODUCED
    elif grows and beyond >= SPREAD_PARTLY_BEYOND_1000:
        verdict = PARTLY
    else:
        verdict = NOT_REPRODUCED
    names = ", ".join(name for name, _ in chosen)
    note = ("" if trials == 10 else
            f" (no 10-trial condition: {names} {'is' if len(chosen) == 1 else 'are'} the "
            f"closest)")
    why = (f"'About 80%' is read as at least {SPREAD_AT_500:.0%} at problem 500 and 'about 100%' "
           f"as at least {SPREAD_BEYOND_1000:.0%} on average beyond problem 1000{note}. The share "
           f"starts at the taught rules' share of the first population, drops while covering "
           f"adds untaught rules, then "
           + ("rises as descendants of taught rules take over the population"
              if grows else "does not recover")
           + f"; at problem 500 it is {at_500:.0%}, beyond 1000 {beyond:.0%}.")
    return Claim("spread", _TEXTS["spread"], measured, verdict, why)


def _amount_claim(early: list[EarlyRow]) -> Claim:
    base, taught = early[0], early[1:]
    by_teacher: dict[str, dict[int, list[float]]] = {}
    for row in taught:
        by_teacher.setdefault(row.teacher, {}).setdefault(row.trials, []).append(row.mean)
    several = len(by_teacher) > 1

    def amounts(teacher: str) -> tuple[list[int], list[float]]:
        """No teaching, then the teacher's amounts (conditions of one amount averaged)."""
        trials = sorted(by_teacher[teacher])
        return [0, *trials], [base.mean] + [float(np.mean(by_teacher[teacher][t]))
                                            for t in trials]

    measured = "; ".join((f"{teacher}: " if several else "") + ", ".join(
        f"{t} trials: {m:.2f}" for t, m in zip(*amounts(teacher))) for teacher in by_teacher)
    testable = [teacher for teacher in by_teacher if len(by_teacher[teacher]) >= 2]
    if not testable:
        return Claim("amount", _TEXTS["amount"], measured, NOT_TESTABLE,
                     "needs no teaching and at least two amounts of teaching by one teacher")
    if min(row.experiments for row in early) < 2:
        # (an order of single values says nothing of the means: as the other claims, which
        # need two experiments for their tests)
        return Claim("amount", _TEXTS["amount"], measured, NOT_TESTABLE,
                     "needs at least two experiments of every condition")
    found = []
    for teacher in testable:
        trials, means = amounts(teacher)
        rho = float(stats.spearmanr(trials, means).statistic)
        monotone = bool(np.all(np.diff(means) < 0))
        found.append((teacher, rho, monotone, trials[int(np.argmin(means))]))
    if all(monotone for *_, monotone, _ in found):
        verdict = REPRODUCED
    elif all(rho < 0 for _, rho, *_ in found):
        verdict = PARTLY
    else:
        verdict = NOT_REPRODUCED
    parts = []
    for teacher, rho, monotone, lowest in found:
        who = f"{teacher}: " if several else ""
        parts.append(f"{who}Spearman rho = {rho:.2f}; " + (
            "they fall with every added amount of teaching, so the best point is simply the "
            "most teaching tried (no interior optimum)" if monotone else
            f"they do not fall at every step; the lowest is at {lowest} trials"))
    why = (f"Early steps to food (first {WINDOW} exploit problems) against the number of teaching "
           f"trials" + (", teacher by teacher (conditions of one amount averaged)" if several
                        else "") + ": " + "; ".join(parts) + ".")
    return Claim("amount", _TEXTS["amount"], measured, verdict, why)
