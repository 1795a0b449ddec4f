"""Pre-teaching: teaching trials in a session, and that they help early learning."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from study.ics import XCS, XCSConfig
from study.protocol import Condition, load_protocol
from study.session import RecordingPlan, run_session
from study.teachers import OracleTeacher, ScriptedTeacher
from study.teaching import TeacherConfig, TeacherKind, TeachingConfig, Timing, teaching_trial
from study.world import Woods, grid_tables
from tests.conftest import PROTOCOLS


def pre(trials: int, **teacher) -> Condition:
    return Condition(name=f"pre-{trials}", teaching=TeachingConfig(
        timing=Timing.PRE, trials=trials, teacher=TeacherConfig(**teacher)))


def test_an_oracle_teaching_trial_teaches_every_step_of_a_shortest_path(woods2):
    tables = grid_tables(woods2)
    world = Woods(woods2, rng=np.random.default_rng(0))
    learner = XCS(XCSConfig(), seed=0)
    oracle = OracleTeacher(tables, np.random.default_rng(0))
    steps = 0
    for trial in range(20):
        start = world.draw_start()
        outcome = teaching_trial(world, learner, oracle, trial, start)
        assert outcome.food and outcome.taught == outcome.steps == tables.distance[start]
        steps += outcome.steps
    assert learner.stats().taught_steps == steps
    assert learner.stats().ga_runs == 0  # teaching mode runs no GA


def test_a_declining_teacher_leaves_the_step_to_the_learner(woods2):
    world = Woods(woods2, max_steps=5, rng=np.random.default_rng(0))
    learner = XCS(XCSConfig(), seed=0)
    outcome = teaching_trial(world, learner, ScriptedTeacher([None, None]), 0,
                             woods2.cell(0, 0))
    assert outcome.taught == 0
    assert learner.stats().taught_steps == 0
    assert learner.stats().covered >= 8  # the learner's own steps cover as usual


def test_a_session_records_its_teaching_trials_before_problem_zero():
    rows = run_session(pre(5), 0, run_seed=2, problems=40).problems
    teach = rows[rows["phase"] == "teach"]
    assert teach["problem"].tolist() == [-5, -4, -3, -2, -1]
    assert (teach["taught"] == teach["steps"]).all() and teach["food"].all()
    assert (teach["taught_macro"] > 0).all()
    autonomous = rows[rows["problem"] >= 0]
    assert autonomous["phase"].tolist()[:4] == ["explore", "exploit", "explore", "exploit"]
    assert (autonomous["taught"] == 0).all()
    assert len(autonomous) == 40


def test_problems_after_the_trials_start_where_the_untaught_condition_s_do():
    # Common random numbers (docs/protocols.md "Seeds"): problem k of an experiment starts on
    # the same cell in every condition, however many teaching trials came first.
    def starts(condition: Condition) -> tuple[list[int], list[int]]:
        events = run_session(condition, 0, run_seed=7, problems=30,
                             plan=RecordingPlan(detail="full")).events.to_pandas()
        ends = events[events["kind"] == "problem_end"]
        after = ends[ends["problem"] >= 0]
        assert after["problem"].tolist() == list(range(30))
        return ends[ends["problem"] < 0]["cell"].tolist(), after["cell"].tolist()

    _, untaught = starts(Condition(name="none"))
    trials_5, after_5 = starts(pre(5))
    trials_10, after_10 = starts(pre(10))
    assert after_5 == untaught and after_10 == untaught
    assert trials_10[:5] == trials_5  # the trials' own stream: pre-5's are pre-10's first five
    assert trials_5 != untaught[:5]  # (not the problems' cells: with the world's they were)


def test_the_events_before_the_first_trial_are_stamped_with_its_problem():
    events = run_session(pre(3), 0, run_seed=2, problems=4,
                         plan=RecordingPlan(detail="full")).events.to_pandas()
    first_trial = events[events["kind"] == "problem_end"].index[0]
    before = events.loc[:first_trial]
    assert {"session_start", "teacher_state", "ready"} <= set(before["kind"])
    assert (before["problem"] == -3).all()  # (the problem timeline has them before the trials)


def test_a_scripted_pre_teaching_is_reproducible():
    condition = pre(2, kind=TeacherKind.SCRIPTED, moves=(4, 4, 4))
    # (seed 7's experiment 1: its first trial starts a step south of food, its second not)
    first = run_session(condition, 1, run_seed=7, problems=30).problems
    again = run_session(condition, 1, run_seed=7, problems=30).problems
    assert first.equals(again)
    # the script's three moves, one per step, and no more: the first trial starts next to the
    # food (its one step taught), the second is taught its first two steps, then goes on alone
    trials = first[first["phase"] == "teach"]
    assert trials["taught"].tolist() == [1, 2] and trials["steps"].tolist()[0] == 1


def test_pre_teaching_with_the_oracle_improves_early_steps_to_food():
    """Across 30 paired seeds, 20 oracle teaching trials lower the steps to food of the first
    50 exploit problems (one-sided Wilcoxon signed-rank and paired t-test, p < 0.001)."""
    none, taught = [], []
    for experiment in range(30):
        for condition, out in ((Condition(name="none"), none), (pre(20), taught)):
            rows = run_session(condition, experiment, run_seed=123, problems=100).problems
            out.append(rows.loc[rows["phase"] == "exploit", "steps"].mean())
    none, taught = np.array(none), np.array(taught)
    assert stats.wilcoxon(none, taught, alternative="greater").pvalue < 1e-3
    assert stats.ttest_rel(none, taught, alternative="greater").pvalue < 1e-3
    assert taught.mean() < 0.8 * none.mean()


def test_the_table1_protocol_is_the_papers_experiment():
    protocol = load_protocol(PROTOCOLS / "table1.toml")
    assert [c.name for c in protocol.conditions] == ["no-teaching", "pre-5", "pre-10", "pre-20",
                                                    "pre-50"]
    assert [c.teaching.teaching_trials for c in protocol.conditions] == [0, 5, 10, 20, 50]
    assert (protocol.experiments, protocol.problems) == (10, 5000)
    for condition in protocol.conditions:
        assert (condition.learner.N, condition.learner.chi, condition.learner.mu) == (
            800, 0.8, 0.04)
        assert condition.teaching.teacher.kind is TeacherKind.ORACLE


def test_pre_teaching_needs_trials():
    with pytest.raises(Exception, match="trials: expected at least 1 teaching trial"):
        TeachingConfig(timing=Timing.PRE, trials=0)
