"""Teaching settings of a condition, and a teaching trial driven through the step API.

The timings of the paper (section 3.4), each run by the load model's scheduler
(``study/load_model.py``):

* ``none``: plain XCS, no teacher;
* ``pre``: ``trials`` teaching trials in teaching mode first, then the teacher leaves;
* ``passive``: the robot asks when it has no effective rule (``trigger``) and waits up to
  ``patience_s``; at most ``budget`` answered requests;
* ``anytime``: the teacher watches and steps in on a wrong move; at most ``budget``
  interventions.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import ClassVar

import numpy as np

from study.errors import ConfigError, StudyError
from study.ics import XCS, Mode
from study.teachers import (
    HumanFactors,
    NoisyOracleTeacher,
    OracleTeacher,
    ScriptedTeacher,
    SimulatedHumanTeacher,
    Situation,
    Teacher,
)
from study.world import Woods, WorldTables


class Timing(enum.Enum):
    """When the teacher teaches."""

    NONE = "none"
    PRE = "pre"
    PASSIVE = "passive"
    ANYTIME = "anytime"


class Trigger(enum.Enum):
    """When a passive-teaching robot has no effective rule and asks."""

    EMPTY_MATCH_SET = "empty_match_set"  #: nothing matches before covering (the paper's reading)
    LOW_CONFIDENCE = "low_confidence"  #: the chosen action's share of [M]'s fitness is low
    EITHER = "either"  #: either of the two
    ALWAYS = "always"  #: every step (for tests and teacher-driven sessions)


class CueKind(enum.Enum):
    """How a request is signalled."""

    VISUAL = "visual"  #: on screen: the teacher must be watching to notice
    AUDIBLE = "audible"  #: with a sound: noticed from away too, but later


class TeacherKind(enum.Enum):
    """Which simulated teacher."""

    ORACLE = "oracle"
    NOISY_ORACLE = "noisy_oracle"
    SCRIPTED = "scripted"
    HUMAN = "human"  #: the oracle's knowledge with a person's timing (study.teachers.human)
    JOYSTICK = "joystick"  #: a live person (``study live``); simulated runs refuse it
    REPLAY = "replay"  #: re-applies a recorded session's teaching (``session`` names it)


@dataclass(frozen=True, kw_only=True, slots=True)
class TeacherConfig:
    """The simulated teacher of a condition."""

    kind: TeacherKind = TeacherKind.ORACLE
    """``oracle`` (shortest paths), ``noisy_oracle`` (a share of wrong moves), ``scripted``,
    ``human`` (the oracle's knowledge with a person's timing), ``joystick`` (a person at the
    controls, ``study live`` only) or ``replay`` (a recorded session's teaching)."""
    label: str = ""
    """The teacher's name in tables and figures (a ``[teachers.NAME]`` preset sets it)."""
    error_rate: float = 0.1
    """Share of wrong moves of the noisy oracle."""
    moves: tuple[int, ...] = ()
    """The scripted teacher's moves, one per request (then it declines)."""
    human: HumanFactors = field(default_factory=HumanFactors)
    """Reaction times, lapses, attention, vigilance and move errors of the ``human`` teacher."""
    session: str = ""
    """The ``replay`` teacher's recorded session (a session folder or its event table)."""

    #: the settings that one kind of teacher alone reads (the rest apply to every kind)
    KIND_OF_KEY: ClassVar[dict[str, TeacherKind]] = {
        "error_rate": TeacherKind.NOISY_ORACLE, "moves": TeacherKind.SCRIPTED,
        "human": TeacherKind.HUMAN, "session": TeacherKind.REPLAY}

    @property
    def name(self) -> str:
        """The label, or the kind when there is none."""
        return self.label or self.kind.value

    def own_settings(self) -> TeacherConfig:
        """This teacher with what only other kinds read at its defaults (which it never reads)."""
        defaults = TeacherConfig()
        unread = {key: getattr(defaults, key) for key, owner in self.KIND_OF_KEY.items()
                  if owner is not self.kind and getattr(self, key) != getattr(defaults, key)}
        return replace(self, **unread) if unread else self

    def __post_init__(self) -> None:
        if not 0.0 <= self.error_rate <= 1.0:
            raise ConfigError(f"error_rate: expected a probability in [0, 1], found "
                              f"{self.error_rate!r}")
        bad = [m for m in self.moves if not 0 <= m < 8]
        if bad:
            raise ConfigError(f"moves: expected actions in 0..7, found {bad[0]}")
        if self.kind is TeacherKind.REPLAY and not self.session:
            raise ConfigError("session: expected the recorded session the replay teacher "
                              "re-applies, found none")
        if self.kind is TeacherKind.SCRIPTED and not self.moves:
            raise ConfigError("moves: expected at least one move for the scripted teacher, "
                              "found none")


@dataclass(frozen=True, kw_only=True, slots=True)
class TeachingConfig:
    """When and how much a condition teaches, and by which teacher."""

    timing: Timing = Timing.NONE
    """``none``, ``pre``, ``passive`` or ``anytime``."""
    trials: int = 0
    """Pre-teaching: teaching trials before autonomous learning (Table 1: 5, 10, 20, 50)."""
    budget: int = 0
    """Passive: answered requests at most; anytime: interventions at most."""
    patience_s: float = 5.0
    """Passive: how long the robot waits for an answer before it explores alone."""
    trigger: Trigger = Trigger.EMPTY_MATCH_SET
    """Passive: when the robot asks."""
    confidence: float = 0.5
    """Passive: the confidence below which ``low_confidence`` asks."""
    cue: CueKind = CueKind.VISUAL
    """Passive: how a request is signalled."""
    teacher: TeacherConfig = field(default_factory=TeacherConfig)

    def __post_init__(self) -> None:
        if not 0 <= self.trials <= 1_000_000:  # (trials are numbered below 0 in the tables)
            raise ConfigError(f"trials: expected an integer in 0..1000000, found {self.trials}")
        if self.timing is Timing.PRE and self.trials < 1:
            raise ConfigError("trials: expected at least 1 teaching trial for timing 'pre', "
                              f"found {self.trials}")
        least = 1 if self.timing in (Timing.PASSIVE, Timing.ANYTIME) else 0
        if self.budget < least:  # (one message: -1 was told '>= 0', and then 0 refused)
            timing = f" for timing '{self.timing.value}'" if least else ""
            raise ConfigError(f"budget: expected an integer >= {least}{timing}, found "
                              f"{self.budget}")
        if not 0 < self.patience_s <= 3600:
            # (an endless patience would hold the robot for ever on a request nobody answers)
            raise ConfigError(f"patience_s: expected a number in (0, 3600], found "
                              f"{self.patience_s!r}")
        if not 0.0 <= self.confidence <= 1.0:
            raise ConfigError(f"confidence: expected a number in [0, 1], found "
                              f"{self.confidence!r}")

    @property
    def teaching_trials(self) -> int:
        """Teaching trials run before autonomous learning."""
        return self.trials if self.timing is Timing.PRE else 0


def make_teacher(config: TeacherConfig, tables: WorldTables, rng: np.random.Generator,
                 attention_rng: np.random.Generator | None = None) -> Teacher:
    """The simulated teacher a config describes, with its own generator (and, for a simulated
    person, a separate one for attention)."""
    if config.kind is TeacherKind.ORACLE:
        return OracleTeacher(tables, rng)
    if config.kind is TeacherKind.NOISY_ORACLE:
        return NoisyOracleTeacher(tables, rng, error_rate=config.error_rate)
    if config.kind is TeacherKind.HUMAN:
        return SimulatedHumanTeacher(tables, rng, config.human, attention_rng)
    if config.kind is TeacherKind.JOYSTICK:
        raise StudyError("a joystick teacher is a person at the controls: run the protocol with "
                         "`study live`, not `study run`")
    if config.kind is TeacherKind.REPLAY:
        from study.teachers.replay import ReplayTeacher

        return ReplayTeacher.from_session(Path(config.session), tables, rng)
    return ScriptedTeacher(config.moves)


@dataclass(frozen=True, slots=True)
class TrialOutcome:
    """What a problem with a teacher in the loop gave."""

    steps: int
    food: bool
    system_error: float
    taught: int


def teaching_trial(world: Woods, learner: XCS, teacher: Teacher, trial: int,
                   start: int) -> TrialOutcome:
    """One teaching trial in teaching mode: the teacher instructs every step it will.

    Each step the learner senses (covering as ``ICSConfig.cover_on_taught_steps``), the teacher
    sees the learner's choice and instructs; a declined step is the learner's own (it covers
    first, as any autonomous step does).
    """
    learner.begin_problem(Mode.TEACH)
    teacher.reset()
    observation = world.reset(start)
    taught = 0
    while True:
        learner.sense(observation)
        instruction = teacher.instruct(
            Situation(cell=world.cell, observation=observation, decision=learner.decide(),
                      problem=trial, step=world.steps))
        if instruction is None:
            learner.sense(observation, cover=True)
            action = learner.decide()
        else:
            learner.teach(instruction)
            action = instruction
            taught += 1
        learner.act(action)
        observation, reward, terminated, truncated = world.step(action)
        learner.reward(reward, terminated)
        if terminated or truncated:
            return TrialOutcome(world.steps, terminated, learner.end_problem(), taught)
