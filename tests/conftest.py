"""Shared fixtures: the Woods2 map, small hand-built learners, Ctrl-C as a terminal sends it."""

from __future__ import annotations

import signal

import numpy as np
import pytest

from study.ics import XCS, XCSConfig
from study.world import Woods, load_map


@pytest.fixture(scope="session")
def woods2():
    return load_map("woods2")


@pytest.fixture
def woods2_world(woods2):
    return Woods(woods2, max_steps=50, rng=np.random.default_rng(0))


@pytest.fixture
def ctrl_c_handler():
    """SIGINT handled by Python's own handler (a KeyboardInterrupt), as in a command typed at a
    terminal, for the tests that send it to their own process. A test run started in the
    background of a script inherits SIGINT ignored, which Python leaves ignored: those tests
    would fail, or wait for ever at a screen that only a person or the interrupt ends."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def quiet_learner(**overrides) -> XCS:
    """A learner for hand-computed cases: no subsumption, covering only when asked."""
    settings = dict(N=50, do_action_set_subsumption=False, do_ga_subsumption=False,
                    theta_mna=1)
    settings.update(overrides)
    n_actions = settings.pop("n_actions", 8)
    bits = settings.pop("condition_bits", 24)
    return XCS(XCSConfig(**settings), seed=0, n_actions=n_actions, condition_bits=bits)
