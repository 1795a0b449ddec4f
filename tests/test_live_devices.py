"""Joysticks in live sessions, on real SDL device events: SDL's virtual joysticks plugged in and
out while ``run_live`` runs (no synthetic device events)."""

from __future__ import annotations

import collections
import ctypes
import json
import os
import re
from pathlib import Path

import pygame
import pytest

from study.live.app import LiveSession, run_live
from study.live.input import Joysticks
from study.protocol import parse_protocol
from tests.live_support import events_of, in_session, key, post_quit

#: SDL hat bits (up 1, right 2, down 4, left 8) of the eight directions N..NW.
HAT_BITS = {0: 1, 1: 3, 2: 2, 3: 6, 4: 4, 5: 12, 6: 8, 7: 9}


#: Set (to anything but 0) to skip the tests that need virtual joysticks, for a pygame whose
#: SDL cannot make them; without it, not finding pygame's SDL fails those tests.
NO_PADS = "STUDY_SKIP_VIRTUAL_JOYSTICKS"
#: an SDL2 library file, whatever the suffix a wheel gave it (not SDL2_image and the like)
_SDL2_FILE = re.compile(r"/libSDL2-2[.-][^/]*\.so[^/]*$")


def _loaded_sdl() -> tuple[str | None, str]:
    """The file of the SDL2 library this process loaded with pygame, or None and why not.

    Virtual joysticks are pygame's devices only when they are made through the copy of SDL
    that pygame runs on: a wheel bundles its own (pygame_ce.libs/libSDL2-2-<hash>...), a pygame
    built from source links the system's, and any other libSDL2 (one that
    ctypes.util.find_library finds, say) keeps devices pygame never sees. The files mapped into
    the process name the one loaded, wherever it came from."""
    try:
        maps = Path("/proc/self/maps").read_text()
    except OSError as exc:
        return None, f"the libraries this process loaded cannot be read ({exc})"
    found = sorted({line.split(maxsplit=5)[5] for line in maps.splitlines()
                    if _SDL2_FILE.search(line)})
    if len(found) != 1:
        return None, (f"expected one SDL2 library loaded with pygame {pygame.version.ver}, found "
                      f"{len(found)}{': ' + ', '.join(found) if found else ''}")
    return found[0], ""


def _sdl():
    """The SDL2 library that pygame loaded, with the virtual joystick API's signatures (its
    virtual joysticks are pygame's devices); None and why not, when it cannot be had."""
    path, why = _loaded_sdl()
    if path is None:
        return None, why
    lib = ctypes.CDLL(path)  # (the library already loaded: the same copy, not a second one)
    if not hasattr(lib, "SDL_JoystickAttachVirtual"):
        return None, f"{path} has no virtual joysticks (SDL 2.0.14 or later has them)"
    lib.SDL_JoystickAttachVirtual.argtypes = [ctypes.c_int] * 4
    lib.SDL_JoystickAttachVirtual.restype = ctypes.c_int
    lib.SDL_JoystickDetachVirtual.argtypes = [ctypes.c_int]
    lib.SDL_JoystickDetachVirtual.restype = ctypes.c_int
    lib.SDL_JoystickGetDeviceInstanceID.argtypes = [ctypes.c_int]
    lib.SDL_JoystickGetDeviceInstanceID.restype = ctypes.c_int32
    lib.SDL_JoystickFromInstanceID.argtypes = [ctypes.c_int32]
    lib.SDL_JoystickFromInstanceID.restype = ctypes.c_void_p
    lib.SDL_JoystickSetVirtualHat.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint8]
    lib.SDL_JoystickSetVirtualHat.restype = ctypes.c_int
    lib.SDL_NumJoysticks.restype = ctypes.c_int
    return lib, ""


SDL, _NO_SDL = _sdl()


def need_virtual_pads() -> None:
    """Fail the test (skip it with STUDY_SKIP_VIRTUAL_JOYSTICKS=1) if pygame's SDL was not
    found: a silent skip hid that the joystick tests had not run."""
    if SDL is not None:
        return
    if os.environ.get(NO_PADS, "") not in ("", "0"):
        pytest.skip(f"{NO_PADS} is set: no virtual joysticks ({_NO_SDL})")
    pytest.fail(f"no virtual joysticks: pygame's SDL2 library was not found: {_NO_SDL} "
                f"({NO_PADS}=1 skips the tests that need them)", pytrace=False)


class VirtualPad:
    """A gamepad (2 axes, 8 buttons, 1 hat) plugged in through SDL's virtual joystick API:
    SDL sends its JOYDEVICEADDED / JOYDEVICEREMOVED and, once a program opened it, its hat
    events, exactly as for a real device."""

    def __init__(self) -> None:
        index = SDL.SDL_JoystickAttachVirtual(1, 2, 8, 1)  # SDL_JOYSTICK_TYPE_GAMECONTROLLER
        if index < 0:
            raise RuntimeError("SDL_JoystickAttachVirtual failed")
        self.instance_id = SDL.SDL_JoystickGetDeviceInstanceID(index)
        self.plugged = True

    @property
    def opened(self) -> bool:
        """Whether a program opened the device (SDL knows it by instance id only then)."""
        return self.plugged and bool(SDL.SDL_JoystickFromInstanceID(self.instance_id))

    def hat(self, direction: int | None) -> bool:
        """Push the hat to a direction (None: centre); False if the device is not open."""
        joystick = SDL.SDL_JoystickFromInstanceID(self.instance_id) if self.plugged else None
        if not joystick:
            return False
        bits = 0 if direction is None else HAT_BITS[direction]
        return SDL.SDL_JoystickSetVirtualHat(joystick, 0, bits) == 0

    def unplug(self) -> None:
        """Pull the cable."""
        if not self.plugged:
            return
        for index in range(SDL.SDL_NumJoysticks()):
            if SDL.SDL_JoystickGetDeviceInstanceID(index) == self.instance_id:
                SDL.SDL_JoystickDetachVirtual(index)
        self.plugged = False


@pytest.fixture
def pads():
    """Virtual pads to plug in; every one is unplugged at the end (they outlive run_live)."""
    need_virtual_pads()
    pygame.init()
    plugged: list[VirtualPad] = []

    def plug() -> VirtualPad:
        pad = VirtualPad()
        plugged.append(pad)
        return pad

    yield plug
    for pad in plugged:
        pad.unplug()
    pygame.display.init()  # (events need the video system; run_live closed it)
    pygame.event.pump()
    pygame.event.clear()
    pygame.display.quit()




TWO_CONDITIONS = """\
name = "devices"
seed = 1
experiments = 1
problems = 4

[clock]
step_s = 1.0
reset_s = 0.5
available_s = 600

[[conditions]]
name = "pre"
[conditions.teaching]
timing = "pre"
trials = 1

[[conditions]]
name = "anytime"
[conditions.teaching]
timing = "anytime"
budget = 2
"""
KEYS = (pygame.K_w, pygame.K_e, pygame.K_d, pygame.K_c, pygame.K_x, pygame.K_z, pygame.K_a,
        pygame.K_q)


class Teaching:
    """Enter on every screen and on the questionnaire. In pre-teaching, the best move whenever
    the robot waits for one (with the pad's hat, or the keyboard for the conditions in
    ``keyboard``); in anytime teaching, the hat pushed S once a step until the teacher's part
    is over.
    ``on_screen`` is called on the screens between sessions (to plug a pad in there)."""

    def __init__(self, keyboard=()) -> None:
        self.pad: VirtualPad | None = None
        self.keyboard = set(keyboard)
        self.pushed = collections.Counter()
        self.frames = collections.Counter()
        self.opened_on: dict[str, bool] = {}
        self.on_screen = None
        self.next_push = 0.0

    def __call__(self, s) -> None:
        if not isinstance(s, LiveSession):
            if self.on_screen is not None:
                self.on_screen(s)
            pygame.event.post(key(pygame.K_RETURN))
            return
        if s.screen == "questionnaire":
            pygame.event.post(key(pygame.K_RETURN))
            return
        name = s.condition.name
        self.frames[name] += 1
        if self.pad is not None:
            self.opened_on[name] = self.pad.opened
        best = int(s.teacher.tables.optimal[s.scheduler.world.cell])
        direction = next((a for a in range(8) if best >> a & 1), 0)
        if name in self.keyboard:
            if name == "pre" and s.teacher.waiting:
                pygame.event.post(key(KEYS[direction]))
            return
        if self.pad is None:
            return
        if self.frames[name] % 2:  # centred every other frame: each push is an event
            self.pad.hat(None)
        elif name == "pre" and s.teacher.waiting:
            self.pushed[name] += self.pad.hat(direction)
        elif name == "anytime" and s.scheduler.present and s.env.now >= self.next_push:
            self.next_push = s.env.now + 1.0  # one push a step: some come while it resets
            self.pushed[name] += self.pad.hat(4)


def test_a_joystick_plugged_in_before_the_start_is_opened_and_teaches(pads, tmp_path):
    protocol = parse_protocol(TWO_CONDITIONS, source="devices")
    driver = Teaching()
    driver.pad = pads()  # plugged in before study live starts
    pygame.event.pump()
    assert not driver.pad.opened
    folders = run_live(protocol, "P2", tmp_path, speed=20.0, driver=driver)
    assert driver.opened_on == {"pre": True, "anytime": True}
    pre, anytime = (events_of(f) for f in folders)
    # each session starts with the devices open then; nothing was plugged in meanwhile
    for events in (pre, anytime):
        added = events[events["kind"] == "device_added"]
        assert added["detail"].tolist() == ["Virtual Controller"]
        assert not (events["kind"] == "device_lost").any()
    # every hat push taught a trial step: the device's own events reached the session
    taught = pre[pre["kind"] == "taught"]
    assert driver.pushed["pre"] == len(taught) == (pre["kind"] == "input").sum() > 0
    trials = pre[(pre["kind"] == "problem_end") & (pre["detail"] == "teach")]
    assert len(trials) == 1 and trials["food"].all()
    # and the same device, opened once, still works in the second condition: its budget of
    # two interventions is used, and every push is in the log
    interventions = anytime[anytime["kind"] == "intervention"]
    assert interventions["action"].tolist() == [4, 4]
    assert driver.pushed["anytime"] == (anytime["kind"] == "input").sum() >= 2


def test_a_joystick_plugged_in_on_the_break_screen_is_opened_and_used_next(pads, tmp_path):
    protocol = parse_protocol(TWO_CONDITIONS, source="devices")
    driver = Teaching(keyboard={"pre"})

    def on_screen(stub):
        if stub.screen == "break" and driver.pad is None:
            driver.pad = pads()  # plugged in between the conditions

    driver.on_screen = on_screen
    folders = run_live(protocol, "P2", tmp_path, speed=20.0, driver=driver)
    pre, anytime = (events_of(f) for f in folders)
    assert not (pre["kind"] == "device_added").any()
    assert (pre["kind"] == "taught").sum() > 0  # taught with the keyboard
    # opened on the break screen, the pad is one of the devices the next session starts with
    added = anytime[anytime["kind"] == "device_added"]
    assert added["detail"].tolist() == ["Virtual Controller"]
    assert driver.opened_on["anytime"]
    interventions = anytime[anytime["kind"] == "intervention"]
    assert interventions["action"].tolist() == [4, 4]
    assert added["seq"].iloc[0] < interventions["seq"].min()


PASSIVE = """\
name = "unplug"
seed = 1
experiments = 1
problems = 3

[clock]
step_s = 1.0
reset_s = 0.5
available_s = 600

[[conditions]]
name = "passive"
[conditions.teaching]
timing = "passive"
budget = 50
trigger = "always"
patience_s = 30.0
"""


def test_after_an_unplug_any_key_resumes_and_space_clears_the_overlay(pads, tmp_path):
    """A direction key resumes (recorded, moving nothing); space resumes and the unplugged
    overlay goes; removing a device that was never opened pauses nothing."""
    protocol = parse_protocol(PASSIVE, source="unplug")
    first = pads()
    seen = {}
    stage = collections.Counter()

    def driver(s):
        sch = s.scheduler
        stage["frame"] += 1
        step = stage["step"]
        if step == 0 and sch.open_request is not None:
            first.unplug()
            stage["step"] = 1
        elif step == 1 and s.lost_pause:
            s.refresh()
            seen["lost"] = (sch.paused, s.view.paused)
            pygame.event.post(key(pygame.K_w))  # a direction key
            stage["step"] = 2
        elif step == 2:
            seen["after key"] = (sch.paused, s.lost_pause)
            stage["step"] = 3
            seen["pad"] = pads()  # a second pad plugged in: it resumes nothing (not paused)
        elif step == 3 and seen["pad"].opened:
            seen["pad"].unplug()
            stage["step"] = 4
        elif step == 4 and s.lost_pause:
            pygame.event.post(key(pygame.K_SPACE))
            stage["step"] = 5
        elif step == 5:
            s.refresh()
            seen["after space"] = (sch.paused, s.lost_pause, s.view.paused)
            # a device that was never open goes away: nothing to pause for
            pygame.event.post(pygame.event.Event(pygame.JOYDEVICEREMOVED, instance_id=9999))
            stage["step"] = 6
        elif step == 6:
            seen["stray removal"] = sch.paused
            post_quit()
            stage["step"] = 7

    folders = run_live(protocol, "P1", tmp_path, speed=4.0, driver=in_session(driver))
    assert stage["step"] == 7, stage
    assert seen["lost"][0] and "unplugged" in seen["lost"][1]
    assert seen["after key"] == (False, False)
    assert seen["after space"] == (False, False, None)
    assert seen["stray removal"] is False
    events = events_of(folders[0])
    controls = events.loc[events["kind"] == "control", "detail"].tolist()
    assert controls == ["pause (device lost)", "resume (key)", "pause (device lost)",
                        "resume (key)", "pause (quit asked)", "quit"]
    resumed_by = events[(events["kind"] == "input") & (events["detail"] == "resume")]
    assert resumed_by["action"].tolist() == [0]  # the key is in the log, and moved nothing
    assert not (events["kind"] == "answer").any()
    lost = events[events["kind"] == "device_lost"]
    assert lost["detail"].fillna("").tolist() == ["", "", "not open"]
    record = json.loads((folders[0] / "session.json").read_text())
    assert record["status"] == "quit" and record["quit"]


def test_the_joystick_table_opens_what_is_plugged_in(pads):
    pad = pads()
    pygame.event.pump()
    table = Joysticks()
    assert table.open_present() == [pad.instance_id] and pad.opened
    assert table.open_present() == []  # open already
    assert table.add(0)[2] is False  # announced again by SDL: known
    assert table.add(None) == (None, "not openable", False)
    assert table.remove(pad.instance_id) and not table.remove(pad.instance_id)
    assert dict(table.names()) == {}


def test_a_joystick_without_the_mapped_axis_or_button_is_noted(pads, capsys):
    """The virtual pad has 2 axes and 8 buttons: a mapping that names axis 3 and button 9 is
    noted on the terminal when the pad opens, at the start and when plugged in later."""
    from study.live.app import Controls
    from study.live.input import Command, InputConfig, Kind

    pygame.display.set_mode((10, 10))
    pad = pads()
    pygame.event.pump()
    controls = Controls(InputConfig(axis_y=3, quit_button=9))
    controls.open_present()
    assert pad.opened
    note = ("study: note: joystick 'Virtual Controller' has 2 axes and 8 buttons, so "
            "live.input's axis_y = 3, quit_button = 9 is not on it: check [live.input] (axes "
            "and buttons count from 0)\n")
    assert capsys.readouterr().err == note
    later = pads()
    pygame.event.pump()
    index = next(i for i in range(pygame.joystick.get_count())
                 if pygame.joystick.Joystick(i).get_instance_id() == later.instance_id)
    controls.device(Command(Kind.DEVICE_ADDED, source="device", device=index))
    assert capsys.readouterr().err == note
    controls.device(Command(Kind.DEVICE_ADDED, source="device", device=index))  # known
    assert capsys.readouterr().err == ""
    # a mapping the pad has: nothing to note
    fits = Controls(InputConfig(axis_x=1, axis_y=0, quit_button=7, pause_button=6))
    fits.open_present()
    assert capsys.readouterr().err == ""


def test_an_unplug_during_a_pause_says_so_and_any_key_resumes(pads, tmp_path):
    """Unplugged while paused with space: the overlay says the joystick is gone; plugged in
    again, the session stays paused as the person left it (space goes on). Unplugged again,
    a key that means nothing elsewhere (tab) resumes."""
    protocol = parse_protocol(PASSIVE, source="unplug")
    first = pads()
    seen = {}
    stage = collections.Counter()

    def driver(s):
        sch = s.scheduler
        step = stage["step"]
        s.refresh()
        if step == 0 and sch.open_request is not None:
            pygame.event.post(key(pygame.K_SPACE))
            stage["step"] = 1
        elif step == 1 and sch.paused:
            first.unplug()
            stage["step"] = 2
        elif step == 2 and s.lost_pause:
            seen["unplugged while paused"] = s.view.paused
            seen["second"] = pads()
            stage["step"] = 3
        elif step == 3 and not s.lost_pause:
            seen["plugged in"] = (sch.paused, s.view.paused)
            pygame.event.post(key(pygame.K_SPACE))
            stage["step"] = 4
        elif step == 4 and not sch.paused:
            seen["second"].unplug()
            stage["step"] = 5
        elif step == 5 and s.lost_pause:
            pygame.event.post(key(pygame.K_TAB))
            stage["step"] = 6
        elif step == 6:
            seen["after tab"] = (sch.paused, s.lost_pause)
            post_quit()
            stage["step"] = 7

    folders = run_live(protocol, "P1", tmp_path, speed=4.0, driver=in_session(driver))
    assert stage["step"] == 7, stage
    assert "unplugged" in seen["unplugged while paused"]
    assert seen["plugged in"] == (True, "press space to go on")
    assert seen["after tab"] == (False, False)
    events = events_of(folders[0])
    controls = events.loc[events["kind"] == "control", "detail"].tolist()
    assert controls == ["pause (key)", "pause (device lost)", "still paused (device added)",
                        "resume (key)", "pause (device lost)", "resume (key)",
                        "pause (quit asked)", "quit"]
    assert (events["kind"] == "device_lost").sum() == 2


def test_the_holds_on_a_session_lift_one_at_a_time(pads, tmp_path):
    """Pause, unplug and the quit question each hold the session; it runs again only once
    every hold is lifted: a key after an unplug during the quit question takes the question
    back and leaves the unplug; plugging in during the question leaves the question; after a
    space pause and an unplug, a key leaves the space pause, and space lifts both."""
    from study.live.app import Controls, QuitGuard

    pygame.display.set_mode((10, 10))
    pad = pads()
    pygame.event.pump()
    controls = Controls()
    controls.joysticks.open_present()
    protocol = parse_protocol(PASSIVE, source="holds")
    s = LiveSession(protocol, protocol.conditions[0], "P1", tmp_path / "s", None, controls)
    s.scheduler.start()

    def act(*keys) -> tuple[bool, str | None]:
        for k in keys:
            pygame.event.post(key(k))
        for _ in range(10):  # device events take a moment to arrive
            for command in controls.read(0.01):
                s.handle(command)
        s.refresh()
        return s.scheduler.paused, s.view.paused

    unplugged = "the joystick was unplugged: plug it in or press a key"
    assert act(pygame.K_ESCAPE) == (True, QuitGuard.QUESTION)
    pad.unplug()
    assert act() == (True, QuitGuard.QUESTION)
    assert act(pygame.K_b) == (True, unplugged)  # the question taken back; still unplugged
    assert act(pygame.K_ESCAPE) == (True, QuitGuard.QUESTION)
    second = pads()
    assert act() == (True, QuitGuard.QUESTION)  # plugged in: the question stays
    assert act(pygame.K_w) == (False, None)
    assert act(pygame.K_SPACE) == (True, "press space to go on")
    second.unplug()
    assert act() == (True, unplugged)
    assert act(pygame.K_w) == (True, "press space to go on")  # back, but paused with space
    assert act(pygame.K_SPACE) == (False, None)
    third = pads()
    assert act(pygame.K_SPACE) == (True, "press space to go on")
    third.unplug()
    assert act() == (True, unplugged)
    assert act(pygame.K_SPACE) == (False, None)  # space lifts them all (docs/live.md)
    assert not s.quit
    s.recorder.flush(force=True)
    events = s.built.sink.table().to_pandas().sort_values("seq")
    controls_log = events.loc[events["kind"] == "control", "detail"].tolist()
    assert controls_log == [
        "pause (quit asked)", "pause (device lost)", "still paused (quit cancelled)",
        "pause (quit asked)", "still paused (device added)", "resume (quit cancelled)",
        "pause (key)", "pause (device lost)", "still paused (key)", "resume (key)",
        "pause (key)", "pause (device lost)", "resume (key)"]
    inputs = events[events["kind"] == "input"]
    assert inputs["detail"].tolist() == ["paused", "resume"]  # the two direction keys
