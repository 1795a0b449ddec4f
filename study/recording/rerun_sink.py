"""Events into Rerun: the entity tree, the timelines and the default blueprint of a session.

Entity tree (every entity is logged on the timelines ``step`` (sequence), ``problem``
(sequence), ``sim_time`` (duration) and, in live sessions, ``wall_time`` (timestamp)):

======================================  ==============================================================
entity                                  what
======================================  ==============================================================
``/world/map``                          static image of the map, one pixel per cell
``/world/animat``                       the animat's position after every step (Points2D: red where
                                        the learner moved, blue where the teacher did); the world
                                        view shows the last :data:`TRAIL` steps as its trail
``/sensors/neighbours``                 the eight neighbours as a 3 x 3 image per step, the animat in
                                        the middle
``/learner/prediction_array``           the prediction array per step, one series per action N..NW
                                        (a null action is a gap)
``/teacher/state``                      the teacher's state as lanes over time (StateChange, a colour
                                        per state; ``gone`` for away after ``teacher_gone``)
``/metrics/steps_to_food/<phase>``,     per problem: its steps (a series per phase: explore,
``/metrics/system_error``,              exploit, teach), its system error, the population size
``/metrics/population/macroclassifiers``
``/load/time_s/<name>``,                the teacher's load as it changes (``metric`` events):
``/load/count/<name>``, ``/load/index`` seconds, counts, and the combined index
``/log``                                every interaction and problem end in words (TextLog)
``/events/<kind>``                      every event of the table, its fields as values: the .rrd holds
                                        the same events as the Parquet table
======================================  ==============================================================
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import rerun as rr
import rerun.blueprint as rrb

from study.recording.events import EVENT_FIELDS
from study.world import ACTION_NAMES, GridMap
from study.world.palette import ANIMAT_COLOUR, CELL_COLOURS, TEACHER_COLOUR, TRAIL, neighbour_images

#: The teacher's states in the lane, each its colour (``gone``: the Rerun view's name for away
#: once the teacher has left; the event table keeps ``away``).
STATE_COLOURS = {"away": 0x9E9E9EFF, "watching": 0x1E88E5FF, "waiting": 0xFFB300FF,
                 "responding": 0xE53935FF, "teaching": 0x43A047FF, "gone": 0x424242FF}
_STRING_FIELDS = frozenset({"state", "trigger", "detail", "who"})
_PANEL_FORMAT = rr.components.ImageFormat(width=3, height=3, color_model="RGB",
                                          channel_datatype="U8")


def map_image(grid: GridMap) -> np.ndarray:
    """The map as an RGB image, one pixel per cell."""
    image = np.zeros((grid.n_rows, grid.n_cols, 3), dtype=np.uint8)
    for r, row in enumerate(grid.rows):
        for c, char in enumerate(row):
            image[r, c] = CELL_COLOURS[char]
    return image


def blueprint(step_s: float = 1.0, teacher: bool = True) -> rrb.Blueprint:
    """The default layout: world with trail, neighbours, prediction array, teacher lanes,
    learning and load metrics, and the interaction log, on the ``sim_time`` timeline (on
    ``step`` a taught step's states last no time: they change within the step). Without a
    ``teacher`` (no teaching) the teacher's lane and load, which would stay empty, are left
    out."""
    learning = rrb.Tabs(
        rrb.TimeSeriesView(name="Steps to food", origin="/metrics/steps_to_food"),
        rrb.TimeSeriesView(name="System error", origin="/metrics/system_error"),
        rrb.TimeSeriesView(name="Population", origin="/metrics/population"),
    )
    log = rrb.TextLogView(name="Interactions", origin="/log")
    right = [learning, log]
    if teacher:
        right = [rrb.StateTimelineView(name="Teacher", origin="/teacher"), learning,
                 rrb.Tabs(rrb.TimeSeriesView(name="Load: time (s)", origin="/load/time_s"),
                          rrb.TimeSeriesView(name="Load: counts", origin="/load/count"),
                          rrb.TimeSeriesView(name="Load index", origin="/load/index")),
                 log]
    now = rrb.TimeRangeBoundary.cursor_relative()
    trail = [rrb.VisibleTimeRange("step", start=rrb.TimeRangeBoundary.cursor_relative(seq=-TRAIL),
                                  end=now),
             rrb.VisibleTimeRange("sim_time", end=now, start=rrb.TimeRangeBoundary.cursor_relative(
                 seconds=-TRAIL * step_s))]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(name="Woods world", origin="/world", time_ranges=trail),
                rrb.Horizontal(
                    rrb.Spatial2DView(name="Eight neighbours", origin="/sensors"),
                    rrb.TimeSeriesView(name="Prediction array",
                                       origin="/learner/prediction_array"),
                ),
                row_shares=[3, 2],
            ),
            rrb.Vertical(*right, row_shares=[2, 2, 2, 3] if teacher else [3, 2]),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline="sim_time", state="collapsed"),
        collapse_panels=True,
    )


class RerunSink:
    """Sends every flushed batch of events to a Rerun recording stream (file and/or viewer)."""

    def __init__(self, stream: rr.RecordingStream, grid: GridMap, *, live: bool,
                 durable: bool = False) -> None:
        self.stream = stream
        self.grid = grid
        self.live = live
        #: the wall time of each step sent whose problem has not ended yet (live sessions)
        self._step_walls: dict[int, float] = {}
        self._gone_at: int | None = None  # the seq of the teacher_gone event, once seen
        #: wait at every flush until Rerun has written the data (a killed session then loses
        #: nothing flushed); otherwise Rerun writes it from its own thread moments later
        self.durable = durable
        stream.log("world/map", rr.Image(map_image(grid)), static=True)
        # What never changes is logged once, statically; per step only the data is sent.
        stream.log("world/animat", rr.Points2D.from_fields(colors=[ANIMAT_COLOUR], radii=[0.42]),
                   static=True)
        stream.log("sensors/neighbours", rr.Image.from_fields(format=_PANEL_FORMAT), static=True)
        stream.log("learner/prediction_array", rr.SeriesLines(names=list(ACTION_NAMES)),
                   static=True)
        stream.log("teacher/state", rr.StateConfiguration(values=list(STATE_COLOURS),
                                                          colors=list(STATE_COLOURS.values())),
                   static=True)

    @classmethod
    def to_file(cls, path: Path, grid: GridMap, *, session: str, live: bool = False,
                viewer: str | None = None, durable: bool = False,
                step_s: float = 1.0, teacher: bool = True) -> RerunSink:
        """A sink writing ``path`` (and streaming to a viewer: ``"spawn"`` or a gRPC URL);
        ``step_s`` sets the trail's length on the session clock, ``teacher`` whether the
        layout has the teacher's views (see :func:`blueprint`)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        stream = rr.RecordingStream("ics-study", recording_id=session)
        if not live:
            rr.set_log_time_enabled(False, recording=stream)  # comparable files
        if viewer is None:
            stream.save(path, default_blueprint=blueprint(step_s, teacher))
        else:
            if viewer == "spawn":
                stream.spawn(connect=False)
                url = "rerun+http://127.0.0.1:9876/proxy"
            else:
                url = viewer
            stream.set_sinks(rr.FileSink(path), rr.GrpcSink(url),
                             default_blueprint=blueprint(step_s, teacher))
        stream.send_recording_name(session)
        return cls(stream, grid, live=live, durable=durable)

    # --- batches --------------------------------------------------------------------------

    def _indexes(self, batch: pa.RecordBatch) -> list:
        indexes = [rr.TimeColumn("step", sequence=batch.column("step").to_numpy()),
                   rr.TimeColumn("problem", sequence=batch.column("problem").to_numpy()),
                   rr.TimeColumn("sim_time", duration=batch.column("sim_time").to_numpy())]
        if self.live:
            indexes.append(rr.TimeColumn("wall_time",
                                         timestamp=batch.column("wall_time").to_numpy()))
        return indexes

    def write(self, batch: pa.RecordBatch) -> None:
        """Send the batch to Rerun: every event's fields; steps drawn as the animat, the sensor
        panel and the prediction array; problem ends, teacher states, load metrics and the text
        log by kind. With ``durable``, wait until Rerun has written it."""
        is_step = pc.equal(batch.column("kind"), "step")
        if pc.any(is_step).as_py():
            steps = batch.filter(is_step)
            indexes = self._indexes(steps)
            self._mirror("step", steps, indexes)
            self._steps(steps, indexes)
        # The few other events: filtered once, without the list-typed prediction column, then
        # split by kind (filtering the whole wide batch once per kind costs more than the sends).
        others = batch.drop_columns(["prediction"]).filter(pc.invert(is_step))
        kinds = others.column("kind")
        gone = others.filter(pc.equal(kinds, "teacher_gone")).column("seq")
        if self._gone_at is None and len(gone):
            self._gone_at = gone[0].as_py()
        for kind in pc.unique(kinds).to_pylist():
            rows = others.filter(pc.equal(kinds, kind))
            indexes = self._indexes(rows)  # (once per kind: every entity below shares them)
            self._mirror(kind, rows, indexes)
            if kind == "problem_end":
                self._problem_ends(rows, indexes)
                self._log(kind, rows, indexes)
            elif kind == "teacher_state":
                self._teacher_states(rows, indexes)
            elif kind == "metric":
                self._metrics(rows)
            else:
                self._log(kind, rows, indexes)  # the interaction log: teacher and session
        self.stream.flush(timeout_sec=1e9 if self.durable else 0.0)

    def _mirror(self, kind: str, rows: pa.RecordBatch, indexes: list) -> None:
        # Arrow list arrays (one value per row) go to Rerun as they are; numpy or Python
        # sequences would be turned into a list of lists first, element by element.
        offsets = pa.array(np.arange(rows.num_rows + 1, dtype=np.int32))
        values = {"seq": pa.ListArray.from_arrays(offsets, rows.column("seq"))}
        for name in EVENT_FIELDS:
            if name == "prediction":
                continue
            column = rows.column(name)
            if column.null_count == len(column):
                continue
            if column.null_count:
                if name in _STRING_FIELDS:
                    column = pc.fill_null(column, "")
                elif pa.types.is_boolean(column.type):
                    column = pc.fill_null(column, False)
                elif pa.types.is_integer(column.type):
                    column = pc.fill_null(column, -1)
                else:
                    column = pc.fill_null(column, np.nan)
            values[name] = pa.ListArray.from_arrays(offsets, column)
        self.stream.send_columns(f"events/{kind}", indexes=indexes,
                                 columns=rr.AnyValues.columns(**values))

    def _teacher_states(self, rows: pa.RecordBatch, indexes: list) -> None:
        states = rows.column("state").to_pylist()
        if self._gone_at is not None:  # away after leaving is gone, in the lane
            seqs = rows.column("seq").to_pylist()
            states = ["gone" if state == "away" and seq > self._gone_at else state
                      for state, seq in zip(states, seqs)]
        self.stream.send_columns("teacher/state", indexes=indexes,
                                 columns=rr.StateChange.columns(state=states))

    def _positions(self, cells: np.ndarray) -> np.ndarray:
        return np.stack([cells % self.grid.n_cols + 0.5, cells // self.grid.n_cols + 0.5], axis=1)

    def _steps(self, rows: pa.RecordBatch, indexes: list) -> None:
        if self.live:  # (where a problem's start cell goes on the wall clock: its first step)
            self._step_walls.update(zip(rows.column("step").to_pylist(),
                                        rows.column("wall_time").to_pylist()))
        moved = rows.column("moved_to").to_numpy()
        by_teacher = pc.equal(rows.column("who"), "teacher").to_numpy(zero_copy_only=False)
        colours = np.where(by_teacher[:, None], TEACHER_COLOUR, ANIMAT_COLOUR).astype(np.uint8)
        self.stream.send_columns("world/animat", indexes=indexes, columns=rr.Points2D.columns(
            positions=self._positions(moved), colors=colours))
        panels = neighbour_images(rows.column("observation").to_numpy())
        self.stream.send_columns("sensors/neighbours", indexes=indexes,
                                 columns=rr.Image.columns(buffer=panels.reshape(len(panels), -1)))
        prediction = rows.column("prediction")
        flat = prediction.flatten().to_numpy(zero_copy_only=False)
        lengths = np.diff(prediction.offsets.to_numpy())
        self.stream.send_columns("learner/prediction_array", indexes=indexes,
                                 columns=rr.Scalars.columns(scalars=flat).partition(lengths))

    def _problem_ends(self, rows: pa.RecordBatch, indexes: list) -> None:
        # The animat's start cell, placed at the problem's first step.
        steps = rows.column("steps").to_numpy()
        first_steps = rows.column("step").to_numpy() - steps
        starts = [rr.TimeColumn("step", sequence=first_steps),
                  rr.TimeColumn("problem", sequence=rows.column("problem").to_numpy()),
                  rr.TimeColumn("sim_time", duration=rows.column("start_s").to_numpy())]
        if self.live:
            # at its first step's wall time (the problem's end came a problem's time later,
            # and put there the animat went back to its start after every problem)
            ends = rows.column("wall_time").to_pylist()
            walls = [self._step_walls.get(int(step), end) for step, end in zip(first_steps, ends)]
            done = int(rows.column("step").to_numpy().max())
            self._step_walls = {k: v for k, v in self._step_walls.items() if k >= done}
            starts.append(rr.TimeColumn("wall_time", timestamp=np.array(walls)))
        self.stream.send_columns("world/animat", indexes=starts, columns=rr.Points2D.columns(
            positions=self._positions(rows.column("cell").to_numpy())))
        phases = rows.column("detail")
        for phase in pc.unique(phases).to_pylist():  # (explore and exploit mixed is a sawtooth)
            these = rows.filter(pc.equal(phases, phase))
            steps = pc.cast(these.column("steps"), pa.float64()).to_numpy(zero_copy_only=False)
            self.stream.send_columns(f"metrics/steps_to_food/{phase}",
                                     indexes=self._indexes(these),
                                     columns=rr.Scalars.columns(scalars=steps))
        for entity, column in (("metrics/system_error", "value"),
                               ("metrics/population/macroclassifiers", "macro")):
            values = pc.fill_null(pc.cast(rows.column(column), pa.float64()), np.nan)
            self.stream.send_columns(entity, indexes=indexes, columns=rr.Scalars.columns(
                scalars=values.to_numpy(zero_copy_only=False)))

    def _metrics(self, rows: pa.RecordBatch) -> None:
        names = rows.column("detail")
        for name in pc.unique(names).to_pylist():
            these = rows.filter(pc.equal(names, name))
            group = ("index" if name == "load_index" else
                     f"time_s/{name}" if name.endswith("_s") else f"count/{name}")
            self.stream.send_columns(f"load/{group}", indexes=self._indexes(these),
                                     columns=rr.Scalars.columns(
                                         scalars=these.column("value").to_numpy()))

    def _log(self, kind: str, rows: pa.RecordBatch, indexes: list) -> None:
        lines = [describe(kind, row, self.grid) for row in rows.to_pylist()]
        level = "DEBUG" if kind in ("problem_start", "metric") else "INFO"
        self.stream.send_columns("log", indexes=indexes,
                                 columns=rr.TextLog.columns(text=lines, level=[level] * len(lines)))

    def close(self) -> None:
        """Write everything out and end the recording (the file's footer)."""
        self.stream.flush()
        self.stream.disconnect()


def _action(value) -> str:
    return ACTION_NAMES[value] if value is not None and 0 <= value < len(ACTION_NAMES) else "-"


#: A passive-teaching trigger in words (the log is read by people who may not know XCS).
_TRIGGER_WORDS = {"empty_match_set": "no rule matched", "low_confidence": "its rules unsure",
                  "either": "no rule, or unsure", "always": "asked every step"}


def describe(kind: str, e: dict, grid: GridMap | None = None) -> str:
    """One line of the interaction log for an event (cells as the world view's x, y with a
    ``grid``)."""

    def at(cell) -> str:
        if grid is None or cell is None:
            return f"cell {cell}"
        row, col = grid.position(int(cell))
        return f"x {col}, y {row}"

    if kind == "request":
        why = _TRIGGER_WORDS.get(e["trigger"], e["trigger"])
        return f"request {e['request']} ({why}) at {at(e['cell'])}"
    if kind == "answer":
        return f"answer {e['request']}: {_action(e['action'])} after {e['latency_s']:.2f} s"
    if kind == "miss":
        return f"request {e['request']} missed ({e['detail']})"
    if kind == "intervention":
        return (f"intervention: {_action(e['action'])} after {e['latency_s']:.2f} s at "
                f"{at(e['cell'])}")
    if kind == "taught":
        return f"taught {_action(e['action'])} (the learner chose {_action(e['decision'])})"
    if kind == "teacher_state":
        return f"teacher: {e['state']}"
    if kind == "teacher_gone":
        return f"teacher gone ({e['detail']})"
    if kind == "ready":
        return "teacher needed" if e["on"] else "teacher no longer needed"
    if kind == "input":
        # why it taught nothing, if it did not: unused, paused, late, resume, cleared
        why = f" ({e['detail']})" if e.get("detail") else ""
        return f"teacher input {_action(e['action'])}{why}"
    if kind == "stall":
        return f"stall: {e['value']:.2f} s taken out of the session clock"
    if kind == "problem_end":
        food = "food" if e["food"] else "cut"
        return (f"problem {e['problem']} ({e['detail']}): {e['steps']} steps, {food}, "
                f"system error {e['value']:.3f}")
    if kind == "metric":
        return f"{e['detail']} = {e['value']:.3g}"
    return f"{kind} {e.get('detail') or ''}".strip()
