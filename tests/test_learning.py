"""XCS learns Woods2, and its two drivers (step API, whole problem) agree exactly."""

from __future__ import annotations

import numpy as np
import pandas as pd

from study.ics import XCS, XCSConfig
from study.protocol import Condition
from study.seeding import session_seeds
from study.session import RecordingPlan, play_problem, problem_mode, run_problem_fast, run_session
from study.world import Woods


def test_step_api_and_whole_problem_give_identical_results(woods2):
    condition = Condition(name="x")
    fast = run_session(condition, 3, run_seed=11, problems=400).problems
    stepwise = run_session(condition, 3, run_seed=11, problems=400, stepwise=True).problems
    pd.testing.assert_frame_equal(fast, stepwise)
    assert fast["steps"].sum() > 2000  # a real run, not a trivial one


def test_both_drivers_record_the_same_problems_fully(woods2):
    """Fully recorded, the step-API driver logs the problems (their start cells, the mode)
    as the compiled one does; only the compiled one logs each step."""
    condition = Condition(name="x")
    plan = RecordingPlan(detail="full")
    logs = []
    for stepwise in (False, True):
        events = run_session(condition, 3, run_seed=11, problems=50, stepwise=stepwise,
                             plan=plan).events.to_pandas()
        kept = events[events["kind"].isin(["mode", "problem_end"])]
        logs.append(kept[["kind", "detail", "problem", "cell", "steps"]].reset_index(drop=True))
    pd.testing.assert_frame_equal(*logs)
    assert (logs[0]["kind"] == "mode").sum() >= 1


def test_both_drivers_leave_identical_populations(woods2):
    learners = []
    for play in (play_problem, run_problem_fast):
        seeds = session_seeds(5, 0)
        world = Woods(woods2, rng=seeds.generator("world"))
        learner = XCS(XCSConfig(), seed=seeds.learner)
        for problem in range(300):
            play(world, learner, problem_mode(problem), world.draw_start())
        learners.append(learner)
    pd.testing.assert_frame_equal(learners[0].population(), learners[1].population())
    assert learners[0].stats() == learners[1].stats()


def test_learners_in_one_process_keep_their_own_streams(woods2):
    def run(interleave: bool) -> list[int]:
        a = XCS(XCSConfig(), seed=1)
        b = XCS(XCSConfig(), seed=2)
        world_a = Woods(woods2, rng=np.random.default_rng(1))
        world_b = Woods(woods2, rng=np.random.default_rng(2))
        steps = []
        for problem in range(200):
            steps.append(run_problem_fast(world_a, a, problem_mode(problem),
                                          world_a.draw_start()).steps)
            if interleave:
                run_problem_fast(world_b, b, problem_mode(problem), world_b.draw_start())
        return steps

    assert run(interleave=False) == run(interleave=True)


def test_xcs_learns_woods2_with_table1_parameters():
    """10 experiments x 5000 problems: the last 50 exploit problems average at most 1.85 steps
    (optimum 1.6875, random walk about 29)."""
    condition = Condition(name="no-teaching", learner=XCSConfig(N=800, chi=0.8, mu=0.04))
    last50 = []
    first50 = []
    for experiment in range(10):
        rows = run_session(condition, experiment, run_seed=1, problems=5000).problems
        exploit = rows[rows["phase"] == "exploit"]["steps"].to_numpy()
        last50.append(exploit[-50:].mean())
        first50.append(exploit[:50].mean())
    assert np.mean(last50) <= 1.85
    assert np.mean(first50) > 3.0  # it starts far from the optimum: the learning is real
