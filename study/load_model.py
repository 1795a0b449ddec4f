"""The teacher load model: the robot, the teacher and the requests between them on one clock.

A session runs on a SimPy environment - :class:`BatchEnvironment` (a ``simpy.Environment``
on which a wait with nothing due meanwhile passes at once) in batch runs,
``simpy.rt.RealtimeEnvironment`` with a person - and the same processes run on both:

* the **robot** takes a step every ``step_s`` seconds and asks the timing policy who acts; a
  taught step lasts as long as the teacher's operation (reaction, then the move); resetting the
  animat between problems takes ``reset_s``;
* the **teacher** has a state timeline - ``away``, ``watching``, ``waiting`` (engaged, blocked
  on the system), ``responding`` (reaction time running), ``teaching`` (operating) - recorded as
  events with times; an attention process moves a simulated person between watching and away;
* **requests** (passive teaching) go through a mailbox: the robot waits for the answer or its
  patience, whichever comes first; **interventions** (anytime teaching) interrupt the robot,
  which hands the step it is in to the teacher.

The teacher is available for ``available_s`` (default 30 simulated minutes); after that, or
when the budget is used or the teaching trials are done, the teacher is gone and the learner
goes on alone - in one compiled call per problem, the clock advanced by the problem's steps.

Load metrics are computed afterwards from the recorded events only (:func:`load_metrics`);
docs/load-model.md gives every definition.
"""

from __future__ import annotations

import dataclasses
import enum
import heapq
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import simpy

from study.errors import ConfigError
from study.ics import XCS, Mode, Origin
from study.recording import Recorder
from study.recording.table import in_order
from study.teachers import Cue, Situation, Teacher
from study.teaching import CueKind, TeachingConfig, Timing, Trigger
from study.world import FOOD_REWARD, Woods


class TeacherState(enum.Enum):
    """What the teacher is doing."""

    AWAY = "away"  #: not engaged (looking away, or gone)
    WATCHING = "watching"  #: monitoring the robot, ready
    WAITING = "waiting"  #: engaged but blocked on the system (the robot resets)
    RESPONDING = "responding"  #: a cue was noticed; the reaction time runs
    TEACHING = "teaching"  #: operating the robot


# Enum members the scheduler names on every state change, cue or problem, as module constants:
# in Python 3.11 reading a member off its enum class (``TeacherState.WATCHING``) goes through the
# slow attribute hook that ``EnumType.__getattr__`` installs (some 70 ns each, a constant 6 ns).
_AWAY, _WATCHING, _WAITING, _RESPONDING, _TEACHING = TeacherState
_MOVE = Cue.MOVE  #: the cue of anytime teaching
_TAUGHT, _DESCENDED = Origin.TAUGHT, Origin.DESCENDED
#: the (mode, phase) of an autonomous problem by its parity: explore first, then exploit
_ALTERNATION = ((Mode.EXPLORE, "explore"), (Mode.EXPLOIT, "exploit"))


class BatchEnvironment(simpy.Environment):
    """The clock of batch runs: a ``simpy.Environment`` on which a process may let a wait pass
    at once when nothing else is due before it ends (:meth:`jump`), or take the next event due
    within it and do itself what its callbacks would (:meth:`take`).

    A session's own steps are most of its events, and in a batch run most of them have nothing
    else due meanwhile: the robot then goes on without a ``Timeout``, its two heap operations
    and its generator's trip through the event loop. What runs, and at what simulated time,
    is what the same processes do on a plain ``simpy.Environment`` (tested, event table for
    event table) when the session is run to an event or a time (``run(until=...)``, whose stop
    is an event a jump does not pass). Stepping by hand is not the same: one ``step()`` may
    now hold many waits. Live sessions keep their real-time environment, whose waits take wall
    time.
    """

    def jump(self, delay: float) -> bool:
        """Move the clock on by ``delay`` now if no scheduled event falls at or before the
        end; return whether it did (if not, the caller waits for a timeout as usual).

        Strictly before: an event already scheduled at the very end would come before a timeout
        made now, so then the caller waits. Only for a process resumed by an event with no
        callbacks after its own - a timeout it made, an interrupt, a condition (SimPy schedules
        a condition's firing as an event of its own) - since callbacks still to run in the
        event being processed would otherwise run after the jump.

        A timeout that nobody waits for any more - the step an interrupt broke off, the
        patience of a request answered - is no reason to wait: processing it would run no
        callback. When the jump is made, such timeouts due by its end are taken off the queue
        and marked processed (they are in the past then); when it is not, they stay queued.
        """
        if delay < 0:
            raise ValueError(f"negative delay {delay}")
        end = self._now + delay
        queue = self._queue
        if queue and queue[0][0] <= end:  # (most jumps have nothing due: no scan for them)
            passed, live = self._pass_dead(end)
            self._settle(passed, made=live is None)
            if live is not None:
                return False
        self._now = end
        return True

    def take(self, event: simpy.Event, delay: float) -> bool:
        """Move the clock on to ``event`` and take it off the queue, processed, if it is the
        next event due within ``delay`` (timeouts nobody waits for aside, as in :meth:`jump`);
        return whether it did.

        Its callbacks do not run: the caller does at once what they would have done, as the
        process they would have resumed first (and under the same condition as :meth:`jump`:
        the caller was resumed by an event with no callbacks after its own). At or before the
        end: an event due at the very end comes before a timeout the caller would make now.
        """
        if delay < 0:
            raise ValueError(f"negative delay {delay}")
        passed, live = self._pass_dead(self._now + delay)
        taken = live is event
        self._settle(passed, made=taken)
        if taken:
            self._now = heapq.heappop(self._queue)[0]
            event.callbacks = None
        return taken

    def _pass_dead(self, end: float) -> tuple[list, simpy.Event | None]:
        """Take the dead timeouts due by ``end`` off the head of the queue; return their
        entries and the first other event due by then (None if there is none)."""
        queue = self._queue
        passed = []
        while queue and queue[0][0] <= end:
            event = queue[0][3]
            if type(event) is not simpy.Timeout or event.callbacks:
                return passed, event
            passed.append(heapq.heappop(queue))
        return passed, None

    def _settle(self, passed: list, *, made: bool) -> None:
        """Mark the dead timeouts of a move that was made processed (they are in the past
        then); put those of a move refused back in the queue, as it was."""
        if made:
            for entry in passed:
                entry[3].callbacks = None
        else:
            for entry in passed:
                heapq.heappush(self._queue, entry)


@dataclass(frozen=True, kw_only=True, slots=True)
class ClockConfig:
    """The session clock: how long things take, in simulated seconds."""

    step_s: float = 1.0
    """One robot step."""
    reset_s: float = 2.0
    """Putting the animat on its next start cell, before every problem."""
    available_s: float = 1800.0
    """How long the teacher is available (30 minutes); then the learner goes on alone."""

    def __post_init__(self) -> None:
        if not 0 < self.step_s <= 3600:
            raise ConfigError(f"step_s: expected a number in (0, 3600], found {self.step_s!r}")
        if not self.available_s > 0:
            raise ConfigError(f"available_s: expected a number > 0 (inf: the whole run), found "
                              f"{self.available_s!r}")
        if not 0 <= self.reset_s <= 3600:
            raise ConfigError(f"reset_s: expected a number in [0, 3600], found {self.reset_s!r}")


@dataclass(frozen=True, kw_only=True, slots=True)
class LoadConfig:
    """Weights of the combined load index (docs/load-model.md)."""

    w_physical: float = 0.5
    """Weight of the physical share (time operating)."""
    w_mental: float = 0.5
    """Weight of the mental share (time vigilant or waiting)."""

    def __post_init__(self) -> None:
        for name in ("w_physical", "w_mental"):
            if not 0 <= getattr(self, name) < math.inf:
                raise ConfigError(f"{name}: expected a finite number >= 0, found "
                                  f"{getattr(self, name)!r}")


@dataclass
class _Request:
    """A passive-teaching request in flight."""

    number: int
    raised: float
    reply: simpy.Event
    closed: simpy.Event
    open: bool = True
    noticed: bool = False
    reason: str = "unnoticed"


@dataclass(slots=True)  # (not frozen: a frozen __init__ sets each field by object.__setattr__)
class _Intervention:
    """An anytime intervention, carried by the interrupt (made for every wrong move seen)."""

    seen: float
    action: int | None = None
    """A live person's own move (a simulated teacher's is asked for at take-over)."""
    problem: int | None = None
    """The problem of the move a simulated teacher judged wrong: a reaction that lands in
    another comes to nothing (a live person's move interrupts at once, in the problem it
    meets)."""


@dataclass
class ProblemRecord:
    """What one problem gave, with its times on the session clock."""

    problem: int
    phase: str
    steps: int
    food: bool
    system_error: float
    start_s: float
    end_s: float
    taught: int = 0
    requests: int = 0
    answered: int = 0
    missed: int = 0
    interventions: int = 0
    macro: int = 0
    micro: int = 0
    taught_macro: int = 0
    descended_macro: int = 0
    taught_micro: int = 0
    descended_micro: int = 0


class _LoadTally:
    """The teacher's load so far, kept up to date at every state change (a live view of what
    :func:`load_metrics` computes from the finished event table)."""

    def __init__(self) -> None:
        self.spent = {state.value: 0.0 for state in TeacherState}
        self.vigilance = 0.0
        self.state: str | None = None
        self.ready = False
        self.since = 0.0

    def move_to(self, state: str, now: float) -> None:
        """The teacher's state changes to ``state`` at ``now``."""
        self.advance(now)
        self.state = state

    def advance(self, now: float) -> None:
        if self.state is not None:
            elapsed = now - self.since
            self.spent[self.state] += elapsed
            if self.ready and self.state in ("watching", "responding"):
                self.vigilance += elapsed
        self.since = now


@dataclass
class _Counts:
    taught: int = 0
    requests: int = 0
    answered: int = 0
    missed: int = 0
    interventions: int = 0

    def __add__(self, other: _Counts) -> _Counts:
        return _Counts(*(a + b for a, b in zip(dataclasses.astuple(self),
                                               dataclasses.astuple(other))))


class ScheduledSession:
    """One session on a SimPy clock: robot, teacher, timing policy and their events.

    ``on_problem`` is called with every finished :class:`ProblemRecord` (the session table);
    ``trial_starts`` draws the start cells of pre-teaching trials.
    """

    def __init__(self, env: simpy.Environment, *, world: Woods, learner: XCS,
                 teacher: Teacher | None, teaching: TeachingConfig, clock: ClockConfig,
                 recorder: Recorder, problems: int, on_problem,
                 trial_starts: np.random.Generator, load: LoadConfig | None = None) -> None:
        if teaching.timing is not Timing.NONE and teacher is None:
            raise ValueError(f"timing '{teaching.timing.value}' needs a teacher")
        self.env = env
        #: whether waits with nothing else due may pass at once (BatchEnvironment.jump)
        self._jumps = isinstance(env, BatchEnvironment)
        self.world = world
        self.learner = learner
        self.teacher = teacher
        self.teaching = teaching
        self.clock = clock
        self.recorder = recorder
        # The events before the first problem (the session's start, the teacher's first state)
        # are stamped with it: -T with T pre-teaching trials, which come before problem 0.
        recorder.problem = -teaching.teaching_trials
        self.problems = problems
        self.on_problem = on_problem
        #: where pre-teaching trials start: a stream apart from the world's, which the
        #: problems draw from, so that problem k starts on the same cell in every condition
        self.trial_starts = trial_starts
        self.load = load or LoadConfig()
        #: the running load, read only by the ``metric`` events of a full recording (kept
        #: there alone: every state change updates it, on the scheduler's hottest path)
        self.tally: _LoadTally | None = _LoadTally() if recorder.full else None
        self.totals = _Counts()  # over the session, for the running load metrics
        self.mode: str | None = None
        self.timing = teaching.timing
        self._pre = self.timing is Timing.PRE  # (asked at every state change: see _AWAY above)
        self.state: TeacherState | None = None
        self.present = self.timing is not Timing.NONE
        self.attending = True
        self.busy: TeacherState | None = None
        self.used = 0  # answered requests or interventions so far
        self._budgeted = self.timing in (Timing.PASSIVE, Timing.ANYTIME)
        #: answered requests or interventions the policy may use (no limit without a budget)
        self._budget = teaching.budget if self._budgeted else math.inf
        self.pending: _Intervention | None = None
        #: the teacher's reaction to a wrong move, while it runs (its timeout; see _watch_move)
        self._reaction: simpy.Timeout | None = None
        self.mailbox = simpy.Store(env)
        self.gone = env.event()
        self.attention_changed = env.event()
        self._requests = 0
        self._counts = _Counts()
        self._last_stats = learner.stats()
        self._start_cell = -1
        self._resetting = False
        #: a live person (study.teachers.joystick): moves are waited for, not drawn
        self.live = bool(getattr(teacher, "live", False))
        self.open_request: _Request | None = None  # the request on screen (passive)
        #: the last request missed, until the next one is raised (a move meanwhile is late)
        self.missed_request: _Request | None = None
        self.paused = False
        self._resumed = env.event()
        self._paused_s = 0.0  # the clock time spent paused, pauses that ended
        self._paused_since = 0.0
        self._last_move_s = 0.0
        self._trace = learner.new_trace(world.max_steps) if recorder.full else None
        self.robot: simpy.Process | None = None
        #: how a problem without a teacher runs (a generator function of problem and mode)
        self.alone = self.alone_compiled

    # --- lifecycle --------------------------------------------------------------------

    def start(self) -> simpy.Process:
        """Create the processes; return the robot's (the session ends when it does)."""
        self.robot = self.env.process(self._robot())
        if self.present:
            self._set_state()
            self._ready(True)
            self.env.process(self._availability())
            if self._budgeted and not self.live:
                self.env.process(self._attention())
            if self.timing is Timing.PASSIVE:
                self.env.process(self._responder())
            if self.timing is Timing.ANYTIME and self.live:
                self.env.process(self._live_interventions())
        else:
            self._set_state()
        return self.robot

    def run(self) -> None:
        """Run the whole session."""
        robot = self.start()
        self.env.run(until=robot)

    def pause(self, why: str) -> None:
        """Hold the robot at its next step (the clock goes on; the pause is recorded)."""
        if not self.paused:
            self.paused = True
            self._paused_since = self.env.now
            self.recorder.emit("control", detail=f"pause ({why})")

    def resume(self, why: str) -> None:
        """Let the robot go on."""
        if self.paused:
            self.paused = False
            self._paused_s += self.env.now - self._paused_since
            self.recorder.emit("control", detail=f"resume ({why})")
            resumed, self._resumed = self._resumed, self.env.event()
            resumed.succeed()

    def set_attending(self, attending: bool) -> None:
        """A live person's attention as the window observes it (focus gained or lost)."""
        if attending != self.attending:
            self.attending = attending
            self._set_state()
            changed, self.attention_changed = self.attention_changed, self.env.event()
            changed.succeed()

    @property
    def paused_s(self) -> float:
        """Clock time spent paused so far, the pause in progress included."""
        ongoing = self.env.now - self._paused_since if self.paused else 0.0
        return self._paused_s + ongoing

    @property
    def taught(self) -> int:
        """Taught steps so far, the problem in progress included."""
        return self.totals.taught + self._counts.taught

    def _held(self):
        """Wait while the session is paused."""
        while self.paused:
            try:
                yield self._resumed
            except simpy.Interrupt as interrupt:
                # An intervention that raced the pause (a move taken just before it): kept,
                # and taken over at the first step after the pause (see _anytime_step).
                self.pending = interrupt.cause

    @property
    def engaged(self) -> bool:
        """The teacher is there and the policy may still use them."""
        return self.present and self.used < self._budget

    def _leave(self, why: str) -> None:
        if not self.present:
            return
        self.present = False
        self.busy = None
        self._ready(False)
        self.recorder.emit("teacher_gone", detail=why)
        self._set_state()
        self._emit_load()
        if not self.gone.triggered:
            self.gone.succeed()

    def _availability(self):
        yield self.env.timeout(self.clock.available_s) | self.gone
        self._leave("time")

    # --- the teacher's state timeline --------------------------------------------------

    def _base_state(self) -> TeacherState:
        if not self.present:
            return _AWAY
        if self._pre:
            return self.busy or _WATCHING
        if not self.attending and (self.busy is None or self.busy is _WAITING):
            return _AWAY  # looking away, also while the robot resets
        if self.busy is not None:
            return self.busy
        return _WATCHING if self.attending else _AWAY

    def _set_state(self) -> None:
        """Record the teacher's state if it changed (it follows from presence, attention and
        what the teacher is busy with)."""
        state = self._base_state()
        if state is not self.state:
            self.state = state
            # (``_value_`` is the member's plain attribute: ``.value`` is a descriptor call, and
            # a table keyed by members would hash them with Enum's own Python __hash__)
            value = state._value_
            if self.tally is not None:
                self.tally.move_to(value, self.env.now)
            self.recorder.state_event(value)

    def _ready(self, on: bool) -> None:
        if self.tally is not None:
            self.tally.advance(self.env.now)
            self.tally.ready = on
        self.recorder.emit("ready", on=on)

    def _emit_load(self) -> None:
        """The teacher's load so far, as ``metric`` events (the running view of the load)."""
        if self.tally is None:  # (kept by full recordings only)
            return
        self.tally.advance(self.env.now)
        # The shares of the window the teacher committed, as in the load table: the index
        # grows to the table's (a share of the time so far stood at 0.5 for anyone engaged
        # throughout, with equal weights); an endless window: of the time so far.
        window = self.clock.available_s
        if math.isinf(window):
            window = self.env.now
        spent = self.tally.spent
        *_, load_index = load_shares(self.load, window, spent["teaching"], self.tally.vigilance,
                                     spent["waiting"], empty=0.0)
        so_far = self.totals + self._counts  # (the teacher may leave in mid-problem)
        for name, value in (("teach_count", so_far.taught), ("teaching_s", spent["teaching"]),
                            ("vigilance_s", self.tally.vigilance),
                            ("waiting_s", spent["waiting"]), ("requests", so_far.requests),
                            ("answered", so_far.answered), ("missed", so_far.missed),
                            ("interventions", so_far.interventions),
                            ("load_index", load_index)):
            self.recorder.emit("metric", detail=name, value=float(value))

    def _set_mode(self, mode: str) -> None:
        if mode != self.mode:
            self.mode = mode
            self.recorder.emit("mode", detail=mode)

    def _busy(self, state: TeacherState | None) -> None:
        if self.present:
            self.busy = state
            self._set_state()

    def _attention(self):
        watching = True
        while self.present:
            dwell = self.teacher.attention_dwell(watching)
            if math.isinf(dwell):
                return
            yield self.env.timeout(dwell) | self.gone
            if not self.present:
                return
            watching = not watching
            self.attending = watching
            self._set_state()
            changed, self.attention_changed = self.attention_changed, self.env.event()
            changed.succeed()

    # --- the robot ------------------------------------------------------------------------

    def _wait(self, delay: float, takeover: bool):
        """Wait on the clock; an intervention meanwhile is kept in ``pending``.

        With ``takeover`` the wait ends at the intervention (the teacher takes the step over);
        returns whether it did.
        """
        if self._jumps and self.env.jump(delay):
            return False  # nothing was due meanwhile, so no intervention either
        end = self.env.now + delay
        while True:
            try:
                yield self.env.timeout(delay)
                return False
            except simpy.Interrupt as interrupt:
                # No yield in here: a second interrupt during one would kill the process.
                self.pending = interrupt.cause
                if takeover:
                    return True
            delay = end - self.env.now
            if delay <= 0:
                return False

    def _robot(self):
        if self.timing is Timing.PRE:
            trials = self.teaching.trials
            for trial in range(trials):
                if not self.present:
                    break
                yield from self._problem(trial - trials, "teach", Mode.TEACH, self._trial_step)
            self._leave("trials")
        # who acts each step of a problem with an engaged teacher (none: the learner alone)
        taught_step = {Timing.PASSIVE: self._passive_step,
                       Timing.ANYTIME: self._anytime_step}.get(self.timing)
        for problem in range(self.problems):
            mode, phase = _ALTERNATION[problem % 2]
            if taught_step is not None and self.engaged:
                yield from self._problem(problem, phase, mode, taught_step)
            else:
                yield from self.alone(problem, mode)

    def reset_robot(self):
        """Put the animat on its next start: ``reset_s`` on the clock.

        An engaged teacher who is watching waits (blocked on the system) meanwhile; one who is
        reacting to a move goes on, and their intervention comes to nothing.
        """
        if self.present and (self._pre or self.busy is None):
            self._busy(_WAITING)
        self._resetting = True
        yield from self._wait(self.clock.reset_s, takeover=False)
        self._resetting = False
        if self.busy is _WAITING and not self._pre:
            # (a pre-teaching teacher stays waiting until the trial's first step)
            self._busy(None)

    def _problem(self, problem: int, phase: str, mode: Mode, step):
        """A problem stepped on the clock, with ``step`` deciding who acts each step."""
        self.recorder.problem = problem
        yield from self.reset_robot()
        start_s = self.env.now
        self._counts = _Counts()
        self.learner.begin_problem(mode)
        if self.teacher is not None:
            self.teacher.reset()
        self.world.reset(self.world.draw_start(self.trial_starts if problem < 0 else None))
        self._set_mode("teaching" if mode is Mode.TEACH else "autonomous")
        self._start_cell = self.world.cell
        while True:
            if self.paused:
                yield from self._held()
            terminated, truncated = yield from step(problem)
            self.recorder.step += 1
            if terminated or truncated:
                break
        c = self._counts
        self.finish_problem(ProblemRecord(problem, phase, self.world.steps, terminated,
                                   self.learner.end_problem(), start_s, self.env.now, c.taught,
                                   c.requests, c.answered, c.missed, c.interventions))

    def finish_problem(self, record: ProblemRecord) -> None:
        """Complete a problem's record with the population, log its end, and hand it on."""
        learner = self.learner
        macro, micro = learner.origin_counts()
        record.macro, record.micro = learner.macro_size, learner.micro_size
        record.taught_macro, record.taught_micro = macro[_TAUGHT], micro[_TAUGHT]
        record.descended_macro, record.descended_micro = macro[_DESCENDED], micro[_DESCENDED]
        totals = self.totals
        totals.taught += record.taught
        totals.requests += record.requests
        totals.answered += record.answered
        totals.missed += record.missed
        totals.interventions += record.interventions
        # The problem's counts are in the totals now: cleared here rather than at the next
        # problem's start, so that totals + counts never counts a problem twice (during the
        # reset in between, as the live window shows them).
        self._counts = _Counts()
        if self.recorder.full:
            stats = learner.stats()
            last = self._last_stats
            self._last_stats = stats
            self.recorder.emit(
                "problem_end", detail=record.phase, cell=self._start_cell, steps=record.steps,
                food=record.food,
                value=record.system_error, taught=record.taught, requests=record.requests,
                answered=record.answered, missed=record.missed,
                interventions=record.interventions, start_s=record.start_s, macro=record.macro,
                micro=record.micro, taught_macro=record.taught_macro,
                descended_macro=record.descended_macro, taught_micro=record.taught_micro,
                descended_micro=record.descended_micro, covered=stats.covered - last.covered,
                ga_runs=stats.ga_runs - last.ga_runs, deleted=stats.deleted - last.deleted,
                subsumed=stats.subsumed - last.subsumed)
            if self.present:
                self._emit_load()
        self.on_problem(record)

    def begin_alone(self, problem: int):
        """The start of a problem without a teacher, whichever path runs it: the robot reset,
        its start cell drawn, the mode autonomous; returns the start time and cell."""
        self.recorder.problem = problem
        yield from self.reset_robot()
        start = self.world.draw_start()
        self._set_mode("autonomous")
        self._start_cell = start
        return self.env.now, start

    def alone_compiled(self, problem: int, mode: Mode):
        """A problem without a teacher: one compiled call, the clock moved by its steps."""
        start_s, start = yield from self.begin_alone(problem)
        steps, cell, error = self.learner.run_problem(
            self.world.tables, start, mode, self.world.max_steps, FOOD_REWARD, self._trace)
        self.world.cell, self.world.steps = cell, steps
        if self._trace is not None:
            self.recorder.trace(self._trace, start_s=start_s, step_s=self.clock.step_s)
        self.recorder.step += steps
        yield from self._wait(steps * self.clock.step_s, takeover=False)
        self.finish_problem(ProblemRecord(problem, mode.name.lower(), steps,
                                   bool(self.world.tables.food[cell]), error, start_s,
                                   self.env.now))

    def alone_paced(self, problem: int, mode: Mode):
        """A problem without a teacher stepped on the clock, every step ``step_s`` and
        recorded (what a person watches in a live session), not in one compiled call: the
        same learning, at the clock's pace."""
        yield from self._problem(problem, mode.name.lower(), mode,
                                 lambda problem: self._own_move())

    def _move(self, action: int, who: str = "learner"):
        """Execute ``action`` in the world and reinforce; return (terminated, truncated)."""
        learner = self.learner
        learner.act(action)
        cell, full = self.world.cell, self.recorder.full
        # (the observation is a property read, and only the step event needs it)
        observation = self.world.observation if full else None
        _, reward, terminated, truncated = self.world.step(action)
        if full:
            self.recorder.step_event(cell=cell, observation=observation, action=action, who=who,
                                     reward=reward, moved_to=self.world.cell,
                                     prediction=learner.prediction_array,
                                     covered=learner.covered)
        learner.reward(reward, terminated)
        return terminated, truncated

    def _situation(self, problem: int) -> Situation:
        return Situation(cell=self.world.cell, observation=self.world.observation,
                         decision=self.learner.decide(), problem=problem, step=self.world.steps,
                         time_s=self.env.now)

    def _taught_move(self, action: int, problem: int, release: bool = True):
        """The teacher operates this step: a taught move that lasts ``step_s``.

        Without ``release`` the teacher stays ``teaching`` until their next state (a trial's
        next step or reset), so the timeline has no zero-length ``watching`` in between.
        """
        self.learner.teach(action)
        self.recorder.emit("taught", action=action, decision=self.learner.decide(),
                           cell=self.world.cell)
        self._counts.taught += 1
        self._busy(_TEACHING)
        # The robot moves at once (a person sees their input take effect within a frame) and
        # the step lasts step_s, the teacher operating all along.
        result = self._move(action, "teacher")
        yield from self._wait(self.clock.step_s, takeover=False)
        if release:
            self._busy(None)
        return result

    def _own_move(self):
        """The robot senses its cell (covering what no rule matches) and acts on its own rules
        for ``step_s``."""
        self.learner.sense(self.world.observation, cover=True)
        action = self.learner.decide()
        yield from self._wait(self.clock.step_s, takeover=False)
        if self.live:  # (as in _anytime_step)
            self._last_move_s = self.env.now
        return self._move(action)

    # --- pre-teaching ---------------------------------------------------------------------

    def _trial_step(self, problem: int):
        self.learner.sense(self.world.observation)
        if not self.present:  # the teacher's time ran out mid-trial: the robot goes on alone
            return (yield from self._own_move())
        self._busy(_RESPONDING)
        if self.live:
            instruction = yield from self._live_move(self.gone)
            if instruction is not None and not self.present:
                # the move came as the teacher's time ran out: it teaches nothing
                self.recorder.emit("input", action=instruction, detail="late")
                instruction = None
        else:
            yield from self._wait(self.teacher.reaction_time(Cue.STEP, True), takeover=False)
            instruction = self.teacher.instruct(self._situation(problem))
        if instruction is None or not self.present:
            self._busy(None)
            return (yield from self._own_move())
        self.recorder.emit("input", action=instruction)
        return (yield from self._taught_move(instruction, problem, release=False))

    # --- passive teaching -----------------------------------------------------------------

    def _needs_help(self) -> str | None:
        """The trigger that fires for the sensed state, if any."""
        trigger = self.teaching.trigger
        if trigger is Trigger.ALWAYS:
            return "always"
        empty = self.learner.matched_before_covering == 0
        unsure = self.learner.confidence < self.teaching.confidence
        if trigger in (Trigger.EMPTY_MATCH_SET, Trigger.EITHER) and empty:
            return "empty_match_set"
        if trigger in (Trigger.LOW_CONFIDENCE, Trigger.EITHER) and unsure:
            return "low_confidence"
        return None

    def _passive_step(self, problem: int):
        observation = self.world.observation
        self.learner.sense(observation, cover=False)
        trigger = self._needs_help() if self.engaged else None
        if trigger is not None:
            answer = yield from self._ask(trigger)
            if answer is not None:
                return (yield from self._taught_move(answer, problem))
        return (yield from self._own_move())

    def _ask(self, trigger: str):
        self._requests += 1
        self._counts.requests += 1
        request = _Request(self._requests, self.env.now, self.env.event(), self.env.event())
        self.recorder.emit("request", request=request.number, trigger=trigger,
                           cell=self.world.cell)
        self.mailbox.put(request)
        self.open_request = request
        self.missed_request = None
        # The patience runs on the session clock but stops while the session is paused (the
        # window holds the person's moves then): the request waits out the pause and then the
        # rest of its patience.
        deadline = self.env.now + self.teaching.patience_s
        paused_before = self.paused_s
        while True:
            if self.paused:
                yield request.reply | self._resumed
            else:
                remaining = deadline + (self.paused_s - paused_before) - self.env.now
                if remaining <= 0:
                    break
                yield request.reply | self.env.timeout(remaining)
            if request.reply.triggered:
                break
        self.open_request = None
        if request.reply.triggered:
            self._counts.answered += 1
            return request.reply.value
        request.open = False
        request.closed.succeed()
        if not self.present and request.reason in ("unnoticed", "slow"):
            # the teacher's time ran out before they saw it, or while they reacted (a lapse or
            # a decline before that stays what it was: it is the teacher's own)
            request.reason = "gone"
        self._counts.missed += 1
        self.missed_request = request
        self.recorder.emit("miss", request=request.number, detail=request.reason)
        return None

    def _responder(self):
        """The teacher's side of passive teaching: notice, react, answer."""
        cue = Cue.AUDIBLE if self.teaching.cue is CueKind.AUDIBLE else Cue.VISUAL
        while True:
            get = self.mailbox.get()
            yield get | self.gone
            if not get.triggered:
                return
            request = get.value
            if self.live:
                yield from self._live_answer(request)
                continue
            while request.open and self.present and cue is Cue.VISUAL and not self.attending:
                # a visual cue needs eyes on the screen
                yield self.attention_changed | request.closed | self.gone
            if not request.open or not self.engaged:
                continue
            if not self.teacher.notices(cue, self.env.now):
                request.reason = "lapse"
                continue
            request.noticed = True
            request.reason = "slow"
            watching = self.attending
            self._busy(_RESPONDING)
            yield self.env.timeout(self.teacher.reaction_time(cue, watching))
            if not self.present:
                continue
            if request.open and self.engaged:
                action = self.teacher.instruct(self._situation(self.recorder.problem))
                self.recorder.emit("input", action=action,
                                   detail=None if action is not None else "declined")
                if action is None:
                    request.reason = "declined"
                    self._busy(None)
                    continue
                request.open = False
                self.used += 1
                self.recorder.emit("answer", request=request.number, action=action,
                                   latency_s=self.env.now - request.raised)
                request.reply.succeed(action)
                self.busy = None  # the robot sets TEACHING for the taught move itself
                if not self.engaged:
                    self.env.process(self._release_after_teaching())
            else:
                self.recorder.emit("input", action=None, detail="late")
                self._busy(None)

    def _live_move(self, *until: simpy.Event):
        """The person's next move, or None when one of ``until`` comes first.

        A wait given up is withdrawn from the teacher: a move after it finds nobody waiting and
        the window records it, instead of it answering a wait that is over.
        """
        moved = self.teacher.next_move(self.env)
        yield self.env.any_of([moved, *until])
        if moved.triggered:
            return moved.value
        self.teacher.cancel(moved)
        return None

    def _live_answer(self, request: _Request):
        """A person answers a request with their next move, if it comes in time."""
        action = yield from self._live_move(request.closed, self.gone)
        if action is None:
            return
        if not request.open or not self.engaged:
            # the move came in the same instant as the miss (or the end of the teacher's time)
            self.recorder.emit("input", action=action, detail="late")
            return
        request.noticed = True
        self.recorder.emit("input", action=action)
        request.open = False
        self.used += 1
        self.recorder.emit("answer", request=request.number, action=action,
                           latency_s=self.env.now - request.raised)
        request.reply.succeed(action)
        if not self.engaged:
            self.env.process(self._release_after_teaching())

    def _live_interventions(self):
        """A person steps in whenever they push a direction while the robot acts alone."""
        while self.engaged:
            action = yield from self._live_move(self.gone)
            if action is None:
                return
            if not self.engaged:  # the budget ran out meanwhile (its last move is under way)
                self.recorder.emit("input", action=action, detail="unused")
                return
            if self.busy is None and self.robot is not None and self.robot.is_alive and \
                    not self._resetting:
                self._busy(_RESPONDING)
                self.robot.interrupt(_Intervention(self._last_move_s, action))
            else:
                self.recorder.emit("input", action=action, detail="unused")

    def _release_after_teaching(self):
        """The budget is used: the teacher leaves once the last taught move is done."""
        yield self.env.timeout(self.clock.step_s)
        self._leave("budget")

    # --- anytime teaching -----------------------------------------------------------------

    def _anytime_step(self, problem: int):
        if self.pending is not None:  # an intervention kept over a pause (see _held)
            # it acts on the cell the robot is in now: sensed afresh (the last sensing was
            # the step before the pause, since rewarded)
            self.learner.sense(self.world.observation, cover=False)
            return (yield from self._take_over(problem))
        cell = self.world.cell
        # Sensed without covering, as for every step a teacher may take over (docs/ics.md):
        # the robot covers the same match set only once the move turns out to be its own.
        self.learner.sense(self.world.observation, cover=False)
        action = self.learner.decide()
        # The hot path of anytime teaching: the step passes at once when nothing is due
        # meanwhile, or is one plain timeout (no _wait generator).
        if not (self._jumps and self.env.jump(self.clock.step_s)):
            # A reaction of the teacher due within the step with nothing before it is the next
            # event, and its callback (_intervene) would interrupt this step for the take-over.
            # The robot takes the reaction itself and goes on to the take-over: no interrupt
            # thrown into the step, no step timeout left dead. Only where _intervene would
            # interrupt: the teacher engaged, the reaction in its move's problem.
            reaction = self._reaction
            if (reaction is not None and self._jumps and self.engaged
                    and self._in_its_problem(reaction.value)
                    and self.env.take(reaction, self.clock.step_s)):
                self._reaction = None
                self.pending = reaction.value
                return (yield from self._take_over(problem))
            try:
                yield self.env.timeout(self.clock.step_s)
            except simpy.Interrupt as interrupt:
                # No yield in here (as in _wait): the take-over comes after the handler.
                self.pending = interrupt.cause  # the teacher takes this step over
            if self.pending is not None:
                return (yield from self._take_over(problem))
        self.learner.cover()
        if self.live:  # (the time of the last own move: only live interventions read it)
            self._last_move_s = self.env.now
        terminated, truncated = self._move(action)
        if not (terminated or truncated):  # a move that ended its problem is not judged
            self._watch_move(cell, action)
        return terminated, truncated

    def _in_its_problem(self, intervention: _Intervention) -> bool:
        """Whether a simulated teacher's reaction lands in the problem of the move it
        corrects: not in the reset after it, nor in a later problem."""
        return not self._resetting and intervention.problem == self.recorder.problem

    def _take_over(self, problem: int):
        """An intervention acts on the state it finds: the robot's current, sensed cell."""
        intervention, self.pending = self.pending, None
        if not self.present:  # the teacher's time ran out while reacting
            return (yield from self._own_move())
        if intervention.action is not None:
            instruction = intervention.action
        else:
            instruction = self.teacher.instruct(self._situation(problem))
        self.recorder.emit("input", action=instruction,
                           detail=None if instruction is not None else "declined")
        if instruction is None:
            self._busy(None)
            return (yield from self._own_move())
        self.used += 1
        self._counts.interventions += 1
        self.recorder.emit("intervention", action=instruction,
                           latency_s=self.env.now - intervention.seen, cell=self.world.cell)
        result = yield from self._taught_move(instruction, problem)
        if not self.engaged:
            self._leave("budget")
        return result

    def _watch_move(self, cell: int, action: int) -> None:
        """The teacher judges the move just made; a wrong one seen starts an intervention."""
        if self.busy is not None or not self.attending or not self.engaged:
            return
        if not self.teacher.judges_wrong(cell, action):
            return
        if not self.teacher.notices(_MOVE, self.env.now):
            return
        self._busy(_RESPONDING)
        # The reaction time runs as one timeout whose callback steps in (no process needed).
        reacted = self.env.timeout(self.teacher.reaction_time(_MOVE, True),
                                   value=_Intervention(self.env.now,
                                                       problem=self.recorder.problem))
        reacted.callbacks.append(self._intervene)
        self._reaction = reacted

    def _intervene(self, reacted: simpy.Event) -> None:
        self._reaction = None
        if not self.present:
            return  # the teacher's time ran out while reacting: nothing comes of it
        if not self._in_its_problem(reacted.value):
            # The problem of the wrong move is over (the robot resets for the next one, or
            # is in it already): nothing is left to correct.
            self.recorder.emit("input", action=None, detail="void")
            self._busy(_WAITING if self._resetting else None)
        elif self.engaged and self.robot is not None and self.robot.is_alive:
            self.robot.interrupt(reacted.value)
        else:
            self._busy(None)


# ------------------------------------------------------------------------------------------
# load, from the recorded events


@dataclass(frozen=True, slots=True)
class LoadMetrics:
    """The teacher's load over their part of a session (docs/load-model.md)."""

    window_s: float
    teach_count: int
    teaching_trials: int
    teaching_s: float
    input_events: int
    waiting_s: float
    vigilance_s: float
    responding_s: float
    watching_s: float
    requests: int
    answered: int
    missed: int
    interventions: int
    latency_mean_s: float
    latency_p95_s: float
    physical: float
    mental: float
    load_index: float

    def as_dict(self) -> dict:
        """The metrics as a plain dict (one row of the load table)."""
        return {name: getattr(self, name) for name in self.__slots__}


def _stretches(times: np.ndarray, end: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each entry of a timeline lasts until the next one, the last until ``end``, all cut at
    ``end``: returns the starts and stops of the stretches that are not empty, and which
    entries they belong to (a mask)."""
    starts = np.asarray(times, dtype=np.float64)
    stops = np.empty_like(starts)
    stops[:-1] = starts[1:]
    stops[-1:] = end
    np.minimum(stops, end, out=stops)
    kept = stops > starts
    return starts[kept], stops[kept], kept


def _in_order_sum(values: np.ndarray, start: float = 0.0) -> float:
    """``start`` plus ``values`` added one by one in their order - the float a Python loop of
    ``+=`` gives (a cumulative sum is sequential; ``np.sum`` adds pairwise, and Python 3.12's
    ``sum()`` compensates, so either could differ in the last bits from the tables so far)."""
    if values.size == 0:
        return start
    return float(np.cumsum(np.concatenate(([start], values)))[-1])


#: pairs of intervals :func:`_overlap` compares at a time (bounds its memory)
_OVERLAP_PAIRS = 1 << 20


def _overlap(starts: np.ndarray, stops: np.ndarray, other_starts: np.ndarray,
             other_stops: np.ndarray) -> float:
    """The total time two sets of intervals overlap, every pair's overlap added in order (each
    interval of the first set with every one of the second)."""
    total = 0.0
    rows = max(1, _OVERLAP_PAIRS // max(1, other_starts.size))
    for first in range(0, starts.size, rows):
        chunk = slice(first, first + rows)
        shared = (np.minimum(stops[chunk, None], other_stops[None, :])
                  - np.maximum(starts[chunk, None], other_starts[None, :]))
        total = _in_order_sum(np.maximum(shared, 0.0).ravel(), total)
    return total


def log_end(events: pd.DataFrame) -> float:
    """When a session's log ends: its ``session_end`` event, or its last event for a log cut
    short."""
    ends = events.loc[events["kind"] == "session_end", "sim_time"]
    return float(ends.iloc[-1] if len(ends) else events["sim_time"].max())


def load_shares(weights: LoadConfig, window: float, teaching_s: float, vigilance_s: float,
                waiting_s: float, *, empty: float) -> tuple[float, float, float]:
    """Physical load (teaching time) and mental load (vigilance and waiting) as shares of the
    window, and their weighted index; ``empty`` for both shares of an empty window."""
    if window > 0:
        physical, mental = teaching_s / window, (vigilance_s + waiting_s) / window
    else:
        physical = mental = empty
    return physical, mental, weights.w_physical * physical + weights.w_mental * mental


#: the event table's columns that :func:`load_metrics` reads
LOAD_EVENT_COLUMNS = ("seq", "kind", "sim_time", "state", "on", "latency_s", "problem")
#: the teacher's states, in the order of the codes :func:`load_metrics` gives them
_STATE_NAMES = tuple(state.value for state in TeacherState)
#: the kinds :func:`load_metrics` counts, in the order of their codes
_LOAD_KINDS = ("teacher_state", "ready", "answer", "intervention", "taught", "input",
               "request", "miss")


@dataclass(frozen=True)
class _Timeline:
    """The columns of an event table that the load is computed from, as arrays in the order
    of ``seq``: the kinds and states as codes (the index in :data:`_LOAD_KINDS` and
    :data:`_STATE_NAMES`; -1: null or none of them)."""

    kinds: np.ndarray
    times: np.ndarray
    states: np.ndarray
    on: np.ndarray
    """As recorded (a frame's as objects): only the ready events' are read and made booleans,
    so that a missing value (NA) of another row does no harm."""
    latencies: np.ndarray
    problems: np.ndarray
    state_values: Callable[[np.ndarray], list]
    """The recorded states of the rows a mask selects (to name unknown ones)."""

    @classmethod
    def of_frame(cls, events: pd.DataFrame) -> _Timeline:
        """From a DataFrame, whatever the dtypes it was read or built with."""
        events = events[list(LOAD_EVENT_COLUMNS)].sort_values("seq")

        def codes(name: str, values: tuple[str, ...]) -> np.ndarray:
            return pd.Index(values).get_indexer(events[name].to_numpy(dtype=object))

        state_values = events["state"].to_numpy(dtype=object)
        return cls(kinds=codes("kind", _LOAD_KINDS),
                   times=events["sim_time"].to_numpy(dtype=np.float64, na_value=np.nan),
                   states=codes("state", _STATE_NAMES),
                   on=events["on"].to_numpy(dtype=object),
                   latencies=events["latency_s"].to_numpy(dtype=np.float64, na_value=np.nan),
                   problems=events["problem"].to_numpy(dtype=object),
                   state_values=lambda mask: list(state_values[mask]))

    @classmethod
    def of_table(cls, events: pa.Table) -> _Timeline:
        """From an Arrow table, as a session's closing has it: the strings made codes in
        compiled code (pandas' object and string columns, compared per kind and per state,
        cost several times that on long sessions)."""
        events = in_order(events)

        def array(name: str, kind: pa.DataType, fill) -> np.ndarray:
            # (cast: a table in other types - large strings, dictionaries, integer times -
            # reads as one in the event schema's; a cast to the same type costs nothing)
            column = pc.fill_null(events.column(name).cast(kind), fill)
            return column.to_numpy(zero_copy_only=False)

        def codes(name: str, values: tuple[str, ...]) -> np.ndarray:
            found = pc.index_in(events.column(name).cast(pa.string()),
                                value_set=pa.array(values, pa.string()))
            return pc.fill_null(found, -1).to_numpy(zero_copy_only=False)

        return cls(kinds=codes("kind", _LOAD_KINDS),
                   times=array("sim_time", pa.float64(), np.nan),
                   states=codes("state", _STATE_NAMES), on=array("on", pa.bool_(), False),
                   latencies=array("latency_s", pa.float64(), np.nan),
                   problems=events.column("problem").to_numpy(zero_copy_only=False),
                   state_values=lambda mask: list(events.column("state").to_numpy(
                       zero_copy_only=False)[mask]))


def load_metrics(events: pd.DataFrame | pa.Table, *, available_s: float,
                 session_end: float | None = None,
                 weights: LoadConfig | None = None) -> LoadMetrics:
    """The load metrics of one session, computed from its event table alone: a DataFrame or an
    Arrow table with the columns :data:`LOAD_EVENT_COLUMNS`, rows in any order.

    The window is the teacher's availability, cut at the session's end (``session_end``, by
    default the time of the log's ``session_end`` event, or its last event for a log cut
    short): every duration is the time spent in a state within it; the shares divide by its
    length.
    """
    weights = weights or LoadConfig()
    if isinstance(events, pa.Table):
        if session_end is None:
            session_end = log_end(events.select(["kind", "sim_time"]).to_pandas())
        timeline = _Timeline.of_table(events)
    else:
        if session_end is None:
            session_end = log_end(events)
        timeline = _Timeline.of_frame(events)
    window = min(available_s, session_end)

    def of_kind(*names: str) -> np.ndarray:
        return np.isin(timeline.kinds, [_LOAD_KINDS.index(name) for name in names])

    is_state = of_kind("teacher_state")
    starts, stops, kept = _stretches(timeline.times[is_state], window)
    spent_in = timeline.states[is_state][kept]
    if (spent_in < 0).any():
        where = np.flatnonzero(is_state)[kept][spent_in < 0]
        unknown = set(map(str, timeline.state_values(where)))
        raise ValueError(f"teacher_state event(s) with unknown state {sorted(unknown)}"
                         f"; known: {', '.join(sorted(_STATE_NAMES))}")
    lasted = stops - starts
    spent = {name: _in_order_sum(lasted[spent_in == code])
             for code, name in enumerate(_STATE_NAMES)}
    is_ready = of_kind("ready")
    ready_starts, ready_stops, ready_kept = _stretches(timeline.times[is_ready], window)
    on = timeline.on[is_ready][ready_kept].astype(bool)
    alert = ((spent_in == _STATE_NAMES.index("watching"))
             | (spent_in == _STATE_NAMES.index("responding")))
    vigilance = _overlap(starts[alert], stops[alert], ready_starts[on], ready_stops[on])
    latencies = timeline.latencies[of_kind("answer", "intervention")]
    latencies = latencies[~np.isnan(latencies)]
    is_taught = of_kind("taught")
    teaching_s = spent["teaching"]
    physical, mental, load_index = load_shares(weights, window, teaching_s, vigilance,
                                               spent["waiting"], empty=math.nan)
    return LoadMetrics(
        window_s=window,
        teach_count=int(is_taught.sum()),
        teaching_trials=int(pd.Series(timeline.problems[is_taught]).nunique()),
        teaching_s=teaching_s,
        input_events=int(of_kind("input").sum()),
        waiting_s=spent["waiting"],
        vigilance_s=vigilance,
        responding_s=spent["responding"],
        watching_s=spent["watching"],
        requests=int(of_kind("request").sum()),
        answered=int(of_kind("answer").sum()),
        missed=int(of_kind("miss").sum()),
        interventions=int(of_kind("intervention").sum()),
        latency_mean_s=float(latencies.mean()) if latencies.size else math.nan,
        latency_p95_s=float(np.percentile(latencies, 95)) if latencies.size else math.nan,
        physical=physical,
        mental=mental,
        load_index=load_index,
    )
