"""The event table's schema, and the recorder that stamps every event and hands it to sinks.

An event is a kind and a few typed fields, stamped with the session, a sequence number, the
simulated time, the wall time (live sessions), and the step and problem it happened in. One row
per event; a field a kind does not have is null. The kinds and their fields:

================  ==========================================================================
kind              fields
================  ==========================================================================
session_start     ``detail``: the condition (the run's seed is in its protocol.toml)
step              ``cell`` (where the animat acted), ``observation`` (its sensor string),
                  ``action``, ``who`` (learner or teacher), ``reward``, ``moved_to`` (the cell
                  it ended in), ``prediction`` (the prediction array, NaN for null actions),
                  ``covered`` (classifiers made by covering in this step)
problem_end       ``detail`` (phase: teach, explore, exploit), ``cell`` (the start cell),
                  ``start_s`` (when it started), ``steps``, ``food``, ``value`` (system
                  error), ``taught``, ``requests``, ``answered``, ``missed``,
                  ``interventions``, ``macro``, ``micro``, ``taught_macro``,
                  ``descended_macro``, ``taught_micro``, ``descended_micro``, ``covered``,
                  ``ga_runs``, ``deleted``, ``subsumed`` (the last four: the problem's
                  covering, GA and deletion summary)
mode              ``detail``: teaching or autonomous (the ICS mode)
metric            ``detail``: the metric's name (the teacher's load so far), ``value``
teacher_state     ``state``: away, watching, waiting, responding, teaching
ready             ``on``: the timing policy needs the teacher ready (true) or no longer (false)
teacher_gone      ``detail``: why the teacher's part ended (time, budget, trials)
request           ``request``, ``trigger``, ``cell``: the robot asks for help
answer            ``request``, ``action``, ``latency_s``: the teacher's answer arrived in time
miss              ``request``, ``detail``: the robot explores alone after its patience; why:
                  unnoticed (not seen, e.g. looking away), lapse, slow (still reacting),
                  declined, gone (the teacher's time ran out before they saw it, or as they
                  reacted; a lapse or decline stays one)
input             ``action``, ``detail``: one input of the teacher (``late`` when it came after
                  the robot gave up)
intervention      ``action``, ``latency_s``, ``cell``: an anytime intervention takes over a step
taught            ``action``, ``decision``, ``cell``: a taught step (the learner's choice beside
                  the instruction)
device_added      ``detail``: the device's name, ``value``: its index (live sessions)
device_lost       ``value``: the lost device's instance id (the session pauses)
control           ``detail``: pause or resume (and why), quit, interrupted (Ctrl-C or SIGTERM)
stall             ``value``: wall seconds taken out of a live session's clock (its loop was
                  held up; the clock goes on from where it was)
questionnaire     ``detail``: the scale, ``value``: the answer (live sessions, NASA-TLX);
                  also ``raw_tlx``, ``weight:{scale}``, ``weighted_tlx`` and, for each scale
                  the person never moved, ``unmoved:{scale}`` with ``value`` 1 (a flag);
                  ``pairs_unfinished`` (``value``: pairs answered) when the person stopped
                  in the pairs of the weighted TLX
session_end       ``detail``: complete (a session whose log has none was cut short)
================  ==========================================================================

A recorder in ``interactions`` detail keeps only the teacher's events (what the load metrics
need); ``full`` keeps everything, every step included.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any, Literal, Protocol

import numpy as np
import pyarrow as pa

EVENT_SCHEMA = pa.schema(
    [
        ("session", pa.string()),
        ("seq", pa.int64()),
        ("sim_time", pa.float64()),
        ("wall_time", pa.float64()),
        ("step", pa.int64()),
        ("problem", pa.int32()),
        ("kind", pa.string()),
        ("state", pa.string()),
        ("on", pa.bool_()),
        ("request", pa.int64()),
        ("trigger", pa.string()),
        ("cell", pa.int32()),
        ("action", pa.int32()),
        ("decision", pa.int32()),
        ("latency_s", pa.float64()),
        ("detail", pa.string()),
        ("observation", pa.int64()),
        ("who", pa.string()),
        ("reward", pa.float64()),
        ("moved_to", pa.int32()),
        ("prediction", pa.list_(pa.float64())),
        ("steps", pa.int32()),
        ("food", pa.bool_()),
        ("value", pa.float64()),
        ("taught", pa.int32()),
        ("requests", pa.int32()),
        ("answered", pa.int32()),
        ("missed", pa.int32()),
        ("interventions", pa.int32()),
        ("start_s", pa.float64()),
        ("macro", pa.int32()),
        ("micro", pa.int32()),
        ("taught_macro", pa.int32()),
        ("descended_macro", pa.int32()),
        ("taught_micro", pa.int32()),
        ("descended_micro", pa.int32()),
        ("covered", pa.int32()),
        ("ga_runs", pa.int32()),
        ("deleted", pa.int32()),
        ("subsumed", pa.int32()),
    ]
)
STAMP_FIELDS = ("session", "seq", "sim_time", "wall_time", "step", "problem", "kind")
EVENT_FIELDS = tuple(name for name in EVENT_SCHEMA.names if name not in STAMP_FIELDS)
#: (interned, as keyword names are: emit() checks every event's fields against this set)
_KNOWN = frozenset(sys.intern(name) for name in EVENT_FIELDS)
#: the fields of an event that has no others (a teacher_state event's state has its own place)
_NO_FIELDS: dict[str, Any] = {}
#: the values a recorded event takes in the recorder's list (see Recorder._events)
_EVENT_SLOTS = 8
#: Kinds that only a ``full`` recorder keeps.
FULL_ONLY = frozenset({"step", "problem_end", "mode", "metric"})
#: Kinds after which the recorder flushes: teaching events and problem ends, and what a person
#: does or fails to do between them - requests and their misses, inputs, pauses (a participant
#: looking away may miss requests for minutes with nothing taught: a kill then lost the very
#: misses calibration fits lapses from). At a person's pace these are seconds apart.
FLUSH_AFTER = frozenset({"taught", "answer", "intervention", "problem_end", "request", "miss",
                         "input", "control"})
#: Where the columns of events recorded one by one are allocated: the C library's allocator,
#: not Arrow's default (mimalloc). mimalloc asks for transparent huge pages for its arena, and
#: on a virtual machine a huge page's first touch can cost some 5 ms (the host backs its 2 MB
#: there and then); each session's fresh columns then took 8-26 ms instead of a steady 9-10,
#: the run-to-run spread of bench_scheduler.py (docs/performance.md). They live as long as the
#: session's table (some 4 MB for the benchmark's 17,700 events). The compiled steps of full
#: recordings, columns from NumPy, keep the default pool (not measured to matter).
_COLUMN_POOL = pa.system_memory_pool()

Detail = Literal["full", "interactions"]


class Sink(Protocol):
    """Where recorded events land, a record batch at a time."""

    def write(self, batch: pa.RecordBatch) -> None:
        """Take the events flushed since the last call."""
        ...

    def close(self) -> None:
        """No more events will come."""
        ...


class StepBatch:
    """Step events in columns (from a compiled problem's trace, or gathered step by step)."""

    __slots__ = ("seq", "sim_time", "wall_time", "step", "problem", "cell", "observation",
                 "action", "who", "reward", "moved_to", "prediction", "covered")

    def __init__(self, **columns: Any) -> None:
        for name in self.__slots__:
            setattr(self, name, columns[name])

    def __len__(self) -> int:
        return len(self.seq)

    def to_batch(self, session: str) -> pa.RecordBatch:
        """The steps as ``step`` events of ``session`` in the event schema (other fields null)."""
        n = len(self)
        flat = np.asarray(self.prediction, dtype=np.float64)
        width = flat.shape[1] if flat.ndim == 2 else 0
        offsets = pa.array(np.arange(0, (n + 1) * width, width, dtype=np.int32))
        columns = {
            "session": pa.array([session] * n, pa.string()),
            "seq": pa.array(self.seq, pa.int64()),
            "sim_time": pa.array(self.sim_time, pa.float64()),
            "wall_time": pa.array(self.wall_time, pa.float64()),
            "step": pa.array(self.step, pa.int64()),
            "problem": pa.array(self.problem, pa.int32()),
            "kind": pa.array(["step"] * n, pa.string()),
            "cell": pa.array(self.cell, pa.int32()),
            "observation": pa.array(self.observation, pa.int64()),
            "action": pa.array(self.action, pa.int32()),
            "who": pa.array(self.who, pa.string()),
            "reward": pa.array(self.reward, pa.float64()),
            "moved_to": pa.array(self.moved_to, pa.int32()),
            "prediction": pa.ListArray.from_arrays(offsets, pa.array(flat.reshape(-1))),
            "covered": pa.array(self.covered, pa.int32()),
        }
        arrays = [columns.get(f.name, pa.nulls(n, f.type)) for f in EVENT_SCHEMA]
        return pa.RecordBatch.from_arrays(arrays, schema=EVENT_SCHEMA)


class _TraceChunk:
    """The raw trace of one compiled problem, with its stamps."""

    __slots__ = ("seq", "step", "problem", "start_s", "step_s", "wall", "ints", "floats")

    def __init__(self, seq, step, problem, start_s, step_s, wall, ints, floats) -> None:
        self.seq, self.step, self.problem = seq, step, problem
        self.start_s, self.step_s, self.wall = start_s, step_s, wall
        self.ints, self.floats = ints, floats

    @staticmethod
    def batch(chunks: Sequence[_TraceChunk]) -> StepBatch:
        """All the chunks' steps as columns."""
        from study.ics import kernels as K

        ints = np.concatenate([c.ints for c in chunks])
        floats = np.concatenate([c.floats for c in chunks])
        sizes = np.array([len(c.ints) for c in chunks])
        within = np.arange(len(ints)) - np.repeat(np.cumsum(sizes) - sizes, sizes)
        first = np.repeat([c.seq for c in chunks], sizes)
        return StepBatch(
            seq=first + within,
            sim_time=np.repeat([c.start_s for c in chunks], sizes)
            + np.repeat([c.step_s for c in chunks], sizes) * (within + 1),
            wall_time=np.repeat([c.wall for c in chunks], sizes),
            step=np.repeat([c.step for c in chunks], sizes) + within,
            problem=np.repeat([c.problem for c in chunks], sizes),
            cell=ints[:, K.TRACE_CELL], observation=ints[:, K.TRACE_OBSERVATION],
            action=ints[:, K.TRACE_ACTION], who=np.full(len(ints), "learner", dtype=object),
            reward=floats[:, 0], moved_to=ints[:, K.TRACE_MOVED_TO], prediction=floats[:, 1:],
            covered=ints[:, K.TRACE_COVERED])


class Recorder:
    """Stamps events and passes them, in batches, to every sink.

    ``now`` reads the simulated clock; ``live`` adds the wall time. The session keeps
    :attr:`step` and :attr:`problem` current. The recorder flushes to its sinks after the events
    of :data:`FLUSH_AFTER` (teaching, problem ends, requests, misses, inputs, pauses), at most
    once per ``flush_interval_s`` of wall time (0: every time - what live sessions use, so that
    a killed session keeps every finished problem and what the person did since).
    """

    def __init__(self, session: str, sinks: Sequence[Sink], now: Callable[[], float], *,
                 live: bool = False, detail: Detail = "interactions",
                 flush_interval_s: float = 0.0) -> None:
        self.session = session
        self.sinks = list(sinks)
        self.now = now
        self.live = live
        self.full = detail == "full"
        self._dropped = frozenset() if self.full else FULL_ONLY  # kinds emit() leaves out
        self.flush_interval_s = flush_interval_s
        self.step = 0
        self.problem = 0
        #: hold the flushes that teaching events and problem ends ask for until
        #: :meth:`flush_due` (a live window flushes right after it has drawn the frame)
        self.defer = False
        self._due = False
        self._seq = 0
        #: events one by one (step API steps included), _EVENT_SLOTS values each, one after
        #: the other: its stamps, its state (state_event's; else None: emit() keeps a state
        #: among the fields) and its other fields (a dict; else _NO_FIELDS). One flat list
        #: rather than a tuple per event: a tuple that stays alive is an object the garbage
        #: collector counts and visits, and a session's tens of thousands of them set off its
        #: collections (full ones among them); the flat list is one object, and its columns
        #: are slices of it.
        self._events: list = []
        self._step_chunks: list[_TraceChunk] = []  # steps of compiled problems, in columns
        self._last_flush = -math.inf
        self._closed = False

    # --- recording ----------------------------------------------------------------------

    def emit(self, kind: str, **fields: Any) -> None:
        """Record one event of ``kind`` with its fields."""
        if kind in self._dropped:
            return
        if not _KNOWN.issuperset(fields):  # (cheaper than fields.keys() <= _KNOWN)
            unknown = sorted(set(fields) - _KNOWN)
            raise ValueError(f"event '{kind}' has unknown field(s) {unknown}; known: "
                             f"{', '.join(EVENT_FIELDS)}")
        # The stamps beside the keyword dict: a flush makes the stamps into columns at once,
        # and fills in only the fields. The session (the same in every event) and the
        # float type of a clock that started at an integer are left to the batch: this is the
        # scheduler's hottest call but one.
        seq = self._seq
        self._seq = seq + 1
        self._events.extend((seq, self.now(), time.time() if self.live else math.nan,
                             self.step, self.problem, kind, None, fields))
        if kind in FLUSH_AFTER:
            if self.defer:
                self._due = True
            elif self.flush_interval_s != math.inf:  # (an infinite interval: flushed at the end)
                self.flush()

    def state_event(self, state: str) -> None:
        """Record a ``teacher_state`` event, the row ``emit("teacher_state", state=state)`` makes.

        The scheduler's most frequent event (every change of the teacher's state, some 60% of
        a session's events), with its one field in a place of its own, so without a keyword
        dict to check and fill in. A kind that both details keep and that asks for no
        flush.
        """
        self._events.extend((self._seq, self.now(), time.time() if self.live else math.nan,
                             self.step, self.problem, "teacher_state", state, _NO_FIELDS))
        self._seq += 1

    def trace(self, trace, *, start_s: float, step_s: float) -> None:
        """Record the steps of a compiled problem (:class:`study.ics.xcs.ProblemTrace`) at once
        (``full`` detail only), timed from ``start_s``; the learner chose every action.

        The step stamps are ``self.step`` onwards; the caller advances ``self.step``. Only the
        trace's two blocks are copied here; the columns are made when the events are flushed.
        """
        n = trace.steps
        if not self.full or n == 0:
            return
        self._step_chunks.append(_TraceChunk(self._seq, self.step, self.problem, start_s, step_s,
                                             time.time() if self.live else math.nan,
                                             trace.ints[:n].copy(), trace.floats[:n].copy()))
        self._seq += n

    def step_event(self, *, cell: int, observation: int, action: int, who: str, reward: float,
                   moved_to: int, prediction: np.ndarray, covered: int) -> None:
        """Record one step taken through the step API (``full`` detail only)."""
        if not self.full:
            return
        self._events.extend((self._seq, self.now(), time.time() if self.live else math.nan,
                             self.step, self.problem, "step", None,
                             {"cell": cell, "observation": observation, "action": action,
                              "who": who, "reward": reward, "moved_to": moved_to,
                              "prediction": prediction.tolist(), "covered": covered}))
        self._seq += 1

    # --- flushing -------------------------------------------------------------------------

    def flush_due(self) -> None:
        """Carry out a flush that a deferred teaching event or problem end asked for."""
        if self._due:
            self._due = False
            self.flush(force=True)

    def flush(self, force: bool = False) -> None:
        """Hand the pending events to every sink (now, or when the interval has passed)."""
        if not self._events and not self._step_chunks:
            return
        clock = time.monotonic()
        if not force and clock - self._last_flush < self.flush_interval_s:
            return
        self._last_flush = clock
        batch = self._batch()
        self._events = []
        self._step_chunks = []
        for sink in self.sinks:
            sink.write(batch)

    def _batch(self) -> pa.RecordBatch:
        """The pending events as one record batch (events one by one, then compiled steps:
        readers order them by ``seq``)."""
        parts = []
        if self._events:
            parts.append(self._events_batch())
        if self._step_chunks:
            parts.append(_TraceChunk.batch(self._step_chunks).to_batch(self.session))
        if len(parts) == 1:
            return parts[0]
        return pa.Table.from_batches(parts, schema=EVENT_SCHEMA).combine_chunks().to_batches()[0]

    def _events_batch(self) -> pa.RecordBatch:
        """The events recorded one by one, as a record batch."""
        events = self._events
        seq, sim_time, wall_time, step, problem, kind, state, fields = (
            events[slot::_EVENT_SLOTS] for slot in range(_EVENT_SLOTS))
        n = len(seq)
        pool = _COLUMN_POOL
        columns: dict[str, Any] = {
            "session": pa.repeat(self.session, n, memory_pool=pool), "seq": seq,
            "sim_time": sim_time, "wall_time": wall_time, "step": step, "problem": problem,
            "kind": kind, "state": state}
        # Column by column (pyarrow's from_pylist is some 20x slower on these wide rows): each
        # event fills in its own few fields of columns made empty, and a column no event holds
        # is left null.
        held = set().union(*fields)
        for name in held - {"state"}:  # (the state column, a slice of its own, takes the rest)
            columns[name] = [None] * n
        if held:
            for i, row in enumerate(fields):
                if row:
                    for name, value in row.items():
                        columns[name][i] = value
        arrays = [pa.array(columns[f.name], f.type, memory_pool=pool) if f.name in columns
                  else pa.nulls(n, f.type, memory_pool=pool) for f in EVENT_SCHEMA]
        return pa.RecordBatch.from_arrays(arrays, schema=EVENT_SCHEMA)

    def close(self, complete: bool = True) -> None:
        """Mark the end of the session (``session_end``), flush, and close every sink."""
        if self._closed:
            return
        if complete:
            self.emit("session_end", detail="complete")
        self.flush(force=True)
        for sink in self.sinks:
            sink.close()
        self._closed = True
