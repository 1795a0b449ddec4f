"""A live session end to end, headless: a virtual gamepad (real SDL device events) and
synthetic keyboard events drive it."""

from __future__ import annotations

import collections
import json
from pathlib import Path

import numpy as np
import pygame
import pytest

from study.cli import live_ended_early, main
from study.errors import StudyError
from study.live.app import LiveSession, condition_order, participant_number, run_live
from study.live.window import CUE
from study.protocol import parse_protocol
from study.world import grid_tables, load_map
from study.world.palette import CELL_COLOURS
from tests.conftest import PROTOCOLS
from tests.live_support import events_of, key
from tests.test_live_devices import VirtualPad, need_virtual_pads

PROTOCOL = """\
name = "live-test"
seed = 1
experiments = 1
problems = 6

[clock]
step_s = 1.0
reset_s = 1.0
available_s = 120

[[conditions]]
name = "pre"
[conditions.teaching]
timing = "pre"
trials = 2

[[conditions]]
name = "passive"
[conditions.teaching]
timing = "passive"
budget = 3
trigger = "always"
patience_s = 3.0
"""
KEYS = {0: pygame.K_w, 1: pygame.K_e, 2: pygame.K_d, 3: pygame.K_c, 4: pygame.K_x,
        5: pygame.K_z, 6: pygame.K_a, 7: pygame.K_q}


class Participant:
    """Acts on what the window shows, with a (virtual) gamepad plugged in before the start: its
    hat in pre-teaching trials and for the first request of the passive condition (the pad
    opened at the start still works in the second condition), the keyboard for the others;
    ignores the second request and unplugs the pad meanwhile, plugs a new one in 40 frames
    later; answers the questionnaire."""

    def __init__(self, pad, plug) -> None:
        self.tables = grid_tables(load_map("woods2"))
        self.pad = pad
        self.plug = plug
        self.seen: set[int] = set()
        self.unplugged_at = None
        self.frames = 0
        self.shot = None
        self.moves = collections.Counter()
        self.centre = False

    def best(self, cell: int) -> int:
        mask = int(self.tables.optimal[cell])
        return next(a for a in range(8) if mask >> a & 1)

    def push(self, condition: str, direction: int) -> None:
        assert self.pad.hat(direction), "the pad is not open"
        self.centre = True
        self.moves[condition, "hat"] += 1

    def __call__(self, s) -> None:
        if not isinstance(s, LiveSession):  # instructions and breaks
            pygame.event.post(key(pygame.K_RETURN))
            return
        if s.screen == "questionnaire":
            if s.tlx.selected == 0 and s.tlx.ratings["mental demand"] == 50:
                for k in (pygame.K_d, pygame.K_d, pygame.K_x, pygame.K_a, pygame.K_RETURN):
                    pygame.event.post(key(k))  # mental +10, next scale, physical -5, done
            return
        self.frames += 1
        if self.centre:  # every push is followed by the centred hat, a frame later
            self.pad.hat(None)
            self.centre = False
            return
        scheduler = s.scheduler
        name = s.condition.name
        if name == "pre" and s.teacher.waiting and not scheduler.paused:
            self.push(name, self.best(scheduler.world.cell))
        request = scheduler.open_request
        if name == "passive" and request is not None and request.number not in self.seen:
            self.seen.add(request.number)
            if request.number == 1:
                # the cue, drawn and saved as it is now: a request open, the session running
                assert not scheduler.paused
                s.refresh()
                s.window.draw(s.view)
                self.shot = s.folder / "cue.png"
                s.window.save(self.shot)
                self.push(name, self.best(scheduler.world.cell))
            elif request.number == 2:
                self.pad.unplug()
                self.unplugged_at = self.frames
            else:
                pygame.event.post(key(KEYS[self.best(scheduler.world.cell)]))
                self.moves[name, "key"] += 1
        if self.unplugged_at is not None and self.frames == self.unplugged_at + 40:
            self.pad = self.plug()


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    need_virtual_pads()
    out = tmp_path_factory.mktemp("live")
    protocol = parse_protocol(PROTOCOL, source="live-test")
    pygame.init()
    pads = [VirtualPad()]
    participant = Participant(pads[0], lambda: pads.append(VirtualPad()) or pads[-1])
    try:
        folders = run_live(protocol, "P2", out, speed=20.0, driver=participant)
    finally:
        for pad in pads:
            pad.unplug()
    return folders, participant


def quit_at_once() -> None:
    """The window's quit (closing it) waiting for the next live command: it ends at once."""
    pygame.init()  # (a run before closed the window)
    pygame.event.post(pygame.event.Event(pygame.QUIT))


def test_each_condition_is_a_session_folder_with_its_record(live_run, capsys):
    folders, _ = live_run
    assert [f.name.split("__")[:3] for f in folders] == [["P2", "live-test", "pre"],
                                                         ["P2", "live-test", "passive"]]
    for folder in folders:
        names = {p.name for p in folder.iterdir()}
        assert {"protocol.toml", "session.rrd", "session.events.parquet", "problems.parquet",
                "load.parquet", "session.json"} <= names
        record = json.loads((folder / "session.json").read_text())
        assert record["status"] == "complete" and record["participant"] == "P2"
        assert not record["quit"]
        assert record["tlx"]["ratings"]["mental demand"] == 60
        assert record["tlx"]["ratings"]["physical demand"] == 45
        assert record["tlx"]["unmoved"] == ["temporal demand", "performance", "effort",
                                            "frustration"]
    # `study status` is for run folders: a session folder is named as what it is
    assert main(["status", str(folders[0])]) == 2
    assert f"{folders[0]}: expected a run folder of 'study run', found a live session's " \
           "folder (session.json" in capsys.readouterr().err


def test_pre_teaching_trials_are_taught_by_the_hat_then_the_robot_goes_on(live_run):
    folders, participant = live_run
    events = events_of(folders[0])
    kinds = collections.Counter(events["kind"])
    trials = events[(events["kind"] == "problem_end") & (events["detail"] == "teach")]
    assert len(trials) == 2 and trials["food"].all()
    assert kinds["taught"] == kinds["input"] == trials["steps"].sum()
    assert participant.moves["pre", "hat"] == kinds["input"]  # every push of the hat taught
    assert (events.loc[events["kind"] == "teacher_gone", "detail"] == "trials").all()
    assert (events["kind"] == "problem_end").sum() == 2 + 6  # the trials, then 6 problems
    # six scales, raw TLX, and the four scales never moved
    assert kinds["questionnaire"] == 7 + 4 and kinds["session_end"] == 1
    unmoved = events.loc[events["detail"].str.startswith("unmoved:", na=False), "detail"]
    assert unmoved.tolist() == ["unmoved:temporal demand", "unmoved:performance",
                                "unmoved:effort", "unmoved:frustration"]
    # the pad plugged in before the start was opened, and is the session's device
    added = events[events["kind"] == "device_added"]
    assert added["detail"].tolist() == ["Virtual Controller"]


def test_a_request_answered_one_missed_and_an_unplugged_joystick(live_run):
    folders, participant = live_run
    events = events_of(folders[1])
    kinds = collections.Counter(events["kind"])
    assert kinds["request"] == 4  # the budget of 3 is answered, the 2nd request is missed
    assert kinds["answer"] == 3 and kinds["taught"] == 3 and kinds["miss"] == 1
    assert events.loc[events["kind"] == "miss", "request"].tolist() == [2]
    assert events.loc[events["kind"] == "answer", "request"].tolist() == [1, 3, 4]
    # the first answer came from the pad opened before the first condition, the others from
    # the keyboard
    assert participant.moves["passive", "hat"] == 1 and participant.moves["passive", "key"] == 2
    devices = events.loc[events["kind"].isin(["device_added", "device_lost"]),
                         ["kind", "detail"]].fillna("").values.tolist()
    assert devices == [["device_added", "Virtual Controller"], ["device_lost", ""],
                       ["device_added", "Virtual Controller"]]
    controls = events.loc[events["kind"] == "control", "detail"].tolist()
    assert controls == ["pause (device lost)", "resume (device added)"]
    # nothing is dropped: every input the person gave is in the log
    assert kinds["input"] == 3
    lost = events.loc[events["kind"] == "device_lost", "sim_time"].iloc[0]
    resumed = events.loc[events["kind"] == "control", "sim_time"].iloc[1]
    steps = events[(events["kind"] == "step")]
    # paused: the robot holds at its next step, so only a step already under way may end
    # after the joystick was lost (within one step_s of it), and none after that
    held = steps[(steps["sim_time"] > lost) & (steps["sim_time"] < resumed)]
    assert len(held) <= 1 and (held["sim_time"] <= lost + 1.0).all()
    # the patience (3 s) stood still while paused: missed 3 s of unpaused time after it came
    raised = events.loc[(events["kind"] == "request") & (events["request"] == 2), "sim_time"]
    missed = events.loc[events["kind"] == "miss", "sim_time"]
    assert missed.iloc[0] - raised.iloc[0] - (resumed - lost) == pytest.approx(3.0)


def test_the_window_shows_the_grid_and_the_cue(live_run):
    _, participant = live_run
    assert participant.shot is not None, "no screenshot was taken while a request was open"
    image = pygame.surfarray.array3d(pygame.image.load(str(participant.shot)))
    image = image.transpose(1, 0, 2)
    assert image.shape[:2] == (720, 1280)
    grid = image[90:560, 20:980].reshape(-1, 3)
    for char in (".", "O", "Q"):
        assert (np.abs(grid - CELL_COLOURS[char]).sum(axis=1) == 0).mean() > 0.02, char
    border = np.concatenate([image[4:12, :].reshape(-1, 3), image[:, 4:12].reshape(-1, 3)])
    on = (np.abs(border - CUE).sum(axis=1) < 30).mean()  # the cue flashes: bright or dim
    off = (np.abs(border - (120, 70, 0)).sum(axis=1) < 30).mean()
    assert on + off > 0.8, (on, off)


def test_conditions_are_counterbalanced_by_a_balanced_latin_square():
    orders = [condition_order(4, p) for p in range(4)]
    assert orders[0] == [0, 1, 3, 2]
    for position in range(4):  # every condition once at every position
        assert sorted(o[position] for o in orders) == [0, 1, 2, 3]
    follows = collections.Counter((o[i], o[i + 1]) for o in orders for i in range(3))
    assert set(follows.values()) == {1}  # every condition follows every other once
    odd = [condition_order(3, p) for p in range(6)]
    assert all(sorted(o) == [0, 1, 2] for o in odd) and odd[3] == list(reversed(odd[0]))
    assert participant_number("P07") == 7
    with pytest.raises(StudyError, match="expected an ID with a number in it"):
        participant_number("anna")
    # an ID names the session folders: nothing that would leave --out, or a space
    for outside in ("../../P9", "P01/../x1", "P 01", "/tmp/P1", "P1..", ".P1"):
        with pytest.raises(StudyError, match="expected an ID of letters, digits, '.', '_' or "
                                             "'-'"):
            participant_number(outside)
    assert participant_number("P-07_b.2") == 2


def test_the_live_command_runs_until_the_person_quits(tmp_path, capsys):
    path = tmp_path / "p.toml"
    path.write_text(PROTOCOL)
    quit_at_once()
    assert main(["live", str(path), "--participant", "P1", "--out", str(tmp_path / "out")]) == 0
    said = capsys.readouterr()
    out = said.out
    assert "participant P1: parts in order passive, pre" in out
    assert "no condition" not in said.err  # (the note is for protocols with nothing to teach)
    watching = tmp_path / "watch.toml"
    watching.write_text('name = "watch"\nproblems = 20\n[[conditions]]\nname = "alone"\n')
    quit_at_once()  # (the run before closed the window)
    assert main(["live", str(watching), "--participant", "P1", "--out",
                 str(tmp_path / "out2")]) == 0
    assert ("study: note: no condition of 'watch' asks the person to teach: they watch the "
            "robot learn alone, then answer the questionnaire") in capsys.readouterr().err
    # a protocol of simulated teachers (one for `study run`) is said to be taught by the person
    simulated = tmp_path / "sim.toml"
    simulated.write_text('name = "sim"\nproblems = 20\n[[conditions]]\nname = "a"\n'
                         '[conditions.teaching]\ntiming = "anytime"\nbudget = 3\n'
                         'teacher = { kind = "human" }\n')
    quit_at_once()
    assert main(["live", str(simulated), "--participant", "P1", "--out",
                 str(tmp_path / "out3")]) == 0
    assert ("study: note: the person teaches every condition; the simulated teachers of 'a' "
            "(human) are not used (set kind = \"joystick\" to say so)") in capsys.readouterr().err
    # it ended before anything ran: the command says how to go on (docs/live.md: --from-part)
    # (with the --out it was given: followed, the parts land in one folder)
    assert out.rstrip().endswith(f"the run ended before part 1 began; to go on: study live "
                                 f"{path} --participant P1 --out {tmp_path / 'out'} "
                                 f"--from-part 1"), out
    assert main(["live", str(path), "--participant", "nobody"]) == 2
    assert "expected an ID with a number in it" in capsys.readouterr().err
    assert main(["live", str(path), "--participant", "P1", "--from-part", "3"]) == 2
    said = capsys.readouterr()
    assert "--from-part: expected a part from 1 to 2 (the protocol has 2 conditions), " \
           "found 3" in said.err and "parts in order" not in said.out


def test_an_out_that_cannot_hold_session_folders_is_refused_before_the_window(tmp_path,
                                                                           capsys):
    path = tmp_path / "p.toml"
    path.write_text('name = "p"\nproblems = 2\n[[conditions]]\nname = "a"\n')
    afile = tmp_path / "afile"
    afile.write_text("")
    session = tmp_path / "P02__p__a__20261224-010101"  # another participant's session
    session.mkdir()
    (session / "session.json").write_text("{}")
    holds = "expected a folder to hold the session folders,"
    # (a folder that cannot be made, also by root: /proc takes no new entries)
    unmade = Path("/proc/ics-study-test/live")
    for out, found in ((afile, f"{holds} found a file"),
                       (session, f"{holds} found a recorded session's or run's own folder"),
                       (unmade, "expected a folder the session folders can be written in, "
                                "found: ")):
        quit_at_once()  # (a window that opened anyway closes at once: the test fails)
        code = main(["live", str(path), "--participant", "P1", "--out", str(out)])
        pygame.event.clear()
        assert code == 2
        said = capsys.readouterr()
        assert f"--out {out}: {found}" in said.err, said.err
        assert "parts in order" not in said.out  # (before anything starts)
    assert sorted(p.name for p in session.iterdir()) == ["session.json"]
    # the check makes nothing: refused for another reason, the run leaves no folder behind
    assert main(["live", str(path), "--participant", "no id", "--out",
                 str(tmp_path / "new" / "live")]) == 2
    assert "--participant" in capsys.readouterr().err and not (tmp_path / "new").exists()


def test_a_participant_with_sessions_in_the_folder_already_is_noted(tmp_path, capsys):
    path = tmp_path / "p.toml"
    path.write_text('name = "p"\nproblems = 2\n[[conditions]]\nname = "a"\n'
                    '[[conditions]]\nname = "b"\n')
    live = tmp_path / "live"
    (live / "P1__p__a__20261224-010101").mkdir(parents=True)
    (live / "P10__p__a__20261224-010101").mkdir()  # (another participant: P10 is not P1)
    quit_at_once()  # (the person quits at once)
    assert main(["live", str(path), "--participant", "P1", "--out", str(live)]) == 0
    err = capsys.readouterr().err
    assert (f"study: note: {live} already holds 1 session(s) of participant P1 "
            f"(P1__p__a__20261224-010101); this run's go beside them") in err, err
    quit_at_once()
    assert main(["live", str(path), "--participant", "P2", "--out", str(live)]) == 0
    assert "already holds" not in capsys.readouterr().err
    quit_at_once()  # going on with --from-part (as the command says): the earlier are meant
    assert main(["live", str(path), "--participant", "P1", "--out", str(live),
                 "--from-part", "2"]) == 0
    assert "already holds" not in capsys.readouterr().err


def test_a_run_that_ended_early_says_how_to_go_on(tmp_path):
    def session(name: str, status: str) -> Path:
        folder = tmp_path / name
        folder.mkdir()
        (folder / "session.json").write_text(json.dumps({"status": status}))
        return folder

    done, quit_ = session("one", "complete"), session("two", "quit")
    hint = "study live p.toml --participant P3 --from-part"
    assert live_ended_early("p.toml", "P3", 1, 3, [done, session("x", "complete"),
                                                   session("y", "complete")]) is None
    assert live_ended_early("p.toml", "P3", 1, 3, [done]) == \
        f"the run ended after part 1 of 3; to go on: {hint} 2"
    assert live_ended_early("p.toml", "P3", 2, 3, [quit_]) == (
        f"the run ended in part 2 of 3, cut short; to run it again and go on: {hint} 2; to go "
        f"on after it: {hint} 3")
    assert live_ended_early("p.toml", "P3", 3, 3, [quit_]) == \
        f"the run ended in part 3 of 3, cut short; to run it again and go on: {hint} 3"
    # where the sessions went and the clock's speed are said again (the parts in one folder)
    assert live_ended_early("p.toml", "P3", 1, 3, [done], ["--out", "my live", "--speed", "4"]) \
        == ("the run ended after part 1 of 3; to go on: study live p.toml --participant P3 "
            "--out 'my live' --speed 4 --from-part 2")


def test_the_shipped_live_protocol_is_for_people_only(tmp_path, capsys):
    from study.protocol import load_protocol

    protocol = load_protocol(PROTOCOLS / "live.toml")
    assert [c.teaching.timing.value for c in protocol.conditions] == ["pre", "passive",
                                                                      "anytime"]
    assert protocol.live.input.dead_zone == 0.5
    assert main(["run", str(PROTOCOLS / "live.toml"), "--out", str(tmp_path), "--quiet",
                 "--no-analyze", "--problems", "5"]) == 2
    assert "conditions[0] ('pre') is taught by teacher kind 'joystick', a person at the " \
           "controls: run this protocol with 'study live'" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # refused before a run folder was made
