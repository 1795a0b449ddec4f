"""The replay teacher: a recorded person's teaching, re-applied to a new learner.

From a recorded session (live or simulated) it takes every taught step - its time, the state
(sensor string) and cell, and the action - and the person's reaction times and their share of
requests answered. Asked in a situation it answers with what the person taught in the same state,
the recording nearest in time first (the person's view then); in a state they never taught, it
declines. So a human's teaching can be compared across learner settings.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from study.errors import RunFolderError
from study.teachers.base import Cue, Situation
from study.world import WorldTables


@dataclass(frozen=True)
class _Taught:
    time_s: float
    cell: int
    observation: int
    action: int


class ReplayTeacher:
    """Teaches as a recorded session's teacher did, by state and time."""

    name = "replay"

    def __init__(self, taught: list[_Taught], reactions: list[float], answered_share: float,
                 tables: WorldTables, rng: np.random.Generator) -> None:
        if not taught:
            raise RunFolderError("the recorded session has no taught step to replay")
        self.tables = tables
        self.rng = rng
        self.reactions = reactions or [0.0]
        self.answered_share = answered_share
        self._by_state: dict[int, list[_Taught]] = {}
        for t in sorted(taught, key=lambda t: t.time_s):
            self._by_state.setdefault(t.observation, []).append(t)
        self._times = {state: [t.time_s for t in ts] for state, ts in self._by_state.items()}

    @classmethod
    def from_session(cls, path: Path, tables: WorldTables, rng: np.random.Generator
                     ) -> ReplayTeacher:
        """Read the recorded session (a session folder, or its event table)."""
        return cls(*cls.read_session(path), tables, rng)

    @staticmethod
    def read_session(path: Path) -> tuple[list[_Taught], list[float], float]:
        """A recorded session's taught steps, reaction times and share of requests answered;
        a clear error when ``path`` holds no such session (also used to check a protocol
        before a run)."""
        from study.recording.files import locate, speed_off_real_time
        from study.recording.table import check_columns, read_events

        files = locate(path)
        if files.events is None:
            raise RunFolderError(f"{path}: expected a recorded event table to replay, found none")
        events = read_events(files.events).table.to_pandas()
        check_columns(files.events, events.columns, ("wall_time", "who", "cell", "observation",
                                                     "action", "latency_s"),
                      "what a replay teacher re-applies")
        speed = speed_off_real_time(files.events, events)
        if speed is not None:  # (as study calibrate refuses it)
            raise RunFolderError(f"{files.events}: recorded at clock speed {speed:g} (study live "
                                 f"--speed): its reaction times are not the person's in real "
                                 f"time - replay a session recorded at speed 1")
        steps = events[(events["kind"] == "step") & (events["who"] == "teacher")]
        if steps.empty:
            raise RunFolderError(f"{files.events}: expected a session with taught steps to "
                                 f"replay (recorded in full), found none")
        taught = [_Taught(float(r.sim_time), int(r.cell), int(r.observation), int(r.action))
                  for r in steps.itertuples()]
        reactions = events.loc[events["kind"].isin(["answer", "intervention"]), "latency_s"]
        requests = int((events["kind"] == "request").sum())
        answered = int((events["kind"] == "answer").sum())
        share = answered / requests if requests else 1.0
        return taught, [float(x) for x in reactions.dropna()], share

    @staticmethod
    def check_map(taught: list[_Taught], tables: WorldTables, name: str) -> None:
        """Refuse a session whose taught cells do not sense what they sense on this map: it was
        recorded on another one, and would teach nothing (every state a stranger) or the wrong
        thing."""
        sensors = tables.sensors
        matching = sum(0 <= t.cell < len(sensors) and int(sensors[t.cell]) == t.observation
                       for t in taught)
        if matching < len(taught):
            raise RunFolderError(f"expected a session recorded on map {name}, found one whose "
                                 f"taught cells sense otherwise there ({len(taught) - matching} "
                                 f"of {len(taught)} taught steps): recorded on another map?")

    def _recorded(self, observation: int, time_s: float) -> _Taught | None:
        taught = self._by_state.get(observation)
        if not taught:
            return None
        times = self._times[observation]
        i = bisect.bisect_left(times, time_s)
        candidates = [taught[j] for j in (i - 1, i) if 0 <= j < len(taught)]
        return min(candidates, key=lambda t: abs(t.time_s - time_s))

    def instruct(self, situation: Situation) -> int | None:
        """What the person taught in this state, nearest in time; None where they never did."""
        found = self._recorded(situation.observation, situation.time_s)
        return None if found is None else found.action

    def reset(self) -> None:
        """Nothing per problem."""

    def reaction_time(self, cue: Cue, watching: bool) -> float:
        """One of the person's recorded reaction times."""
        return float(self.reactions[int(self.rng.integers(len(self.reactions)))])

    def notices(self, cue: Cue, time_on_task: float) -> bool:
        """As often as the person answered requests."""
        return cue is Cue.STEP or bool(self.rng.random() < self.answered_share)

    def attention_dwell(self, watching: bool) -> float:
        """Watching throughout (the recording's own attention is not re-played)."""
        return math.inf if watching else 0.0

    def judges_wrong(self, cell: int, action: int) -> bool:
        """A move differs from what the person taught in this state."""
        found = self._recorded(int(self.tables.sensors[cell]), math.inf)
        return found is not None and found.action != action
