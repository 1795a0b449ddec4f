"""Recording: one recorder, a Parquet event table and a Rerun file that agree, read back with
Rerun's own reader, replay and export, and nothing lost when a session is killed."""

from __future__ import annotations

import collections
import math
import os
import re
import shutil
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import simpy.rt

from study.cli import main
from study.errors import RunFolderError
from study.load_model import ClockConfig
from study.protocol import Condition
from study.recording import EVENT_SCHEMA, JournalSink, Recorder, TableSink, read_events
from study.recording.files import locate, read_rrd
from study.recording.table import in_order
from study.session import RecordingPlan, build_session, run_session
from study.teachers import HumanFactors
from study.teaching import TeacherConfig, TeacherKind, TeachingConfig, Timing
from tests.conftest import study_appending_to

PERSON = TeacherConfig(kind=TeacherKind.HUMAN, human=HumanFactors())


def anytime(budget: int = 20) -> Condition:
    return Condition(name="anytime", teaching=TeachingConfig(timing=Timing.ANYTIME,
                                                             budget=budget, teacher=PERSON),
                     clock=ClockConfig(available_s=600.0))


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A fully recorded session: its result and its files."""
    folder = tmp_path_factory.mktemp("recorded")
    plan = RecordingPlan.full(folder, "anytime__000", flush_interval_s=0.0)
    result = build_session(anytime(), 0, run_seed=3, problems=80, plan=plan).run()
    table = folder / "anytime__000.events.parquet"
    pa.parquet.write_table(result.events, table)  # as the sweep does with the journal
    (folder / "anytime__000.events.arrows").unlink()
    return result, folder


def kind_counts(table: pa.Table) -> dict[str, int]:
    return dict(collections.Counter(table.column("kind").to_pylist()))


def copy_of(folder: Path, tmp_path: Path, *, cut: bool = False) -> Path:
    """The recorded session's folder copied (to change it), its .rrd cut mid-message (a
    killed writer's) with ``cut``."""
    copy = tmp_path / "run"
    shutil.copytree(folder, copy)
    if cut:
        rrd = copy / "anytime__000.rrd"
        rrd.write_bytes(rrd.read_bytes()[: mid_message(rrd.read_bytes())])
    return copy


def test_recording_changes_no_result():
    plain = run_session(anytime(), 0, run_seed=3, problems=80)
    full = run_session(anytime(), 0, run_seed=3, problems=80,
                       plan=RecordingPlan(detail="full", flush_interval_s=0.0))
    pd.testing.assert_frame_equal(plain.problems, full.problems)
    assert plain.load == full.load


def test_every_step_and_interaction_is_an_event(recorded):
    result, _ = recorded
    counts = kind_counts(result.events)
    problems = result.problems
    assert counts["step"] == problems["steps"].sum()
    assert counts["problem_end"] == len(problems)
    assert counts["taught"] == problems["taught"].sum() == counts["intervention"]
    assert counts["session_start"] == counts["session_end"] == 1
    for kind in ("teacher_state", "ready", "teacher_gone", "input", "mode", "metric"):
        assert counts[kind] > 0, kind
    events = result.events.to_pandas()
    steps = events[events["kind"] == "step"]
    assert set(steps["who"]) == {"learner", "teacher"}
    assert (steps["who"] == "teacher").sum() == counts["taught"]
    assert steps["prediction"].map(len).eq(8).all()
    ordered = in_order(result.events).column("seq").to_numpy()
    assert (ordered == np.arange(len(ordered))).all()  # one event per sequence number


def test_events_are_put_in_order_only_when_they_are_not():
    ordered = pa.table({"seq": [0, 1, 5, 9], "kind": ["a", "b", "c", "d"]})
    assert in_order(ordered) is ordered  # (no copy of a table already in order)
    shuffled = pa.table({"seq": [5, 0, 9, 1], "kind": ["c", "a", "d", "b"]})
    assert in_order(shuffled).to_pydict() == ordered.to_pydict()
    tied = pa.table({"seq": [0, 0], "kind": ["a", "b"]})  # (not strictly increasing: sorted)
    assert in_order(tied).column("seq").to_pylist() == [0, 0]
    empty = ordered.slice(0, 0)
    assert in_order(empty).num_rows == 0


def test_the_rrd_holds_the_same_events_as_the_table(recorded):
    result, folder = recorded
    summary = read_rrd(folder / "anytime__000.rrd")
    assert summary.events == kind_counts(result.events)
    assert summary.complete and not summary.truncated


def test_the_rrd_has_the_documented_entities_and_timelines(recorded):
    from rerun.chunk import RrdReader

    _, folder = recorded
    entities: dict[str, set[str]] = collections.defaultdict(set)
    for chunk in RrdReader(folder / "anytime__000.rrd").stream():
        entities[chunk.entity_path].update(chunk.timeline_names)
    for entity in ("/world/map", "/world/animat", "/sensors/neighbours",
                   "/learner/prediction_array", "/teacher/state", "/metrics/steps_to_food/exploit",
                   "/metrics/system_error", "/metrics/population/macroclassifiers",
                   "/load/index", "/load/count/teach_count", "/load/time_s/vigilance_s", "/log",
                   "/events/step"):
        assert entity in entities, entity
    for entity in ("/world/animat", "/teacher/state", "/log", "/events/step"):
        assert {"step", "problem", "sim_time"} <= entities[entity], entity
    assert "wall_time" not in entities["/world/animat"]  # batch sessions: no wall clock


def test_the_rrd_views_show_who_moved_and_the_teacher_gone(recorded):
    """Taught steps are blue in the trail, the learner's red; the lane says 'gone' once the
    teacher has left (the table keeps 'away'); steps to food are a series per phase."""
    from rerun.chunk import RrdReader

    from study.recording.rerun_sink import STATE_COLOURS
    from study.world.palette import ANIMAT_COLOUR, TEACHER_COLOUR

    result, folder = recorded
    lane, colours, series = [], [], set()
    for chunk in RrdReader(folder / "anytime__000.rrd").stream():
        if chunk.is_static:
            continue
        rows = chunk.to_record_batch().to_pylist()
        if chunk.entity_path == "/teacher/state":
            lane += [(row["sim_time"].total_seconds(), row["StateChange:state"][0])
                     for row in rows]
        elif chunk.entity_path == "/world/animat":
            colours += [row["Points2D:colors"][0] for row in rows if row.get("Points2D:colors")]
        elif chunk.entity_path.startswith("/metrics/steps_to_food/"):
            series.add(chunk.entity_path.rsplit("/", 1)[1])
    lane.sort(key=lambda change: change[0])  # (stable: changes at one instant keep their order)
    events = result.events.to_pandas()
    gone = events.loc[events["kind"] == "teacher_gone", "sim_time"].iloc[0]
    assert {state for _, state in lane} <= set(STATE_COLOURS)
    assert lane[-1][1] == "gone" and all(state != "gone" for t, state in lane if t < gone - 1e-6)
    assert (events.loc[events["kind"] == "teacher_state", "state"] == "gone").sum() == 0

    def rgba(rgb):
        return (rgb[0] << 24) | (rgb[1] << 16) | (rgb[2] << 8) | 0xFF

    taught = int((events["kind"] == "taught").sum())
    assert colours.count(rgba(TEACHER_COLOUR)) == taught > 0
    assert colours.count(rgba(ANIMAT_COLOUR)) == (events["kind"] == "step").sum() - taught
    assert series == {"explore", "exploit"}


def test_a_check_tells_teaching_trials_from_problems(tmp_path, capsys):
    """Pre-teaching's trials are problems -T..-1 of the tables: `replay --check` said 1010
    problems for 1000 problems after 10 trials."""
    cond = Condition(name="pre", teaching=TeachingConfig(timing=Timing.PRE, trials=3,
                                                         teacher=PERSON))
    build_session(cond, 0, run_seed=1, problems=6,
                  plan=RecordingPlan.full(tmp_path, "pre__000", flush_interval_s=0.0)).run()
    assert main(["replay", str(tmp_path / "pre__000.rrd"), "--check"]) == 0
    assert re.match(r"pre__000: 6 problems and 3 teaching trial\(s\), \d+ steps; the session "
                    r"ended normally", capsys.readouterr().out)
    # the recording alone (no event table beside it) says the same
    (tmp_path / "pre__000.events.arrows").unlink()
    assert main(["replay", str(tmp_path / "pre__000.rrd"), "--check"]) == 0
    assert capsys.readouterr().out.startswith(
        "pre__000: 6 problems and 3 teaching trial(s); the session ended normally")


def test_the_interaction_log_speaks_plainly():
    """Triggers in words and cells as the world view's x, y (it said 'empty_match_set' and
    'cell 335', which nothing on screen shows)."""
    from study.recording.rerun_sink import describe
    from study.world import load_map

    grid = load_map("woods2")  # 30 columns: cell 335 is row 11, column 5
    assert describe("request", {"request": 9, "trigger": "empty_match_set", "cell": 335},
                    grid) == "request 9 (no rule matched) at x 5, y 11"
    assert describe("intervention", {"action": 6, "latency_s": 1.07, "cell": 335}, grid) == \
        "intervention: W after 1.07 s at x 5, y 11"


def test_an_untaught_sessions_layout_has_no_empty_teacher_views():
    """No teaching: the teacher's lane and load would stay empty (a lane 'away' throughout, an
    empty -1..1 plot: it looked broken), so the layout leaves them out."""
    from study.recording.rerun_sink import blueprint

    def views(container) -> list[str]:
        found = []
        for part in getattr(container, "contents", []):
            if not isinstance(part, str):
                found += ([part.name] if getattr(part, "name", None) else []) + views(part)
        return found

    taught, untaught = views(blueprint().root_container), views(
        blueprint(teacher=False).root_container)
    assert {"Teacher", "Load: time (s)", "Load index"} <= set(taught)
    assert set(untaught) == set(taught) - {"Teacher", "Load: time (s)", "Load: counts",
                                           "Load index"}


def test_a_live_session_also_has_the_wall_time(tmp_path):
    from rerun.chunk import RrdReader

    env = simpy.rt.RealtimeEnvironment(factor=0.01, strict=False)
    cond = Condition(name="live", clock=ClockConfig(step_s=1.0, reset_s=1.0))
    plan = RecordingPlan.full(tmp_path, "live__000")
    built = build_session(cond, 0, run_seed=1, problems=5, env=env, plan=plan)
    built.run()
    timelines = set()
    for chunk in RrdReader(tmp_path / "live__000.rrd").stream():
        if chunk.entity_path == "/events/problem_end":
            timelines.update(chunk.timeline_names)
    assert {"step", "problem", "sim_time", "wall_time"} <= timelines
    events = read_events(tmp_path / "live__000.events.arrows").table.to_pandas()
    assert events["wall_time"].notna().all()
    # the animat's start cell is on the wall clock at its problem's first step, not at the
    # problem's end (there it jumped back to the start after every problem)
    starts, moves = {}, {}
    for chunk in RrdReader(tmp_path / "live__000.rrd").stream():
        if chunk.entity_path == "/world/animat" and not chunk.is_static:
            batch = chunk.to_record_batch().to_pydict()
            into = moves if "Points2D:colors" in batch else starts
            for step, wall in zip(batch["step"], batch["wall_time"]):
                into.setdefault(step, wall)
    assert len(starts) == 5 and all(step in moves for step in starts)
    assert all(starts[step] == moves[step] for step in starts), (starts, moves)


def test_the_recorder_checks_fields_and_keeps_interactions_only_by_default():
    sink = TableSink()
    recorder = Recorder("s", [sink], now=lambda: 1.5)
    with pytest.raises(ValueError, match=r"event 'request' has unknown field\(s\) \['colour'\]"):
        recorder.emit("request", colour="red")
    recorder.emit("step", cell=1)  # a full-only kind: dropped
    recorder.emit("request", request=1, trigger="always", cell=4)
    recorder.close()
    assert kind_counts(sink.table()) == {"request": 1, "session_end": 1}
    assert sink.table().column("sim_time").to_pylist() == [1.5, 1.5]


def test_a_teacher_state_is_the_same_row_from_state_event_or_emit():
    # state_event() keeps the state in a slot of its own, emit() among the fields: one batch
    # of both, with other kinds between, has each field in its own row.
    sink = TableSink()
    clock = iter([0, 1.0, 2.5, 4.0])  # (a clock that starts at an integer)
    recorder = Recorder("s", [sink], now=lambda: next(clock))
    recorder.state_event("watching")
    recorder.emit("teacher_state", state="responding")
    recorder.problem, recorder.step = 3, 7
    recorder.emit("intervention", action=2, latency_s=0.5, cell=9)
    recorder.state_event("teaching")
    recorder.flush(force=True)
    rows = sink.table().to_pylist()
    assert [(r["seq"], r["sim_time"], r["kind"], r["state"], r["action"], r["problem"],
             r["step"]) for r in rows] == [
        (0, 0.0, "teacher_state", "watching", None, 0, 0),
        (1, 1.0, "teacher_state", "responding", None, 0, 0),
        (2, 2.5, "intervention", None, 2, 3, 7),
        (3, 4.0, "teacher_state", "teaching", None, 3, 7)]
    assert {r["session"] for r in rows} == {"s"}
    assert all(math.isnan(r["wall_time"]) for r in rows)
    assert sink.table().schema == EVENT_SCHEMA


def test_a_journal_cut_mid_write_is_read_up_to_its_last_batch(tmp_path):
    path = tmp_path / "s.events.arrows"
    journal = JournalSink(path)
    recorder = Recorder("s", [journal], now=lambda: 0.0, detail="full")
    for problem in range(5):
        recorder.problem = problem
        recorder.emit("problem_end", steps=3, food=True)  # flushes: one batch per problem
    size = path.stat().st_size
    cut = tmp_path / "cut.events.arrows"
    cut.write_bytes(path.read_bytes()[: size - 40])  # the last batch torn
    log = read_events(cut)
    assert log.truncated and not log.complete
    assert log.table.column("problem").to_pylist() == [0, 1, 2, 3]


def test_replay_and_export_name_what_is_wrong(tmp_path, capsys, recorded):
    _, folder = recorded
    assert main(["replay", str(folder), "--check"]) == 0
    assert "anytime__000: 80 problems" in capsys.readouterr().out
    foreign = tmp_path / "x.rrd"
    foreign.write_text("not a recording")
    assert main(["replay", str(foreign), "--check"]) == 2
    assert "expected a Rerun recording (.rrd, starting 'RRF2'), found a file that is not one" \
        in capsys.readouterr().err
    (tmp_path / "notes.txt").write_text("hello")
    assert main(["export", str(tmp_path / "notes.txt")]) == 2
    assert "found a file of neither kind" in capsys.readouterr().err
    assert main(["replay", str(tmp_path / "missing.rrd")]) == 2
    assert "found nothing there" in capsys.readouterr().err
    assert main(["replay", str(folder), "--session", "nope__000", "--check"]) == 2
    assert "no recorded session 'nope__000'; recorded: anytime__000" in capsys.readouterr().err
    # a file is one session: --session naming another is refused (it was left unread, and
    # the file's own session exported as if it were the one asked for)
    for recorded_file in (folder / "anytime__000.rrd", folder / "anytime__000.events.parquet"):
        assert main(["export", str(recorded_file), "--session", "none__000",
                     "--out", str(tmp_path / "x.csv")]) == 2
        assert (f"{recorded_file}: a file of session 'anytime__000', and --session asks for "
                f"'none__000'; give its folder") in capsys.readouterr().err
    assert not (tmp_path / "x.csv").exists()
    assert main(["replay", str(folder / "anytime__000.rrd"), "--session", "anytime__000",
                 "--check"]) == 0
    assert "anytime__000: 80 problems" in capsys.readouterr().out
    # a table with no more than the columns every reader needs, or one of them of another
    # type: one line, not a KeyError or ArrowNotImplementedError traceback
    bare = tmp_path / "bare__000.events.parquet"
    pq.write_table(pa.table({"session": ["s", "s"], "seq": [0, 1], "sim_time": [0.0, 1.0],
                             "kind": ["session_start", "session_end"]}), bare)
    assert main(["export", str(bare)]) == 2
    err = capsys.readouterr().err
    assert err == (f"study: error: {bare}: expected an event table with the column(s) "
                   f"detail (what its summary counts), found one without them\n"), err
    pq.write_table(pa.table({"session": ["s"], "seq": [0], "sim_time": [0.0], "kind": [3]}),
                   bare)
    assert main(["export", str(bare)]) == 2
    assert capsys.readouterr().err == (f"study: error: {bare}: expected an event table of "
                                       f"ics-study, found its column kind of type int64\n")


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_export_writes_the_event_table(recorded, tmp_path, fmt):
    result, folder = recorded
    out = tmp_path / f"events.{fmt}"
    assert main(["export", str(folder), "--format", fmt, "--out", str(out)]) == 0
    frame = pd.read_csv(out) if fmt == "csv" else pd.read_parquet(out)
    assert len(frame) == result.events.num_rows
    assert dict(collections.Counter(frame["kind"])) == kind_counts(result.events)
    if fmt == "csv":  # integer columns with gaps are written as integers, not as 304.0
        steps = result.events.to_pandas().query("kind == 'step'")
        lines = out.read_text().splitlines()
        header = lines[0].split(",")
        row = next(line.split(",") for line in lines[1:] if ",step," in line)
        for column in ("cell", "action", "observation", "moved_to"):
            assert row[header.index(column)] == str(int(steps[column].iloc[0]))
        # the prediction array in full, as every other number (it was rounded to 6 digits)
        written = [float(x) for x in frame.loc[frame["kind"] == "step", "prediction"].iloc[-1]
                   .split(" ")]
        recorded = list(steps["prediction"].iloc[-1])
        assert len(written) == 8 and all(a == b or (math.isnan(a) and math.isnan(b))
                                         for a, b in zip(written, recorded)), (written, recorded)


KILL_PROTOCOL = """\
name = "killed"
seed = 5
experiments = 1
problems = 100000

[recording]
full = "all"
flush_interval_s = 0.0

[[conditions]]
name = "none"
"""


def test_a_session_killed_with_sigkill_keeps_both_logs_up_to_its_last_problem(tmp_path, capsys):
    protocol = tmp_path / "killed.toml"
    protocol.write_text(KILL_PROTOCOL)
    out = tmp_path / "runs"
    study = Path(sys.executable).parent / "study"
    process = subprocess.Popen([str(study), "run", str(protocol), "--out", str(out), "--quiet",
                                "--no-analyze"], stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
    journal = None
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline:
            found = list(out.glob("*/sessions/*.events.arrows"))
            if found:
                journal = found[0]
                try:
                    log = read_events(journal)
                except RunFolderError:  # not even its schema yet
                    log = None
                if log and log.table.num_rows and \
                        kind_counts(log.table).get("problem_end", 0) >= 40:
                    break
            time.sleep(0.2)
        else:
            pytest.fail("the session recorded fewer than 40 problems in 120 s")
    finally:
        process.send_signal(signal.SIGKILL)
        process.wait()
    assert process.returncode == -signal.SIGKILL
    folder = journal.parent.parent
    log = read_events(journal)
    ends = log.table.to_pandas()
    finished = ends[ends["kind"] == "problem_end"]
    last = int(finished["problem"].max())
    assert finished["problem"].tolist() == list(range(last + 1))  # every one, in order
    steps = ends[(ends["kind"] == "step") & (ends["problem"] <= last)]
    assert steps.groupby("problem").size().tolist() == finished["steps"].tolist()
    assert not log.complete
    summary = read_rrd(folder / "sessions" / "none__000.rrd")
    assert abs(summary.events.get("problem_end", 0) - (last + 1)) <= 1  # killed between the two
    assert not summary.complete
    # replay and analysis work on what is left, and say the session was cut short
    assert main(["replay", str(folder), "--check"]) == 0
    assert "the session was cut short" in capsys.readouterr().out
    assert main(["analyze", str(folder)]) == 0
    capsys.readouterr()
    report = (folder / "analysis" / "report.md").read_text()
    assert "This run was cut short" in report


def _viewer_available() -> str | None:
    if shutil.which("xvfb-run") is None and not os.environ.get("DISPLAY"):
        return "no display and no xvfb-run (apt-get install xvfb mesa-vulkan-drivers)"
    if not list(Path("/usr/share/vulkan/icd.d").glob("lvp_icd*.json")):
        return "no software Vulkan (apt-get install mesa-vulkan-drivers)"
    return None


@pytest.mark.skipif(_viewer_available() is not None, reason=str(_viewer_available()))
def test_the_real_rerun_viewer_draws_the_world(recorded, tmp_path, capsys):
    _, folder = recorded
    png = tmp_path / "shot.png"
    # Something already listens on the viewer's default port (as an open viewer would): the
    # screenshot must still come from a viewer of its own (it hung until its timeout before).
    with socket.socket() as taken:
        taken.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            taken.bind(("0.0.0.0", 9876))
            taken.listen()
        except OSError:
            pass  # taken already: the same situation
        assert main(["replay", str(folder), "--screenshot", str(png)]) == 0
    import matplotlib.image

    image = (matplotlib.image.imread(png)[..., :3] * 255).round().astype(int)
    height, width = image.shape[:2]
    world = image[: height // 2, : width // 2]  # the world view fills the top left
    def share(colour):
        return float(np.all(np.abs(world - colour) <= 6, axis=-1).mean())
    assert share((236, 236, 228)) > 0.10  # blank cells
    assert share((95, 95, 105)) > 0.01  # O rocks
    assert share((150, 100, 55)) > 0.01  # Q rocks
    elsewhere = image[height // 2:, width // 2:]
    assert float(np.all(np.abs(elsewhere - (236, 236, 228)) <= 6, axis=-1).mean()) < 0.05


def test_a_screenshot_uses_the_wayland_display_there_is(recorded, tmp_path, monkeypatch, capsys):
    # Only DISPLAY used to count: a Wayland desktop was sent to xvfb-run (or refused without
    # it). Here the Wayland display is a name with no compositor behind it, so the real viewer
    # must be the one that fails, saying so - not xvfb-run rendering it.
    _, folder = recorded
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.setenv("WAYLAND_DISPLAY", "ics-study-no-compositor")
    png = tmp_path / "shot.png"
    assert main(["replay", str(folder), "--screenshot", str(png)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("study: error: the Rerun viewer could not render "), err
    assert "wayland" in err.lower() and "\x1b[" not in err and "WARN" not in err, err
    assert not png.exists()


def test_a_screenshot_of_a_cut_recording_leaves_no_copy_behind(recorded, tmp_path, monkeypatch,
                                                                 capsys):
    _, folder = recorded
    copy = copy_of(folder, tmp_path, cut=True)
    # (a viewer that fails at once, as in the test above: the copy goes whatever came of it)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.setenv("WAYLAND_DISPLAY", "ics-study-no-compositor")
    assert main(["replay", str(copy), "--screenshot", str(tmp_path / "shot.png")]) == 2
    assert "opening the readable part" in capsys.readouterr().out
    assert sorted(path.name for path in copy.iterdir() if path.name.startswith(".")) == []


def test_a_whole_recording_is_replayed_beside_a_damaged_event_table(recorded, tmp_path, capsys):
    _, folder = recorded
    copy = copy_of(folder, tmp_path)
    table = copy / "anytime__000.events.parquet"
    table.write_bytes(table.read_bytes()[:5000])
    assert main(["replay", str(copy / "anytime__000.rrd"), "--check"]) == 0
    out = capsys.readouterr().out
    assert "the session ended normally (its event table is not readable - " in out, out
    assert f"{table}: a damaged Parquet file" in out
    table.write_bytes(b"")  # (an event table is written whole: an empty one was damaged)
    assert main(["export", str(table)]) == 2
    assert f"{table}: an empty file, where an event table was expected (one is written " \
           f"whole" in capsys.readouterr().err


def test_a_folder_of_session_folders_is_told_from_an_empty_one(tmp_path, capsys):
    live = tmp_path / "live"  # as study live leaves it: a folder per session
    for name in ("P01__study__pre__20261224-010101", "P01__study__anytime__20261224-010202"):
        (live / name).mkdir(parents=True)
        (live / name / "session.json").write_text("{}")
    assert main(["export", str(live)]) == 2
    assert (f"{live}: expected recorded sessions (.rrd or event tables), found a folder of 2 "
            f"session or run folder(s) (P01__study__anytime__20261224-010202, "
            f"P01__study__pre__20261224-010101); give them, e.g. {live}/P01__*/") in \
        capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["export", str(tmp_path / "empty")]) == 2
    assert "found none" in capsys.readouterr().err


def test_a_miss_is_on_disk_as_soon_as_it_is_recorded(tmp_path):
    # A participant who looks away misses requests with nothing taught in between: a session
    # killed then lost the misses since the last answer (what calibration fits lapses from).
    from study.recording.events import Recorder
    from study.recording.table import JournalSink, read_events

    journal = tmp_path / "s.events.arrows"
    recorder = Recorder("s", [JournalSink(journal)], now=lambda: 1.0, flush_interval_s=0.0)
    recorder.emit("request", request=1, trigger="empty_match_set", cell=3)
    recorder.emit("miss", request=1, detail="unnoticed")
    kinds = read_events(journal).table.column("kind").to_pylist()  # (as a kill leaves it)
    assert kinds == ["request", "miss"]


def test_a_check_says_where_the_recording_and_the_table_differ(recorded, tmp_path, capsys):
    _, folder = recorded
    copy = copy_of(folder, tmp_path)
    assert main(["replay", str(copy), "--session", "anytime__000", "--check"]) == 0
    assert "differ" not in capsys.readouterr().out  # (one session's two logs agree)
    # another session's recording under this one's name: --check summarised the table only
    other = tmp_path / "other"
    build_session(anytime(), 1, run_seed=4, problems=30,
                  plan=RecordingPlan.full(other, "x", flush_interval_s=0.0)).run()
    shutil.copy(other / "x.rrd", copy / "anytime__000.rrd")
    assert main(["replay", str(copy), "--session", "anytime__000", "--check"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"its recording and its event table differ: \d+ steps in the \.rrd, \d+ in "
                     r"the table", out), out


@pytest.mark.parametrize(("ends_lost", "said"), [(1, False), (2, True)])
def test_a_killed_sessions_logs_a_problem_apart_are_not_said_to_differ(recorded, tmp_path,
                                                                       capsys, ends_lost, said):
    # docs/recording.md: a session killed between its two logs' writes leaves them at most a
    # problem apart; more than that is worth saying
    result, folder = recorded
    copy = tmp_path / "run"
    copy.mkdir()
    shutil.copy(folder / "anytime__000.rrd", copy)
    events = in_order(result.events)
    kinds = events.column("kind").to_pylist()
    last_ends = [i for i, kind in enumerate(kinds) if kind == "problem_end"][-ends_lost]
    cut = events.slice(0, last_ends)  # (the journal as a kill leaves it: no session_end)
    with pa.OSFile(str(copy / "anytime__000.events.arrows"), "wb") as sink:
        writer = pa.ipc.new_stream(sink, cut.schema)
        writer.write_table(cut)
    assert main(["replay", str(copy), "--check"]) == 0
    assert ("its recording and its event table differ" in capsys.readouterr().out) is said


def test_locate_finds_the_first_recorded_session_of_a_run(recorded):
    _, folder = recorded
    files = locate(folder)
    assert files.name == "anytime__000" and files.rrd is not None
    with pytest.raises(RunFolderError, match="expected a session"):
        locate(folder / "nothing-here")
    assert EVENT_SCHEMA.field("prediction").type == pa.list_(pa.float64())


def test_export_never_overwrites_the_recording_and_names_a_bad_out(recorded, tmp_path, capsys):
    # a copy of the session: the exports written beside it would otherwise be in the folder
    # the module's other tests read, for those that happen to run later
    folder = tmp_path / "recorded"
    shutil.copytree(recorded[1], folder)
    table = folder / "anytime__000.events.parquet"
    before = table.read_bytes()
    # --out naming the session's own files: refused, nothing written
    for own in (table, folder / "anytime__000.rrd"):
        assert main(["export", str(folder), "--format", "csv", "--out", str(own)]) == 2
        err = capsys.readouterr().err
        assert f"--out {own}: that file holds what was recorded" in err, err
    assert table.read_bytes() == before
    # the default Parquet export goes beside the table, not over it
    assert main(["export", str(folder), "--format", "parquet"]) == 0
    assert f"wrote {folder / 'anytime__000.export.parquet'}" in capsys.readouterr().out
    assert table.read_bytes() == before
    exported = pd.read_parquet(folder / "anytime__000.export.parquet")
    assert exported.equals(read_events(table).table.to_pandas())
    # an --out that cannot be written: one line each, no traceback
    assert main(["export", str(folder), "--out", str(tmp_path / "no-such" / "x.csv")]) == 2
    err = capsys.readouterr().err
    assert "expected an existing folder to write into" in err and "Traceback" not in err
    assert main(["export", str(folder), "--out", str(tmp_path)]) == 2
    assert "expected a file to write, found a folder" in capsys.readouterr().err
    # another existing file is not written over (it was, and the user's data was gone) ...
    mine = tmp_path / "mydata.csv"
    mine.write_text("precious,data\n")
    for fmt in ("csv", "parquet"):
        target = mine if fmt == "csv" else mine.with_suffix(".parquet")
        target.write_bytes(mine.read_bytes())
        assert main(["export", str(folder), "--out", str(target)]) == 2
        assert f"--out {target}: expected a new file or an earlier export, found another " \
            "file there (nothing was written; --force writes over it)" in capsys.readouterr().err
        assert target.read_text() == "precious,data\n"
    # ... an earlier export is, as asked; and anything with --force
    for fmt in ("csv", "parquet"):
        export = tmp_path / f"again.{fmt}"
        for _ in range(2):
            assert main(["export", str(folder), "--out", str(export)]) == 0, \
                capsys.readouterr().err
    assert main(["export", str(folder), "--out", str(mine), "--force"]) == 0
    assert mine.read_text().startswith("session,")
    # --force over another name of a recorded table (a hard link, which no name check can
    # tell apart): the export is a new file renamed into place, and the recording stays whole
    other_name = tmp_path / "linked.parquet"
    other_name.hardlink_to(table)
    assert main(["export", str(folder), "--out", str(other_name), "--force"]) == 0
    assert table.read_bytes() == before
    assert pd.read_parquet(other_name).equals(exported)
    # ... and through a symbolic link to a file of one's own, that file is what is replaced
    pointer = tmp_path / "pointer.csv"
    pointer.symlink_to(mine)
    mine.write_text("precious,data\n")
    assert main(["export", str(folder), "--out", str(pointer), "--force"]) == 0
    assert pointer.is_symlink() and mine.read_text().startswith("session,")
    # /dev/stdout sent to a file (appended to) is written through, not replaced or truncated
    done, added = study_appending_to(tmp_path / "log.csv", "export", str(folder), "--out",
                                     "/dev/stdout")
    assert done.returncode == 0, done.stderr
    assert added.startswith("session,seq,")
    assert "wrote /dev/stdout" in done.stderr
    # an export made before exports were marked is taken for one at its default name only
    default = folder / "anytime__000.export.parquet"
    pa.parquet.write_table(pa.parquet.read_table(default).replace_schema_metadata({}), default)
    assert main(["export", str(folder), "--format", "parquet"]) == 0, capsys.readouterr().err
    # a copy of a recorded event table has an export's columns, but is no export
    backup = tmp_path / "backup.parquet"
    backup.write_bytes(table.read_bytes())
    assert main(["export", str(folder), "--out", str(backup)]) == 2
    assert "found another file there" in capsys.readouterr().err
    assert backup.read_bytes() == table.read_bytes()


def mid_message(data: bytes, share: float = 2 / 3) -> int:
    """An offset in the middle of the payload of the message about ``share`` into an .rrd file
    (its messages: a 12-byte file header, then each a 16-byte header - kind and length, little
    endian - and its payload). A cut at a fixed share of the file could land on a message
    boundary or in a header, which reads as a shorter file, not a cut one (seen once)."""
    offset = 12
    while True:
        _, length = struct.unpack_from("<QQ", data, offset)
        end = offset + 16 + length
        if end > len(data) * share and length > 64:
            return offset + 16 + length // 2
        offset = end


def test_a_cut_recording_is_read_from_a_copy_that_is_no_session(recorded, tmp_path, capsys):
    _, folder = recorded
    copy = copy_of(folder, tmp_path, cut=True)
    rrd = copy / "anytime__000.rrd"
    summary = read_rrd(rrd)  # (as for the viewer: the readable part, copied beside it)
    assert summary.truncated and summary.readable == copy / ".anytime__000.cut.rrd"
    assert summary.readable.is_file() and locate(copy).others == ()  # the copy is no session
    assert main(["replay", str(copy), "--check"]) == 0
    out = capsys.readouterr().out
    assert "its recording was cut mid-write: its readable part was checked" in out, out
    assert "other recorded sessions" not in out
    # a check opens no viewer, so it leaves no copy behind
    assert sorted(path.name for path in copy.iterdir() if path.name.startswith(".")) == []
    # cut before any of its data was complete: one line, exit 2, and no copy left beside it
    lone = tmp_path / "alone" / "t1000.rrd"
    lone.parent.mkdir()
    lone.write_bytes(rrd.read_bytes()[:1000])
    for command in (["replay", str(lone), "--check"], ["export", str(lone)]):
        assert main(command) == 2
        err = capsys.readouterr().err
        assert f"{lone}: a Rerun recording cut short before any of the session's data was " \
            "complete: nothing to read" in err and "Traceback" not in err, err
    assert sorted(path.name for path in lone.parent.iterdir()) == ["t1000.rrd"]


def without_footer(data: bytes) -> bytes:
    """An .rrd's bytes up to its footer (its last message, of kind 0, and the trailer after it,
    which end in b"RRF2FOOT"): a recording whose writer was stopped before closing it."""
    assert data.endswith(b"RRF2FOOT\x01\x00\x00\x00"), data[-16:]
    offset, last = 12, None
    while offset + 16 <= len(data):
        kind, length = struct.unpack_from("<QQ", data, offset)
        if offset + 16 + length > len(data):
            break
        if kind == 0:
            last = offset
        offset += 16 + length
    assert last is not None
    return data[:last]


def test_a_recording_without_its_footer_is_said_to_be_not_closed(recorded, tmp_path, capsys):
    _, folder = recorded
    copy = copy_of(folder, tmp_path)
    rrd = copy / "anytime__000.rrd"
    whole = read_rrd(rrd)
    assert whole.footer and not whole.truncated
    rrd.write_bytes(without_footer(rrd.read_bytes()))
    opened = read_rrd(rrd)
    # every message of the session is there, read in place: only the footer is missing
    assert not opened.footer and not opened.truncated and opened.readable == rrd
    assert opened.events == whole.events and opened.complete
    assert main(["replay", str(copy), "--check"]) == 0
    out = capsys.readouterr().out
    assert "the session ended normally" in out
    assert ("its recording was not closed (no footer: the process writing it was stopped "
            "after the session's end), so the viewer reads it whole") in out, out
    # a whole recording says nothing of it
    assert main(["replay", str(folder), "--check"]) == 0
    assert "not closed" not in capsys.readouterr().out
