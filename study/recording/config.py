"""What a run records: which sessions in full, whether they get a Rerun file, how often to flush."""

from __future__ import annotations

import enum
from dataclasses import dataclass

from study.errors import ConfigError


class FullSessions(enum.Enum):
    """Which sessions of a run record every step (event table and Rerun recording)."""

    NONE = "none"
    FIRST = "first"  #: experiment 0 of every condition
    ALL = "all"


@dataclass(frozen=True, kw_only=True, slots=True)
class RecordingConfig:
    """The ``[recording]`` table of a protocol.

    Every session records the teacher's events (what the load metrics need); the ``full``
    sessions record every step too, into a crash-safe journal that becomes their Parquet event
    table, and into a Rerun ``.rrd`` to replay.
    """

    full: FullSessions = FullSessions.FIRST
    """Sessions that record every step: ``none``, ``first`` (experiment 0) or ``all``."""
    rerun: bool = True
    """Full sessions also write a Rerun recording (``sessions/NAME.rrd``)."""
    flush_interval_s: float = 0.1
    """Full sessions flush both logs after the events of :data:`~study.recording.events.FLUSH_AFTER`
    (teaching, problem ends, requests, misses, inputs, pauses), at most once per this many
    wall-clock seconds; 0 flushes every time (live sessions always do)."""

    def __post_init__(self) -> None:
        if not self.flush_interval_s >= 0:
            raise ConfigError(f"flush_interval_s: expected a number >= 0, found "
                              f"{self.flush_interval_s!r}")

    def is_full(self, experiment: int) -> bool:
        """Whether experiment ``experiment`` of a condition records in full."""
        return self.full is FullSessions.ALL or (self.full is FullSessions.FIRST
                                                 and experiment == 0)
