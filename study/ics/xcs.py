"""The XCS learner (Butz & Wilson 2001), stepped one decision at a time or a problem at a time.

The step API is what a teacher and a scheduler sit between::

    learner.begin_problem(Mode.EXPLORE)
    obs = world.reset()
    while True:
        learner.sense(obs)            # [M] with covering, prediction array
        action = learner.decide()     # the learner's choice for this mode
        learner.act(action)           # the action actually executed (a teacher may differ)
        obs, reward, terminated, truncated = world.step(action)
        learner.reward(reward, terminated)
        if terminated or truncated:
            break
    system_error = learner.end_problem()

:meth:`XCS.run_problem` runs the same sequence inside compiled code for runs with no teacher;
both give identical results for the same seed. The learner knows nothing of teachers, time,
screens or files.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
import pandas as pd

from study.ics import kernels as K
from study.ics import rgc
from study.ics.config import ICSConfig, XCSConfig
from study.ics.rng import new_state

MAX_CONDITION_BITS = 62


class Mode(enum.IntEnum):
    """What a problem is for."""

    EXPLORE = K.MODE_EXPLORE  #: random actions (p_explr), updates and GA
    EXPLOIT = K.MODE_EXPLOIT  #: best actions, updates, no GA
    EVALUATE = K.MODE_EVALUATE  #: best actions; the population is never altered (no covering)
    TEACH = K.MODE_TEACH  #: teaching trials: the configured action choice, updates, no GA


#: Mode.EVALUATE for cover() and teach(), which a teaching session calls on most steps: in
#: Python 3.11 reading a member off its enum class goes through EnumType's slow __getattr__ hook.
_EVALUATE = Mode.EVALUATE


class Origin(enum.IntEnum):
    """Where a classifier came from (for the spread of taught rules)."""

    NONE = K.ORIGIN_NONE  #: covering, or GA offspring of untaught parents
    TAUGHT = K.ORIGIN_TAUGHT  #: made from a teacher's instruction
    DESCENDED = K.ORIGIN_DESCENDED  #: GA offspring with a taught or descended parent


def pack_params(config: XCSConfig, n_actions: int, condition_bits: int,
                ics: ICSConfig | None = None) -> np.ndarray:
    """The parameter vector that the compiled functions read."""
    ics = ics if ics is not None else ICSConfig()
    par = np.zeros(K.N_PAR, dtype=np.float64)
    par[K.P_N] = config.N
    par[K.P_BETA] = config.beta
    par[K.P_GAMMA] = config.gamma
    par[K.P_THETA_GA] = config.theta_ga
    par[K.P_EPS0] = config.epsilon_0
    par[K.P_ALPHA] = config.alpha
    par[K.P_NU] = config.nu
    par[K.P_CHI] = config.chi
    par[K.P_MU] = config.mu
    par[K.P_DELTA] = config.delta
    par[K.P_THETA_DEL] = config.theta_del
    par[K.P_HASH] = config.p_hash
    par[K.P_PI] = config.p_i
    par[K.P_EPSI] = config.epsilon_i
    par[K.P_FI] = config.f_i
    par[K.P_THETA_SUB] = config.theta_sub
    par[K.P_THETA_MNA] = config.theta_mna
    par[K.P_EXPLR] = config.p_explr
    par[K.P_GA_SUB] = float(config.do_ga_subsumption)
    par[K.P_AS_SUB] = float(config.do_action_set_subsumption)
    par[K.P_SELECTION] = int(config.selection)
    par[K.P_TAU] = config.tau
    par[K.P_ACTION_SEL] = int(config.action_selection)
    par[K.P_EXPLOIT_UPDATES] = float(config.exploit_updates)
    par[K.P_UPDATE_ORDER] = int(config.update_order)
    par[K.P_GA_NICHE] = int(config.ga_niche)
    par[K.P_RANGE] = config.reward_range
    par[K.P_N_ACTIONS] = n_actions
    par[K.P_N_BITS] = condition_bits
    par[K.P_R_TEACH] = ics.r_teach
    par[K.P_REWRITE] = int(ics.rewrite)
    par[K.P_REWRITTEN_TAUGHT] = float(ics.rewritten_are_taught)
    par[K.P_CLUSTER] = int(ics.cluster)
    par[K.P_HASH_TAUGHT] = ics.p_hash_taught
    return par


class ProblemTrace:
    """The steps of one compiled problem: the first :attr:`steps` rows are valid. ``ints``
    holds a step's cell, observation, action, cell moved to and classifiers covered (columns
    ``kernels.TRACE_*``); ``floats`` its reward, then its prediction array (NaN for null
    actions)."""

    def __init__(self, max_steps: int, n_actions: int) -> None:
        self.ints = np.zeros((max_steps, K.N_TRACE_INTS), dtype=np.int64)
        self.floats = np.zeros((max_steps, 1 + n_actions), dtype=np.float64)
        self.steps = 0


@dataclass(frozen=True, slots=True)
class PopulationStats:
    """Size of the population and cumulative counts of what changed it."""

    macro: int
    micro: int
    covered: int
    ga_runs: int
    deleted: int
    subsumed: int
    taught_steps: int


class XCS:
    """An XCS learner with the ICS layer, its population as arrays and its own generators.

    Args:
        config: the learner's parameters.
        ics: how instructions become rules (see :meth:`teach`).
        seed: a ``numpy.random.SeedSequence`` (or an int) for the learner's generators: one
            for learning, and a separate one for evaluation problems, so that evaluating a
            learner never changes what it learns afterwards.
        n_actions: number of actions (8 in Woods).
        condition_bits: length of the sensor string (24 in Woods, at most 62).
    """

    def __init__(self, config: XCSConfig | None = None, *, ics: ICSConfig | None = None,
                 seed: np.random.SeedSequence | int | None = None, n_actions: int = 8,
                 condition_bits: int = 24) -> None:
        if not 1 <= condition_bits <= MAX_CONDITION_BITS:
            raise ValueError(
                f"condition_bits must be in 1..{MAX_CONDITION_BITS}, got {condition_bits}"
            )
        if not 1 <= n_actions <= 62:
            raise ValueError(f"n_actions must be in 1..62, got {n_actions}")
        self.config = config if config is not None else XCSConfig()
        self.ics = ics if ics is not None else ICSConfig()
        self.n_actions = n_actions
        self.condition_bits = condition_bits
        # Kernels insert at most two classifiers before trimming to N, and add_classifier keeps
        # at most N macroclassifiers, so N + 4 columns always suffice.
        capacity = self.config.N + 4
        self._pop_i = np.zeros((K.N_INT_ROWS, capacity), dtype=np.int64)
        self._pop_f = np.zeros((K.N_FLOAT_ROWS, capacity), dtype=np.float64)
        self._meta = np.zeros(K.N_META, dtype=np.int64)
        self._fm = np.zeros(K.N_FM_SCALARS + 2 * n_actions, dtype=np.float64)
        self._par = pack_params(self.config, n_actions, condition_bits, self.ics)
        self._learn_rng = new_state(seed)
        self._evaluate_rng = new_state(seed, stream=1)
        self._rng = self._learn_rng
        self._origins = np.zeros(6, dtype=np.int64)
        self._no_trace = ProblemTrace(0, n_actions)
        self._mode = Mode.EXPLORE
        self._allow_cover = True
        self._decision = -1
        self._coverable = False  # see cover()
        self._theta_mna = min(self.config.theta_mna, n_actions)

    # --- the step API -----------------------------------------------------------------

    def begin_problem(self, mode: Mode) -> None:
        """Start a problem: forget the previous action set, reset the error accumulators."""
        K.begin_problem(self._meta, self._fm, int(mode))
        self._coverable = False
        self._mode = mode
        self._rng = self._evaluate_rng if mode == Mode.EVALUATE else self._learn_rng
        self._allow_cover = self._covers(mode)

    def _covers(self, mode: Mode) -> bool:
        if mode == Mode.EVALUATE:
            return False
        if mode == Mode.TEACH:
            return self.ics.cover_on_taught_steps
        return True

    def sense(self, observation: int, *, cover: bool | None = None) -> None:
        """Form [M] for the observation, the prediction array and the learner's decision, in one
        compiled call.

        ``cover`` overrides the mode's covering (none when evaluating; on teaching trials as
        ``ICSConfig.cover_on_taught_steps``; else on). Sensing again without covering first
        and then with it is how a caller looks at the uncovered match set (the passive-teaching
        trigger) before letting the learner cover; :meth:`cover` instead covers the sensed match
        set and keeps the decision made from it.
        """
        allow = self._allow_cover if cover is None else cover and self._mode != Mode.EVALUATE
        self._decision = K.sense(self._pop_i, self._pop_f, self._meta, self._fm, self._par,
                                 self._rng, observation, allow)
        self._coverable = not allow

    def cover(self) -> int:
        """Cover the match set of the last ``sense(cover=False)``, keeping its decision.

        For a step whose owner is known only after the decision: the anytime-teaching robot
        decides without covering (a step the teacher takes over must not cover), and covers
        once the move turns out to be its own. Unlike sensing again, this neither re-matches
        nor re-decides, so the only random draws are covering's. Nothing may change the
        population in between (no teach or reward). Returns the number of covering
        classifiers (none when evaluating).
        """
        if not self._coverable:
            raise RuntimeError("cover() needs a step sensed with cover=False and not yet "
                               "taught or rewarded")
        self._coverable = False
        if self._mode == _EVALUATE or self._meta[K.REPRESENTED] >= self._theta_mna:
            return 0  # (what the kernel would find, without calling it: the hot path)
        return int(K.cover_sensed(self._pop_i, self._pop_f, self._meta, self._fm, self._par,
                                  self._rng))

    def decide(self) -> int:
        """The learner's action for the sensed state, by the mode's action selection."""
        return self._decision

    def teach(self, action: int) -> bool:
        """Apply an instruction to the sensed step (ICS steps 3-5; docs/ics.md).

        Rewrites [M]'s advocates of the learner's choice when it differs, adds the taught rule
        unless one of its cluster exists, and makes this step a taught one: its [A] receives
        r_teach at once when :meth:`reward` is called. Call :meth:`act` with the same action.
        Returns whether a new taught rule was added.
        """
        if self._mode == _EVALUATE:
            raise ValueError("teach() in an evaluation problem: evaluation never alters the "
                             "population; begin the problem in another mode")
        self._check_action(action)
        self._coverable = False
        return bool(rgc.teach(self._pop_i, self._pop_f, self._meta, self._fm, self._par,
                              self._rng, action))

    def act(self, action: int) -> None:
        """Record the action actually executed; [A] is formed from it."""
        if not 0 <= action < self.n_actions:
            self._check_action(action)
        self._meta[K.ACTION_EXEC] = action

    def _check_action(self, action: int) -> None:
        if not (isinstance(action, (int, np.integer)) and 0 <= action < self.n_actions):
            raise ValueError(f"action must be an integer in 0..{self.n_actions - 1}, "
                             f"got {action!r}")

    def reward(self, reward: float, terminal: bool) -> None:
        """Reinforce after the executed action earned ``reward`` (updates and GA by mode)."""
        self._coverable = False
        K.reinforce(self._pop_i, self._pop_f, self._meta, self._fm, self._par, self._rng,
                    reward, terminal)

    def end_problem(self) -> float:
        """End the problem; return its system error (NaN when it had no error term)."""
        terms = self._meta[K.ERR_TERMS]
        self._meta[K.HAS_PREV] = 0
        return float(self._fm[K.ERR_SUM] / terms) if terms else float("nan")

    def run_problem(self, tables, start: int, mode: Mode, max_steps: int, food_reward: float,
                    trace: ProblemTrace | None = None) -> tuple[int, int, float]:
        """Run a whole problem in compiled code on a world's tables (see
        :class:`study.world.WorldTables`); return ``(steps, final cell, system_error)``.

        With a ``trace`` (of at least ``max_steps`` rows) every step is written into it.
        """
        if mode == Mode.TEACH:
            raise ValueError("run_problem() runs problems without a teacher; teaching trials "
                             "go through the step API")
        self._mode = mode
        self._rng = self._evaluate_rng if mode == Mode.EVALUATE else self._learn_rng
        self._allow_cover = self._covers(mode)
        self._coverable = False
        trace = trace if trace is not None else self._no_trace
        steps, cell = K.run_problem(self._pop_i, self._pop_f, self._meta, self._fm, self._par,
                                    self._rng, tables.sensors, tables.moves, tables.food, start,
                                    max_steps, food_reward, int(mode), trace.ints, trace.floats)
        trace.steps = steps
        return steps, cell, self.end_problem()

    def new_trace(self, max_steps: int) -> ProblemTrace:
        """Arrays to record the steps of compiled problems of up to ``max_steps`` steps."""
        return ProblemTrace(max_steps, self.n_actions)

    # --- questions ----------------------------------------------------------------------

    @property
    def prediction_array(self) -> np.ndarray:
        """The current prediction array (a copy); NaN for actions no classifier advocates."""
        return self._fm[K.N_FM_SCALARS:K.N_FM_SCALARS + self.n_actions].copy()

    @property
    def match_set(self) -> np.ndarray:
        """Indices of the classifiers in [M] (a copy)."""
        return self._pop_i[K.SET_M, : self._meta[K.LEN_M]].copy()

    @property
    def action_set(self) -> np.ndarray:
        """Indices of the classifiers in the last [A] (a copy)."""
        return self._pop_i[K.SET_A, : self._meta[K.LEN_A]].copy()

    @property
    def previous_action_set(self) -> np.ndarray:
        """Indices of the classifiers in [A]-1 (a copy)."""
        return self._pop_i[K.SET_PREV_A, : self._meta[K.LEN_PREV_A]].copy()

    @property
    def confidence(self) -> float:
        """Share of [M]'s fitness behind the chosen action (0 when [M] is empty).

        Early on, with eight fresh covering rules, it is about 1/8; it grows as accurate rules of
        one action come to dominate the state.
        """
        start = K.N_FM_SCALARS + self.n_actions
        sums = self._fm[start:start + self.n_actions]
        total = sums.sum()
        return float(sums[self._decision] / total) if total > 0 and self._decision >= 0 else 0.0

    @property
    def decision(self) -> int:
        """The learner's choice in the last sense (the a_j of ICS step 2)."""
        return self._decision

    @property
    def rewritten(self) -> int:
        """Classifiers whose action the last instruction rewrote."""
        return int(self._meta[K.REWRITTEN])

    @property
    def covered(self) -> int:
        """Classifiers made by covering in the last sense."""
        return int(self._meta[K.COVERED])

    @property
    def matched_before_covering(self) -> int:
        """Size of [M] in the last sense before any covering (0: nothing matched)."""
        return int(self._meta[K.MATCHED])

    @property
    def time(self) -> int:
        """Learning steps so far (the GA's clock)."""
        return int(self._meta[K.TIME])

    @property
    def macro_size(self) -> int:
        """Number of macroclassifiers."""
        return int(self._meta[K.SIZE])

    @property
    def micro_size(self) -> int:
        """Sum of numerosities (never above N after a step)."""
        return int(self._meta[K.MICRO])

    def stats(self) -> PopulationStats:
        """Population size and cumulative covering, GA, deletion and subsumption counts."""
        m = self._meta
        return PopulationStats(
            macro=int(m[K.SIZE]), micro=int(m[K.MICRO]), covered=int(m[K.N_COVERED]),
            ga_runs=int(m[K.N_GA]), deleted=int(m[K.N_DELETED]), subsumed=int(m[K.N_SUBSUMED]),
            taught_steps=int(m[K.N_TAUGHT]),
        )

    def origin_counts(self) -> tuple[list[int], list[int]]:
        """Per :class:`Origin`: number of macroclassifiers, and their summed numerosity."""
        K.count_origins(self._pop_i, self._meta, self._origins)
        counts = self._origins.tolist()
        return counts[:3], counts[3:]

    def condition_string(self, index: int) -> str:
        """Classifier ``index``'s condition as a string of 0, 1 and #, position 0 leftmost."""
        care = int(self._pop_i[K.CARE, index])
        value = int(self._pop_i[K.VALUE, index])
        chars = []
        for position in range(self.condition_bits):
            bit = 1 << (self.condition_bits - 1 - position)
            chars.append(("1" if value & bit else "0") if care & bit else "#")
        return "".join(chars)

    def population(self) -> pd.DataFrame:
        """The population as a table, one row per macroclassifier."""
        n = int(self._meta[K.SIZE])
        return pd.DataFrame(
            {
                "condition": [self.condition_string(k) for k in range(n)],
                "action": self._pop_i[K.ACTION, :n].copy(),
                "prediction": self._pop_f[K.PRED, :n].copy(),
                "error": self._pop_f[K.ERR, :n].copy(),
                "fitness": self._pop_f[K.FIT, :n].copy(),
                "numerosity": self._pop_i[K.NUM, :n].copy(),
                "experience": self._pop_i[K.EXP, :n].copy(),
                "action_set_size": self._pop_f[K.ASIZE, :n].copy(),
                "time_stamp": self._pop_i[K.TS, :n].copy(),
                "origin": [Origin(o).name.lower() for o in self._pop_i[K.ORIGIN, :n]],
            }
        )

    # --- building populations by hand (tests, taught rules) -----------------------------

    def parse_condition(self, condition: str) -> tuple[int, int]:
        """``(care, value)`` masks of a condition string of 0, 1 and #."""
        if len(condition) != self.condition_bits or set(condition) - set("01#"):
            raise ValueError(
                f"condition must be {self.condition_bits} characters of 0, 1 and #, "
                f"got {condition!r}"
            )
        care = value = 0
        for char in condition:
            care = (care << 1) | (char != "#")
            value = (value << 1) | (char == "1")
        return care, value

    def add_classifier(self, condition: str, action: int, *, prediction: float | None = None,
                       error: float | None = None, fitness: float | None = None,
                       numerosity: int = 1, experience: int = 0,
                       action_set_size: float = 1.0, time_stamp: int | None = None,
                       origin: Origin = Origin.NONE) -> int:
        """Add a macroclassifier (defaults: p_I, epsilon_I, F_I); return its index.

        The population is not trimmed to N; :meth:`trim` does that. At most N macroclassifiers
        can be added this way (the compiled procedures need the room beyond N), and never a
        rule that is already there (raise that one's numerosity instead).
        """
        self._check_action(action)
        if numerosity < 1:
            raise ValueError(f"numerosity must be at least 1, got {numerosity}")
        if self.macro_size >= self.config.N:
            raise ValueError(f"the population already holds N = {self.config.N} "
                             f"macroclassifiers; trim() or a larger N first")
        care, value = self.parse_condition(condition)
        n = self.macro_size
        pop = self._pop_i
        same = np.flatnonzero((pop[K.CARE, :n] == care) & (pop[K.VALUE, :n] == value)
                              & (pop[K.ACTION, :n] == action))
        if same.size:
            raise ValueError(f"classifier {condition}:{action} is already in the population "
                             f"(index {same[0]})")
        cfg = self.config
        self._coverable = False  # [M] would miss the new rule
        k = K.add_classifier(
            self._pop_i, self._pop_f, self._meta, care, value, action,
            cfg.p_i if prediction is None else prediction,
            cfg.epsilon_i if error is None else error,
            cfg.f_i if fitness is None else fitness,
            action_set_size, self.time if time_stamp is None else time_stamp, int(origin),
        )
        self._pop_i[K.NUM, k] = numerosity
        self._pop_i[K.EXP, k] = experience
        self._meta[K.MICRO] += numerosity - 1
        return int(k)

    def trim(self) -> None:
        """Delete by vote until the population holds at most N microclassifiers."""
        self._coverable = False
        K.delete_from_population(self._pop_i, self._pop_f, self._meta, self._par, self._rng)

    def deletion_votes(self) -> np.ndarray:
        """Every classifier's current deletion vote."""
        votes = np.zeros(self._pop_f.shape[1])
        K.deletion_votes(self._pop_i, self._pop_f, self._meta, self._par, votes)
        return votes[: self.macro_size]
