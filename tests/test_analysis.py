"""`study analyze`: figures are written and the report's numbers are those of the table."""

from __future__ import annotations

import dataclasses
import re
import shutil
from pathlib import Path

import matplotlib.image
import numpy as np
import pandas as pd
import pytest

from analysis import claims as C
from analysis.report import analyze
from analysis.runs import Run, load_run
from study.cli import main
from study.protocol import Condition, Protocol
from study.results import read_table
from study.sweep import run_protocol
from study.teaching import TeachingConfig, Timing


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    conditions = (
        Condition(name="no-teaching"),
        Condition(name="pre-5", teaching=TeachingConfig(timing=Timing.PRE, trials=5)),
        Condition(name="pre-20", teaching=TeachingConfig(timing=Timing.PRE, trials=20)),
    )
    protocol = Protocol(name="mini", seed=4, experiments=3, problems=1200, conditions=conditions,
                        description="a small generated run")
    return run_protocol(protocol, out=tmp_path_factory.mktemp("runs"), progress=False).folder


@pytest.fixture(scope="module")
def analysed_and_drawn(run_folder):
    """The run's analysis, and its figures by file name, caught as they were saved (a PNG of
    empty axes is as readable as one with curves: their lines are read back)."""
    from analysis import figures

    drawn = {}
    save = figures._save
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(figures, "_save", lambda fig, path: (drawn.update({path.name: fig}),
                                                           save(fig, path))[1])
        return analyze(run_folder), drawn


@pytest.fixture(scope="module")
def analysed(analysed_and_drawn):
    return analysed_and_drawn[0]


def test_figures_are_readable_pngs_that_draw_the_tables_numbers(run_folder, analysed_and_drawn):
    result, drawn = analysed_and_drawn
    names = sorted(p.name for p in result.figures)
    assert names == ["fig6_steps_to_food.png", "fig7_system_error.png", "fig8_taught_share.png",
                     "teaching_amount.png"] == sorted(drawn)
    for path in result.figures:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        height, width = matplotlib.image.imread(path).shape[:2]
        assert width >= 1000 and height >= 600, path.name
    # the curves, against numbers taken from the table by hand
    table = read_table(run_folder / "problems.parquet")
    exploit = table[table["phase"] == "exploit"].sort_values(["experiment", "problem"])
    conditions = ["no-teaching", "pre-5", "pre-20"]

    def curves(ax) -> dict:
        return {line.get_label(): line for line in ax.lines if line.get_label() in conditions}

    def last_window(condition: str, column: str) -> float:
        """The moving average's last point: each experiment's last 50 exploit problems."""
        rows = exploit[exploit["condition"] == condition]
        return rows.groupby("experiment").tail(50).groupby("experiment")[column].mean().mean()

    for ax in drawn["fig6_steps_to_food.png"].axes:  # the whole run, and its start
        assert set(curves(ax)) == set(conditions)
    whole_run = curves(drawn["fig6_steps_to_food.png"].axes[0])
    errors = curves(drawn["fig7_system_error.png"].axes[0])
    for condition in conditions:
        for line, column in ((whole_run[condition], "steps"), (errors[condition], "system_error")):
            x, y = line.get_xdata(), line.get_ydata()
            # a value for every exploit problem from the 50th on, ending at the last one
            assert len(x) == 600 - 49 and x[-1] == 1199 and np.isfinite(y).all()
            assert y[-1] == pytest.approx(last_window(condition, column)), (condition, column)
    for ax, by in zip(drawn["fig8_taught_share.png"].axes, ("macro", "micro")):
        lines = curves(ax)
        assert set(lines) == {"pre-5", "pre-20"}  # the taught conditions
        for condition, line in lines.items():
            first = table[(table["condition"] == condition) & (table["problem"] == 0)]
            share = ((first[f"taught_{by}"] + first[f"descended_{by}"]) / first[by]).mean()
            assert line.get_xdata()[0] == 0 and line.get_ydata()[0] == pytest.approx(100 * share)
            assert ((0 <= line.get_ydata()) & (line.get_ydata() <= 100)).all()
    early = pd.read_csv(result.folder / "early.csv")
    (ax,) = drawn["teaching_amount.png"].axes
    (bars,) = ax.containers  # the error bars: the line through the means, its caps, its bars
    points = bars.lines[0]
    assert points.get_xdata().tolist() == [0, 5, 20]
    assert points.get_ydata() == pytest.approx(early["mean"].to_numpy())


def test_the_amount_figure_draws_one_line_per_teacher_from_no_teaching(tmp_path, monkeypatch):
    from analysis import figures

    drawn = {}
    monkeypatch.setattr(figures, "_save", lambda fig, path: drawn.setdefault("fig", fig))
    early = [("none", 0, 6.0, 1.0, ""), ("pre-5-a", 5, 4.0, 0.5, "a"),
             ("pre-5-b", 5, 5.0, 0.5, "b"), ("pre-20-a", 20, 3.0, 0.4, "a"),
             ("pre-20-b", 20, 3.5, 0.4, "b")]
    figures.teaching_amount(early, tmp_path / "amount.png", "two teachers")
    (ax,) = drawn["fig"].axes
    assert [c.get_label() for c in ax.containers] == ["a", "b"]
    for teacher, means in (("a", [6.0, 4.0, 3.0]), ("b", [6.0, 5.0, 3.5])):
        (line,) = [bars.lines[0] for bars in ax.containers if bars.get_label() == teacher]
        assert line.get_xdata().tolist() == [0, 5, 20]
        assert line.get_ydata().tolist() == means
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["a", "b"]
    assert [t.get_text() for t in ax.texts] == ["none"]  # (the legend names the others)


def test_the_reports_numbers_come_from_the_table(run_folder, analysed):
    result = analysed
    table = read_table(run_folder / "problems.parquet")
    early = pd.read_csv(result.folder / "early.csv").set_index("condition")
    report = result.report.read_text()
    exploit = table[table["phase"] == "exploit"].sort_values(["experiment", "problem"])
    for condition in ("no-teaching", "pre-5", "pre-20"):
        rows = exploit[exploit["condition"] == condition]
        expected = rows.groupby("experiment").head(50).groupby("experiment")["steps"].mean().mean()
        assert early.loc[condition, "mean"] == pytest.approx(expected)
        assert re.search(rf"\| {condition} \| \d+ \| {expected:.2f} \|", report), condition
    base = early.loc["no-teaching", "mean"]
    assert early.loc["pre-20", "ratio"] == pytest.approx(base / early.loc["pre-20", "mean"])
    spread = pd.read_csv(result.folder / "spread.csv")
    row = spread[(spread["condition"] == "pre-20") & (spread["by"] == "macro")].iloc[0]
    at500 = table[(table["condition"] == "pre-20") & (table["problem"] == 500)]
    expected_share = ((at500["taught_macro"] + at500["descended_macro"]) / at500["macro"]).mean()
    assert row["at_500"] == pytest.approx(expected_share)
    assert f"| {expected_share:.0%} |" in report


def test_the_learning_curve_is_the_moving_average_at_each_checkpoint(run_folder, analysed):
    """curve.csv and the report's learning-curve section: per experiment the mean of the 50
    exploit problems ending at the checkpoint's, then the mean and the sample standard deviation
    across experiments; checkpoints past the run (600 exploit problems here) left out."""
    import statistics

    table = read_table(run_folder / "problems.parquet")
    curve = pd.read_csv(analysed.folder / "curve.csv")
    report = analysed.report.read_text()
    section = report.split("## Learning curve", 1)[1].split("\n## ", 1)[0]
    exploit = table[table["phase"] == "exploit"].sort_values(["experiment", "problem"])
    for condition in ("no-teaching", "pre-5", "pre-20"):
        rows = curve[curve["condition"] == condition].set_index("exploit_problems")
        assert rows.index.tolist() == [50, 100, 250, 500]
        for column, digits in (("steps", 2), ("system_error", 3)):
            cells = []
            for checkpoint in (50, 100, 250, 500):
                windows = [rows_of[column].tolist()[checkpoint - 50:checkpoint]
                           for _, rows_of in exploit[exploit["condition"] == condition]
                           .groupby("experiment")]
                means = [sum(w) / len(w) for w in windows]
                assert all(len(w) == 50 for w in windows) and len(means) == 3
                mean, sd = statistics.mean(means), statistics.stdev(means)
                assert rows.loc[checkpoint, f"{column}_mean"] == pytest.approx(mean)
                assert rows.loc[checkpoint, f"{column}_sd"] == pytest.approx(sd)
                assert rows.loc[checkpoint, "experiments"] == 3
                cells.append(f"{mean:.{digits}f} ({sd:.{digits}f})")
            assert f"| {condition} | {' | '.join(cells)} |" in section, (condition, column)
    # the first checkpoint is the early window of early.csv
    early = pd.read_csv(analysed.folder / "early.csv").set_index("condition")
    first = curve[curve["exploit_problems"] == 50].set_index("condition")
    assert first["steps_mean"].to_dict() == pytest.approx(early["mean"].to_dict())


def test_a_checkpoint_not_every_experiment_reached_says_how_many_did():
    # (a run cut short: its means are of fewer experiments than the others')
    from analysis.report import _curve_lines

    curve = pd.DataFrame({"condition": ["a", "a"], "exploit_problems": [50, 100],
                          "experiments": [3, 2], "steps_mean": [4.0, 2.5],
                          "steps_sd": [1.0, 0.5], "system_error_mean": [0.1, 0.05],
                          "system_error_sd": [0.01, float("nan")]})
    lines = _curve_lines(curve, experiments=3)
    assert "| a | 4.00 (1.00) | 2.50 (0.50; 2 of 3) |" in lines
    assert "| a | 0.100 (0.010) | 0.050 (2 of 3) |" in lines


def test_a_checkpoint_whose_system_error_is_nan_everywhere_has_a_nan_mean():
    """A system error with no term is NaN; a checkpoint where every experiment's window holds
    one has no row in the system-error curve (it raised KeyError) - its mean is NaN, the steps'
    are kept."""
    from analysis.runs import learning_curve

    rows = []
    for experiment in (0, 1):
        for k in range(120):
            rows.append({"condition": "a", "experiment": experiment, "problem": 2 * k + 1,
                         "phase": "exploit", "steps": 2 + experiment,
                         "system_error": float("nan") if k == 10 else 0.1})
    curve = learning_curve(pd.DataFrame(rows), ["a"], checkpoints=(50, 100)).set_index(
        "exploit_problems")
    assert curve.loc[50, "steps_mean"] == 2.5 and curve.loc[50, "experiments"] == 2
    assert np.isnan(curve.loc[50, "system_error_mean"])
    assert curve.loc[100, "system_error_mean"] == pytest.approx(0.1)


def test_an_experiment_cut_short_is_left_out_of_the_windows_it_does_not_fill():
    """Experiment 0 is whole (60 exploit problems, steps 2 then 1 after its 50th), experiment 1
    cut after 10 (steps 9): its 10 are no 'first 50', and its last problems are not the run's."""
    from analysis.runs import per_experiment
    from study.results import summarize

    rows = [{"condition": "a", "experiment": 0, "problem": 2 * k + 1, "phase": "exploit",
             "steps": 2 if k < 50 else 1, "system_error": 0.1, "macro": 10} for k in range(60)]
    rows += [{"condition": "a", "experiment": 1, "problem": 2 * k + 1, "phase": "exploit",
              "steps": 9, "system_error": 0.5, "macro": 10} for k in range(10)]
    table = pd.DataFrame(rows)
    whole = summarize(table, planned=60).iloc[0]
    # last 50: 40 problems of 2 steps and 10 of 1
    assert [whole["steps_first50"], whole["steps_last50"], whole["error_last50"]] == \
        pytest.approx([2.0, 1.8, 0.1])
    assert whole["experiments"] == 2
    blind = summarize(table).iloc[0]  # (no plan: every experiment as far as it goes)
    assert blind["steps_first50"] == pytest.approx((2.0 + 9.0) / 2)
    assert per_experiment(table, "a", "steps", first=50, planned=60).to_dict() == {0: 2.0}
    assert per_experiment(table, "a", "steps", planned=60).to_dict() == {0: 110 / 60}
    # a run planned shorter than the window: every experiment that has all it planned
    assert per_experiment(table, "a", "steps", first=50, planned=10).to_dict() == {0: 2.0,
                                                                                   1: 9.0}


def test_the_claims_table_gives_a_verdict_for_each_claim(analysed):
    result = analysed
    claims = pd.read_csv(result.folder / "claims.csv")
    assert claims["key"].tolist() == ["early", "error", "spread", "amount"]
    assert set(claims["verdict"]) <= {"reproduced", "partly reproduced", "not reproduced",
                                      "not testable with this run"}
    report = result.report.read_text()
    for verdict in claims["verdict"]:
        assert f"**{verdict}**" in report
    # with no 10-trial condition the spread claim says which condition stood in
    assert "pre-5 is the closest" in claims.set_index("key").loc["spread", "why"]


@pytest.mark.parametrize("factors, verdict", [
    ((0.95, 0.96, 0.94), "reproduced"),  # a small change everywhere
    ((0.70, 0.69, 0.71), "not reproduced"),  # a large change, the same in every experiment
    ((0.40, 1.00, 0.70), "not testable with this run"),  # as large, but 3 experiments disagree
])
def test_no_visible_effect_on_system_error_is_not_read_off_a_test_without_power(
        run_folder, factors, verdict):
    # pre-5's system error set to the baseline's times a factor per experiment (pre-20 to the
    # baseline's): what the claim reads is then known
    run = load_run(run_folder)
    problems = run.problems.copy()
    base = problems[problems["condition"] == "no-teaching"].set_index(["experiment", "problem"])
    for name in ("pre-5", "pre-20"):
        rows = problems["condition"] == name
        keys = list(zip(problems.loc[rows, "experiment"], problems.loc[rows, "problem"]))
        scale = [factors[e] if name == "pre-5" else 1.0 for e, _ in keys]
        problems.loc[rows, "system_error"] = base["system_error"].reindex(keys).to_numpy() * scale
    claim = next(c for c in C.evaluate(dataclasses.replace(run, problems=problems), 100)
                 if c.key == "error")
    assert claim.verdict == verdict, (claim.measured, claim.why)
    assert "first 250 exploit problems" in claim.measured  # (1200 problems: 600 exploit)
    if verdict == "not testable with this run":
        assert re.search(r"As large, not confirmed: pre-5 over the first 250 exploit problems "
                         r"\(-3\d%\), pre-5 over the whole run \(-3\d%\)\.$", claim.why), claim.why


def _row(condition, trials, mean, teacher="oracle", ratio=float("nan"), p=float("nan"),
         experiments=3):
    return C.EarlyRow(condition, trials, mean, 0.1, ratio, p, teacher, experiments=experiments,
                      paired=experiments)


def test_amounts_of_teaching_are_compared_teacher_by_teacher():
    """Two teachers at one amount are one amount, not a dose step (an oracle and a noisy
    oracle at 5 trials each read as 'they fall with every added amount': reproduced)."""
    base = _row("none", 0, 6.97, teacher="")
    one_amount = C._amount_claim([base, _row("oracle-5", 5, 3.74),
                                  _row("noisy-5", 5, 3.61, teacher="noisy-oracle")])
    assert one_amount.verdict == "not testable with this run", one_amount.why
    assert one_amount.measured == "oracle: 0 trials: 6.97, 5 trials: 3.74; noisy-oracle: " \
        "0 trials: 6.97, 5 trials: 3.61"
    # each teacher's early steps fall with their trials, though not across the two teachers
    two = [base, _row("a-5", 5, 5.0), _row("a-20", 20, 3.0),
           _row("b-5", 5, 4.0, teacher="b"), _row("b-20", 20, 3.5, teacher="b")]
    assert C._amount_claim(two).verdict == "reproduced"
    two[4] = _row("b-20", 20, 4.5, teacher="b")  # b: 6.97, 4.0, 4.5
    claim = C._amount_claim(two)
    assert claim.verdict == "partly reproduced"
    assert "b: Spearman rho = -0.50; they do not fall at every step; the lowest is at 5 " \
        "trials" in claim.why


def test_more_teaching_helps_more_is_not_read_off_single_experiments():
    """One experiment a condition: falling single values are no finding (it read
    'reproduced' while the other claims were not testable)."""
    rows = [_row("none", 0, 6.97, teacher="", experiments=1), _row("a-5", 5, 5.0, experiments=1),
            _row("a-20", 20, 3.0, experiments=1)]
    claim = C._amount_claim(rows)
    assert claim.verdict == "not testable with this run"
    assert claim.why == "needs at least two experiments of every condition"
    assert claim.measured == "0 trials: 6.97, 5 trials: 5.00, 20 trials: 3.00"
    rows[0] = _row("none", 0, 6.97, teacher="", experiments=2)
    assert C._amount_claim(rows).verdict == "not testable with this run"  # a-5, a-20: one each
    rows = [_row(r.condition, r.trials, r.mean, teacher=r.teacher, experiments=2) for r in rows]
    assert C._amount_claim(rows).verdict == "reproduced"


def _spread_run(macro: tuple[float, float, float], micro: tuple[float, float, float]) -> Run:
    """A run of pre-10 (two experiments) whose share of taught and descended classifiers is set
    by hand, by macroclassifiers and by numerosity: 90% after problems 0 and 1000, and each's
    share at 100, at 500 and beyond 1000 (1050 and 1100, one point below and above it), as
    means of two experiments 4 points apart."""
    def shares(at_100, at_500, beyond):
        return {0: (0.9, 0.9), 100: (at_100, at_100), 500: (at_500 - 0.02, at_500 + 0.02),
                1000: (0.9, 0.9), 1050: (beyond - 0.03, beyond + 0.01),
                1100: (beyond - 0.01, beyond + 0.03)}

    by_macro, by_micro = shares(*macro), shares(*micro)
    rows = [{"condition": "pre-10", "experiment": experiment, "problem": problem,
             "macro": 1000, "taught_macro": 200, "descended_macro": round(1000 * share) - 200,
             "micro": 2000, "taught_micro": 0, "descended_micro": round(2000 * other)}
            for problem in by_macro
            for experiment, (share, other) in enumerate(zip(by_macro[problem], by_micro[problem]))]
    protocol = Protocol(name="spread", conditions=(
        Condition(name="pre-10", teaching=TeachingConfig(timing=Timing.PRE, trials=10)),))
    return Run(folder=Path("."), protocol=protocol, problems=pd.DataFrame(rows), record={},
               complete=True)


@pytest.mark.parametrize("macro, micro, verdict", [
    ((0.4, 0.66, 0.96), (0.4, 0.66, 0.96), "reproduced"),  # just at least 65% and 95%
    ((0.4, 0.64, 0.96), (0.4, 0.64, 0.96), "partly reproduced"),  # too low at 500, then grows
    ((0.4, 0.66, 0.94), (0.4, 0.66, 0.94), "partly reproduced"),  # not about 100% beyond 1000
    ((0.4, 0.66, 0.96), (0.4, 0.66, 0.94), "partly reproduced"),  # by numerosity it is not
    ((0.4, 0.66, 0.96), (0.4, 0.64, 0.96), "partly reproduced"),  # nor here
    ((0.4, 0.66, 0.45), (0.4, 0.66, 0.45), "not reproduced"),  # beyond 1000 below a half
    ((0.7, 0.66, 0.6), (0.7, 0.66, 0.6), "not reproduced"),  # lower beyond 1000 than at 100
])
def test_the_spread_claim_reads_the_shares_at_500_and_beyond_1000(macro, micro, verdict):
    # the thresholds the shares above are set either side of
    assert (C.SPREAD_AT_500, C.SPREAD_BEYOND_1000) == (0.65, 0.95)
    claim = C._spread_claim(_spread_run(macro, micro), [("pre-10", 10)])
    assert claim.verdict == verdict, claim.why
    at_500, beyond = min(macro[1], micro[1]), min(macro[2], micro[2])  # the lower of the two
    assert claim.why.endswith(f"at problem 500 it is {at_500:.0%}, beyond 1000 {beyond:.0%}.")
    assert claim.measured.startswith(f"pre-10 by macroclassifiers: 90% at problem 0, "
                                     f"{macro[0]:.0%} at 100, {macro[1]:.0%} at 500, 90% at "
                                     f"1000, {macro[2]:.0%} beyond 1000; pre-10 by numerosity")


def test_the_spread_claim_holds_every_teachers_10_trial_condition():
    """Two teachers' pre-10 conditions: the claim is as good as the weaker one's shares (it
    took the first alone, whatever the second did)."""
    strong = _spread_run((0.4, 0.66, 0.96), (0.4, 0.66, 0.96)).problems.assign(
        condition="pre-10-a")
    weak = _spread_run((0.4, 0.64, 0.96), (0.4, 0.64, 0.96)).problems.assign(
        condition="pre-10-b")
    protocol = Protocol(name="spread", conditions=tuple(
        Condition(name=name, teaching=TeachingConfig(timing=Timing.PRE, trials=10))
        for name in ("pre-10-a", "pre-10-b")))
    run = Run(folder=Path("."), protocol=protocol, problems=pd.concat([strong, weak]),
              record={}, complete=True)
    claim = C._spread_claim(run, [("pre-10-a", 10), ("pre-10-b", 10), ("pre-20", 20)])
    assert claim.verdict == "partly reproduced", claim.why
    assert claim.why.endswith("at problem 500 it is 64%, beyond 1000 96%.")
    assert "pre-10-a by numerosity" in claim.measured and "pre-10-b by numerosity" in \
        claim.measured and "pre-20" not in claim.measured
    alone = C._spread_claim(run, [("pre-10-a", 10)])
    assert alone.verdict == "reproduced"


def test_about_twice_counts_only_when_it_is_significant(run_folder):
    """Ratios of about twice that the run cannot tell from no effect are not confirmed (two at
    p = 0.14 and 0.16 read as 'reproduced')."""
    run = load_run(run_folder)
    base = _row("no-teaching", 0, 6.0, teacher="")
    unsure = [base, _row("pre-5", 5, 3.0, ratio=2.0, p=0.14),
              _row("pre-20", 20, 2.9, ratio=2.07, p=0.16)]
    claim = C._early_claim(run, unsure, 70)
    assert claim.verdict == "not testable with this run", claim.why
    assert "in that range but not significant, so not confirmed by this run: pre-5, pre-20" \
        in claim.why
    sure = [base, _row("pre-5", 5, 3.0, ratio=2.0, p=0.01),
            _row("pre-20", 20, 2.9, ratio=2.07, p=0.16)]
    assert C._early_claim(run, sure, 70).verdict == "partly reproduced"
    both = [base, _row("pre-5", 5, 3.0, ratio=2.0, p=0.01),
            _row("pre-20", 20, 2.9, ratio=2.07, p=0.02)]
    assert C._early_claim(run, both, 70).verdict == "reproduced"
    # with one experiment there is no test: said so, not 'not significant'
    alone = [base, _row("pre-5", 5, 3.0, ratio=2.0)]
    claim = C._early_claim(run, alone, 70)
    assert claim.verdict == "not testable with this run"
    assert "in that range but not tested (fewer than two experiments pair up): pre-5" in claim.why
    assert "not significant" not in claim.why
    # an untaught condition's default teacher does not count as a teacher of the same name
    import types

    from study.teachers import HumanFactors
    from study.teaching import TeacherConfig, TeacherKind

    tuned = TeacherConfig(kind=TeacherKind.ORACLE, human=HumanFactors(lapse_rate=0.2))
    protocol = Protocol(name="t", conditions=(
        Condition(name="none"),
        Condition(name="pre", teaching=TeachingConfig(timing=Timing.PRE, trials=5,
                                                      teacher=tuned))))
    assert C._teacher_names(types.SimpleNamespace(protocol=protocol)) == {"pre": "oracle"}


def test_the_report_says_what_it_chose(tmp_path):
    """A second untaught condition, conditions on two maps and windows that overlap are said so
    (the second baseline was left out of the comparison without a word, the optimum line was
    the first map's, and a short run's first and last 50 were the same problems)."""
    import dataclasses as dc

    from study.ics import XCSConfig
    from study.protocol import WorldConfig

    corridor = tmp_path / "corridor.txt"
    corridor.write_text("# wrap: no\nOOOOOO\nO...FO\nOOOOOO\n")
    conditions = (Condition(name="ctrl-a"),
                  Condition(name="ctrl-b", learner=dc.replace(XCSConfig(), mu=0.01)),
                  Condition(name="pre-5", teaching=TeachingConfig(timing=Timing.PRE, trials=5),
                            world=WorldConfig(map=str(corridor))))
    protocol = Protocol(name="notes", seed=1, experiments=2, problems=60, conditions=conditions)
    folder = run_protocol(protocol, out=tmp_path, progress=False).folder
    report = analyze(folder).report.read_text()
    assert ("Note: ctrl-b: no teaching too; the paper's comparison takes the first, ctrl-a, as "
            "the baseline (the summary and the timing tables show all); the conditions ran on 2 "
            "maps (woods2, " in report)
    assert ("the run has as few as 30 exploit problems per session, so its first and last 50 "
            "exploit problems overlap (or are the same problems)." in report)


def test_analyze_command_and_its_errors(run_folder, tmp_path, capsys):
    assert main(["analyze", str(run_folder), "--out", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    assert f"Report: {tmp_path / 'a' / 'report.md'}" in out
    assert main(["analyze", str(tmp_path / "nowhere")]) == 2
    assert "expected a run folder (made by 'study run'), found nothing" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["analyze", str(tmp_path / "empty")]) == 2
    assert "expected protocol.toml in a run folder, found none" in capsys.readouterr().err


def test_a_run_cut_short_is_analysed_from_its_finished_sessions(run_folder, tmp_path,
                                                                 capsys):
    cut = tmp_path / "cut"
    shutil.copytree(run_folder, cut)
    (cut / "problems.parquet").unlink()
    for extra in sorted((cut / "sessions").glob("pre-20__*.parquet")):
        extra.unlink()
    result = analyze(cut)
    report = result.report.read_text()
    assert "**This run was cut short** (" in report
    assert "pre-20" not in pd.read_csv(result.folder / "early.csv")["condition"].tolist()
    # the command says so too, not only the report
    assert main(["analyze", str(cut)]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("This run was cut short (") and "cover the finished sessions" in first


def test_a_ratio_over_fewer_experiments_than_the_means_says_how_many_it_pairs(run_folder,
                                                                           tmp_path):
    """Cut short without no teaching's experiment 0: pre-5's mean is of its 3 experiments, its
    ratio and p of the 2 that no teaching has too, which the report says beside the ratio."""
    cut = tmp_path / "cut"
    shutil.copytree(run_folder, cut)
    (cut / "problems.parquet").unlink()
    (cut / "sessions" / "no-teaching__000.parquet").unlink()
    result = analyze(cut)
    early = pd.read_csv(result.folder / "early.csv").set_index("condition")
    assert early.loc["pre-5", ["experiments", "paired"]].tolist() == [3, 2]
    assert early.loc["no-teaching", "experiments"] == 2
    table = read_table(run_folder / "problems.parquet")
    exploit = table[table["phase"] == "exploit"].sort_values(["experiment", "problem"])
    firsts = exploit.groupby(["condition", "experiment"]).head(50).groupby(
        ["condition", "experiment"])["steps"].mean()
    assert early.loc["pre-5", "ratio"] == pytest.approx(
        firsts["no-teaching"].loc[[1, 2]].mean() / firsts["pre-5"].loc[[1, 2]].mean())
    assert early.loc["pre-5", "mean"] == pytest.approx(firsts["pre-5"].mean())
    report = result.report.read_text()
    assert f"| {early.loc['pre-5', 'ratio']:.2f} (2 paired) |" in report
    assert "(3 paired)" not in report and report.count("paired) |") == 2  # pre-5 and pre-20


def test_the_clock_figure_and_load_labels_follow_each_teachers_conditions():
    """Each teacher's panel shows that teacher's budget (a run-wide budget left a teacher
    whose conditions had another one with no curve but no teaching), and the load axes name the
    window the shares divide by (they said 30 min whatever the protocol set)."""
    from analysis import timing as T

    table = pd.DataFrame({
        "condition": ["none", "pre-oracle", "pre-noisy", "passive-x"],
        "timing": ["none", "pre", "pre", "passive"],
        "budget": [0, 5, 5, 10], "teacher": ["-", "oracle", "noisy", "x"],
        "available_s": [600.0, 600.0, 600.0, 600.0],
        "w_physical": [0.5] * 4, "w_mental": [0.5] * 4})
    assert [T.clock_budget(table, t) for t in ("oracle", "noisy", "x")] == [5, 5, 10]
    assert T._window_words(table) == "the teacher's 10 min"
    assert T._weights_words(table) == "0.5 physical + 0.5 mental"
    table.loc[3, "available_s"] = float("inf")
    table.loc[3, "w_physical"] = 0.7
    assert T._window_words(table) == "the teacher's available time"
    assert T._weights_words(table) == "each condition's [load] weights"
    endless = table[table["condition"].isin(["none", "passive-x"])]
    assert T._window_words(endless) == "the session (the teacher's time is endless)"


@pytest.fixture(scope="module")
def timing_run(tmp_path_factory):
    from study.load_model import ClockConfig
    from study.teachers import HumanFactors
    from study.teaching import TeacherConfig, TeacherKind

    human = TeacherConfig(kind=TeacherKind.HUMAN, label="steady", human=HumanFactors())
    clock = ClockConfig(available_s=600.0)
    # (a budget on the untaught condition, as a protocol's top-level budget gives it: unused)
    conditions = [Condition(name="none", clock=clock,
                            teaching=TeachingConfig(timing=Timing.NONE, budget=10))]
    for timing, key in ((Timing.PRE, "trials"), (Timing.PASSIVE, "budget"),
                        (Timing.ANYTIME, "budget")):
        for budget in (5, 20):
            conditions.append(Condition(
                name=f"{timing.value}-{budget}", clock=clock,
                teaching=TeachingConfig(timing=timing, teacher=human, **{key: budget})))
    protocol = Protocol(name="timing-mini", seed=2, experiments=3, problems=300,
                        conditions=tuple(conditions))
    folder = run_protocol(protocol, out=tmp_path_factory.mktemp("timing"), progress=False).folder
    return folder, analyze(folder)


def test_the_clock_figure_draws_each_conditions_leaving_and_tells_alike_ones_apart(
        timing_run, tmp_path, monkeypatch):
    from analysis import figures
    from analysis import timing as T

    folder, _ = timing_run
    run = load_run(folder)
    table = T.condition_table(run, run.load)
    # passive-5 made a second 'passive (20)', with a teacher who stays for ever; anytime-20's
    # teacher leaves after 5 minutes
    table.loc[table["condition"] == "passive-5", ["budget", "available_s"]] = [20, float("inf")]
    table.loc[table["condition"] == "anytime-20", "available_s"] = 300.0
    drawn = []
    save = figures._save
    monkeypatch.setattr(figures, "_save", lambda fig, path: (drawn.append(fig),
                                                             save(fig, path))[1])
    T.clock_curves(run, table, tmp_path / "clock.png")
    (ax,) = drawn[0].axes
    labels = [text.get_text() for text in ax.get_legend().get_texts()]
    assert {"passive-5", "passive-20"} <= set(labels) and "passive (20)" not in labels
    assert {"none", "pre (20)", "anytime (20)", "teacher's time ends"} <= set(labels)
    leaves = sorted({line.get_xdata()[0] for line in ax.lines
                     if line.get_linestyle() == "--" and len(set(line.get_xdata())) == 1})
    assert leaves == [5.0, 10.0]  # (600 s and 300 s; none for the endless one)
    assert ax.get_title() == "teacher: steady, budget 20"
    # the axis reaches over the highest curve (it stopped at 30 steps, hiding early bins): a
    # condition made slow at its start, 40 steps a problem in its first minutes
    slow = run.problems.copy()
    slow.loc[(slow["condition"] == "none") & (slow["end_s"] < 600), "steps"] = 40
    drawn.clear()
    T.clock_curves(dataclasses.replace(run, problems=slow), table, tmp_path / "slow.png")
    (ax,) = drawn[0].axes
    highest = max(np.nanmax(line.get_ydata()) for line in ax.lines if len(line.get_ydata()) > 2)
    assert highest == pytest.approx(40.0) and ax.get_ylim()[1] >= highest
    # the start of a 300-problem run is its first 100 problems, not an empty 1000
    drawn.clear()
    figures.steps_to_food(run, tmp_path / "fig6.png", optimum=None)
    assert drawn[0].axes[1].get_title() == "Steps to food, first 100 problems"
    assert drawn[0].axes[1].get_xlim() == (0.0, 100.0)


def test_a_timing_run_gets_clock_load_and_pareto_figures(timing_run):
    _, result = timing_run
    names = {p.name for p in result.figures}
    assert {"clock_steps_to_food.png", "load_vs_performance.png", "pareto.png"} <= names
    report = result.report.read_text()
    assert "## The timing of teaching and the teacher's load" in report
    assert "### Pareto frontier" in report and "### The appropriate point" in report
    # a run of 300 problems: the early system-error window is what it has, and the spread
    # table has no share at problem 500 or later (a dash, not 'nan%')
    assert "pre-5 first 150 exploit problems: " in report and "first 250" not in report
    assert "| pre-5 | macroclassifiers | " in report and "nan" not in report
    assert re.search(r"\| pre-5 \| macroclassifiers \| \d+% \| \d+% \| - \| - \| - \|", report)


def test_the_load_table_is_the_mean_of_the_sessions(timing_run):
    folder, result = timing_run
    load = read_table(folder / "load.parquet")
    table = pd.read_csv(result.folder / "load_by_condition.csv").set_index("condition")
    for condition in ("pre-20", "passive-5", "anytime-20"):
        sessions = load[load["condition"] == condition]
        assert len(sessions) == 3
        for column in ("teach_count", "vigilance_s", "load_index"):
            assert table.loc[condition, column] == pytest.approx(sessions[column].mean())
    assert table.loc["none", "load_index"] == 0.0
    assert table.loc["none", "budget"] == 0  # (its teaching config holds a budget of 10)
    assert (table.loc["anytime-5", "interventions"] <= 5) and (table.loc["passive-5",
                                                                       "answered"] <= 5)


def test_early_untaught_problems_are_the_early_window_less_the_taught_ones(timing_run):
    folder, result = timing_run
    problems = read_table(folder / "problems.parquet")
    table = pd.read_csv(result.folder / "load_by_condition.csv").set_index("condition")
    for condition in ("passive-20", "anytime-20"):
        exploit = problems[(problems["condition"] == condition)
                           & (problems["phase"] == "exploit")]
        by_hand = []
        for _, rows in exploit.sort_values("problem").groupby("experiment"):
            window = rows.head(50)  # the first 50 exploit problems, as "early steps" has them
            assert (window["taught"] > 0).any()  # (the case: some of them taught)
            by_hand.append(window.loc[window["taught"] == 0, "steps"].mean())
        assert table.loc[condition, "early_own_steps"] == pytest.approx(np.mean(by_hand))


def test_the_teachers_part_ends_when_the_teacher_left(timing_run):
    folder, result = timing_run
    problems = read_table(folder / "problems.parquet")
    events = read_table(folder / "events.parquet")
    gone = events[events["kind"] == "teacher_gone"].set_index("session")["sim_time"]
    table = pd.read_csv(result.folder / "load_by_condition.csv").set_index("condition")
    for condition in ("pre-20", "anytime-5", "passive-20"):
        by_hand = []
        for experiment, rows in problems[(problems["condition"] == condition)
                                         & (problems["phase"] == "exploit")].groupby("experiment"):
            left = gone.get(f"{condition}__{experiment:03d}", 600.0)  # (else: the time is up)
            part = rows[rows["end_s"] <= left]
            if len(part):
                by_hand.append(part["steps"].mean())
        expected = np.mean(by_hand) if by_hand else float("nan")
        assert table.loc[condition, "part_steps"] == pytest.approx(expected, nan_ok=True)
    # pre-teaching's teacher leaves after the trials, before any exploit problem
    assert np.isnan(table.loc["pre-20", "part_steps"])


def test_the_summary_and_the_analysis_give_one_interval_for_one_number(timing_run):
    folder, result = timing_run
    summary = pd.read_csv(folder / "summary.csv").set_index("condition")
    table = pd.read_csv(result.folder / "load_by_condition.csv").set_index("condition")
    for condition in ("none", "anytime-20"):  # (3 experiments: t 4.3027, which 4.303 was)
        assert summary.loc[condition, "steps_first50_ci95"] == pytest.approx(
            table.loc[condition, "early_ci"], rel=1e-9)


def test_points_alike_but_for_other_settings_are_labelled_by_their_conditions():
    from analysis.timing import _point_names

    table = pd.DataFrame({"condition": ["none", "short-wait", "long-wait", "anytime-10"],
                          "timing": ["none", "passive", "passive", "anytime"],
                          "budget": [0, 10, 10, 10], "teacher": ["-", "p", "p", "p"]})
    # (the two passive ones differ in their patience: "10" twice told them not apart)
    assert _point_names(table) == ["0", "short-wait", "long-wait", "10"]


def _not_dominated(table: pd.DataFrame) -> set[str]:
    """The conditions no other has at most the load and at most the early steps of, and less of
    one: every pair compared."""
    points = list(zip(table["condition"], table["load_index"], table["early_steps"]))
    return {name for name, load, steps in points
            if not any(l2 <= load and s2 <= steps and (l2 < load or s2 < steps)
                       for _, l2, s2 in points)}


def test_the_pareto_frontier_is_every_condition_not_dominated():
    from analysis.timing import pareto

    table = pd.DataFrame([
        ("none", 0.0, 10.0), ("b", 0.1, 6.0),
        ("c", 0.2, 6.0),  # as good as b, at more load
        ("d", 0.3, 3.0), ("d-again", 0.3, 3.0),  # the same point twice: neither beats the other
        ("e", 0.3, 4.0), ("f", 0.5, 3.0), ("g", 0.6, 2.0), ("h", 0.7, 2.5)],
        columns=["condition", "load_index", "early_steps"])
    frontier = pareto(table.sample(frac=1.0, random_state=1))  # (rows in no particular order)
    assert set(frontier["condition"]) == _not_dominated(table) == {"none", "b", "d", "d-again",
                                                                   "g"}
    assert frontier["load_index"].tolist() == [0.0, 0.1, 0.3, 0.3, 0.6]  # by load
    # a condition without early steps (too short a run) beats nothing and is on no frontier
    short = pd.concat([table, pd.DataFrame([("x", 0.0, float("nan"))], columns=table.columns)])
    assert set(pareto(short)["condition"]) == {"none", "b", "d", "d-again", "g"}


def test_of_two_at_one_load_the_target_takes_the_one_with_fewer_early_steps():
    from analysis.timing import cheapest

    table = pd.DataFrame([("none", "none", 0.0, 8.0), ("a", "pre", 0.02, 5.5),
                          ("b", "anytime", 0.02, 4.0), ("c", "anytime", 0.05, 3.0)],
                         columns=["condition", "timing", "load_index", "early_steps"])
    target = cheapest(table, 6.0)
    assert target.cheapest["condition"] == "b" and target.reached == 3


def test_the_pareto_frontier_is_not_dominated(timing_run):
    _, result = timing_run
    table = pd.read_csv(result.folder / "load_by_condition.csv")
    frontier = pd.read_csv(result.folder / "pareto.csv")
    for row in frontier.itertuples():
        better = table[(table["load_index"] <= row.load_index)
                       & (table["early_steps"] <= row.early_steps)
                       & ((table["load_index"] < row.load_index)
                          | (table["early_steps"] < row.early_steps))]
        assert better.empty, row.condition
    # and no condition that is not dominated is left out
    assert set(frontier["condition"]) == _not_dominated(table)
    assert len(frontier) >= 2
    assert "none" in frontier["condition"].tolist()  # no load at all is never dominated


def test_a_target_names_the_cheapest_condition_that_reaches_it(timing_run):
    folder, first = timing_run
    # the default target of the first analysis: 25% below no teaching's early steps
    default = pd.read_csv(first.folder / "target.csv")
    conditions = pd.read_csv(first.folder / "load_by_condition.csv").set_index("condition")
    assert default.loc[0, "set_by"] == "default: 25% fewer early steps than no teaching"
    assert default.loc[0, "target_steps"] == pytest.approx(
        0.75 * conditions.loc["none", "early_steps"])
    result = analyze(folder, folder / "again", target_steps=100.0)  # every condition reaches
    table = pd.read_csv(result.folder / "load_by_condition.csv")
    taught = table[table["timing"] != "none"].sort_values("load_index")
    assert f"the cheapest is **{taught.iloc[0]['condition']}**" in result.report.read_text()
    target = pd.read_csv(result.folder / "target.csv")
    assert len(target) == 1 and target.loc[0, "condition"] == taught.iloc[0]["condition"]
    assert (target.loc[0, "target_steps"], target.loc[0, "set_by"], target.loc[0, "reached"]) \
        == (100.0, "--target-steps", len(taught))
    assert target.loc[0, "load_index"] == pytest.approx(taught.iloc[0]["load_index"])
    never = analyze(folder, folder / "never", target_steps=0.5)
    assert "no teaching condition reached it" in never.report.read_text()
    missed = pd.read_csv(never.folder / "target.csv")
    assert missed.loc[0, "reached"] == 0 and missed["condition"].isna().all()
    assert set(table.columns) <= set(missed.columns)  # the same columns, empty


def test_a_timing_run_without_no_teaching_has_no_default_target(timing_run, tmp_path):
    folder, _ = timing_run
    copy = tmp_path / "without-none"
    shutil.copytree(folder, copy)
    (copy / "problems.parquet").unlink()
    for session in (copy / "sessions").glob("none__*"):
        session.unlink()
    report = analyze(copy).report.read_text()
    assert ("No target (no no-teaching condition to set the default target by; `study analyze "
            "--target-steps X` sets one).") in report
    assert "at most -" not in report and "at most nan" not in report
    target = pd.read_csv(copy / "analysis" / "target.csv")  # (it said "default: 25% fewer...")
    assert target.loc[0, "set_by"] == "none: no no-teaching condition to set the default by"


def test_a_run_with_failed_sessions_is_not_said_to_be_cut_short(tmp_path, woods2):
    from study.protocol import WorldConfig
    from study.sweep import SweepFailed

    doomed = tmp_path / "doomed.txt"
    doomed.write_text("\n".join(woods2.rows))
    protocol = Protocol(name="fails", seed=1, experiments=2, problems=40, conditions=(
        Condition(name="a"), Condition(name="b", world=WorldConfig(map=str(doomed)))))
    doomed.unlink()  # the map disappears after the protocol was checked: b's sessions raise
    with pytest.raises(SweepFailed):
        run_protocol(protocol, run_dir=tmp_path / "run", progress=False)
    doomed.write_text("\n".join(woods2.rows))  # (back, for the protocol to load)
    result = analyze(tmp_path / "run")
    assert result.cut_short == ("This run had 2 failed session(s) (2 of 4 sessions finished): "
                                "the figures and numbers cover the finished sessions and "
                                "problems only.")


def test_a_run_is_analysed_with_the_map_it_ran_on(tmp_path):
    from importlib import resources

    from study.errors import RunFolderError
    from study.protocol import WorldConfig

    woods = tmp_path / "woods.txt"
    original = (resources.files("study.world") / "maps" / "woods2.txt").read_text()
    woods.write_text(original)
    protocol = Protocol(name="mapped", seed=2, experiments=1, problems=30, conditions=(
        Condition(name="none", world=WorldConfig(map=str(woods))),))
    folder = tmp_path / "run"
    run_protocol(protocol, run_dir=folder, progress=False)
    copy, = (folder / "maps").iterdir()  # the run keeps the map it ran on
    assert copy.read_text() == original
    woods.write_text(original.replace("QQF", "OOF", 1))  # changed after the run
    assert load_run(folder).protocol.conditions[0].world.map == str(copy)
    # the map gone and the run folder moved: its analysis still has what it needs
    woods.unlink()
    moved = shutil.move(folder, tmp_path / "elsewhere")
    assert load_run(moved).protocol.conditions[0].world.map == str(moved / "maps" / copy.name)
    assert main(["analyze", str(moved)]) == 0
    # a folder without the copy (made before they were kept) reads the map file itself, and
    # refuses one whose cells are no longer those the run started with
    shutil.rmtree(moved / "maps")
    woods.write_text(original)
    assert load_run(moved).protocol.conditions[0].world.map == str(woods)
    woods.write_text(original.replace("QQF", "OOF", 1))
    with pytest.raises(RunFolderError, match=f"map file {woods}: expected the cells this run "
                                             f"started with \\(run.json\\), found others"):
        load_run(moved)


def test_teachers_compared_at_one_timing_get_the_load_table(tmp_path):
    # (a teacher comparison: one timing, two simulated persons; the table's teacher column is
    # their labels, as docs/protocols.md says)
    from study.teachers import HumanFactors
    from study.teaching import TeacherConfig, TeacherKind

    conditions = tuple(
        Condition(name=f"anytime-{label}", teaching=TeachingConfig(
            timing=Timing.ANYTIME, budget=10, teacher=TeacherConfig(
                kind=TeacherKind.HUMAN, label=label, human=HumanFactors(lapse_rate=lapses))))
        for label, lapses in (("steady", 0.02), ("lapsing", 0.3)))
    protocol = Protocol(name="teachers", seed=5, experiments=2, problems=300,
                        conditions=conditions)
    folder = run_protocol(protocol, out=tmp_path, progress=False).folder
    result = analyze(folder)
    table = pd.read_csv(result.folder / "load_by_condition.csv").set_index("condition")
    assert table.loc["anytime-steady", "teacher"] == "steady"
    assert table.loc["anytime-lapsing", "teacher"] == "lapsing"
    assert (table["interventions"] <= 10).all()
    assert {"load_vs_performance.png", "pareto.png"} <= {p.name for p in result.figures}
    assert "No target (no no-teaching condition" in result.report.read_text()
