"""One session: one condition x one experiment, from its seeds to its tables.

A session builds its world, learner and teacher from the condition and the session's seeds,
then runs on the load model's clock (:class:`study.load_model.ScheduledSession`).
Even-numbered problems explore, odd-numbered ones exploit (Wilson 1995). With no teacher in the
loop a problem runs in one compiled call (:meth:`study.ics.XCS.run_problem`);
:func:`play_problem` is the same problem driven through the step API.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import simpy
import simpy.rt

from study.ics import XCS, Mode
from study.load_model import (
    LOAD_EVENT_COLUMNS,
    BatchEnvironment,
    ProblemRecord,
    ScheduledSession,
    load_metrics,
)
from study.protocol import Condition
from study.recording import JOURNAL_SUFFIX, Detail, JournalSink, Recorder, TableSink
from study.seeding import session_seeds
from study.teaching import Timing, make_teacher
from study.world import FOOD_REWARD, Woods, load_map


@dataclass(frozen=True, slots=True)
class ProblemOutcome:
    """What one problem gave."""

    steps: int
    food: bool
    system_error: float


def problem_mode(problem: int) -> Mode:
    """Explore on even problems, exploit on odd ones."""
    return Mode.EXPLORE if problem % 2 == 0 else Mode.EXPLOIT


def play_problem(world: Woods, learner: XCS, mode: Mode, start: int) -> ProblemOutcome:
    """One problem through the step API (sense, decide, act, world step, reward)."""
    learner.begin_problem(mode)
    observation = world.reset(start)
    while True:
        learner.sense(observation)
        action = learner.decide()
        learner.act(action)
        observation, reward, terminated, truncated = world.step(action)
        learner.reward(reward, terminated)
        if terminated or truncated:
            return ProblemOutcome(world.steps, terminated, learner.end_problem())


def run_problem_fast(world: Woods, learner: XCS, mode: Mode, start: int) -> ProblemOutcome:
    """One problem in a single compiled call; the same result as :func:`play_problem`."""
    steps, cell, error = learner.run_problem(world.tables, start, mode, world.max_steps,
                                             FOOD_REWARD)
    world.cell = cell
    world.steps = steps
    return ProblemOutcome(steps, bool(world.tables.food[cell]), error)


@dataclass(frozen=True)
class SessionResult:
    """A finished session: its per-problem rows, its event table (in flush order;
    :func:`study.recording.table.in_order` sorts it by ``seq``) and its teacher's load."""

    problems: pd.DataFrame
    events: pa.Table
    load: dict


def session_name(condition: str, experiment: int) -> str:
    """The name that stamps a session's events."""
    return f"{condition}__{experiment:03d}"


@dataclass(frozen=True)
class RecordingPlan:
    """How one session records: its detail and, for a full session, its files."""

    detail: Detail = "interactions"
    rrd: Path | None = None
    journal: Path | None = None
    viewer: str | None = None
    flush_interval_s: float = math.inf

    @classmethod
    def full(cls, folder: Path, name: str, *, rerun: bool = True, viewer: str | None = None,
             flush_interval_s: float = 0.0) -> RecordingPlan:
        """Every step, into ``folder/NAME.events.arrows`` and (with ``rerun``) ``NAME.rrd``."""
        return cls(detail="full", rrd=folder / f"{name}.rrd" if rerun else None,
                   journal=folder / f"{name}{JOURNAL_SUFFIX}", viewer=viewer,
                   flush_interval_s=flush_interval_s)


@dataclass
class BuiltSession:
    """A session ready to run: the scheduler with its recorder's table and its rows."""

    condition: Condition
    experiment: int
    scheduler: ScheduledSession
    sink: TableSink
    rows: _Rows
    recorder: Recorder
    plan: RecordingPlan

    def run(self) -> SessionResult:
        """Run the session to its end, close its recording, return its tables."""
        self.run_clock()
        return self.close()

    def run_clock(self) -> None:
        """The first half of :meth:`run`: the session on its clock, to its end."""
        self.recorder.emit("session_start", detail=self.condition.name)
        self.scheduler.run()

    def close(self) -> SessionResult:
        """Close the recording of a session that has run, and return its tables."""
        self.recorder.close()
        return self.result()

    def result(self) -> SessionResult:
        """The tables of the session so far (its load computed from the event table)."""
        env = self.scheduler.env
        self.recorder.flush(force=True)
        events = self.sink.table()
        # (only the columns the load is computed from, and not the step rows, most of a full
        # session's table, which it does not read; only a full recording has any)
        interactions = events.select(list(LOAD_EVENT_COLUMNS))
        if self.recorder.full:
            interactions = interactions.filter(pc.not_equal(events.column("kind"), "step"))
        load = load_metrics(interactions,
                            available_s=self.condition.clock.available_s, session_end=env.now,
                            weights=self.condition.load).as_dict()
        return SessionResult(self.rows.frame(self.condition.name, self.experiment), events,
                             {"condition": self.condition.name, "experiment": self.experiment,
                              "session_end_s": env.now, **load})


def build_session(condition: Condition, experiment: int, *, run_seed: int, problems: int,
                  env: simpy.Environment | None = None, world: Woods | None = None,
                  learner: XCS | None = None, teacher=None,
                  plan: RecordingPlan | None = None) -> BuiltSession:
    """Everything of a session, from its seeds, on ``env`` (default: a
    :class:`~study.load_model.BatchEnvironment`).

    ``world``, ``learner`` and ``teacher`` replace the ones the seeds and the condition would
    build (hand-made scenarios; the live person's joystick teacher); ``plan`` says what to
    record (default: the teacher's events, in memory).
    """
    seeds = session_seeds(run_seed, experiment)
    if world is None:
        world = Woods(load_map(condition.world.map), max_steps=condition.world.max_steps,
                      rng=seeds.generator("world"))
    if learner is None:
        learner = XCS(condition.learner, ics=condition.ics, seed=seeds.learner, n_actions=8,
                      condition_bits=24)
    if condition.teaching.timing is Timing.NONE:
        teacher = None
    elif teacher is None:
        teacher = make_teacher(condition.teaching.teacher, world.tables,
                               seeds.generator("teacher"), seeds.generator("attention"))
    env = env if env is not None else BatchEnvironment()
    live = isinstance(env, simpy.rt.RealtimeEnvironment)
    plan = plan or RecordingPlan()
    name = session_name(condition.name, experiment)
    sink = TableSink()
    sinks: list = [sink]
    if plan.journal is not None:
        sinks.append(JournalSink(plan.journal))
    interval = 0.0 if live else plan.flush_interval_s
    if plan.rrd is not None:
        from study.recording.rerun_sink import RerunSink  # Rerun only where it is used

        sinks.append(RerunSink.to_file(plan.rrd, world.grid, session=name, live=live,
                                       viewer=plan.viewer, durable=interval == 0.0,
                                       step_s=condition.clock.step_s,
                                       teacher=condition.teaching.timing is not Timing.NONE))
    recorder = Recorder(name, sinks, now=lambda: env.now, live=live, detail=plan.detail,
                        flush_interval_s=interval)
    rows = _Rows()
    scheduler = ScheduledSession(env, world=world, learner=learner, teacher=teacher,
                                 teaching=condition.teaching, clock=condition.clock,
                                 recorder=recorder, problems=problems, on_problem=rows.add,
                                 trial_starts=seeds.generator("trials"), load=condition.load)
    return BuiltSession(condition, experiment, scheduler, sink, rows, recorder, plan)


def run_session(condition: Condition, experiment: int, *, run_seed: int, problems: int,
                stepwise: bool = False, plan: RecordingPlan | None = None) -> SessionResult:
    """Run one session on the load model's clock (see :mod:`study.load_model`).

    Pre-teaching conditions first run their teaching trials (rows with phase ``teach`` and
    problem numbers -T..-1), then the autonomous problems. Problems without a teacher run in
    one compiled call each; ``stepwise`` drives them through the step API instead (slower,
    identical results).
    """
    built = build_session(condition, experiment, run_seed=run_seed, problems=problems,
                          plan=plan)
    if stepwise:
        built.scheduler.alone = _stepwise_alone(built.scheduler)
    return built.run()


def _stepwise_alone(session: ScheduledSession):
    """A replacement for the compiled teacher-less problem that goes through the step API."""

    def alone(problem: int, mode: Mode):
        start_s, start = yield from session.begin_alone(problem)
        outcome = play_problem(session.world, session.learner, mode, start)
        session.recorder.step += outcome.steps
        yield session.env.timeout(outcome.steps * session.clock.step_s)
        session.finish_problem(ProblemRecord(problem, mode.name.lower(), outcome.steps,
                                      outcome.food, outcome.system_error, start_s,
                                      session.env.now))

    return alone


class _Rows:
    """A session's per-problem rows: a tuple per problem, made into columns at the end."""

    _COLUMNS = ("problem", "steps", "taught", "requests", "answered", "missed",
                "interventions", "macro", "micro", "taught_macro", "descended_macro",
                "taught_micro", "descended_micro", "system_error", "start_s", "end_s", "food",
                "phase")

    def __init__(self) -> None:
        self.rows: list[tuple] = []

    def add(self, record: ProblemRecord) -> None:
        r = record
        self.rows.append((
            r.problem, r.steps, r.taught, r.requests, r.answered, r.missed, r.interventions,
            r.macro, r.micro, r.taught_macro, r.descended_macro, r.taught_micro,
            r.descended_micro, r.system_error, r.start_s, r.end_s, r.food, r.phase))

    def frame(self, condition: str, experiment: int) -> pd.DataFrame:
        columns = list(zip(*self.rows)) if self.rows else [()] * len(self._COLUMNS)
        frame = {"condition": condition,
                 "experiment": np.full(len(self.rows), experiment, dtype=np.int32)}
        for name, values in zip(self._COLUMNS, columns):
            if name == "phase":
                frame[name] = list(values)
            elif name == "food":
                frame[name] = np.array(values, dtype=np.bool_)
            elif name in ("system_error", "start_s", "end_s"):
                frame[name] = np.array(values, dtype=np.float64)
            else:
                frame[name] = np.array(values, dtype=np.int32)
        return pd.DataFrame(frame)
