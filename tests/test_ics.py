"""The ICS Rule Generation Component: each step of section 3.2 on hand-built cases."""

from __future__ import annotations

import pytest

from study.ics import XCS, ICSConfig, Mode, Origin, Rewrite, XCSConfig
from study.ics.config import Cluster

STATE = 0b1010


def ics_learner(ics: ICSConfig | None = None, seed: int = 0, **xcs) -> XCS:
    settings = dict(N=50, do_action_set_subsumption=False, do_ga_subsumption=False, theta_mna=1)
    settings.update(xcs)
    n_actions = settings.pop("n_actions", 4)
    return XCS(XCSConfig(**settings), ics=ics or ICSConfig(), seed=seed, n_actions=n_actions,
               condition_bits=4)


def taught_step(learner: XCS, state: int, action: int, reward: float = 0.0,
                terminal: bool = False, mode: Mode = Mode.TEACH) -> bool:
    learner.begin_problem(mode)
    learner.sense(state)
    added = learner.teach(action)
    learner.act(action)
    learner.reward(reward, terminal)
    learner.end_problem()
    return added


def by_rule(learner: XCS):
    pop = learner.population()
    return pop.set_index(pop["condition"] + ":" + pop["action"].astype(str))


def test_empty_match_set_adds_the_taught_rule_with_r_teach():
    learner = ics_learner(ICSConfig(r_teach=800.0))
    assert taught_step(learner, STATE, 2) is True
    pop = by_rule(learner)
    assert list(pop.index) == ["1010:2"]  # exactly the sensed state, the taught action
    rule = pop.loc["1010:2"]
    assert rule["origin"] == "taught"
    assert rule["prediction"] == pytest.approx(800.0) and rule["experience"] == 1


def test_a_taught_action_equal_to_the_choice_rewrites_nothing():
    learner = ics_learner()
    learner.add_classifier("1###", 2, prediction=500.0)
    learner.add_classifier("##1#", 1, prediction=10.0)
    learner.begin_problem(Mode.TEACH)
    learner.sense(STATE)
    assert learner.decide() == 2
    learner.teach(2)
    learner.act(2)
    learner.reward(0.0, False)
    assert learner.rewritten == 0
    pop = by_rule(learner)
    assert {"1###:2", "##1#:1", "1010:2"} == set(pop.index)
    assert pop.loc["1###:2", "origin"] == "none"
    # the existing advocate is in [A] and is reinforced toward r_teach = 1000 (rate 1)
    assert pop.loc["1###:2", "prediction"] == pytest.approx(1000.0)
    assert pop.loc["##1#:1", "prediction"] == pytest.approx(10.0)


def test_a_different_taught_action_rewrites_the_advocates_of_the_choice():
    learner = ics_learner()
    learner.add_classifier("1###", 0, prediction=600.0)
    learner.add_classifier("1#1#", 0, prediction=600.0)
    learner.add_classifier("##1#", 1, prediction=100.0)
    learner.add_classifier("0###", 0, prediction=900.0)  # does not match: untouched
    learner.begin_problem(Mode.TEACH)
    learner.sense(STATE)
    assert learner.decide() == 0
    learner.teach(3)
    assert learner.rewritten == 2
    learner.act(3)
    learner.reward(0.0, False)
    pop = by_rule(learner)
    assert {"1###:3", "1#1#:3", "##1#:1", "0###:0", "1010:3"} == set(pop.index)
    assert pop.loc["1###:3", "origin"] == pop.loc["1#1#:3", "origin"] == "taught"
    assert pop.loc["0###:0", "origin"] == "none"


def test_rewritten_classifiers_can_keep_their_origin():
    learner = ics_learner(ICSConfig(rewritten_are_taught=False))
    learner.add_classifier("1###", 0, prediction=600.0)
    taught_step(learner, STATE, 3)
    assert by_rule(learner).loc["1###:3", "origin"] == "none"


def test_a_rewrite_onto_an_existing_rule_merges_into_it():
    learner = ics_learner()
    learner.add_classifier("1###", 0, prediction=600.0, numerosity=2)
    learner.add_classifier("1###", 3, prediction=50.0, experience=7)
    taught_step(learner, STATE, 3)
    pop = by_rule(learner)
    assert "1###:0" not in pop.index
    assert pop.loc["1###:3", "numerosity"] == 3
    assert pop.loc["1###:3", "experience"] == 8  # the existing rule, reinforced once
    assert learner.micro_size == 4  # 3 + the new taught rule 1010:3


def previous_step_then_taught(learner: XCS, previous_reward: float = 0.0) -> None:
    """An explore step in state 1010 (action 0, [A] = every rule of action 0 that matches
    it), then state 1100, sensed without covering, where the learner's choice 0 is taught 1."""
    learner.begin_problem(Mode.EXPLORE)
    learner.sense(0b1010)
    learner.act(0)
    learner.reward(previous_reward, False)
    learner.sense(0b1100, cover=False)
    assert learner.decide() == 0
    learner.teach(1)
    learner.act(1)
    learner.reward(0.0, False)


def test_a_rewritten_rule_leaves_the_previous_action_set():
    """1###:0 was in the previous step's [A] (action 0) and is rewritten to action 1: it is
    updated as the taught step's [A] alone, not also toward the previous step's payoff."""
    learner = ics_learner(n_actions=2)
    learner.add_classifier("1###", 0, prediction=500.0)
    learner.add_classifier("1010", 0, prediction=500.0)
    previous_step_then_taught(learner)
    pop = by_rule(learner)
    # 1010:0, of [A]-1 only: toward 0 + 0.71 x 500 = 355 (its first update, at rate 1)
    assert pop.loc["1010:0", "prediction"] == pytest.approx(355.0)
    assert pop.loc["1010:0", "experience"] == 1
    # 1###:1: one update, toward r_teach (it was 677.5 after two, 355 then 1000)
    assert pop.loc["1###:1", "prediction"] == pytest.approx(1000.0)
    assert pop.loc["1###:1", "experience"] == 1


def test_a_rewritten_rule_subsumes_nothing_of_the_previous_action():
    """Action-set subsumption in [A]-1 takes its most general accurate rule as subsumer,
    assuming one action: the rewritten 1###:1 must not absorb 1010:0 (it did, leaving the
    state 1010 with no rule for action 0)."""
    learner = ics_learner(n_actions=2, theta_sub=20, do_action_set_subsumption=True)
    learner.add_classifier("1###", 0, prediction=500.0, error=0.0, experience=30)
    learner.add_classifier("1010", 0, prediction=500.0, error=0.0, experience=5, numerosity=3)
    previous_step_then_taught(learner, previous_reward=145.0)
    pop = by_rule(learner)
    assert {"1###:1", "1010:0", "1100:1"} == set(pop.index)
    assert pop.loc["1010:0", "numerosity"] == 3 and pop.loc["1###:1", "numerosity"] == 1
    assert learner.stats().subsumed == 0


def test_no_rewrite_option_leaves_the_choice_alone():
    learner = ics_learner(ICSConfig(rewrite=Rewrite.NONE))
    learner.add_classifier("1###", 0, prediction=600.0)
    taught_step(learner, STATE, 3)
    assert {"1###:0", "1010:3"} == set(by_rule(learner).index)


def test_repeated_teaching_of_a_state_reinforces_the_same_rule():
    learner = ics_learner(ICSConfig(r_teach=1000.0), beta=0.2)
    assert taught_step(learner, STATE, 2) is True
    assert taught_step(learner, STATE, 2) is False
    assert taught_step(learner, STATE, 2) is False
    pop = by_rule(learner)
    assert list(pop.index) == ["1010:2"]
    assert pop.loc["1010:2", "numerosity"] == 1
    assert pop.loc["1010:2", "experience"] == 3
    assert learner.stats().taught_steps == 3


def test_action_set_cluster_reinforces_any_advocate_instead_of_adding():
    learner = ics_learner(ICSConfig(cluster=Cluster.ACTION_SET))
    learner.add_classifier("1###", 2, prediction=100.0)
    assert taught_step(learner, STATE, 2) is False
    assert list(by_rule(learner).index) == ["1###:2"]


def test_the_taught_step_gets_r_teach_not_the_environment_reward():
    learner = ics_learner(ICSConfig(r_teach=300.0))
    learner.add_classifier("1###", 1, prediction=0.0, experience=100)
    taught_step(learner, STATE, 1, reward=1000.0, terminal=True)
    pop = by_rule(learner)
    # experience > 1/beta: rate beta = 0.2 toward 300, not toward the food's 1000
    assert pop.loc["1###:1", "prediction"] == pytest.approx(60.0)
    assert pop.loc["1010:1", "prediction"] == pytest.approx(300.0)


def test_the_untaught_step_before_a_taught_one_gets_its_usual_payoff():
    learner = ics_learner(gamma=0.5, n_actions=2)
    learner.add_classifier("####", 0, prediction=200.0)
    learner.add_classifier("0001", 0, prediction=600.0)  # matches the first state only
    learner.begin_problem(Mode.EXPLOIT)
    learner.sense(0b0001)
    learner.act(0)
    learner.reward(0.0, False)
    learner.sense(STATE)  # PA(0) = 200: the max of the current array
    learner.teach(1)
    learner.act(1)
    learner.reward(0.0, False)
    pop = by_rule(learner)
    # [A]-1 is updated toward 0 + 0.5 * 200 = 100 (a first update, at rate 1) ...
    assert pop.loc["0001:0", "prediction"] == pytest.approx(100.0)
    # ... but for the rewritten ####:1, which left it: updated once, in the taught [A], toward
    # r_teach = 1000 (see test_a_rewritten_rule_leaves_the_previous_action_set)
    assert pop.loc["####:1", "prediction"] == pytest.approx(1000.0)


def test_teaching_in_an_evaluation_problem_is_refused():
    learner = ics_learner()
    learner.begin_problem(Mode.EVALUATE)
    learner.sense(STATE)
    with pytest.raises(ValueError, match="evaluation never alters the population"):
        learner.teach(1)


def _ga_with_two_parents(chi: float, seed: int = 0) -> XCS:
    # One action and mutation 1: each child's condition tells which parent it copies
    # ("1###" -> "#010", "##1#" -> "10#0" for state 1010).
    learner = ics_learner(seed=seed, n_actions=1, mu=1.0, chi=chi, theta_ga=0)
    learner.add_classifier("1###", 0, prediction=500.0, time_stamp=-100, origin=Origin.TAUGHT)
    learner.add_classifier("##1#", 0, prediction=500.0, time_stamp=-100)
    learner.begin_problem(Mode.EXPLORE)
    learner.sense(STATE)
    learner.act(0)
    learner.reward(500.0, True)
    return learner


def test_a_mutated_copy_descends_from_its_own_parent_only():
    kinds = set()
    for seed in range(20):
        learner = _ga_with_two_parents(chi=0.0, seed=seed)
        pop = by_rule(learner)
        children = pop[~pop.index.isin(["1###:0", "##1#:0"])]
        assert len(children) >= 1
        for rule, child in children.iterrows():
            expected = "descended" if rule == "#010:0" else "none"
            assert child["origin"] == expected, rule
            kinds.add(rule)
    assert kinds == {"#010:0", "10#0:0"}  # both parents had children across the seeds


def test_crossed_offspring_of_a_taught_parent_descend_from_it():
    # A child that mixes bits of both parents (neither pure copy "#010" nor "10#0") had the
    # taught parent as one of its two parents; the roulette may also pick one parent twice.
    mixed = 0
    for seed in range(20):
        learner = _ga_with_two_parents(chi=1.0, seed=seed)
        pop = by_rule(learner)
        children = pop[~pop.index.isin(["1###:0", "##1#:0", "#010:0", "10#0:0"])]
        assert (children["origin"] == "descended").all()
        mixed += len(children)
    assert mixed > 0
