"""One seed per run, spawned per session and per component.

Session ``(experiment e)`` of a run with seed ``s`` draws from ``SeedSequence(s, spawn_key=(e,))``
and each component from its own child of that, so the streams never overlap, a session's result
does not depend on which other sessions ran or in which order, and every condition of an
experiment sees the same world stream (common random numbers: conditions are compared on the
same start cells; pre-teaching trials draw theirs from a stream of their own).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Components that own a generator, in a fixed order (append only: the order fixes the streams).
COMPONENTS = ("world", "learner", "teacher", "scheduler", "attention", "trials")


@dataclass(frozen=True, slots=True)
class SessionSeeds:
    """The seed sequence of each component of one session."""

    world: np.random.SeedSequence
    learner: np.random.SeedSequence
    teacher: np.random.SeedSequence
    scheduler: np.random.SeedSequence
    """Reserved: the scheduler draws nothing (its place in the order keeps the streams after
    it as they are)."""
    attention: np.random.SeedSequence
    """The simulated teacher's attention: its own stream, so that settings of requests or
    reactions leave the schedule of watching and looking away the same."""
    trials: np.random.SeedSequence
    """The start cells of pre-teaching trials: their own stream, so that problem k of every
    condition of an experiment starts on the same cell, however many trials came before it."""

    def generator(self, component: str) -> np.random.Generator:
        """A numpy Generator for ``component``."""
        return np.random.default_rng(getattr(self, component))


def session_seeds(run_seed: int, experiment: int) -> SessionSeeds:
    """The component seeds of experiment ``experiment`` of a run seeded ``run_seed``."""
    children = {
        name: np.random.SeedSequence(run_seed, spawn_key=(experiment, index))
        for index, name in enumerate(COMPONENTS)
    }
    return SessionSeeds(**children)
