"""Shared fixtures: the Woods2 map and small hand-built learners; Ctrl-C as at a terminal."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

# pygame, here, has no screen and no sound: SDL's dummy drivers, whatever a developer's own
# environment says (a setdefault kept an SDL_VIDEODRIVER=x11 of theirs: live tests opened real
# windows, or failed with 'x11 not available' where there is no X server). Set before any test
# module imports pygame; the tests that need a driver unset do so themselves (monkeypatch, or
# the environment they give a command). Virtual joysticks' events reach an unfocused window.
os.environ["SDL_VIDEODRIVER"] = "dummy"
os.environ["SDL_AUDIODRIVER"] = "dummy"
os.environ["SDL_JOYSTICK_ALLOW_BACKGROUND_EVENTS"] = "1"

import numpy as np
import pytest

from study.ics import XCS, XCSConfig
from study.world import Woods, load_map

#: The protocols shipped with the project, found from this file (not from the folder pytest was
#: started in, which need not be the checkout).
PROTOCOLS = Path(__file__).resolve().parent.parent / "protocols"


def study_appending_to(log: Path, *arguments: str) -> tuple[subprocess.CompletedProcess, str]:
    """Run ``study ARGUMENTS`` with its stdout appended to ``log``, which holds a line of its
    own first (``--out /dev/stdout`` is then that file); return the command and what it added."""
    log.write_text("earlier line\n")
    with open(log, "a") as appended:
        done = subprocess.run([sys.executable, "-m", "study", *arguments], stdout=appended,
                              stderr=subprocess.PIPE, text=True, timeout=300)
    first, added = log.read_text().split("\n", 1)
    assert first == "earlier line"  # (neither replaced nor truncated)
    return done, added


def pytest_configure(config):
    """Ctrl-C (SIGINT) as in a command typed at a terminal: Python's own handler. A test run
    started in the background of a script inherits SIGINT ignored, which Python leaves ignored,
    and so would every command a test starts (a disposition survives exec): the tests that send
    it to their own process or to such a command would fail, or wait for ever at a screen that
    only a person or the interrupt ends."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(scope="session")
def woods2():
    return load_map("woods2")


@pytest.fixture
def woods2_world(woods2):
    return Woods(woods2, max_steps=50, rng=np.random.default_rng(0))


def quiet_learner(**overrides) -> XCS:
    """A learner for hand-computed cases: no subsumption, covering only when asked."""
    settings = dict(N=50, do_action_set_subsumption=False, do_ga_subsumption=False,
                    theta_mna=1)
    settings.update(overrides)
    n_actions = settings.pop("n_actions", 8)
    bits = settings.pop("condition_bits", 24)
    return XCS(XCSConfig(**settings), seed=0, n_actions=n_actions, condition_bits=bits)
