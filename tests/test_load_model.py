"""The load model: hand-checked scenarios per timing, interventions, budgets, determinism,
and the same processes on the real-time clock."""

from __future__ import annotations

import collections
import dataclasses
import math
import sys
import time

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest
import simpy
import simpy.rt

from study.ics import XCS, XCSConfig
from study.load_model import (
    BatchEnvironment,
    ClockConfig,
    LoadConfig,
    LoadMetrics,
    TeacherState,
    load_metrics,
)
from study.protocol import Condition, WorldConfig
from study.session import RecordingPlan, build_session, run_session
from study.teachers import DwellModel, HumanFactors, ReactionModel
from study.teaching import CueKind, TeacherConfig, TeacherKind, TeachingConfig, Timing, Trigger
from study.world import Woods, grid_tables, load_map, sensor_string

#: One blank cell with food to its east: every problem starts there and the shortest path is E.
ONE_CELL = "# wrap: no\nOOO\nO.F\nOOO\n"
#: A corridor c1 c2 c3 and food at the east end.
CORRIDOR = "# wrap: no\nOOOOOO\nO...FO\nOOOOOO\n"

STEADY = HumanFactors(reaction=ReactionModel.FIXED, rt_median_s=0.5, lapse_rate=0.0,
                      vigilance_drop=0.0, move_error_rate=0.0)
CLOCK = ClockConfig(step_s=1.0, reset_s=2.0, available_s=100.0)


@pytest.fixture
def one_cell(tmp_path):
    path = tmp_path / "one.txt"
    path.write_text(ONE_CELL)
    return str(path)


def condition(map_path: str, human: HumanFactors = STEADY, **teaching) -> Condition:
    return Condition(name="c", world=WorldConfig(map=map_path), clock=CLOCK,
                     teaching=TeachingConfig(**teaching, teacher=TeacherConfig(
                         kind=TeacherKind.HUMAN, human=human)))


def metrics(result) -> LoadMetrics:
    return LoadMetrics(**{k: v for k, v in result.load.items()
                          if k in LoadMetrics.__slots__})


def states(result) -> list[tuple[float, str]]:
    events = result.events.to_pandas()
    rows = events[events["kind"] == "teacher_state"]
    return list(zip(rows["sim_time"].round(6), rows["state"]))


def test_pre_teaching_by_hand(one_cell):
    # Each trial: reset 2 s (waiting), react 0.5 s (responding), one taught move 1 s
    # (teaching) onto the food. Three trials end at 3 x 3.5 = 10.5 s; then the teacher leaves.
    result = run_session(condition(one_cell, timing=Timing.PRE, trials=3), 0, run_seed=1,
                         problems=40)
    m = metrics(result)
    assert m.window_s == 100.0
    assert (m.teach_count, m.teaching_trials, m.input_events) == (3, 3, 3)
    assert m.teaching_s == pytest.approx(3.0)
    assert m.waiting_s == pytest.approx(6.0)
    assert m.responding_s == pytest.approx(1.5)
    assert m.vigilance_s == pytest.approx(1.5)  # ready while the trials last: responding only
    assert m.physical == pytest.approx(3.0 / 100)
    assert m.mental == pytest.approx((1.5 + 6.0) / 100)
    assert m.load_index == pytest.approx(0.5 * 0.03 + 0.5 * 0.075)
    assert states(result)[:5] == [(0.0, "watching"), (0.0, "waiting"), (2.0, "responding"),
                                  (2.5, "teaching"), (3.5, "waiting")]
    assert states(result)[-1] == (10.5, "away")


def test_the_load_index_weighs_the_shares_by_the_conditions_load_weights(one_cell):
    # The pre-teaching by hand above (physical 3 / 100, mental 7.5 / 100), weighted 0.8 / 0.2:
    # 0.039, where equal weights give 0.0525. Both the load table and the running load the
    # full recording logs when the teacher leaves (at 10.5 s) use the condition's weights.
    cond = dataclasses.replace(condition(one_cell, timing=Timing.PRE, trials=3),
                               load=LoadConfig(w_physical=0.8, w_mental=0.2))
    result = run_session(cond, 0, run_seed=1, problems=40, plan=RecordingPlan(detail="full"))
    m = metrics(result)
    assert (m.physical, m.mental) == (pytest.approx(0.03), pytest.approx(0.075))
    assert m.load_index == pytest.approx(0.8 * 0.03 + 0.2 * 0.075)
    events = result.events.to_pandas()
    running = events[(events["kind"] == "metric") & (events["detail"] == "load_index")]
    assert running["sim_time"].iloc[-1] == pytest.approx(10.5)
    assert running["value"].iloc[-1] == pytest.approx(0.039)


def test_passive_teaching_by_hand(one_cell):
    # Every step asks; the teacher answers after 0.5 s and teaches for 1 s. Problems start at
    # 2, 5.5 and 9 s (each: reset 2 s, answer 0.5 s, taught move 1 s). The third answer uses
    # the budget: the teacher leaves when that move ends, at 10.5 s.
    result = run_session(condition(one_cell, timing=Timing.PASSIVE, budget=3,
                                   trigger=Trigger.ALWAYS, patience_s=5.0), 0, run_seed=1,
                         problems=40)
    m = metrics(result)
    assert (m.requests, m.answered, m.missed, m.teach_count) == (3, 3, 0, 3)
    assert m.latency_mean_s == pytest.approx(0.5) and m.latency_p95_s == pytest.approx(0.5)
    assert m.teaching_s == pytest.approx(3.0)
    # waiting during the three resets (6 s: blocked on the system); vigilant while responding
    # (3 x 0.5 s), all while ready
    assert m.vigilance_s == pytest.approx(1.5)
    assert m.waiting_s == pytest.approx(6.0)
    assert m.mental == pytest.approx((1.5 + 6.0) / 100)
    events = result.events.to_pandas()
    requests = events[events["kind"] == "request"]["sim_time"].tolist()
    assert requests == pytest.approx([2.0, 5.5, 9.0])
    assert events[events["kind"] == "teacher_gone"]["sim_time"].tolist() == [10.5]
    assert events[events["kind"] == "teacher_gone"]["detail"].tolist() == ["budget"]


def test_a_passive_trigger_that_always_fires_asks_every_step():
    teaching = dict(timing=Timing.PASSIVE, budget=10_000, trigger=Trigger.ALWAYS)
    cond = dataclasses.replace(condition("woods2", **teaching),
                               clock=ClockConfig(available_s=300.0))
    result = run_session(cond, 2, run_seed=4, problems=200)
    rows = result.problems
    asked = rows[rows["end_s"] <= 300.0]
    assert len(asked) > 10
    assert (asked["requests"] == asked["steps"]).all()
    assert (asked["answered"] == asked["steps"]).all()  # a steady teacher answers every one


def _one_cell_learner(grid, rules: tuple[tuple[int, float], ...]) -> XCS:
    """A learner whose rules for ONE_CELL's blank cell are ``rules``, (action, fitness) each:
    E (2) predicts 1000 and W (6) 10, so the learner chooses E whenever it has an E rule, with
    E's share of the fitness as its confidence (p_explr = 0: explore problems choose so too)."""
    learner = XCS(XCSConfig(p_explr=0.0), seed=0)
    sensed = sensor_string(int(grid_tables(grid).sensors[grid.cell(1, 1)]))
    for action, fitness in rules:
        learner.add_classifier(sensed, action, prediction={2: 1000.0, 6: 10.0}[action],
                               fitness=fitness)
    return learner


NOTHING = ()  #: nothing matches
ONE_RULE = ((2, 100.0),)  #: one rule matches: confidence 1
UNSURE = ((2, 30.0), (6, 70.0))  #: confidence 0.3, below the default 0.5
EVEN = ((2, 50.0), (6, 50.0))  #: confidence 0.5: not below 0.5


@pytest.mark.parametrize("rules, trigger, fired", [
    (NOTHING, Trigger.EMPTY_MATCH_SET, "empty_match_set"),
    (ONE_RULE, Trigger.EMPTY_MATCH_SET, None),
    (UNSURE, Trigger.EMPTY_MATCH_SET, None),
    (EVEN, Trigger.EMPTY_MATCH_SET, None),
    (NOTHING, Trigger.LOW_CONFIDENCE, "low_confidence"),  # (an empty [M]: confidence 0)
    (UNSURE, Trigger.LOW_CONFIDENCE, "low_confidence"),
    (EVEN, Trigger.LOW_CONFIDENCE, None),
    (NOTHING, Trigger.EITHER, "empty_match_set"),  # both fire; the empty match set is named
    (UNSURE, Trigger.EITHER, "low_confidence"),
    (EVEN, Trigger.EITHER, None),
    (ONE_RULE, Trigger.EITHER, None),
])
def test_a_passive_trigger_asks_for_the_state_it_is_about(one_cell, rules, trigger, fired):
    grid = load_map(one_cell)
    cond = condition(one_cell, timing=Timing.PASSIVE, budget=1, trigger=trigger)
    built = build_session(cond, 0, run_seed=1, problems=3,
                          learner=_one_cell_learner(grid, rules))
    built.scheduler.run()
    result = built.result()
    events = result.events.to_pandas()
    # the first problem's one step, sensed at 2 s (after the reset), on the rules set above
    # (later problems' rules are the learner's own)
    asked = events[(events["kind"] == "request") & (events["problem"] == 0)]
    first = result.problems.iloc[0]
    if fired is None:
        assert asked.empty
        assert (first["requests"], first["taught"], first["steps"], first["food"]) == (
            0, 0, 1, True)  # the robot's own move E
    else:
        assert list(zip(asked["sim_time"], asked["trigger"])) == [(2.0, fired)]
        assert (first["requests"], first["answered"], first["taught"]) == (1, 1, 1)


def test_a_teacher_slower_than_the_robots_patience_misses_every_request(one_cell):
    slow = dataclasses.replace(STEADY, rt_median_s=2.0)
    result = run_session(condition(one_cell, slow, timing=Timing.PASSIVE, budget=5,
                                   trigger=Trigger.ALWAYS, patience_s=1.0), 0, run_seed=1,
                         problems=30)
    m = metrics(result)
    assert m.requests > 0 and m.answered == 0 and m.missed == m.requests
    events = result.events.to_pandas()
    while_present = events[(events["kind"] == "miss") & (events["sim_time"] < 100.0)]
    assert set(while_present["detail"]) == {"slow"}
    late = events[(events["kind"] == "input") & (events["detail"] == "late")]
    assert len(late) == len(while_present)  # every answer came, after the robot gave up


def test_a_visual_request_is_missed_by_a_teacher_looking_away(one_cell):
    away = dataclasses.replace(STEADY, watch_mean_s=1.0, away_mean_s=1000.0,
                               dwell=DwellModel.FIXED)
    result = run_session(condition(one_cell, away, timing=Timing.PASSIVE, budget=5,
                                   trigger=Trigger.ALWAYS, patience_s=3.0), 0, run_seed=1,
                         problems=10)
    events = result.events.to_pandas()
    # waiting through the reset from 0 s, away from 1 s: the first request (at 2 s) goes unseen
    states = events[events["kind"] == "teacher_state"]
    assert list(zip(states["sim_time"], states["state"]))[:3] == [
        (0.0, "watching"), (0.0, "waiting"), (1.0, "away")]
    misses = events[events["kind"] == "miss"]
    assert len(misses) > 0
    assert set(misses.loc[misses["sim_time"] < 100.0, "detail"]) == {"unnoticed"}
    assert set(misses.loc[misses["sim_time"] > 100.0, "detail"]) <= {"gone"}
    assert metrics(result).answered == 0


def _corridor_learner(world: Woods, *, east_from_c1: bool = False) -> XCS:
    # The learner's best action at c2 is W (wrong: away from the food); p_explr = 0 makes even
    # explore problems take the best action. ``east_from_c1``: at c1 its best action is E.
    learner = XCS(XCSConfig(p_explr=0.0), seed=0)
    rules = [((1, 2), 6)] + ([((1, 1), 2)] if east_from_c1 else [])
    for (row, col), action in rules:
        cell = world.grid.cell(row, col)
        learner.add_classifier(sensor_string(int(world.tables.sensors[cell])), action,
                               prediction=1000.0, fitness=100.0)
    return learner


def _corridor_session(tmp_path, human: HumanFactors = STEADY, *, east_from_c1: bool = False):
    """A corridor session that starts at c2, whose learner moves W there (wrong); returns the
    session's result and the cells c1, c2."""
    path = tmp_path / "corridor.txt"
    path.write_text(CORRIDOR)
    grid = load_map(path)
    c1, c2 = grid.cell(1, 1), grid.cell(1, 2)
    seed = next(s for s in range(1000)
                if Woods(grid, rng=np.random.default_rng(s)).draw_start() == c2)
    world = Woods(grid, rng=np.random.default_rng(seed))
    cond = condition(str(path), human, timing=Timing.ANYTIME, budget=1)
    built = build_session(cond, 0, run_seed=1, problems=4, world=world,
                          learner=_corridor_learner(world, east_from_c1=east_from_c1))
    built.scheduler.run()
    return built.result(), c1, c2


def test_an_intervention_acts_on_the_state_it_finds(tmp_path):
    result, c1, c2 = _corridor_session(tmp_path)
    events = result.events.to_pandas()
    # start at c2 (t = 2), the wrong move W lands on c1 at t = 3 and is seen; 0.5 s later the
    # teacher steps in - the robot is on c1 by then, and the intervention teaches c1's move E
    intervention = events[events["kind"] == "intervention"].iloc[0]
    assert intervention["sim_time"] == pytest.approx(3.5)
    assert intervention["latency_s"] == pytest.approx(0.5)
    assert intervention["cell"] == c1 != c2
    assert intervention["action"] == 2  # E: the shortest path from c1
    taught = events[events["kind"] == "taught"].iloc[0]
    assert taught["cell"] == c1
    m = metrics(result)
    assert (m.interventions, m.teach_count, m.latency_mean_s) == (1, 1, pytest.approx(0.5))
    assert events[events["kind"] == "teacher_gone"]["detail"].tolist() == ["budget"]
    # waiting through the reset (0-2 s), watching the wrong move (2-3 s), responding
    # (3-3.5 s), teaching (3.5-4.5 s), then gone: vigilance = watching + responding
    assert m.waiting_s == pytest.approx(2.0)
    assert m.watching_s == pytest.approx(1.0)
    assert m.responding_s == pytest.approx(0.5)
    assert m.teaching_s == pytest.approx(1.0)
    assert m.vigilance_s == pytest.approx(1.5)


def test_an_intervention_slower_than_a_step_acts_where_the_robot_has_moved_on(tmp_path):
    slow = dataclasses.replace(STEADY, rt_median_s=1.7)
    result, c1, c2 = _corridor_session(tmp_path, slow, east_from_c1=True)
    events = result.events.to_pandas()
    # The wrong move W lands on c1 at t = 3 and is seen; while the teacher reacts (1.7 s) the
    # robot makes its own next move, E back to c2 (t = 3-4), and is deciding its next step
    # there when the teacher steps in at 4.7 s: the intervention teaches c2's move, E, not the
    # move of c1 where the wrong move was seen.
    intervention = events[events["kind"] == "intervention"].iloc[0]
    assert intervention["sim_time"] == pytest.approx(4.7)
    assert intervention["latency_s"] == pytest.approx(1.7)
    assert intervention["cell"] == c2 != c1
    assert intervention["action"] == 2
    assert events[events["kind"] == "taught"]["cell"].tolist() == [c2]
    # responding from the wrong move to the intervention, through the robot's own move
    assert (3.0, "responding") in states(result) and (4.7, "teaching") in states(result)
    m = metrics(result)
    assert (m.interventions, m.responding_s, m.teaching_s) == (1, pytest.approx(1.7),
                                                                pytest.approx(1.0))


@pytest.mark.parametrize("timing", [Timing.PASSIVE, Timing.ANYTIME])
@pytest.mark.parametrize("budget", [1, 5, 20])
def test_budgets_are_never_exceeded(timing, budget):
    human = HumanFactors(watch_mean_s=30.0, away_mean_s=10.0)
    trigger = Trigger.LOW_CONFIDENCE if timing is Timing.PASSIVE else Trigger.EMPTY_MATCH_SET
    for experiment in range(3):
        result = run_session(condition("woods2", human, timing=timing, budget=budget,
                                       trigger=trigger), experiment, run_seed=9, problems=150)
        m = metrics(result)
        used = m.answered if timing is Timing.PASSIVE else m.interventions
        assert used <= budget and m.teach_count == used
        assert result.problems["taught"].sum() == used
        if budget <= 5:  # small budgets are used up, and then the teacher leaves
            events = result.events.to_pandas()
            assert used == budget
            assert events.loc[events["kind"] == "teacher_gone", "detail"].tolist() == ["budget"]


def test_pre_teaching_runs_exactly_its_trials():
    result = run_session(condition("woods2", timing=Timing.PRE, trials=7), 0, run_seed=3,
                         problems=20)
    assert metrics(result).teaching_trials == 7
    assert (result.problems["phase"] == "teach").sum() == 7


def test_the_same_seed_gives_the_same_timeline():
    human = HumanFactors(watch_mean_s=20.0, away_mean_s=10.0)
    cond = condition("woods2", human, timing=Timing.ANYTIME, budget=30)
    first = run_session(cond, 1, run_seed=5, problems=120)
    again = run_session(cond, 1, run_seed=5, problems=120)
    other = run_session(cond, 1, run_seed=6, problems=120)
    pd.testing.assert_frame_equal(first.events.to_pandas(), again.events.to_pandas())
    pd.testing.assert_frame_equal(first.problems, again.problems)
    assert states(first) != states(other)


class _Counting:
    """A clock that counts the events it processes."""

    processed = 0

    def step(self) -> None:
        self.processed += 1
        super().step()


class _CountingPlain(_Counting, simpy.Environment):
    pass


class _CountingBatch(_Counting, BatchEnvironment):
    """The batch clock, also counting the jumps made and the events taken, by the name of the
    scheduler's function that asked for them."""

    def __init__(self) -> None:
        super().__init__()
        self.jumps: collections.Counter[str] = collections.Counter()
        self.takes: collections.Counter[str] = collections.Counter()

    def jump(self, delay: float) -> bool:
        jumped = super().jump(delay)
        if jumped:
            self.jumps[sys._getframe(1).f_code.co_name] += 1
        return jumped

    def take(self, event: simpy.Event, delay: float) -> bool:
        taken = super().take(event, delay)
        if taken:
            self.takes[sys._getframe(1).f_code.co_name] += 1
        return taken


#: a distractible person, so that attention changes, lapses, misses and late reactions happen
#: among the robot's steps
DISTRACTIBLE = HumanFactors(watch_mean_s=25.0, away_mean_s=15.0, lapse_rate=0.2,
                            vigilance_drop=0.3)


@pytest.mark.parametrize(("human", "teaching", "gone", "jumps_in"), [
    (DISTRACTIBLE, {"timing": Timing.NONE}, None, {"_wait"}),
    (DISTRACTIBLE, {"timing": Timing.PRE, "trials": 6}, "trials", {"_wait"}),
    (DISTRACTIBLE, {"timing": Timing.PRE, "trials": 300}, "time", {"_wait"}),
    (DISTRACTIBLE, {"timing": Timing.PASSIVE, "budget": 40, "trigger": Trigger.EITHER,
                    "patience_s": 2.0}, "budget", {"_wait"}),
    (DISTRACTIBLE, {"timing": Timing.PASSIVE, "budget": 1000, "trigger": Trigger.LOW_CONFIDENCE,
                    "patience_s": 2.0, "cue": CueKind.AUDIBLE}, "time", {"_wait"}),
    (DISTRACTIBLE, {"timing": Timing.ANYTIME, "budget": 60}, "budget",
     {"_wait", "_anytime_step"}),
    (DISTRACTIBLE, {"timing": Timing.ANYTIME, "budget": 1000}, "time",
     {"_wait", "_anytime_step"}),
    # every reaction lands at the very end of the robot's next step, its timeout's time
    (dataclasses.replace(STEADY, rt_median_s=1.0, move_error_rate=0.1),
     {"timing": Timing.ANYTIME, "budget": 1000}, "time", {"_wait", "_anytime_step"}),
    # every reaction outlasts a step, so the teacher may leave on time while one runs
    (dataclasses.replace(STEADY, rt_median_s=1.5, move_error_rate=0.1),
     {"timing": Timing.ANYTIME, "budget": 1000}, "time", {"_wait", "_anytime_step"}),
], ids=["none", "pre", "pre-out-of-time", "passive", "passive-audible-out-of-time", "anytime",
        "anytime-out-of-time", "anytime-reactions-at-the-step-end",
        "anytime-reactions-over-a-step"])
def test_waits_passed_at_once_on_the_batch_clock_change_nothing(human, teaching, gone,
                                                                 jumps_in):
    """The batch clock lets a wait with nothing due meanwhile pass without an event, and the
    robot take the teacher's reaction that would interrupt its step: every event, time and
    load is that of the same session on a plain SimPy clock."""
    cond = dataclasses.replace(condition("woods2", human, **teaching),
                               clock=ClockConfig(step_s=1.0, reset_s=2.0, available_s=400.0))
    plain, batch = _CountingPlain(), _CountingBatch()
    results = [build_session(cond, 2, run_seed=4, problems=150, env=env,
                             plan=RecordingPlan(detail="full")).run() for env in (plain, batch)]
    on_plain, on_batch = results
    pd.testing.assert_frame_equal(on_plain.events.to_pandas(), on_batch.events.to_pandas())
    pd.testing.assert_frame_equal(on_plain.problems, on_batch.problems)
    assert on_plain.load == on_batch.load
    events = on_batch.events.to_pandas()
    assert events.loc[events["kind"] == "teacher_gone", "detail"].tolist() == (
        [gone] if gone else [])
    assert on_batch.load["session_end_s"] > 400.0  # the learner went on after the teacher
    # the waits did pass at once, where the timing waits: fewer events for the same session
    assert set(batch.jumps) == jumps_in and batch.processed < plain.processed
    # and the reactions that step in were taken by the robot's step, in anytime teaching
    interventions = on_batch.problems["interventions"].sum()
    if teaching["timing"] is Timing.ANYTIME:
        assert interventions > 10 and 0 < batch.takes["_anytime_step"] <= interventions
    assert set(batch.takes) <= {"_anytime_step"}


def _resumes_at(env: simpy.Environment, event: simpy.Event) -> list[float]:
    """The times at which a process started now, which takes up ``event`` at t = 1, resumes."""
    resumed: list[float] = []

    def waiter():
        yield env.timeout(1.0)
        yield event
        resumed.append(env.now)

    env.process(waiter())
    return resumed


def test_a_refused_jump_leaves_the_queue_as_it_was():
    times = []
    for env in (simpy.Environment(), BatchEnvironment()):
        held = env.timeout(2.0)  # nobody waits for it now; a process takes it up at t = 1
        live = env.timeout(5.0)
        live.callbacks.append(lambda event: None)
        if isinstance(env, BatchEnvironment):
            assert not env.jump(10.0)  # (a live timeout is due by its end)
            assert not held.processed and env.peek() == 2.0
        times.append(_resumes_at(env, held))
        env.run()
    assert times == [[2.0], [2.0]]


def test_a_jump_passes_timeouts_nobody_waits_for_but_no_other_event():
    env = BatchEnvironment()
    dead = env.timeout(2.0)
    assert env.jump(3.0) and env.now == 3.0 and dead.processed and env.peek() == math.inf
    # a failed event stops a plain clock with its error when it comes: a jump must not pass it
    failed = env.event()
    failed.fail(RuntimeError("the robot broke down"))
    assert not env.jump(1.0) and env.now == 3.0
    with pytest.raises(RuntimeError, match="broke down"):
        env.run()
    with pytest.raises(ValueError, match="negative delay"):
        env.jump(-1.0)


def test_an_event_is_taken_only_when_it_comes_next_within_the_delay():
    env = BatchEnvironment()
    dead = env.timeout(1.0)  # nobody waits for it: passed on the way
    reaction = env.timeout(2.0)
    reaction.callbacks.append(lambda event: pytest.fail("a taken event's callbacks ran"))
    assert not env.take(reaction, 1.5) and env.now == 0.0  # (due after the delay's end)
    assert not dead.processed and env.peek() == 1.0  # (a refusal leaves the queue as it was)
    assert env.take(reaction, 2.0)  # (due at the very end: still taken)
    assert env.now == 2.0 and reaction.processed and dead.processed and env.peek() == math.inf
    env.run()  # (nothing left to run: the taken event's callbacks never run)
    # a live event before it: not taken, and the dead timeout before that stays queued
    dead, first, reaction = env.timeout(1.0), env.timeout(2.0), env.timeout(3.0)
    first.callbacks.append(lambda event: None)
    assert not env.take(reaction, 5.0) and env.now == 2.0 and not dead.processed
    assert [entry[3] for entry in sorted(env._queue)] == [dead, first, reaction]
    with pytest.raises(ValueError, match="negative delay"):
        env.take(reaction, -1.0)


def test_the_load_table_is_re_derived_from_the_written_event_table(tmp_path):
    from study.protocol import Protocol
    from study.results import read_table
    from study.sweep import run_protocol

    cond = dataclasses.replace(condition("woods2", HumanFactors(), timing=Timing.PASSIVE,
                                         budget=10, trigger=Trigger.LOW_CONFIDENCE),
                               clock=ClockConfig(available_s=300.0))
    protocol = Protocol(name="rederive", seed=2, experiments=2, problems=100, conditions=(cond,))
    folder = run_protocol(protocol, out=tmp_path, progress=False).folder
    events = read_table(folder / "events.parquet")
    problems = read_table(folder / "problems.parquet")
    load = read_table(folder / "load.parquet").set_index("experiment")
    for experiment in (0, 1):
        mine = events[events["session"] == f"c__{experiment:03d}"]
        again = load_metrics(mine, available_s=300.0)  # the session's end from its own log
        row = load.loc[experiment]
        assert again.as_dict() == pytest.approx(
            {k: row[k] for k in again.as_dict()}, nan_ok=True)
        # and independently of the timeline: the counts of the problems table
        rows = problems[problems["experiment"] == experiment]
        assert again.teach_count == rows["taught"].sum() > 0
        assert again.requests == rows["requests"].sum()
        assert again.answered == rows["answered"].sum()
        assert again.missed == rows["missed"].sum()


def _loop_reference(events: pd.DataFrame, window: float) -> tuple[dict, float]:
    """Time in each state and vigilance, the plain way: every stretch in a loop."""
    def stretches(rows, column):
        times, values = rows["sim_time"].tolist(), rows[column].tolist()
        for i, (start, value) in enumerate(zip(times, values)):
            stop = min(times[i + 1] if i + 1 < len(times) else window, window)
            if stop > start:
                yield start, stop, value

    states = list(stretches(events[events["kind"] == "teacher_state"], "state"))
    spent = {state.value: 0.0 for state in TeacherState}
    for start, stop, state in states:
        spent[state] += stop - start
    ready = [(s, e) for s, e, on in stretches(events[events["kind"] == "ready"], "on") if on]
    vigilance = 0.0
    for s1, e1, state in states:
        if state in ("watching", "responding"):
            for s2, e2 in ready:
                vigilance += max(0.0, min(e1, e2) - max(s1, s2))
    return spent, vigilance


def test_the_load_of_a_long_random_timeline_is_that_of_a_plain_loop():
    # More teacher states than the overlap takes at a time, the policy's readiness switched
    # on and off many times, stretches of very different lengths, and the window ending inside
    # the log: the same floats.
    rng = np.random.default_rng(1)
    n_states, n_ready = 20000, 40
    state_times = np.cumsum(rng.lognormal(0.0, 2.0, n_states))
    times = np.concatenate([state_times,
                            np.sort(rng.uniform(0, state_times[-1], n_ready))])
    kinds = ["teacher_state"] * n_states + ["ready"] * n_ready
    names = [state.value for state in TeacherState]
    states = [names[i] for i in rng.integers(len(names), size=n_states)] + [None] * n_ready
    ready = [None] * n_states + [bool(i % 2 == 0) for i in range(n_ready)]
    events = pd.DataFrame({"kind": kinds, "sim_time": times, "state": states, "on": ready,
                           "latency_s": np.nan, "problem": 0}).sort_values("sim_time")
    events["seq"] = np.arange(len(events))
    window = float(times[:n_states].max() * 0.8)
    m = load_metrics(events, available_s=window, session_end=times.max())
    spent, vigilance = _loop_reference(events, window)
    assert m.window_s == window
    assert (m.waiting_s, m.watching_s, m.responding_s, m.teaching_s) == (
        spent["waiting"], spent["watching"], spent["responding"], spent["teaching"])
    assert m.vigilance_s == vigilance > 0
    # An Arrow table, as a session's own closing passes it, its rows in any order (a flushed
    # batch holds its compiled steps after its other events), gives the same floats.
    shuffled = pa.Table.from_pandas(events.sample(frac=1.0, random_state=0),
                                    preserve_index=False)
    assert load_metrics(shuffled, available_s=window, session_end=times.max()) == m


def test_a_sessions_load_is_that_of_its_event_table_read_as_a_data_frame():
    # The closing computes the load from the Arrow table in memory; tables read back come as
    # DataFrames: both ways give the same metrics.
    cond = condition("woods2", HumanFactors(watch_mean_s=20.0, away_mean_s=10.0),
                     timing=Timing.ANYTIME, budget=30)
    result = run_session(cond, 0, run_seed=3, problems=60)
    again = load_metrics(result.events.to_pandas(), available_s=cond.clock.available_s)
    assert again == metrics(result)
    assert again.interventions > 0 and again.vigilance_s > 0


def test_a_frame_in_other_dtypes_gives_the_same_load():
    # Frames built by hand or read back differently: integer times, categorical kinds and
    # states, on as 0/1, NaN where there is no value, and an NA in the on of a row that is
    # not a ready event (only the ready events' on is read).
    frame = pd.DataFrame({
        "seq": [0, 1, 2, 3, 4, 5],
        "kind": ["teacher_state", "ready", "teacher_state", "intervention", "taught",
                 "session_end"],
        "sim_time": [0.0, 0.0, 2.0, 3.0, 3.0, 8.0],
        "state": ["watching", None, "teaching", None, None, None],
        "on": [None, True, None, None, None, None],
        "latency_s": [np.nan, np.nan, np.nan, 0.5, np.nan, np.nan], "problem": [0, 0, 0, 0, 0, 0]})
    reference = load_metrics(frame, available_s=10.0)
    assert (reference.watching_s, reference.teaching_s, reference.vigilance_s) == (2.0, 6.0, 2.0)
    other = frame.astype({"kind": "category", "state": "category"}).assign(
        sim_time=[0, 0, 2, 3, 3, 8], on=[0, 1, 0, 0, 0, 0])
    other["on"] = other["on"].astype(object)
    other.loc[0, "on"] = pd.NA
    assert load_metrics(other, available_s=10.0) == reference
    assert load_metrics(pa.Table.from_pandas(other[::-1], preserve_index=False),
                        available_s=10.0) == reference


def test_the_latency_p95_interpolates_between_the_two_nearest_latencies():
    # Four answers and an intervention, their latencies out of order: 0.5, 1.0, 1.5, 2.0, 4.0
    # sorted. The 95th percentile lies 0.95 x 4 = 3.8 ranks in: 2.0 + 0.8 x (4.0 - 2.0) = 3.6
    # (NumPy's default, docs/load-model.md); the largest would be 4.0. Other rows' latencies
    # (none is a response) are not read.
    kinds = ["teacher_state", "ready", "answer", "answer", "intervention", "answer", "answer",
             "request", "session_end"]
    latencies = [np.nan, np.nan, 0.5, 2.0, 1.0, 4.0, 1.5, 9.0, np.nan]
    events = pd.DataFrame({"seq": range(len(kinds)), "kind": kinds,
                           "sim_time": [0.0, 0.0, 1.0, 3.0, 4.0, 6.0, 8.0, 9.0, 10.0],
                           "state": ["watching"] + [None] * (len(kinds) - 1),
                           "on": [None, True] + [None] * (len(kinds) - 2),
                           "latency_s": latencies, "problem": 0})
    m = load_metrics(events, available_s=10.0)
    assert (m.answered, m.interventions) == (4, 1)
    assert m.latency_mean_s == pytest.approx(9.0 / 5)
    assert m.latency_p95_s == pytest.approx(3.6)
    assert load_metrics(pa.Table.from_pandas(events, preserve_index=False),
                        available_s=10.0) == m


def test_a_log_with_an_unknown_teacher_state_is_refused_by_name():
    events = pd.DataFrame({"seq": [0, 1, 2], "kind": ["teacher_state"] * 3,
                           "sim_time": [0.0, 1.0, 2.0], "state": ["watching", "asleep", "away"],
                           "on": None, "latency_s": np.nan, "problem": 0})
    with pytest.raises(ValueError, match=r"unknown state \['asleep'\]; known: away, "):
        load_metrics(events, available_s=10.0, session_end=3.0)


def test_the_same_processes_run_on_the_real_time_clock():
    """A 3-second real-time session takes 3 s of wall time (+/- 0.1 s)."""
    cond = dataclasses.replace(condition("woods2", timing=Timing.PASSIVE, budget=100,
                                         trigger=Trigger.ALWAYS),
                               clock=ClockConfig(step_s=0.2, reset_s=0.2, available_s=60.0))
    # The same 3 s on the plain clock first, with the same seeds (so the same steps): the
    # learner's kernels are compiled here when the numba cache is cold (some 20 s), not inside
    # the timed run, whose clock would otherwise start late and race to catch up.
    warm = simpy.Environment()
    build_session(cond, 0, run_seed=1, problems=1000, env=warm).scheduler.start()
    warm.run(until=3.0)
    env = simpy.rt.RealtimeEnvironment(factor=1.0, strict=False)
    built = build_session(cond, 0, run_seed=1, problems=1000, env=env)
    built.scheduler.start()
    # A real-time clock counts from its creation: building the session is not part of the 3 s
    env.sync()
    begin = time.monotonic()
    env.run(until=3.0)
    elapsed = time.monotonic() - begin
    assert elapsed == pytest.approx(3.0, abs=0.1)
    events = built.sink.table().to_pandas()
    assert (events["kind"] == "answer").sum() >= 3  # the teacher and robot really worked
    assert events["wall_time"].notna().all()  # live sessions stamp the wall time


def test_an_audible_request_is_noticed_from_away_and_answered_later(one_cell):
    away = dataclasses.replace(STEADY, watch_mean_s=1.0, away_mean_s=1000.0,
                               dwell=DwellModel.FIXED, audible_extra_s=0.4)
    result = run_session(condition(one_cell, away, timing=Timing.PASSIVE, budget=1,
                                   trigger=Trigger.ALWAYS, patience_s=3.0,
                                   cue=CueKind.AUDIBLE), 0, run_seed=1, problems=5)
    events = result.events.to_pandas()
    answer = events[events["kind"] == "answer"].iloc[0]
    # raised at 2 s while the teacher looks away: 0.5 s reaction + 0.4 s to turn back
    assert answer["sim_time"] == pytest.approx(2.9)
    assert answer["latency_s"] == pytest.approx(0.9)


def test_a_teacher_who_always_lapses_misses_every_request(one_cell):
    lapsing = dataclasses.replace(STEADY, lapse_rate=1.0)
    result = run_session(condition(one_cell, lapsing, timing=Timing.PASSIVE, budget=3,
                                   trigger=Trigger.ALWAYS, patience_s=1.0), 0, run_seed=1,
                         problems=20)
    events = result.events.to_pandas()
    misses = events[(events["kind"] == "miss") & (events["sim_time"] < 100.0)]
    assert len(misses) > 5 and set(misses["detail"]) == {"lapse"}
    assert metrics(result).answered == 0


def test_a_request_open_when_the_teachers_time_runs_out_is_missed_as_gone(one_cell):
    slow = dataclasses.replace(STEADY, rt_median_s=2.0)
    cond = dataclasses.replace(condition(one_cell, slow, timing=Timing.PASSIVE, budget=3,
                                         trigger=Trigger.ALWAYS, patience_s=5.0),
                               clock=ClockConfig(step_s=1.0, reset_s=2.0, available_s=3.0))
    result = run_session(cond, 0, run_seed=1, problems=5)
    events = result.events.to_pandas()
    # asked at 2 s; the teacher, reacting until 4 s, leaves at 3 s: the request is lost
    assert events.loc[events["kind"] == "teacher_gone", "sim_time"].tolist() == [3.0]
    assert events.loc[events["kind"] == "miss", "detail"].tolist()[0] == "gone"
    assert not (events["kind"] == "input").any()  # an absent teacher gives no input


def test_a_lapse_stays_a_lapse_when_the_teacher_leaves_before_the_patience_ends(one_cell):
    """A request lost to a lapse is the teacher's miss even when their time runs out before its
    patience does (it was reported 'gone', and study calibrate leaves 'gone' misses out)."""
    lapsing = dataclasses.replace(STEADY, lapse_rate=1.0)
    cond = dataclasses.replace(condition(one_cell, lapsing, timing=Timing.PASSIVE, budget=3,
                                         trigger=Trigger.ALWAYS, patience_s=5.0),
                               clock=ClockConfig(step_s=1.0, reset_s=2.0, available_s=3.0))
    events = run_session(cond, 0, run_seed=1, problems=5).events.to_pandas()
    # asked at 2 s, lost to a lapse at once; the teacher leaves at 3 s, the patience ends at 7 s
    assert events.loc[events["kind"] == "teacher_gone", "sim_time"].tolist() == [3.0]
    miss = events[events["kind"] == "miss"].iloc[0]
    assert (miss["sim_time"], miss["detail"]) == (7.0, "lapse")


SCRIPTED_ONCE = TeacherConfig(kind=TeacherKind.SCRIPTED, moves=(2,))  #: E once, then declines


def _asked_and_declined(one_cell, **clock_changes):
    """Passive teaching on ONE_CELL, asked every step, a patience of 1 s, by SCRIPTED_ONCE."""
    cond = condition(one_cell, timing=Timing.PASSIVE, budget=5, trigger=Trigger.ALWAYS,
                     patience_s=1.0)
    return dataclasses.replace(
        cond, teaching=dataclasses.replace(cond.teaching, teacher=SCRIPTED_ONCE),
        clock=dataclasses.replace(cond.clock, **clock_changes))


def test_a_request_the_teacher_declines_is_missed_as_declined(one_cell):
    # A scripted teacher reacts at once and always notices: the first request (2 s) is
    # answered with E, the food; every later one is declined on sight and stays open until
    # the robot's patience (1 s) ends: problem 1 asks at 5 s and gives up at 6 s.
    events = run_session(_asked_and_declined(one_cell), 0, run_seed=1,
                         problems=20).events.to_pandas()
    answers = events[events["kind"] == "answer"]
    assert list(zip(answers["sim_time"], answers["request"])) == [(2.0, 1)]
    declines = events[(events["kind"] == "input") & (events["detail"] == "declined")]
    misses = events[events["kind"] == "miss"]
    assert declines["sim_time"].iloc[0] == 5.0
    assert (misses["sim_time"].iloc[0], misses["request"].iloc[0]) == (6.0, 2)
    assert len(misses) > 5 and set(misses["detail"]) == {"declined"}
    assert len(declines) == len(misses)  # each miss was a decline, not an input that came late
    m = load_metrics(events, available_s=CLOCK.available_s)
    assert (m.answered, m.missed, m.requests) == (1, len(misses), 1 + len(misses))


def test_a_decline_stays_a_decline_when_the_teacher_leaves_before_the_patience_ends(one_cell):
    # declined at 5 s; the teacher's time ends at 5.5 s, the patience at 6 s: declining was the
    # teacher's own doing, as a lapse is (not 'gone', which study calibrate leaves out)
    cond = _asked_and_declined(one_cell, available_s=5.5)
    events = run_session(cond, 0, run_seed=1, problems=5).events.to_pandas()
    assert events.loc[events["kind"] == "teacher_gone", "sim_time"].tolist() == [5.5]
    miss = events[events["kind"] == "miss"].iloc[0]
    assert (miss["sim_time"], miss["detail"]) == (6.0, "declined")


def test_the_running_load_ends_where_the_load_table_does(one_cell):
    """The `metric` events' counts include the problem in progress: a teacher who leaves in
    mid-problem (here when the budget is used) left its taught steps and requests out."""
    cond = condition(one_cell, timing=Timing.PASSIVE, budget=3, trigger=Trigger.ALWAYS,
                     patience_s=1.0)
    result = run_session(cond, 0, run_seed=1, problems=40, plan=RecordingPlan(detail="full"))
    events = result.events.to_pandas().sort_values("seq")
    gone = events.loc[events["kind"] == "teacher_gone", "seq"].iloc[0]
    last = events[(events["kind"] == "metric") & (events["seq"] > gone)].set_index("detail")
    load = metrics(result)
    assert load.teach_count == load.answered == 3
    for name in ("teach_count", "requests", "answered", "missed", "interventions"):
        assert last.loc[name, "value"] == getattr(load, name), name
    for name in ("teaching_s", "vigilance_s", "waiting_s"):
        assert last.loc[name, "value"] == pytest.approx(getattr(load, name)), name
    # and its index is the table's: shares of the committed window, not of the time so far
    # (which read 0.5 for anyone engaged throughout)
    assert load.window_s == CLOCK.available_s
    assert last.loc["load_index", "value"] == pytest.approx(load.load_index)
    assert load.load_index < 0.2


@pytest.mark.parametrize("reset_s", [2.0, 0.0])
def test_an_intervention_whose_problem_ended_meanwhile_comes_to_nothing(tmp_path, reset_s):
    # The teacher reacts so slowly that the robot finds the food (the problem ends) before
    # the intervention lands: one landing during the reset, or in a later problem, is void,
    # and the later problem is not taught by it. Where a reaction lands depends on the drawn
    # moves, so several seeds are run (voids must come; in some seeds a reaction outlives the
    # teacher's time); every one accounts for each reaction it started. Without a reset no
    # reaction can land in one: all voids are in later problems.
    path = tmp_path / "corridor.txt"
    path.write_text(CORRIDOR)
    slow = dataclasses.replace(STEADY, rt_median_s=30.0)
    voids = 0
    for seed in range(20):
        cond = dataclasses.replace(
            condition(str(path), slow, timing=Timing.ANYTIME, budget=5),
            clock=dataclasses.replace(CLOCK, reset_s=reset_s))
        built = build_session(cond, 0, run_seed=seed, problems=30)
        built.scheduler.run()
        events = built.result().events.to_pandas()
        void = events[(events["kind"] == "input") & (events["detail"] == "void")]
        voids += len(void)
        states = events[events["kind"] == "teacher_state"]
        responding = states.loc[states["state"] == "responding", "seq"]
        interventions = events.loc[events["kind"] == "intervention", "seq"]
        # each intervention takes over a step of the problem its reaction began in; each void
        # comes in a later one (a reset is stamped with the problem it starts)
        began_in = events.set_index("seq")["problem"]
        for seq, ended_as in [*((s, "intervention") for s in interventions),
                              *((s, "void") for s in void["seq"])]:
            reaction = responding[responding < seq].iloc[-1]
            same = began_in[seq] == began_in[reaction]
            assert same == (ended_as == "intervention"), (seed, seq, ended_as)
        gone = events.loc[events["kind"] == "teacher_gone", "seq"].iloc[0]
        for seq in void["seq"]:
            # nothing of the next problem is taught by it: a later intervention needs a
            # reaction of its own, and a void comes only while the teacher is there
            assert seq < gone
            later = interventions[interventions > seq]
            if len(later):
                assert ((responding > seq) & (responding < later.iloc[0])).any(), seed
        # a reaction still running when the teacher's time ran out comes to nothing, unlogged
        cut = int(states[states["seq"] < gone].iloc[-1]["state"] == "responding")
        assert len(interventions) + len(void) + cut == len(responding), seed
    assert voids > 0


def test_without_a_teacher_there_is_no_load():
    result = run_session(Condition(name="none"), 0, run_seed=1, problems=50)
    m = metrics(result)
    assert (m.teach_count, m.requests, m.vigilance_s, m.waiting_s, m.load_index) == (0, 0, 0.0,
                                                                                     0.0, 0.0)
    events = result.events.to_pandas()
    assert set(events["kind"]) == {"session_start", "teacher_state", "session_end"}


def test_the_simulated_persons_distributions_match_their_settings(woods2):
    from study.teachers import Cue, SimulatedHumanTeacher

    tables = grid_tables(woods2)
    person = SimulatedHumanTeacher(tables, np.random.default_rng(0), HumanFactors())
    reactions = np.array([person.reaction_time(Cue.VISUAL, True) for _ in range(20000)])
    assert np.median(reactions) == pytest.approx(0.7, rel=0.02)
    assert np.percentile(reactions, [2.5, 97.5]) == pytest.approx([0.39, 1.26], rel=0.05)
    ex = SimulatedHumanTeacher(tables, np.random.default_rng(1),
                               HumanFactors(reaction=ReactionModel.EX_GAUSSIAN))
    assert np.mean([ex.reaction_time(Cue.VISUAL, True) for _ in range(20000)]) == \
        pytest.approx(0.7, rel=0.02)
    factors = HumanFactors(lapse_rate=0.1, vigilance_drop=0.2, vigilance_tau_s=600.0)
    for t in (0.0, 600.0, 6000.0):
        expected = 0.9 * (1 - 0.2 * (1 - np.exp(-t / 600.0)))
        assert factors.notice_probability(t) == pytest.approx(expected)
        noticing = SimulatedHumanTeacher(tables, np.random.default_rng(2), factors)
        share = np.mean([noticing.notices(Cue.VISUAL, t) for _ in range(20000)])
        assert share == pytest.approx(expected, abs=0.01)
    dwell = SimulatedHumanTeacher(tables, np.random.default_rng(3),
                                  HumanFactors(watch_mean_s=40.0, away_mean_s=10.0))
    assert np.mean([dwell.attention_dwell(True) for _ in range(20000)]) == pytest.approx(
        40.0, rel=0.03)
    assert np.mean([dwell.attention_dwell(False) for _ in range(20000)]) == pytest.approx(
        10.0, rel=0.03)


def test_a_problem_without_a_teacher_stepped_on_the_clock_learns_as_the_compiled_one():
    """What a live session's watched part runs (ScheduledSession.alone_paced): every step on
    the clock, the same problems as the compiled call that a sweep runs."""
    tables = []
    for paced in (False, True):
        built = build_session(Condition(name="alone"), 0, run_seed=4, problems=60)
        if paced:
            built.scheduler.alone = built.scheduler.alone_paced
        tables.append(built.run().problems)
    compiled, stepped = tables
    for column in ("steps", "food", "macro", "micro", "system_error", "start_s", "end_s"):
        assert stepped[column].tolist() == compiled[column].tolist(), column
