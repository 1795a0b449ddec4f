"""Every XCS parameter in one frozen, validated config, with the literature's Woods2 defaults.

Field names are the symbols of Butz & Wilson (2001), "An algorithmic description of XCS", so
that a reader can check them against the paper; each field's docstring says what it does.
Defaults are Wilson (1995) for Woods2, with the ICS paper's Table 1 values for N, chi and mu.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, fields

from study.errors import ConfigError


class Selection(enum.IntEnum):
    """How the GA picks parents in its niche."""

    ROULETTE = 0
    TOURNAMENT = 1


class ActionSelection(enum.IntEnum):
    """How an exploit step picks its action from the prediction array."""

    DETERMINISTIC = 0
    ROULETTE = 1


class ErrorUpdateOrder(enum.IntEnum):
    """Which of p and epsilon the MAM update changes first (sources differ)."""

    PREDICTION_FIRST = 0  #: Butz & Wilson's pseudocode: epsilon uses the updated p
    ERROR_FIRST = 1  #: their reference code: epsilon uses the p before this update


class GANiche(enum.IntEnum):
    """Which set the GA runs on."""

    ACTION_SET = 0  #: XCS (Wilson 1998, Butz & Wilson 2001)
    MATCH_SET = 1  #: the ICS paper's wording for autonomous mode (and Wilson 1995)


@dataclass(frozen=True, kw_only=True, slots=True)
class XCSConfig:
    """Parameters of the XCS learner (Butz & Wilson 2001 names)."""

    N: int = 800
    """Maximum population size in microclassifiers (sum of numerosities). Table 1: 800."""
    beta: float = 0.2
    """Learning rate of prediction, error, fitness and action-set size."""
    gamma: float = 0.71
    """Discount factor of the multi-step payoff P = r + gamma * max PA."""
    theta_ga: float = 25.0
    """The GA runs in a niche when the mean time since its last GA exceeds this (steps)."""
    epsilon_0: float = 10.0
    """Error below which a classifier is accurate (1% of the 1000 reward)."""
    alpha: float = 0.1
    """Accuracy fall-off factor above epsilon_0."""
    nu: float = 5.0
    """Accuracy fall-off exponent above epsilon_0."""
    chi: float = 0.8
    """Crossover probability (two-point). Table 1: 0.8."""
    mu: float = 0.04
    """Mutation probability per condition bit and for the action. Table 1: 0.04."""
    delta: float = 0.1
    """Deletion: classifiers with fitness below delta times the mean get a larger vote."""
    theta_del: int = 20
    """Deletion: experience a classifier needs before its fitness counts in its vote."""
    p_hash: float = 0.33
    """Probability of a don't-care (#) per bit in a covering classifier (P#)."""
    p_i: float = 10.0
    """Initial prediction of a new classifier."""
    epsilon_i: float = 0.0
    """Initial prediction error of a new classifier."""
    f_i: float = 10.0
    """Initial fitness of a new classifier."""
    theta_sub: int = 20
    """Experience a classifier needs to subsume others."""
    theta_mna: int = 8
    """Covering until the match set holds at least this many distinct actions."""
    p_explr: float = 1.0
    """In explore problems, the chance per step of a random action (else the best one).
    Wilson (1995) explores with random actions only, hence 1.0; Butz & Wilson use 0.5."""
    do_ga_subsumption: bool = True
    """Offspring that a parent subsumes only increase the parent's numerosity."""
    do_action_set_subsumption: bool = True
    """The most general accurate, experienced classifier of [A] absorbs the ones it subsumes."""
    selection: Selection = Selection.ROULETTE
    """GA parent selection: roulette on fitness (Wilson 1995) or tournament (Butz et al. 2002)."""
    tau: float = 0.4
    """Tournament size as a share of the niche's numerosity (tournament selection only)."""
    action_selection: ActionSelection = ActionSelection.DETERMINISTIC
    """Action choice on exploit steps: the best action, or roulette on the prediction array."""
    exploit_updates: bool = True
    """Exploit problems update parameters (as the reference code does); they never run the GA."""
    update_order: ErrorUpdateOrder = ErrorUpdateOrder.PREDICTION_FIRST
    """Order of the MAM updates of p and epsilon."""
    ga_niche: GANiche = GANiche.ACTION_SET
    """The set the GA runs on."""
    reward_range: float = 1000.0
    """Payoff range that normalises the system error."""

    def __post_init__(self) -> None:
        for name, (is_valid, expected) in _RANGES.items():
            value = getattr(self, name)
            if not is_valid(value):
                raise ConfigError(f"{name}: expected {expected}, found {value!r}")
        if self.theta_mna > self.N:
            # Covering fills [M] with theta_mna distinct actions; fewer than N can never fit.
            raise ConfigError(f"theta_mna: expected at most N ({self.N}), found {self.theta_mna}")

    @classmethod
    def field_names(cls) -> list[str]:
        """Names of all parameters, in declaration order."""
        return [f.name for f in fields(cls)]


#: Descriptive names people type for the literature's symbols (for did-you-mean hints).
SYNONYMS = {
    "population_size": "N", "max_population": "N", "learning_rate": "beta",
    "discount": "gamma", "crossover": "chi", "crossover_prob": "chi",
    "crossover_probability": "chi", "mutation": "mu", "mutation_prob": "mu",
    "mutation_probability": "mu", "p_dontcare": "p_hash", "p_wildcard": "p_hash",
    "explore_probability": "p_explr", "epsilon0": "epsilon_0", "e0": "epsilon_0",
}


def _within(low: float, high: float, *, low_open: bool = False, high_open: bool = False):
    def check(value: float) -> bool:
        above = value > low if low_open else value >= low
        below = value < high if high_open else value <= high
        return above and below

    return check


_PROBABILITY = (_within(0.0, 1.0), "a probability in [0, 1]")
_POSITIVE = (lambda v: 0 < v < math.inf, "a finite number > 0")
_NON_NEGATIVE = (lambda v: 0 <= v < math.inf, "a finite number >= 0")
#: Valid range of each numeric parameter and how to say it in an error message.
_RANGES = {
    # (the population's arrays are allocated at N rows; beyond a million they outgrow memory)
    "N": (lambda v: 1 <= v <= 1_000_000, "an integer in 1..1000000"),
    "beta": (_within(0.0, 1.0, low_open=True), "a number in (0, 1]"),
    "gamma": (_within(0.0, 1.0, high_open=True), "a number in [0, 1)"),
    "theta_ga": (lambda v: v >= 0, "a number >= 0 (inf: no GA)"),
    "epsilon_0": _POSITIVE,
    "alpha": (_within(0.0, 1.0, low_open=True), "a number in (0, 1]"),
    "nu": _POSITIVE,
    "chi": _PROBABILITY,
    "mu": _PROBABILITY,
    "delta": _PROBABILITY,
    "theta_del": _NON_NEGATIVE,
    "p_hash": _PROBABILITY,
    "p_i": _NON_NEGATIVE,
    "epsilon_i": _NON_NEGATIVE,
    "f_i": _POSITIVE,
    "theta_sub": _NON_NEGATIVE,
    "theta_mna": (lambda v: v >= 1, "an integer >= 1"),
    "p_explr": _PROBABILITY,
    "tau": (_within(0.0, 1.0, low_open=True), "a number in (0, 1]"),
    "reward_range": _POSITIVE,
}


class Rewrite(enum.IntEnum):
    """ICS step 3: what happens to [M]'s advocates of the learner's choice a_j != a_t."""

    ADVOCATES = 0  #: every classifier of [M] advocating a_j gets action a_t (the paper's text)
    NONE = 1  #: nothing is rewritten; only the taught rule is added or reinforced


class Cluster(enum.IntEnum):
    """ICS teaching-mode steps 4-5: when does a rule 'of the same cluster' already exist?"""

    CONDITION = 0  #: a classifier of [M] with the taught rule's condition and the taught action
    ACTION_SET = 1  #: any classifier of [M] advocating the taught action


@dataclass(frozen=True, kw_only=True, slots=True)
class ICSConfig:
    """How instructions become rules (the paper's RGC and RC; docs/ics.md explains each)."""

    r_teach: float = 1000.0
    """Reward a taught step's action set receives at once (the teacher is taken to be right)."""
    rewrite: Rewrite = Rewrite.ADVOCATES
    """ICS step 3: rewrite the action of [M]'s advocates of a_j when a_j differs from a_t."""
    rewritten_are_taught: bool = True
    """Rewritten classifiers count as taught (their action now comes from the instruction)."""
    cluster: Cluster = Cluster.CONDITION
    """Which existing rule counts as 'of the same cluster' (then it is reinforced, not added)."""
    p_hash_taught: float = 0.0
    """Chance per bit of a # in a new taught rule's condition (0: exactly the sensed state)."""
    cover_on_taught_steps: bool = False
    """Run covering before a taught step; by default the taught rule stands in for covering."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.r_teach < math.inf:
            raise ConfigError(f"r_teach: expected a finite number >= 0, found {self.r_teach!r}")
        if not 0.0 <= self.p_hash_taught <= 1.0:
            raise ConfigError(
                f"p_hash_taught: expected a probability in [0, 1], found {self.p_hash_taught!r}"
            )
