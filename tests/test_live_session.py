"""The flow of live sessions: requests, pauses, the clock, the screens and what a session
leaves, on real pygame (dummy video driver, synthetic keys) and real SimPy."""

from __future__ import annotations

import collections
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pandas as pd
import pygame
import pytest
import simpy

from analysis.report import analyze
from study.ics import kernels as K
from study.live.app import FRAME_S, STALL_S, LiveSession, run_live
from study.protocol import parse_protocol
from study.recording import read_events
from study.session import RecordingPlan, build_session
from study.teachers.joystick import JoystickTeacher
from study.world import grid_tables, load_map
from tests.conftest import PROTOCOLS
from tests.live_support import events_of, in_session, key, post_quit

KEYS = (pygame.K_w, pygame.K_e, pygame.K_d, pygame.K_c, pygame.K_x, pygame.K_z, pygame.K_a,
        pygame.K_q)
TABLES = grid_tables(load_map("woods2"))


def best(cell: int) -> int:
    mask = int(TABLES.optimal[cell])
    return next((a for a in range(8) if mask >> a & 1), 0)




def protocol(conditions: str, *, problems: int = 4, step_s: float = 1.0, reset_s: float = 0.5,
             available_s: float = 600.0):
    text = (f'name = "flow"\nseed = 1\nexperiments = 1\nproblems = {problems}\n'
            f"[clock]\nstep_s = {step_s}\nreset_s = {reset_s}\navailable_s = {available_s}\n"
            + textwrap.dedent(conditions))
    return parse_protocol(text, source="flow")


ANYTIME = """
[[conditions]]
name = "anytime"
[conditions.teaching]
timing = "anytime"
budget = 5
"""
PASSIVE = """
[[conditions]]
name = "passive"
[conditions.teaching]
timing = "passive"
budget = 50
trigger = "always"
patience_s = 1.0
"""


# --- the scheduler with a person, on a plain SimPy clock -----------------------------------


def live_scheduler(conditions: str = PASSIVE, problems: int = 2):
    """A session taught by a JoystickTeacher on ``simpy.Environment``: the clock moves only
    when the test says so."""
    condition = protocol(conditions).conditions[0]
    teacher = JoystickTeacher(TABLES)
    built = build_session(condition, 0, run_seed=1, problems=problems, env=simpy.Environment(),
                          teacher=teacher, plan=RecordingPlan(detail="full"))
    built.scheduler.start()
    return built, teacher


def logged(built):
    built.recorder.flush(force=True)
    return built.sink.table().to_pandas().sort_values("seq")


def until_request(built):
    env, scheduler = built.scheduler.env, built.scheduler
    while scheduler.open_request is None:
        env.step()
    return scheduler.open_request


def test_after_a_missed_request_nothing_waits_and_a_move_is_late():
    built, teacher = live_scheduler()
    env = built.scheduler.env
    first = until_request(built)
    env.run(until=first.raised + 0.5)
    assert teacher.waiting  # the person's answer is waited for
    env.run(until=first.raised + 1.5)  # the patience (1 s) is over: missed
    assert built.scheduler.open_request is None
    assert not teacher.waiting and not teacher.offer(3)
    # a move in the very instant of the miss is taken by the wait, and logged as late
    second = until_request(built)
    env.run(until=second.raised + 1.0)  # stops before the patience's timeout is processed
    assert teacher.waiting and teacher.offer(5)
    env.run(until=second.raised + 1.5)
    events = logged(built)
    misses = events[events["kind"] == "miss"]
    assert misses["request"].tolist() == [first.number, second.number]
    inputs = events[events["kind"] == "input"]
    assert inputs[["action", "detail"]].values.tolist() == [[5, "late"]]
    assert not (events["kind"] == "answer").any()


def test_a_pause_stops_the_patience_of_an_open_request():
    built, teacher = live_scheduler()
    scheduler, env = built.scheduler, built.scheduler.env
    request = until_request(built)
    raised = request.raised
    env.run(until=raised + 0.5)
    scheduler.pause("key")
    env.run(until=raised + 10.0)  # paused far beyond the patience: still open
    assert scheduler.open_request is request and request.open
    scheduler.resume("key")
    env.run(until=raised + 10.4)  # 0.5 s of patience were left
    assert request.open
    env.run(until=raised + 11.0)
    events = logged(built)
    miss = events[events["kind"] == "miss"]
    assert miss["request"].iloc[0] == request.number
    assert miss["sim_time"].iloc[0] == pytest.approx(raised + 10.5)


def test_an_intervention_that_meets_the_robot_paused_is_taken_after_the_pause():
    built, teacher = live_scheduler(ANYTIME)
    scheduler, env = built.scheduler, built.scheduler.env
    learner, world = scheduler.learner, scheduler.world
    taught_on = []  # (the state the learner had sensed, the robot's observation) at teach()
    teach = learner.teach

    def recording_teach(action):
        taught_on.append((int(learner._meta[K.STATE]), world.observation))
        return teach(action)

    learner.teach = recording_teach
    env.run(until=3.2)  # into the first problem (reset 0.5, steps of 1 s)
    scheduler.pause("key")
    env.run(until=6.0)  # the step under way ends: the robot holds
    held_at = env.now
    assert teacher.waiting and teacher.offer(2)  # the move raced the pause
    env.run(until=8.0)  # the interruption is kept, not a crash of the robot
    assert built.scheduler.robot.is_alive
    assert not (logged(built)["kind"] == "intervention").any()
    scheduler.resume("key")
    env.run(until=10.0)
    events = logged(built)
    intervention = events[events["kind"] == "intervention"]
    assert intervention["action"].tolist() == [2]
    assert intervention["sim_time"].iloc[0] > held_at
    # it teaches the state the robot is in after the pause, sensed afresh (not the step
    # before the pause, long rewarded)
    assert len(taught_on) == 1 and taught_on[0][0] == taught_on[0][1]


def test_the_taught_counter_never_counts_a_problem_twice():
    """What the window shows as 'taught' is the taught events so far, at every event -
    also while the robot resets between problems."""
    pre = """
    [[conditions]]
    name = "pre"
    [conditions.teaching]
    timing = "pre"
    trials = 3
    [conditions.teaching.teacher]
    kind = "oracle"
    """
    condition = protocol(pre, reset_s=2.0).conditions[0]
    # (on a plain clock, as a window steps it: the batch clock's step may hold many waits)
    built = build_session(condition, 0, run_seed=1, problems=2, env=simpy.Environment(),
                          plan=RecordingPlan(detail="full"))
    scheduler = built.scheduler
    robot = scheduler.start()
    checked = collections.Counter()
    while robot.is_alive:
        scheduler.env.step()
        events = logged(built)
        assert scheduler.taught == (events["kind"] == "taught").sum()
        checked["resetting" if scheduler._resetting else "stepping"] += 1
    assert scheduler.taught > 0 and checked["resetting"] > 0 and checked["stepping"] > 10


# --- whole sessions in the window ------------------------------------------------------


def test_a_move_after_a_missed_request_is_in_the_log(tmp_path):
    state = {}

    def driver(s):
        if not isinstance(s, LiveSession):
            pygame.event.post(key(pygame.K_RETURN))
            return
        sch = s.scheduler
        if s.screen != "session" or "posted" in state and state["frames"] == 5:
            post_quit()
        elif "posted" in state:
            state["frames"] += 1
        elif sch.missed_request is not None and sch.open_request is None:
            state["waiting"] = s.teacher.waiting
            pygame.event.post(key(pygame.K_w))  # the person pushes N between two requests
            state.update(posted=True, frames=0)

    folders = run_live(protocol(PASSIVE), "P1", tmp_path, speed=4.0, driver=driver)
    assert state["waiting"] is False
    events = events_of(folders[0])
    inputs = events[events["kind"] == "input"]
    assert inputs[["action", "detail"]].values.tolist() == [[0, "late"]]


def test_the_clock_starts_with_the_session_and_a_stall_is_lost_time(tmp_path):
    """The session clock starts at 0 with the first frame, and neither the time spent building
    the session nor a stall of the loop (here the driver, standing in for a slow machine) is
    caught up in a burst; apart from the stall, the clock keeps the wall clock's pace (the
    timer's ordinary jitter is caught up)."""
    speed = 4.0
    clock = []
    wall = []

    def driver(s):
        clock.append(s.env.now)
        wall.append(time.monotonic())
        if len(clock) == 20:
            time.sleep(0.5)  # 2 s of session clock at this speed: the loop stalls
        if s.env.now > 6.0:
            post_quit()

    folders = run_live(protocol(PASSIVE), "P1", tmp_path, speed=speed, driver=in_session(driver))
    assert clock[0] == 0.0 and len(clock) > 20
    steps = [b - a for a, b in zip(clock, clock[1:])]
    assert max(steps) <= (STALL_S + FRAME_S) * speed + 1e-6, max(steps)
    assert steps[20] <= (STALL_S + FRAME_S) * speed  # the frame after the stall
    events = events_of(folders[0])
    # the stall is in the log (and any other the machine had), and apart from the stalls the
    # clock keeps the wall clock's pace (it was 2% slow when all jitter was dropped)
    stalls = events.loc[events["kind"] == "stall", "value"]
    assert stalls.max() >= 0.5 - FRAME_S
    elapsed = (wall[-1] - wall[0] - stalls.sum()) * speed
    assert clock[-1] - clock[0] == pytest.approx(elapsed, rel=0.01, abs=FRAME_S * speed), \
        (clock[-1] - clock[0]) / elapsed
    assert (events["kind"] == "request").sum() >= 1


def test_paused_when_the_teachers_time_runs_out_the_session_still_ends(tmp_path):
    frames = collections.Counter()

    def driver(s):
        if not isinstance(s, LiveSession) or s.screen == "questionnaire":
            pygame.event.post(key(pygame.K_RETURN))
            return
        frames["session"] += 1
        if frames["session"] == 2:
            pygame.event.post(key(pygame.K_SPACE))  # paused, and left so

    folders = run_live(protocol(ANYTIME, problems=3, available_s=2.0), "P1", tmp_path,
                       speed=4.0, driver=driver)
    record = json.loads((folders[0] / "session.json").read_text())
    assert record["status"] == "complete" and record["problems"] == 3
    events = events_of(folders[0])
    assert events.loc[events["kind"] == "control", "detail"].tolist() == [
        "pause (key)", "resume (part done)"]
    assert events.loc[events["kind"] == "teacher_gone", "detail"].tolist() == ["time"]


def test_focus_lost_before_the_session_starts_it_with_the_person_away(tmp_path):
    """The window lost the focus on the instruction screen (the person went on with the
    joystick's confirm button, say): the session starts with the person away, so the
    requests they could not see are misses while away, not lapses while watching."""
    states = []

    def driver(s):
        if not isinstance(s, LiveSession):
            pygame.event.post(pygame.event.Event(pygame.WINDOWFOCUSLOST))
            pygame.event.post(key(pygame.K_RETURN))
            return
        if s.screen != "session":
            post_quit()
            return
        states.append(s.scheduler.attending)
        if s.scheduler.missed_request is not None or s.env.now > 5:
            post_quit()

    folders = run_live(protocol(PASSIVE), "P1", tmp_path, speed=4.0, driver=driver)
    assert states and not any(states)
    events = events_of(folders[0])
    assert events.loc[events["kind"] == "teacher_state", "state"].iloc[-1] == "away"
    misses = events[events["kind"] == "miss"]
    assert len(misses) >= 1 and (misses["detail"] == "unnoticed").all()


def test_reading_input_does_not_sleep_past_a_stick_direction_coming_due():
    """No event marks the end of a stick's dwell, so the wait for input ends there: the move
    comes with the dwell, not with the next frame (or, here, a 30 s timeout)."""
    from study.live.app import Controls
    from study.live.input import InputConfig

    pygame.display.init()
    try:
        pygame.display.set_mode((10, 10))
        controls = Controls(InputConfig(dwell_s=0.05))
        pygame.event.clear()
        for axis, value in ((0, 1.0), (1, 0.0)):  # pushed east
            pygame.event.post(pygame.event.Event(pygame.JOYAXISMOTION, instance_id=0,
                                                 axis=axis, value=value))
        first = controls.read(0.0)  # the push is seen; its dwell has not ended
        assert [c.kind for c in first] == []
        started = time.monotonic()
        moves = controls.read(30.0)
        assert time.monotonic() - started < 5.0
        assert [(c.kind.value, c.direction) for c in moves] == [("move", 2)]
    finally:
        pygame.display.quit()


def test_quitting_asks_first_and_any_other_key_takes_the_question_back(tmp_path):
    """One escape (or a stray press of the pad's quit button) pauses and asks; a direction
    takes the question back (logged, moving nothing) and the session goes on; two escapes
    quit. On the questionnaire the same: one escape and then tab leave it to be answered."""
    from study.live.app import QuitGuard

    seen = {}
    stage = collections.Counter()

    def driver(s):
        stage["frames"] += 1
        if stage["frames"] > 3000:  # lost: close the window (quits at once), fail below
            pygame.event.post(pygame.event.Event(pygame.QUIT))
        if not isinstance(s, LiveSession):
            pygame.event.post(key(pygame.K_RETURN))
            return
        step = stage["step"]
        if s.screen == "questionnaire":
            if step == 4:
                pygame.event.post(key(pygame.K_ESCAPE))
                stage["step"] = 5
            elif step == 5:
                seen["tlx asked"] = s.controls.quit_guard.asked
                pygame.event.post(key(pygame.K_TAB))  # no: back to the questionnaire
                stage["step"] = 6
            elif step == 6:
                seen["tlx after tab"] = s.controls.quit_guard.asked
                pygame.event.post(key(pygame.K_RETURN))
                stage["step"] = 7
            return
        if step == 0 and s.env.now > 0.5:
            pygame.event.post(pygame.event.Event(pygame.JOYBUTTONDOWN, instance_id=0,
                                                 button=6))  # the pad's quit button
            stage["step"] = 1
        elif step == 1:
            s.refresh()
            seen["asked"] = (s.scheduler.paused, s.view.paused)
            pygame.event.post(key(pygame.K_w))  # any other key: no
            stage["step"] = 2
        elif step == 2:
            seen["after no"] = (s.scheduler.paused, s.controls.quit_guard.asked)
            stage["step"] = 3
        elif step == 3 and s.env.now > 2.0:
            post_quit()
            stage["step"] = 4

    folders = run_live(protocol(PASSIVE, problems=400), "P1", tmp_path, speed=4.0,
                       driver=driver)
    assert stage["frames"] <= 3000, (stage, seen)
    assert seen["asked"] == (True, QuitGuard.QUESTION)
    assert seen["after no"] == (False, False)
    events = events_of(folders[0])
    controls = events.loc[events["kind"] == "control", "detail"].tolist()
    assert controls == ["pause (quit asked)", "resume (quit cancelled)", "pause (quit asked)",
                        "quit"]
    inputs = events[events["kind"] == "input"]
    assert inputs["detail"].tolist() == ["paused"] and not (events["kind"] == "answer").any()
    record = json.loads((folders[0] / "session.json").read_text())
    assert record["status"] == "quit" and record["quit"]
    # the questionnaire is not reached after a quit in the session; a second run shows the
    # question there: one escape, then tab, and it is still answered
    stage["step"], stage["frames"] = 4, 0
    quick = protocol(PASSIVE, problems=2, available_s=1.0)
    folders = run_live(quick, "P1", tmp_path / "tlx", speed=4.0, driver=driver)
    assert stage["frames"] <= 3000, (stage, seen)
    assert seen["tlx asked"] and not seen["tlx after tab"]
    record = json.loads((folders[0] / "session.json").read_text())
    assert record["status"] == "complete" and not record["quit"] and record["tlx"] is not None


def test_a_run_cut_short_goes_on_from_a_later_part(tmp_path):
    """--from-part 2: the participant's second condition only, in their order, and its record
    says which part it was."""
    from study.live.app import condition_order

    def finish(s):
        if not s.scheduler.present:
            return
        if s.teacher.waiting and not s.scheduler.paused:
            pygame.event.post(key(KEYS[best(s.scheduler.world.cell)]))

    two = protocol(SCREENS, problems=3)
    order = [two.conditions[i].name for i in condition_order(2, 3)]
    folders = run_live(two, "P3", tmp_path, speed=20.0, driver=in_session(finish),
                       from_part=2)
    assert [f.name.split("__")[2] for f in folders] == order[1:]
    record = json.loads((folders[0] / "session.json").read_text())
    assert record["part"] == 2 and record["condition"] == order[1]


def test_closing_the_window_quits_at_once():
    from study.live.app import QuitGuard
    from study.live.input import Command, Kind

    guard = QuitGuard()
    assert guard.offer(Command(Kind.QUIT, source="window")) == "quit"
    assert guard.offer(Command(Kind.QUIT, source="keyboard")) == "ask"
    assert guard.offer(Command(Kind.FOCUS_LOST, source="window")) is None  # not an answer
    assert guard.offer(Command(Kind.QUIT, source="button", device=0)) == "quit"
    assert guard.offer(Command(Kind.MOVE, direction=2, source="keyboard")) is None


SCREENS = """
[[conditions]]
name = "pre"
[conditions.teaching]
timing = "pre"
trials = 1

[[conditions]]
name = "alone"
[conditions.teaching]
timing = "none"
[conditions.clock]
available_s = 5.0
"""


def test_screens_take_only_their_own_input_and_a_quit_in_the_questionnaire(tmp_path):
    """Keys pressed before a screen opens (here: as the full-speed part begins, the window
    frozen) do not reach it; a stray key or a direction confirms no questionnaire and no
    break; escape in the questionnaire of a finished session closes it as complete, with no
    answers taken for the person's, and ends the run."""
    calls = collections.Counter()

    def driver(s):
        if not isinstance(s, LiveSession):
            calls[s.screen, s.condition.name] += 1
            if s.screen == "break" and calls[s.screen, s.condition.name] <= 3:
                pygame.event.post(key(pygame.K_b))
                pygame.event.post(key(pygame.K_w))
            else:
                pygame.event.post(key(pygame.K_RETURN))
            return
        name = s.condition.name
        calls[s.screen, name] += 1
        if s.screen == "session" and name == "pre":
            if not s.scheduler.present:
                for k in (pygame.K_b, pygame.K_d, pygame.K_RETURN):  # pressed in the frozen part
                    pygame.event.post(key(k))
            elif s.teacher.waiting and not s.scheduler.paused:
                pygame.event.post(key(KEYS[best(s.scheduler.world.cell)]))
        elif s.screen == "questionnaire" and name == "pre":
            n = calls[s.screen, name]
            if n == 1:
                pygame.event.post(key(pygame.K_b))  # a stray key
            elif n == 6:
                for k in (pygame.K_x, pygame.K_a, pygame.K_RETURN):  # physical -5, done
                    pygame.event.post(key(k))
        elif s.screen == "questionnaire" and name == "alone":
            post_quit()

    folders = run_live(protocol(SCREENS, problems=300), "P2", tmp_path, speed=20.0,
                       driver=driver)
    assert [f.name.split("__")[2] for f in folders] == ["pre", "alone"]
    pre = json.loads((folders[0] / "session.json").read_text())
    assert pre["status"] == "complete" and not pre["quit"]
    assert pre["tlx"]["ratings"]["mental demand"] == 50  # the early 'd' and enter are gone
    # ... but the direction is in the session's log: no input goes unrecorded
    pre_events = events_of(folders[0])
    cleared = pre_events[(pre_events["kind"] == "input") & (pre_events["detail"] == "cleared")]
    assert cleared["action"].tolist() == [2]
    assert pre["tlx"]["ratings"]["physical demand"] == 45
    assert calls["questionnaire", "pre"] >= 6  # the stray key ended nothing
    assert calls["break", "pre"] == 4  # neither a stray key nor a direction went on
    alone = json.loads((folders[1] / "session.json").read_text())
    assert alone["status"] == "complete" and alone["quit"] and alone["tlx"] is None
    assert alone["problems"] == 300
    events = events_of(folders[1])
    kinds = collections.Counter(events["kind"])
    assert kinds["session_end"] == 1 and kinds["questionnaire"] == 0
    assert events.loc[events["kind"] == "control", "detail"].tolist() == [
        "quit (questionnaire)"]


def test_the_stick_answers_the_questionnaire(tmp_path):
    alone = """
    [[conditions]]
    name = "alone"
    [conditions.teaching]
    timing = "none"
    """
    state = {"frames": 0}

    def driver(s):
        if not isinstance(s, LiveSession):
            pygame.event.post(key(pygame.K_RETURN))
            return
        if s.screen != "questionnaire":
            return
        state["frames"] += 1
        if state["frames"] == 1:  # pushed east and held there
            for axis, value in ((0, 1.0), (1, 0.0)):
                pygame.event.post(pygame.event.Event(pygame.JOYAXISMOTION, instance_id=0,
                                                     axis=axis, value=value))
        elif s.tlx.ratings["mental demand"] != 50 or state["frames"] > 600:
            state.setdefault("moved_at", state["frames"])
            if state["frames"] == state["moved_at"] + 30:  # held on: no second step
                pygame.event.post(key(pygame.K_RETURN))

    folders = run_live(protocol(alone, problems=2), "P1", tmp_path, speed=4.0, driver=driver)
    record = json.loads((folders[0] / "session.json").read_text())
    assert record["tlx"]["ratings"]["mental demand"] == 55


CHILD = """
import os, sys
os.environ["SDL_VIDEODRIVER"] = "dummy"
os.environ["SDL_AUDIODRIVER"] = "dummy"
from pathlib import Path
import pygame
from study.live.app import LiveSession, run_live
from study.protocol import parse_protocol
from study.world import grid_tables, load_map

out = Path(sys.argv[1])
tables = grid_tables(load_map("woods2"))
keys = [pygame.K_w, pygame.K_e, pygame.K_d, pygame.K_c, pygame.K_x, pygame.K_z, pygame.K_a,
        pygame.K_q]
text = '''name = "kill"
seed = 1
experiments = 1
problems = 200000
[clock]
step_s = 1.0
reset_s = 0.2
available_s = 600
[[conditions]]
name = "pre"
[conditions.teaching]
timing = "pre"
trials = 1
'''

def driver(s):
    if not isinstance(s, LiveSession):
        pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_RETURN, mod=0,
                                             unicode="", scancode=0))
        return
    if not s.scheduler.present:
        (out / "full-speed").write_text(str(s.folder))
    elif s.teacher.waiting and not s.scheduler.paused:
        mask = int(tables.optimal[s.scheduler.world.cell])
        direction = next(a for a in range(8) if mask >> a & 1)
        pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=keys[direction], mod=0,
                                             unicode="", scancode=0))

run_live(parse_protocol(text, source="kill"), "P1", out, speed=50.0, driver=driver)
"""


def test_a_kill_in_the_full_speed_part_keeps_what_was_done(tmp_path):
    """SIGKILL while the rest of the problems run at full speed: the journal holds the
    problems finished up to a moment before, and session.json says the session was running."""
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    child = subprocess.Popen([sys.executable, str(script), str(tmp_path)],
                             cwd=Path(__file__).parent.parent, stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE)
    marker = tmp_path / "full-speed"
    try:
        deadline = time.monotonic() + 300  # (a cold compile cache takes a while)
        while not marker.exists() and child.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert marker.exists(), child.stderr.read().decode() if child.poll() else "no marker"
        journal = Path(marker.read_text()) / "session.events.arrows"
        # The full-speed part writes as it goes: wait until the journal shows some of its
        # problems (give up after 60 s), then kill.
        deadline = time.monotonic() + 60
        while autonomous_ends(journal) < 10 and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait()
    folder = journal.parent
    record = json.loads((folder / "session.json").read_text())
    assert record["status"] == "running" and record["finished"] is None
    events = read_events(journal).table.to_pandas()
    ends = collections.Counter(events.loc[events["kind"] == "problem_end", "detail"])
    assert ends["teach"] == 1
    assert ends["explore"] + ends["exploit"] >= 10, ends
    # its analysis reads the finished problems back from the journal, as for a killed sweep
    result = analyze(folder, tmp_path / "analysis")
    problems = pd.read_csv(result.folder / "summary.csv")
    assert problems["condition"].tolist() == [record["condition"]]
    report = result.report.read_text()
    assert "**This run was cut short**: the figures and numbers cover the finished sessions" \
        in report


def autonomous_ends(journal: Path) -> int:
    """How many problems after the teacher's part a journal being written holds so far (its
    complete batches)."""
    events = read_events(journal).table
    kinds = events.column("kind").to_pylist()
    details = events.column("detail").to_pylist()
    return sum(k == "problem_end" and d in ("explore", "exploit")
               for k, d in zip(kinds, details))


def test_ctrl_c_in_a_session_keeps_what_it_recorded(tmp_path):
    """Ctrl-C at the experimenter's terminal mid-session: the run stops, and the session's
    tables and record are written as for a quit, status 'interrupted' (before, its events still
    in memory were lost and session.json stayed 'running')."""
    from study.live.app import LiveInterrupted

    def interrupt_later(s):
        if s.scheduler.world.steps >= 3 or s.scheduler.taught >= 1:
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(LiveInterrupted) as raised:
        run_live(protocol(ANYTIME, problems=50), "P1", tmp_path, speed=20.0,
                 driver=in_session(interrupt_later))
    [folder] = raised.value.folders
    record = json.loads((folder / "session.json").read_text())
    assert record["status"] == "interrupted" and record["finished"] is not None
    assert record["quit"] is False and record["tlx"] is None
    events = events_of(folder)
    assert (events["kind"] == "step").sum() >= 3
    assert events["kind"].iloc[-1] == "control" and events["detail"].iloc[-1] == "interrupted"
    assert "session_end" not in set(events["kind"])  # (it did not end: it was stopped)
    assert (folder / "problems.parquet").is_file() and (folder / "load.parquet").is_file()
    assert not (folder / "session.events.arrows").exists()  # the journal became the table
    # its analysis says it is cut short (a live folder's problems table read as complete)
    report = analyze(folder, tmp_path / "analysis").report.read_text()
    assert "**This run was cut short**" in report


@pytest.mark.parametrize("speed", ["0", "-2", "nan", "inf"])
def test_a_clock_speed_with_no_real_time_is_refused_before_any_session(tmp_path, capsys, speed):
    # (inf was let through: the real-time clock then failed on a NaN factor, with a traceback,
    # and left a session folder saying "running" for ever)
    from study.cli import main

    live = PROTOCOLS / "live.toml"
    assert main(["live", str(live), "--participant", "P01", "--out", str(tmp_path),
                 "--speed", speed]) == 2
    assert capsys.readouterr().err == (f"study: error: --speed: expected a finite number > 0, "
                                       f"found {float(speed)}\n")
    assert list(tmp_path.iterdir()) == []


TERMINATED = """
import os, sys
os.environ["SDL_VIDEODRIVER"] = "dummy"
os.environ["SDL_AUDIODRIVER"] = "dummy"
from pathlib import Path
import pygame
import study.live.app as app
from study.cli import main

out = Path(sys.argv[1])

def driver(s):
    if not isinstance(s, app.LiveSession):
        pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_RETURN, mod=0,
                                             unicode="", scancode=0))
    elif s.scheduler.world.steps >= 3:
        (out / "in-session").touch()

run_live = app.run_live
app.run_live = lambda *args, **kwargs: run_live(*args, driver=driver, **kwargs)
sys.exit(main(["live", sys.argv[2], "--participant", "P4", "--out", str(out / "live"),
               "--speed", "5"]))
"""


def test_sigterm_ends_a_live_run_as_an_interrupt_not_a_quit(tmp_path):
    """`study live` ended with SIGTERM (kill, from another terminal): SDL used to turn it into
    a window close, recorded as the person quitting, exit 0. Now: status 'interrupted', exit
    130, and the command that goes on."""
    script, protocol_file = tmp_path / "child.py", tmp_path / "p.toml"
    script.write_text(TERMINATED)
    protocol_file.write_text('name = "term"\nseed = 1\nexperiments = 1\nproblems = 50\n'
                             + textwrap.dedent(ANYTIME) + textwrap.dedent(PASSIVE))
    child = subprocess.Popen([sys.executable, str(script), str(tmp_path), str(protocol_file)],
                             cwd=Path(__file__).parent.parent, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 300  # (a cold compile cache takes a while)
        while (not (tmp_path / "in-session").exists() and child.poll() is None
               and time.monotonic() < deadline):
            time.sleep(0.01)
        assert (tmp_path / "in-session").exists(), child.communicate()
        child.send_signal(signal.SIGTERM)
        out, err = child.communicate(timeout=60)
    finally:
        child.kill()
    assert child.returncode == 130, (out, err)
    assert "study: interrupted; what was recorded so far is kept" in err
    assert "Traceback" not in err
    assert "cut short; to run it again and go on:" in out and "--from-part 1" in out
    [folder] = (tmp_path / "live").iterdir()
    assert json.loads((folder / "session.json").read_text())["status"] == "interrupted"
    assert (events_of(folder)["kind"] == "step").sum() >= 3


def test_ctrl_c_in_the_questionnaire_keeps_a_finished_session_complete(tmp_path):
    """The robot had run all its problems: the session is complete (no TLX), not one to run
    again, as a quit in the questionnaire keeps it."""
    from study.live.app import LiveInterrupted

    def driver(s):
        if not isinstance(s, LiveSession):
            pygame.event.post(key(pygame.K_RETURN))
        elif s.screen == "questionnaire":
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(LiveInterrupted) as raised:
        run_live(protocol(ANYTIME, problems=3), "P1", tmp_path, speed=20.0, driver=driver)
    [folder] = raised.value.folders
    record = json.loads((folder / "session.json").read_text())
    assert (record["status"], record["tlx"], record["problems"]) == ("complete", None, 3)
    kinds = events_of(folder)[["kind", "detail"]].values.tolist()
    assert ["control", "interrupted"] in kinds and kinds[-1] == ["session_end", "complete"]


@pytest.mark.parametrize("stop", ["quit", "ctrl-c"])
def test_a_stop_in_the_pairs_keeps_the_ratings_confirmed_before_them(tmp_path, stop):
    """The ratings confirmed are the raw TLX, an answer: a quit (or Ctrl-C) in the weighted
    TLX's pairs keeps them, with the pairs so far, and no weights (they were all lost)."""
    from study.live.app import LiveInterrupted

    frames = collections.Counter()

    def driver(s):
        if not isinstance(s, LiveSession):
            pygame.event.post(key(pygame.K_RETURN))
        elif s.screen == "questionnaire":
            frames["questionnaire"] += 1
            if frames["questionnaire"] == 1:  # mental demand 60, confirmed; two pairs answered
                for k in (pygame.K_d, pygame.K_d, pygame.K_RETURN, pygame.K_d, pygame.K_RETURN,
                          pygame.K_RETURN):
                    pygame.event.post(key(k))
            elif frames["questionnaire"] == 3:
                if stop == "quit":
                    post_quit()
                else:
                    os.kill(os.getpid(), signal.SIGINT)

    run = protocol(ANYTIME + "[live]\nweighted_tlx = true\n", problems=3)
    if stop == "quit":
        [folder] = run_live(run, "P1", tmp_path, speed=20.0, driver=driver)
    else:
        with pytest.raises(LiveInterrupted) as raised:
            run_live(run, "P1", tmp_path, speed=20.0, driver=driver)
        [folder] = raised.value.folders
    record = json.loads((folder / "session.json").read_text())
    tlx = record["tlx"]
    assert record["status"] == "complete"
    assert tlx["ratings"]["mental demand"] == 60 and tlx["raw_tlx"] == pytest.approx(310 / 6)
    assert (tlx["pairs_answered"], tlx["weights"], tlx["weighted_tlx"]) == (2, None, None)
    assert tlx["unpicked"] == ["mental demand / temporal demand"]
    events = events_of(folder)
    answered = events[events["kind"] == "questionnaire"].set_index("detail")["value"]
    assert answered["mental demand"] == 60 and answered["pairs_unfinished"] == 2
    assert answered["raw_tlx"] == pytest.approx(310 / 6) and "weighted_tlx" not in answered


def test_a_stop_while_a_session_is_set_up_leaves_no_folder_behind(tmp_path, monkeypatch):
    """Ctrl-C as the session is built (its folder made, its recording opened): the person saw
    none of it, so no folder without a record is left to be counted as one of theirs."""
    from study.live import app

    build = app.build_session

    def stopped(*args, plan=None, **kwargs):
        if plan is not None and plan.journal is not None:  # (the warm-up records to memory)
            assert (plan.journal.parent / "protocol.toml").is_file()  # the folder is made
            raise KeyboardInterrupt
        return build(*args, plan=plan, **kwargs)

    monkeypatch.setattr(app, "build_session", stopped)
    with pytest.raises(app.LiveInterrupted) as raised:
        run_live(protocol(ANYTIME, problems=3), "P1", tmp_path, speed=20.0,
                 driver=in_session(lambda s: None))
    assert raised.value.folders == [] and list(tmp_path.iterdir()) == []


def test_a_condition_without_teaching_is_watched_at_the_clocks_pace_for_the_teachers_time(
        tmp_path):
    """'Just watch it': the robot steps on the clock, shown and recorded step by step, for
    the teacher's time (here 8 s of clock at speed 20), then the rest runs at full speed; it
    ran all at full speed before, nothing to watch."""
    seen, on_food, shown_present = [], [], []

    def driver(s):
        if not isinstance(s, LiveSession):
            pygame.event.post(key(pygame.K_RETURN))
        elif s.screen == "session":
            seen.append(s.env.now)
            world = s.scheduler.world
            on_food.append(bool(world.tables.food[world.cell]))
            shown_present.append(s.view.teacher_present)
        elif s.screen == "questionnaire":
            post_quit()

    watch = """
    [[conditions]]
    name = "watch"
    """
    [folder] = run_live(protocol(watch, problems=200, available_s=8.0), "P1", tmp_path,
                        speed=20.0, driver=driver)
    assert len(seen) > 10 and seen == sorted(seen) and 7.0 <= seen[-1] <= 8.0 + 1.0
    # the robot is seen on its way (a compiled problem puts it on the food at its start, and
    # it waits there for the problem's time), and the window does not say the part is done
    assert sum(on_food) < len(on_food) / 2, on_food
    # (until its end: the view drawn last may be of the clock past the watching time)
    assert all(shown for now, shown in zip(seen, shown_present) if now < 7.5), shown_present
    events = events_of(folder)
    steps = events[events["kind"] == "step"]
    # every step of the watched part is on the clock, a step_s apart within a problem
    watched = steps[steps["sim_time"] <= 8.0]
    assert len(watched) >= 5 and (watched["who"] == "learner").all()
    record = json.loads((folder / "session.json").read_text())
    assert (record["status"], record["problems"]) == ("complete", 200)


def closed_with(monkeypatch, tmp_path, before_journal) -> Path:
    """A 3-problem live session whose closing calls ``before_journal()`` as it finishes its
    journal, and is interrupted by it; returns the session's folder."""
    from study.live import app

    finish = app.finish_journal

    def finishing(*args, **kwargs):
        before_journal()
        return finish(*args, **kwargs)

    monkeypatch.setattr(app, "finish_journal", finishing)
    with pytest.raises(app.LiveInterrupted) as raised:
        run_live(protocol(ANYTIME, problems=3), "P1", tmp_path, speed=20.0,
                 driver=in_session(lambda s: None))
    [folder] = raised.value.folders
    return folder


def test_an_interrupt_raised_while_the_session_is_written_leaves_a_killed_sessions_files(
        tmp_path, monkeypatch):
    """An interrupt raised inside the closing (where signals cannot be held off) closed a
    second time on closed sinks: a traceback, exit 1. Now the journal and the 'running' record
    stay, as after a kill (study analyze reads them)."""
    calls = []

    def interrupted_once():
        calls.append(1)
        if len(calls) == 1:
            raise KeyboardInterrupt

    folder = closed_with(monkeypatch, tmp_path, interrupted_once)
    assert len(calls) == 1  # closed once
    assert json.loads((folder / "session.json").read_text())["status"] == "running"
    journal = read_events(folder / "session.events.arrows").table.to_pandas()
    assert (journal["kind"] == "problem_end").sum() == 3


def test_a_ctrl_c_while_the_session_is_written_waits_until_it_is(tmp_path, monkeypatch):
    """Ctrl-C (a real SIGINT) as the session's files are written is held off until they are:
    cut in between, the folder was neither a written session nor a killed one."""
    folder = closed_with(monkeypatch, tmp_path, lambda: os.kill(os.getpid(), signal.SIGINT))
    record = json.loads((folder / "session.json").read_text())
    assert record["status"] == "complete" and record["problems"] == 3
    assert (folder / "problems.parquet").is_file() and (folder / "load.parquet").is_file()
