"""A simulated human teacher: an oracle's knowledge with a person's timing and attention.

Reaction times come from a lognormal (default) or an ex-Gaussian; a share of cues is missed
(lapses); attention alternates between watching the robot and looking away with drawn dwell
times; the chance of noticing falls with time on task (vigilance decrement); and a share of
instructions are wrong moves. Every value is a protocol setting; defaults and their sources are
in docs/load-model.md.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from study.errors import ConfigError
from study.teachers.base import Cue
from study.teachers.oracle import NoisyOracleTeacher
from study.world import WorldTables


class ReactionModel(enum.Enum):
    """The distribution of reaction times."""

    LOGNORMAL = "lognormal"  #: median ``rt_median_s``, log-sd ``rt_log_sd``
    #: normal(``exg_mu_s``, ``exg_sigma_s``) + exponential(``exg_tau_s``)
    EX_GAUSSIAN = "ex_gaussian"
    FIXED = "fixed"  #: always ``rt_median_s`` (for hand-checked scenarios)


class DwellModel(enum.Enum):
    """The distribution of attention dwell times (watching, away)."""

    EXPONENTIAL = "exponential"
    LOGNORMAL = "lognormal"  #: median = the mean setting, log-sd ``dwell_log_sd``
    FIXED = "fixed"


@dataclass(frozen=True, kw_only=True, slots=True)
class HumanFactors:
    """How a simulated person reacts, attends and errs."""

    reaction: ReactionModel = ReactionModel.LOGNORMAL
    """Reaction-time distribution."""
    rt_median_s: float = 0.7
    """Median reaction time: notice, choose one of 8 directions, move the stick."""
    rt_log_sd: float = 0.3
    """Log-scale standard deviation of the lognormal reaction time."""
    exg_mu_s: float = 0.5
    """Ex-Gaussian: mean of the normal part."""
    exg_sigma_s: float = 0.05
    """Ex-Gaussian: standard deviation of the normal part."""
    exg_tau_s: float = 0.2
    """Ex-Gaussian: mean of the exponential tail."""
    audible_extra_s: float = 0.4
    """Extra time to turn back to the screen after hearing a cue while away."""
    lapse_rate: float = 0.05
    """Share of cues missed outright."""
    watch_mean_s: float = math.inf
    """Mean time attention stays on the robot (the median, for lognormal dwell times);
    ``inf``: always watching."""
    away_mean_s: float = 0.0
    """Mean time attention stays away (the median, for lognormal dwell times); 0: always
    watching; ``inf``: once away, away for good."""
    dwell: DwellModel = DwellModel.EXPONENTIAL
    """Distribution of the attention dwell times."""
    dwell_log_sd: float = 0.5
    """Log-scale standard deviation of lognormal dwell times."""
    vigilance_drop: float = 0.15
    """How much of the chance to notice is lost after long time on task."""
    vigilance_tau_s: float = 900.0
    """Time constant of the vigilance decrement; ``inf``: no decrement."""
    move_error_rate: float = 0.05
    """Share of instructions that are wrong moves."""

    def __post_init__(self) -> None:
        positive = ("rt_median_s", "exg_mu_s", "vigilance_tau_s")
        non_negative = ("rt_log_sd", "exg_sigma_s", "exg_tau_s", "audible_extra_s",
                        "away_mean_s", "dwell_log_sd")
        shares = ("lapse_rate", "vigilance_drop", "move_error_rate")
        for name in positive + non_negative:
            value = getattr(self, name)
            strict = name in positive
            # an endless reaction would stall the clock; no decrement or never away may be inf
            finite = name not in ("vigilance_tau_s", "away_mean_s")
            if not ((value > 0 if strict else value >= 0) and (not finite or value < math.inf)):
                raise ConfigError(f"{name}: expected a {'finite ' if finite else ''}number "
                                  f"{'>' if strict else '>='} 0, found {value!r}")
        for name in shares:
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"{name}: expected a probability in [0, 1], found "
                                  f"{getattr(self, name)!r}")
        if not self.watch_mean_s > 0:
            raise ConfigError(f"watch_mean_s: expected a number > 0 (inf: always watching), "
                              f"found {self.watch_mean_s!r}")

    @property
    def always_watching(self) -> bool:
        """Whether attention never leaves the robot."""
        return math.isinf(self.watch_mean_s) or self.away_mean_s == 0.0

    def notice_probability(self, time_on_task: float) -> float:
        """Chance of noticing a cue: (1 - lapses) x (1 - drop x (1 - exp(-t / tau)))."""
        decrement = self.vigilance_drop * (1.0 - math.exp(-time_on_task / self.vigilance_tau_s))
        return (1.0 - self.lapse_rate) * (1.0 - decrement)


#: Members named on every cue, as module constants: in Python 3.11 reading a member off its enum
#: class goes through the slow attribute hook of ``EnumType.__getattr__`` (see study.load_model).
_FIXED, _LOGNORMAL = ReactionModel.FIXED, ReactionModel.LOGNORMAL
_STEP, _AUDIBLE = Cue.STEP, Cue.AUDIBLE


class SimulatedHumanTeacher(NoisyOracleTeacher):
    """An oracle with a person's reaction times, lapses, attention and move errors."""

    name = "simulated-human"

    def __init__(self, tables: WorldTables, rng: np.random.Generator, factors: HumanFactors,
                 attention_rng: np.random.Generator | None = None) -> None:
        super().__init__(tables, rng, error_rate=factors.move_error_rate)
        self.factors = factors
        self.attention_rng = attention_rng if attention_rng is not None else rng

    def reaction_time(self, cue: Cue, watching: bool) -> float:
        """A drawn reaction time (plus the turn-back time for an audible cue heard from away);
        an ex-Gaussian draw below 0.05 s is taken as 0.05 s."""
        f = self.factors
        if f.reaction is _FIXED:
            base = f.rt_median_s
        elif f.reaction is _LOGNORMAL:
            base = float(f.rt_median_s * math.exp(f.rt_log_sd * self.rng.standard_normal()))
        else:
            tail = float(self.rng.exponential(f.exg_tau_s)) if f.exg_tau_s > 0 else 0.0
            base = float(self.rng.normal(f.exg_mu_s, f.exg_sigma_s)) + tail
            base = max(base, 0.05)  # a normal draw far in the left tail is not a reaction
        if cue is _AUDIBLE and not watching:
            base += f.audible_extra_s
        return base

    def notices(self, cue: Cue, time_on_task: float) -> bool:
        """Noticed with the lapse- and vigilance-reduced probability (a driven trial always)."""
        if cue is _STEP:
            return True
        return bool(self.rng.random() < self.factors.notice_probability(time_on_task))

    def attention_dwell(self, watching: bool) -> float:
        """A drawn dwell time of the current attention state."""
        f = self.factors
        if f.always_watching:
            return math.inf if watching else 0.0
        mean = f.watch_mean_s if watching else f.away_mean_s
        if f.dwell is DwellModel.FIXED or mean == 0.0:
            return mean
        if f.dwell is DwellModel.EXPONENTIAL:
            return float(self.attention_rng.exponential(mean))
        return float(mean * math.exp(f.dwell_log_sd * self.attention_rng.standard_normal()))
