"""XCS procedures against values computed by hand (Butz & Wilson 2001)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from study.errors import ConfigError
from study.ics import XCS, ErrorUpdateOrder, Mode, Origin, XCSConfig
from tests.conftest import quiet_learner

STATE = 0b1010  # a 4-bit state for the small hand-built learners


def one_step_problem(learner: XCS, state: int, action: int, reward: float,
                     mode: Mode = Mode.EXPLOIT) -> float:
    learner.begin_problem(mode)
    learner.sense(state)
    learner.act(action)
    learner.reward(reward, True)
    return learner.end_problem()


def test_mam_update_averages_then_uses_beta():
    learner = quiet_learner(condition_bits=4, beta=0.2)
    learner.add_classifier("####", 0, prediction=10.0, error=0.0)
    targets = [100.0, 50.0, 80.0, 80.0, 80.0, 0.0]
    for r in targets:
        one_step_problem(learner, STATE, 0, r)
    row = learner.population().iloc[0]
    # exp 1..4 average (rate 1/exp), exp 5 onwards use beta = 0.2 (1/exp < 1/beta fails at 5).
    p = 10.0
    p = p + 1.0 * (100 - p)          # 100
    p = p + 0.5 * (50 - p)           # 75
    p = p + (1 / 3) * (80 - p)       # 76.666...
    p = p + 0.25 * (80 - p)          # 77.5
    p = p + 0.2 * (80 - p)           # 78.0
    p = p + 0.2 * (0 - p)            # 62.4
    assert row["prediction"] == pytest.approx(62.4)
    assert row["experience"] == 6


def test_error_uses_the_updated_prediction_by_default():
    learner = quiet_learner(condition_bits=4)
    learner.add_classifier("####", 0, prediction=10.0, error=0.0)
    one_step_problem(learner, STATE, 0, 100.0)
    one_step_problem(learner, STATE, 0, 50.0)
    row = learner.population().iloc[0]
    # p: 10 -> 100 -> 75. epsilon (p first): |100-100| = 0, then 0 + 0.5 * (|50-75| - 0) = 12.5
    assert row["prediction"] == pytest.approx(75.0)
    assert row["error"] == pytest.approx(12.5)


def test_error_first_order_uses_the_old_prediction():
    learner = quiet_learner(condition_bits=4, update_order=ErrorUpdateOrder.ERROR_FIRST)
    learner.add_classifier("####", 0, prediction=10.0, error=0.0)
    one_step_problem(learner, STATE, 0, 100.0)
    one_step_problem(learner, STATE, 0, 50.0)
    row = learner.population().iloc[0]
    # epsilon: |100-10| = 90; then 90 + 0.5 * (|50-100| - 90) = 70
    assert row["error"] == pytest.approx(70.0)
    assert row["prediction"] == pytest.approx(75.0)


def test_accuracy_and_relative_fitness():
    learner = quiet_learner(condition_bits=4, beta=0.2, epsilon_0=10.0, alpha=0.1, nu=5.0)
    learner.add_classifier("####", 0, prediction=500.0, error=0.0, fitness=0.5, experience=100)
    learner.add_classifier("1#1#", 0, prediction=500.0, error=20.0, fitness=0.5,
                           numerosity=2, experience=100)
    one_step_problem(learner, STATE, 0, 500.0)
    pop = learner.population()
    # Errors move toward |500 - 500| = 0 at rate beta: 0 -> 0 and 20 -> 16.
    kappa_b = 0.1 * (16.0 / 10.0) ** -5
    accuracy_sum = 1.0 * 1 + kappa_b * 2
    assert pop.loc[1, "error"] == pytest.approx(16.0)
    assert pop.loc[0, "fitness"] == pytest.approx(0.5 + 0.2 * (1.0 / accuracy_sum - 0.5))
    assert pop.loc[1, "fitness"] == pytest.approx(0.5 + 0.2 * (2 * kappa_b / accuracy_sum - 0.5))
    # action set size moves toward the set's numerosity 3 at rate beta: 1 -> 1.4
    assert pop["action_set_size"].tolist() == pytest.approx([1.4, 1.4])


def test_prediction_array_is_fitness_weighted_with_null_for_missing_actions():
    learner = quiet_learner(condition_bits=4, n_actions=4)
    learner.add_classifier("1###", 0, prediction=100.0, fitness=1.0)
    learner.add_classifier("##1#", 0, prediction=200.0, fitness=3.0, numerosity=5)
    learner.add_classifier("1#1#", 2, prediction=50.0, fitness=2.0)
    learner.add_classifier("0###", 1, prediction=999.0, fitness=9.0)  # does not match
    learner.begin_problem(Mode.EVALUATE)
    learner.sense(STATE)
    pa = learner.prediction_array
    # numerosity is already inside the macroclassifier's fitness: it must not weigh twice
    assert pa[0] == pytest.approx((100 * 1 + 200 * 3) / 4)
    assert pa[2] == pytest.approx(50.0)
    assert math.isnan(pa[1]) and math.isnan(pa[3])
    assert learner.decide() == 0


def test_deletion_vote():
    learner = quiet_learner(condition_bits=4, theta_del=20, delta=0.1)
    learner.add_classifier("####", 0, action_set_size=10, numerosity=2, fitness=0.2, experience=30)
    learner.add_classifier("1###", 1, action_set_size=5, fitness=1.0, experience=30)
    learner.add_classifier("11##", 2, action_set_size=20, fitness=0.01, experience=5)
    learner.add_classifier("111#", 3, action_set_size=4, fitness=0.001, experience=50)
    # meanF = 1.211 / 5 = 0.2422; only the last is experienced and below delta * meanF
    expected = [10 * 2, 5 * 1, 20 * 1, 4 * 1 * 0.2422 / 0.001]
    assert learner.deletion_votes() == pytest.approx(expected)


def test_deletion_trims_to_n_and_prefers_high_votes():
    learner = quiet_learner(condition_bits=4, N=3)
    learner.add_classifier("####", 0, action_set_size=1.0, numerosity=2, experience=0)
    learner.add_classifier("1###", 1, action_set_size=1000.0, numerosity=2, experience=0)
    learner.trim()
    assert learner.micro_size == 3
    # the vote of the second is 1000x larger: with this seed it loses the copy
    assert learner.population()["numerosity"].tolist() == [2, 1]


def test_covering_fills_the_match_set_with_theta_mna_actions():
    learner = quiet_learner(condition_bits=24, theta_mna=8, p_hash=0.33)
    learner.begin_problem(Mode.EXPLORE)
    state = 0b101_010_000_110_011_000_111_001
    learner.sense(state)
    pop = learner.population()
    assert learner.covered == 8 and learner.matched_before_covering == 0
    assert sorted(pop["action"]) == list(range(8))
    assert (pop[["prediction", "error", "fitness"]].to_numpy() == [10.0, 0.0, 10.0]).all()
    assert (pop["numerosity"] == 1).all() and (pop["experience"] == 0).all()
    bits = format(state, "024b")
    for condition in pop["condition"]:
        assert all(c in ("#", b) for c, b in zip(condition, bits))
    assert not np.isnan(learner.prediction_array).any()


def test_covering_with_a_full_population_deletes_and_rematches():
    learner = quiet_learner(condition_bits=4, theta_mna=4, n_actions=4, N=6)
    for action in range(4):
        learner.add_classifier("0000", action, experience=0)  # never matches STATE
    learner.add_classifier("1###", 0, numerosity=2)
    learner.begin_problem(Mode.EXPLORE)
    learner.sense(STATE)
    assert learner.micro_size <= 6
    members = learner.population().iloc[learner.match_set]
    assert sorted(set(members["action"])) == [0, 1, 2, 3]


def test_cover_fills_the_sensed_match_set_and_keeps_the_decision():
    # Sensing without covering, then cover(): the step the anytime robot takes as its own.
    learner = quiet_learner(condition_bits=4, theta_mna=4, n_actions=4)
    learner.add_classifier("1###", 2, prediction=50.0)
    learner.begin_problem(Mode.EXPLOIT)
    learner.sense(STATE, cover=False)
    assert learner.decide() == 2 and learner.matched_before_covering == 1
    assert np.isnan(learner.prediction_array[[0, 1, 3]]).all()
    assert learner.cover() == 3
    members = learner.population().iloc[learner.match_set]
    assert sorted(members["action"]) == [0, 1, 2, 3]
    for condition in members["condition"]:
        assert all(c in ("#", b) for c, b in zip(condition, format(STATE, "04b")))
    assert learner.decide() == 2 and learner.covered == 3
    assert learner.matched_before_covering == 1
    assert learner.prediction_array.tolist() == [10.0, 10.0, 50.0, 10.0]  # recomputed
    learner.act(2)
    learner.reward(0.0, False)
    assert learner.action_set.tolist() == [0]


def test_cover_on_a_full_match_set_draws_nothing():
    def learner_with_full_match_set():
        learner = quiet_learner(condition_bits=4, theta_mna=2, n_actions=2)
        learner.add_classifier("####", 0)
        learner.add_classifier("1###", 1)
        learner.begin_problem(Mode.EXPLORE)
        learner.sense(STATE, cover=False)
        return learner

    covered, untouched = learner_with_full_match_set(), learner_with_full_match_set()
    assert covered.cover() == 0 and covered.macro_size == 2
    assert np.array_equal(covered._learn_rng, untouched._learn_rng)  # the generator's state
    # the random stream is where it was: both learners go on alike
    for learner in (covered, untouched):
        learner.act(learner.decide())
        learner.reward(0.0, True)
        learner.end_problem()
        learner.begin_problem(Mode.EXPLORE)
        learner.sense(0b0101)  # matched by the first rule only: covers action 1
    assert covered.population().equals(untouched.population())


def test_cover_needs_a_step_sensed_without_covering():
    learner = quiet_learner(condition_bits=4, theta_mna=4, n_actions=4)
    learner.begin_problem(Mode.EXPLORE)
    with pytest.raises(RuntimeError, match="cover\\(\\) needs a step sensed with cover=False"):
        learner.cover()
    learner.sense(STATE)  # covered already
    with pytest.raises(RuntimeError, match="cover=False"):
        learner.cover()
    learner.sense(STATE, cover=False)
    learner.act(0)
    learner.reward(0.0, False)  # the population may have changed since the sensing
    with pytest.raises(RuntimeError, match="not yet taught or rewarded"):
        learner.cover()
    learner.begin_problem(Mode.EVALUATE)
    learner.sense(0b0001, cover=False)
    size = learner.macro_size
    assert learner.cover() == 0 and learner.macro_size == size  # evaluation never covers


def test_covering_needs_room_for_theta_mna_actions():
    with pytest.raises(ConfigError, match=r"theta_mna: expected at most N \(4\), found 8"):
        XCSConfig(N=4, theta_mna=8)


def test_action_set_subsumption_absorbs_more_specific_members():
    learner = quiet_learner(condition_bits=4, do_action_set_subsumption=True, theta_sub=20)
    learner.add_classifier("1###", 0, prediction=1000.0, error=0.0, experience=50)
    learner.add_classifier("101#", 0, prediction=1000.0, error=0.0, numerosity=3, experience=50)
    learner.add_classifier("1#1#", 0, prediction=1000.0, error=500.0, experience=2)
    learner.add_classifier("0###", 0, experience=50)  # does not match: untouched
    one_step_problem(learner, STATE, 0, 1000.0)
    pop = learner.population()
    assert sorted(pop["condition"]) == ["0###", "1###"]
    assert pop.set_index("condition").loc["1###", "numerosity"] == 1 + 3 + 1
    assert learner.micro_size == 6
    assert learner.stats().subsumed == 4


def test_no_subsumer_without_experience():
    learner = quiet_learner(condition_bits=4, do_action_set_subsumption=True, theta_sub=20)
    learner.add_classifier("1###", 0, prediction=1000.0, error=0.0, experience=5)
    learner.add_classifier("101#", 0, prediction=1000.0, error=0.0, experience=5)
    one_step_problem(learner, STATE, 0, 1000.0)
    assert learner.macro_size == 2


def _ga_niche_learner(do_ga_subsumption: bool) -> XCS:
    # One action, mutation always: both offspring of the all-# parent become the fully
    # specified state, which the experienced, accurate parent is strictly more general than.
    learner = quiet_learner(condition_bits=4, n_actions=1, mu=1.0, chi=0.0, theta_ga=0,
                            do_ga_subsumption=do_ga_subsumption, theta_sub=20)
    learner.add_classifier("####", 0, prediction=1000.0, error=0.0, experience=50,
                           time_stamp=-100, origin=Origin.TAUGHT)
    return learner


def test_ga_subsumption_gives_offspring_to_the_parent():
    learner = _ga_niche_learner(do_ga_subsumption=True)
    one_step_problem(learner, STATE, 0, 1000.0, mode=Mode.EXPLORE)
    pop = learner.population()
    assert pop["condition"].tolist() == ["####"]
    assert pop["numerosity"].tolist() == [3]
    assert learner.stats().ga_runs == 1


def test_ga_offspring_without_subsumption_are_inserted_and_descend_from_taught():
    learner = _ga_niche_learner(do_ga_subsumption=False)
    one_step_problem(learner, STATE, 0, 1000.0, mode=Mode.EXPLORE)
    pop = learner.population().set_index("condition")
    assert sorted(pop.index) == ["####", "1010"]
    child = pop.loc["1010"]
    assert child["numerosity"] == 2  # the second offspring is identical: numerosity, not a copy
    assert child["origin"] == "descended" and child["experience"] == 0
    assert child["fitness"] == pytest.approx(0.1 * pop.loc["####", "fitness"])


def test_exploit_problems_never_run_the_ga():
    learner = _ga_niche_learner(do_ga_subsumption=False)
    one_step_problem(learner, STATE, 0, 1000.0, mode=Mode.EXPLOIT)
    assert learner.stats().ga_runs == 0 and learner.macro_size == 1


def test_multistep_update_uses_the_current_prediction_array_and_system_error():
    learner = quiet_learner(condition_bits=4, n_actions=1, gamma=0.71)
    learner.add_classifier("####", 0, prediction=100.0, error=0.0)
    learner.begin_problem(Mode.EXPLOIT)
    learner.sense(0b0001)
    learner.act(0)
    learner.reward(0.0, False)  # nothing to update yet: there is no [A]-1
    assert learner.population().loc[0, "prediction"] == 100.0
    learner.sense(0b0010)  # PA(0) = 100 before any update of this step
    learner.act(0)
    learner.reward(1000.0, True)
    error = learner.end_problem()
    # [A]-1 toward 0 + 0.71 * 100 = 71 (rate 1), then [A] toward 1000 (rate 1/2): 535.5
    assert learner.population().loc[0, "prediction"] == pytest.approx(535.5)
    # system error: (|71 - 100| + |1000 - 100|) / 1000 / 2 steps
    assert error == pytest.approx((29 + 900) / 1000 / 2)


def test_evaluation_never_alters_the_population():
    learner = XCS(XCSConfig(), seed=3)
    learner.begin_problem(Mode.EXPLORE)
    for state in (1, 2, 3):
        learner.sense(state)
        learner.act(learner.decide())
        learner.reward(0.0, False)
    before = learner.population()
    time_before = learner.time
    learner.begin_problem(Mode.EVALUATE)
    for state in (1, 2, 12345, 999):  # 12345 and 999 match nothing: no covering either
        learner.sense(state)
        learner.act(learner.decide())
        learner.reward(1000.0, state == 999)
    learner.end_problem()
    assert learner.population().equals(before)
    assert learner.time == time_before


def test_explore_draws_random_represented_actions_and_exploit_the_best():
    learner = quiet_learner(condition_bits=4, n_actions=4)
    learner.add_classifier("####", 0, prediction=900.0)
    learner.add_classifier("####", 2, prediction=100.0)
    learner.begin_problem(Mode.EXPLORE)
    explored = set()
    for _ in range(200):
        learner.sense(STATE)
        explored.add(learner.decide())
    assert explored == {0, 2}  # never the null actions 1 and 3
    learner.begin_problem(Mode.EVALUATE)
    learner.sense(STATE)
    assert learner.decide() == 0


def test_config_rejects_out_of_range_values():
    with pytest.raises(ConfigError, match=r"mu: expected a probability in \[0, 1\], found 1.5"):
        XCSConfig(mu=1.5)
    with pytest.raises(ConfigError, match=r"beta: expected a number in \(0, 1\], found 0"):
        XCSConfig(beta=0)


def test_act_and_teach_reject_actions_out_of_range():
    learner = quiet_learner(condition_bits=4, n_actions=4)
    learner.begin_problem(Mode.EXPLORE)
    learner.sense(STATE)
    for bad in (4, -1, 8):
        with pytest.raises(ValueError, match=r"action must be an integer in 0..3"):
            learner.act(bad)
        with pytest.raises(ValueError, match=r"action must be an integer in 0..3"):
            learner.teach(bad)


def test_add_classifier_refuses_duplicates_and_more_than_n_macroclassifiers():
    learner = quiet_learner(condition_bits=4, N=2)
    learner.add_classifier("1###", 0)
    with pytest.raises(ValueError, match=r"classifier 1###:0 is already in the population"):
        learner.add_classifier("1###", 0)
    learner.add_classifier("1###", 1)
    with pytest.raises(ValueError, match=r"already holds N = 2 macroclassifiers"):
        learner.add_classifier("0###", 0)


def test_an_evaluation_problem_covers_nothing_where_no_rule_matches(woods2):
    # (the test below cannot see covering in evaluation: by its problem 50 every state of
    # Woods2 is covered already; an empty population is covered at every step if it may be)
    from study.session import play_problem, run_problem_fast
    from study.world import Woods

    for run in (play_problem, run_problem_fast):  # the step API and the compiled problem
        learner = XCS(XCSConfig(), seed=8)
        world = Woods(woods2, rng=np.random.default_rng(8))
        outcome = run(world, learner, Mode.EVALUATE, world.draw_start())
        assert (outcome.steps, outcome.food) == (world.max_steps, False), run.__name__
        assert (learner.macro_size, learner.micro_size) == (0, 0), run.__name__
        assert learner.stats().covered == 0


def test_evaluation_problems_do_not_change_later_learning(woods2):
    from study.session import problem_mode, run_problem_fast
    from study.world import Woods

    def learn(evaluate_midway: bool):
        learner = XCS(XCSConfig(), seed=8)
        world = Woods(woods2, rng=np.random.default_rng(8))
        probe = Woods(woods2, rng=np.random.default_rng(99))
        for problem in range(200):
            run_problem_fast(world, learner, problem_mode(problem), world.draw_start())
            if evaluate_midway and problem == 50:
                for _ in range(10):
                    run_problem_fast(probe, learner, Mode.EVALUATE, probe.draw_start())
        return learner.population()

    pd.testing.assert_frame_equal(learn(False), learn(True))
