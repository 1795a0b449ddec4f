"""``study live``: a participant teaches the robot, condition after condition.

For each condition, in an order counterbalanced by the participant number (a balanced Latin
square): an instruction screen, the session itself on ``simpy.rt.RealtimeEnvironment`` with the
same scheduler as simulated runs and a :class:`~study.teachers.joystick.JoystickTeacher`, the
NASA-TLX questionnaire, and a break. Each session is a folder
``{participant}__{protocol}__{condition}__{YYYYmmdd-HHMMSS}`` with the resolved protocol, the
Rerun recording, the event table (a journal while it runs: a crash or kill keeps everything up
to the last finished problem), the problems and load tables, and ``session.json`` (written with
status ``running`` when the session starts, completed at its end).

The participant's input (:class:`Controls`: the key and stick mapping, and the joysticks,
opened once for the whole run) is read the same way on every screen; each screen starts from an
empty event queue, so that nothing pressed before it acts on it.

When the teacher's part of a session ends (time, budget, trials), the rest of its problems run at
full speed while the window says so: the person's part is over.
"""

from __future__ import annotations

import datetime as dt
import json
import math
import os
import re
import shutil
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import simpy.rt

from study.display import missing_display
from study.errors import StudyError
from study.live.input import Command, InputConfig, InputMapper, Joysticks, Kind
from study.live.tlx import Questionnaire
from study.protocol import Condition, Protocol, dump_protocol
from study.recording.table import TABLE_SUFFIX, finish_journal, in_order
from study.results import LOAD_SCHEMA, to_table, write_atomic
from study.session import RecordingPlan, build_session
from study.teachers.joystick import JoystickTeacher
from study.teachers.oracle import OracleTeacher
from study.teaching import CueKind, Timing
from study.world import grid_tables, load_map

FPS = 60
FRAME_S = 1.0 / FPS
#: How often the full-speed part (after the person's part) writes its logs. Flushing at every
#: problem end, as the paced part does, costs some 5 ms a flush (docs/recording.md): far too
#: much for thousands of problems a second. A kill then loses at most this much wall time.
FULL_SPEED_FLUSH_S = 0.1
#: A loop interval longer than this is a stall (a slow flush, the machine busy), whose time is
#: taken out of the session clock; shorter ones are the timer's ordinary jitter, caught up.
STALL_S = 0.1
INSTRUCTIONS = {
    Timing.NONE: ["The robot learns on its own this time.", "Just watch it."],
    Timing.PRE: ["First you drive the robot to the food a few times:",
                 "push the stick (or a direction key) to move it, one step at a time.",
                 "Then the robot goes on alone."],
    Timing.PASSIVE: ["The robot moves on its own. When it does not know what to do,",
                     "it asks you: the screen flashes. Then show it a move.",
                     "If you do not answer in time, it tries something itself."],
    Timing.ANYTIME: ["The robot moves on its own. Whenever you see it go wrong,",
                     "push the stick: your move replaces its next one."],
}


class LiveEnvironment(simpy.rt.RealtimeEnvironment):
    """Real time, until :attr:`unpaced`: then as fast as it can (the person's part is over).

    Like SimPy's own real-time environment it only overrides ``step()``.
    """

    unpaced = False

    def step(self) -> None:
        """Process the next event, waiting for its real time unless :attr:`unpaced`."""
        if self.unpaced:
            return simpy.Environment.step(self)
        return super().step()


#: A participant ID becomes part of folder names: letters, digits, '.', '_', '-' (as protocol
#: names), starting with a letter or digit - no '/', '..' or space to leave --out by.
_PARTICIPANT = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,39}")


def participant_number(participant: str) -> int:
    """The number in a participant ID (``P07`` -> 7); it sets the order of the conditions."""
    if not _PARTICIPANT.fullmatch(participant) or ".." in participant:
        raise StudyError(f"--participant '{participant}': expected an ID of letters, digits, "
                         f"'.', '_' or '-' (at most 40, starting with a letter or digit; it "
                         f"names the session folders), e.g. P07")
    digits = re.findall(r"\d+", participant)
    if not digits:
        raise StudyError(f"--participant '{participant}': expected an ID with a number in it "
                         f"(e.g. P07), found none")
    return int(digits[-1])


def condition_order(n: int, participant: int) -> list[int]:
    """A row of a balanced Latin square (Williams design) for ``n`` conditions.

    Across participants every condition comes equally often at every position and after every
    other condition (for odd ``n``, over pairs of rows: each row and its mirror).
    """
    first = [0]
    low, high = 1, n - 1
    take_low = True
    while len(first) < n:
        first.append(low if take_low else high)
        if take_low:
            low += 1
        else:
            high -= 1
        take_low = not take_low
    rows = [[(x + r) % n for x in first] for r in range(n)]
    if n % 2:
        rows += [list(reversed(row)) for row in rows]
    return rows[participant % len(rows)]


def warm_up(condition: Condition, *, run_seed: int, problems: int = 4) -> None:
    """Run a few problems of ``condition`` off any clock, taught by a simulated oracle in the
    condition's timing and fully recorded in memory, and throw them away.

    The learner's compiled code is compiled (or loaded from the disk cache) on first use; in a
    live session that would stall the real-time loop for seconds. Warmed up before the session
    clock starts, the session never waits for it.
    """
    grid = load_map(condition.world.map)
    teacher = None
    if condition.teaching.timing is not Timing.NONE:
        teacher = OracleTeacher(grid_tables(grid), np.random.default_rng(0))
    built = build_session(condition, 0, run_seed=run_seed, problems=problems, teacher=teacher,
                          plan=RecordingPlan(detail="full"))
    built.run()


@dataclass(frozen=True, slots=True)
class DeviceChange:
    """A joystick plugged in or out, as the device table saw it."""

    added: bool
    instance_id: int | None
    name: str
    known: bool
    """Added: it was open already (announced twice). Lost: it was one of the open devices."""


class QuitGuard:
    """Escape or the quit button ends the run only when pressed twice: the first asks, and any
    other key or button takes the question back (and does nothing else). A stray press of the
    pad's quit button must not end a participant's run. Closing the window quits at once."""

    QUESTION = "Quit? Escape (or the quit button) again ends the run; any other key goes on."

    def __init__(self) -> None:
        self.asked = False

    def offer(self, command: Command) -> str | None:
        """What ``command`` means for quitting: ``"quit"``, ``"ask"`` (the question is now
        on screen), ``"cancel"`` (the question is taken back: the command does nothing else),
        or None (nothing: handle it as usual)."""
        if command.kind is Kind.QUIT:
            if command.source == "window" or self.asked:
                self.asked = False
                return "quit"
            self.asked = True
            return "ask"
        if self.asked and command.kind in (Kind.MOVE, Kind.PAUSE, Kind.CONFIRM, Kind.OTHER,
                                           Kind.ADJUST, Kind.SELECT):
            self.asked = False
            return "cancel"
        return None


class Controls:
    """The participant's input for a whole run: the mapping of events to commands and the
    table of open joysticks, read the same way on every screen, and the question before a
    quit (reset as each screen opens)."""

    def __init__(self, config: InputConfig | None = None, *,
                 mapper: InputMapper | None = None) -> None:
        self.mapper = mapper if mapper is not None else InputMapper(config or InputConfig())
        self.joysticks = Joysticks()
        self.quit_guard = QuitGuard()
        self._focused: bool | None = None  # None: no focus event seen yet

    @property
    def focused(self) -> bool:
        """Whether the window has the keyboard focus (the person's observed attention), as the
        last focus event said - on any screen - or else as the window system says now."""
        if self._focused is None:
            import pygame

            return bool(pygame.key.get_focused())
        return self._focused

    def read(self, timeout_s: float = 0.0) -> list[Command]:
        """The commands of the queued events, waiting up to ``timeout_s`` for the first one
        (no longer than until a hat or stick direction is due, which no event marks); the
        directions that came due come last."""
        import pygame

        deadline = self.mapper.next_deadline()
        if deadline is not None and deadline - time.monotonic() <= timeout_s:
            timeout_s = deadline - time.monotonic()
        else:
            deadline = None  # the timeout comes first
        events = []
        wait_ms = math.ceil(timeout_s * 1000)
        if wait_ms > 0:  # (pygame waits for ever on 0)
            first = pygame.event.wait(wait_ms)
            if first.type != pygame.NOEVENT:
                events.append(first)
            elif deadline is not None:
                # the wait may end a fraction of a millisecond early: the direction is due now
                time.sleep(max(0.0, deadline - time.monotonic()))
        events += pygame.event.get()
        now = time.monotonic()
        commands = [self.mapper.handle(event, now) for event in events]
        while (due := self.mapper.poll(now)) is not None:
            commands.append(due)
        commands = [c for c in commands if c is not None]
        self._note_focus(commands)
        return commands

    def clear(self) -> tuple[list[Command], list[Command]]:
        """Empty the event queue as a screen opens: what was pressed before it (on the screen
        before, or while the full-speed part kept the window frozen) must not act on this one.

        Returns the commands to handle still (device changes, focus changes, the window being
        closed) and the moves dropped (for the session's log: no input goes unrecorded). Other
        keys and buttons are dropped; a stick or hat held now counts again only once let go.
        """
        import pygame

        now = time.monotonic()
        kept, dropped = [], []
        for event in pygame.event.get():
            command = self.mapper.handle(event, now)  # (keeps the stick's position)
            if command is None:
                continue
            if command.kind in (Kind.DEVICE_ADDED, Kind.DEVICE_LOST, Kind.FOCUS_LOST,
                                Kind.FOCUS_GAINED) or (command.kind is Kind.QUIT
                                                       and command.source == "window"):
                kept.append(command)
            elif command.kind is Kind.MOVE:
                dropped.append(command)
        while (due := self.mapper.poll(now)) is not None:
            dropped.append(due)  # a direction that came due while the window was frozen
        dropped += self.mapper.pending()  # and those under way, which settle() cancels
        self.mapper.settle()
        self.quit_guard.asked = False
        self._note_focus(kept)
        return kept, dropped

    def _note_focus(self, commands: list[Command]) -> None:
        for command in commands:
            if command.kind is Kind.FOCUS_LOST:
                self._focused = False
            elif command.kind is Kind.FOCUS_GAINED:
                self._focused = True

    def open_present(self) -> None:
        """Open every joystick plugged in now, each noted if the mapping does not fit it."""
        for instance_id in self.joysticks.open_present():
            self._note_mapping(instance_id)

    def _note_mapping(self, instance_id: int) -> None:
        """Tell the experimenter (on the terminal: the window is the participant's) that
        ``[live.input]`` names an axis or button this joystick lacks - its stick or a command
        would never answer, which a participant can only show by struggling."""
        joystick = self.joysticks[instance_id]
        axes, buttons = joystick.get_numaxes(), joystick.get_numbuttons()
        missing = self.mapper.config.not_on(axes, buttons)
        if missing:
            print(f"study: note: joystick '{joystick.get_name()}' has {axes} axes and {buttons} "
                  f"buttons, so live.input's {', '.join(missing)} is not on it: check "
                  f"[live.input] (axes and buttons count from 0)", file=sys.stderr)

    def device(self, command: Command) -> DeviceChange:
        """Bring the joystick table up to date with a device command."""
        if command.kind is Kind.DEVICE_ADDED:
            instance_id, name, new = self.joysticks.add(command.device)
            if new:
                self._note_mapping(instance_id)
            return DeviceChange(True, instance_id, name, not new)
        self.mapper.forget(command.device)
        known = self.joysticks.remove(command.device)
        return DeviceChange(False, command.device, "", known)


@dataclass
class LiveSession:
    """One condition with a person at the controls; ``driver`` (tests, demos) is called every
    frame with the session and may post input events.

    ``controls`` is the run's input (an :class:`~study.live.input.InputMapper` alone is taken
    as controls of their own, with no joystick opened). ``screen`` says where the session is:
    ``session`` (the person's part), ``full speed`` (the rest, the window frozen),
    ``questionnaire``, ``closed``.
    """

    protocol: Protocol
    condition: Condition
    participant: str
    folder: Path
    window: object
    controls: Controls | InputMapper
    speed: float = 1.0
    driver: Callable[[LiveSession], None] | None = None
    quit: bool = False
    """The person quit (escape, the quit button, the window closed): the run ends here."""
    part: int = 1
    """Its place in the participant's order of conditions (1-based)."""
    screen: str = "session"
    #: Why the session is held; it is paused while any hold is on. "key": space, p or the pause
    #: button (any of them again lifts it); "device": an open joystick unplugged (plugging one
    #: in, or a key, lifts it); "quit": the quit question on screen (any other key lifts it).
    _holds: set[str] = field(default_factory=set)

    def __post_init__(self) -> None:
        if isinstance(self.controls, InputMapper):
            self.controls = Controls(mapper=self.controls)
        self.folder.mkdir(parents=True, exist_ok=False)
        (self.folder / "protocol.toml").write_text(dump_protocol(self.protocol))
        # The real-time clock starts in run(), once everything is ready (see run).
        self.env = LiveEnvironment(factor=1.0 / self.speed, strict=False)
        grid = load_map(self.condition.world.map)
        self.teacher = JoystickTeacher(grid_tables(grid))
        self.built = build_session(self.condition, participant_number(self.participant),
                                   run_seed=self.protocol.seed, problems=self.protocol.problems,
                                   env=self.env, teacher=self.teacher,
                                   plan=RecordingPlan.full(self.folder, "session",
                                                           flush_interval_s=0.0))
        self.scheduler = self.built.scheduler
        self.recorder = self.built.recorder
        #: a condition without teaching is watched for the teacher's time, the robot stepping
        #: on the clock, then runs at full speed like every other part after the person's
        self.watching_alone = self.condition.teaching.timing is Timing.NONE
        if self.watching_alone:
            self.scheduler.alone = self._alone_while_watched
        self.recorder.defer = True  # flushed right after each frame is shown (see run)
        from study.live.window import View

        self.view = View(grid=grid, condition=self.condition.name,
                         timing=self.condition.teaching.timing.value,
                         audible=self.condition.teaching.cue is CueKind.AUDIBLE)
        self._last_request = None
        self._beep = _beep()
        self._started = ""
        #: the questionnaire being filled in (None before it opens)
        self.tlx: Questionnaire | None = None
        self._answers: dict | None = None  # its answers, once recorded as events
        self._robot = None  # the robot's process, once the session runs
        self._closing = False  # the session's tables and record are being written

    @property
    def lost_pause(self) -> bool:
        """Held because an open joystick was unplugged."""
        return "device" in self._holds

    def _hold(self, why: str, detail: str) -> None:
        """Put a hold on: the session pauses (``pause (detail)`` is recorded either way)."""
        if self.scheduler.paused:
            self.recorder.emit("control", detail=f"pause ({detail})")
        else:
            self.scheduler.pause(detail)
        self._holds.add(why)

    def _release(self, why: str | None, detail: str) -> None:
        """Lift a hold (None: every hold); the session resumes (``resume (detail)``) when no
        hold is left, else ``still paused (detail)`` is recorded."""
        if why is None:
            self._holds.clear()
        else:
            self._holds.discard(why)
        if self._holds:
            self.recorder.emit("control", detail=f"still paused ({detail})")
        else:
            self.scheduler.resume(detail)

    @property
    def joysticks(self) -> Joysticks:
        """The open joysticks (the run's table, shared by all its sessions)."""
        return self.controls.joysticks

    @property
    def mapper(self) -> InputMapper:
        """The run's event-to-command mapping."""
        return self.controls.mapper

    # --- the loop ---------------------------------------------------------------------

    def run(self) -> dict:
        """Run the session, then its questionnaire; return what session.json records.

        Ctrl-C or SIGTERM (the experimenter at the terminal) stops it with everything recorded
        so far written as for a quit - status ``interrupted``, or ``complete`` (with no TLX)
        when the robot had run all its problems - and raises KeyboardInterrupt on.
        """
        self._started = dt.datetime.now().isoformat(timespec="seconds")
        self._write_record("running", None)
        try:
            return self._run()
        except KeyboardInterrupt:
            if not self._closing:  # (closing holds interrupts off: see _close)
                # A person's session cannot be run again as it was: what it recorded is kept,
                # the ratings of a questionnaire stopped in its pairs too.
                done = self._robot is not None and not self._robot.is_alive
                self.recorder.emit("control", detail="interrupted")
                self._close(self._recorded_answers(), finished=done,
                            status=None if done else "interrupted")
            raise

    def _run(self) -> dict:
        self.recorder.emit("session_start", detail=self.condition.name)
        for instance_id, joystick in self.joysticks.items():
            # the devices the session starts with (plugged in before it, kept open by the run)
            self.recorder.emit("device_added", detail=joystick.get_name(),
                               value=float(instance_id))
        kept, dropped = self.controls.clear()
        self.mapper.confirm_moves = True  # (with confirm on: the button sends the stick)
        for command in kept:
            if command.kind not in (Kind.FOCUS_LOST, Kind.FOCUS_GAINED):
                self.handle(command)
        self._log_cleared(dropped)
        robot = self._robot = self.scheduler.start()
        # The person's attention at the start is the window's focus now (it may have been lost
        # on a screen before, which had no session to tell).
        self.scheduler.set_attending(self.controls.focused)
        # The session clock starts now, not when the session was built: building it (and the
        # Rerun sink starting) took time the person never saw.
        self.env.sync()
        next_draw = last_tick = time.monotonic()
        while robot.is_alive and not self.quit:
            # Sleep until an input arrives or the next frame is due, whichever is first: an
            # input is handled, simulated and drawn at once (not at the next frame).
            acted = False
            for command in self.controls.read(next_draw - time.monotonic()):
                acted = True
                self.handle(command)
            if self.driver is not None:
                self.driver(self)
            if not self._person_part():
                break
            # A stall of the loop (a slow flush, the machine busy) is lost time: the clock goes
            # on from where it was, at most one frame on, instead of catching up in a burst of
            # steps, requests and misses that the person would never see. (Ordinary jitter is
            # caught up: dropping every interval over a frame ran the clock 2% slow.)
            tick = time.monotonic()
            if tick - last_tick > STALL_S:
                lost = tick - last_tick - FRAME_S
                self.env.real_start += lost
                self.recorder.emit("stall", value=lost)
            last_tick = tick
            self.env.run(until=max(self.env.now + 1e-9, self._sim_at(tick)))
            now = time.monotonic()
            if acted or now >= next_draw:
                self.refresh()
                self.window.draw(self.view)
                if now >= next_draw:
                    # the next frame is due a frame after this one was (not after it was
                    # drawn: that would lose the drawing time every frame)
                    next_draw = max(next_draw + FRAME_S, now)
            # What a teaching event or a problem end asked to flush is written now, after the
            # person sees its effect and before the next input is taken.
            self.recorder.flush_due()
        if robot.is_alive and not self.quit:
            self._run_alone(robot)
        answers = None if self.quit else self.questionnaire()
        return self._close(answers, finished=not robot.is_alive)

    def _sim_at(self, wall: float) -> float:
        """The session clock that the wall clock ``wall`` has reached (the clock's stalls
        taken out)."""
        return self.env.env_start + (wall - self.env.real_start) * self.speed

    def _person_part(self) -> bool:
        """Whether the person's part goes on: the teacher is there, or (no teaching) the
        watching time has not run out."""
        if self.watching_alone:
            return self.env.now < self.condition.clock.available_s
        return self.scheduler.present

    def _alone_while_watched(self, problem: int, mode):
        scheduler = self.scheduler
        if self._person_part():
            yield from scheduler.alone_paced(problem, mode)
        else:
            yield from scheduler.alone_compiled(problem, mode)

    def _run_alone(self, robot) -> None:
        """The person's part is over: the rest runs at full speed, the window showing how far.

        The window takes no input meanwhile (what is pressed is cleared when the questionnaire
        opens); the logs are flushed every ``FULL_SPEED_FLUSH_S``, so that a kill keeps all but
        the last moments of it.
        """
        import pygame

        self.screen = "full speed"
        s = self.scheduler
        self.controls.quit_guard.asked = False  # (the window takes no input in this part)
        if s.paused:  # (paused as the teacher's time ran out: nothing is left to wait for)
            self._release(None, "part done")
        self.env.unpaced = True
        self.recorder.flush_due()
        self.recorder.defer = False
        self.recorder.flush_interval_s = FULL_SPEED_FLUSH_S
        total = self.protocol.problems
        shown = -math.inf
        while robot.is_alive:
            try:
                self.env.step()
            except simpy.core.EmptySchedule:
                raise RuntimeError("the robot waits for an event that nothing will trigger "
                                   "(the full-speed part of a live session)") from None
            now = time.monotonic()
            if now - shown >= FRAME_S * 6:
                shown = now
                pygame.event.pump()  # the window stays responsive to the system
                self.view.message = (f"Your part is done: the robot now learns on its own "
                                     f"(problem {s.recorder.problem + 1} of {total}).")
                self.refresh()
                self.window.draw(self.view)
        self.recorder.flush(force=True)

    def handle(self, command: Command | None) -> None:
        """Carry out one command of the person."""
        if command is None:
            return
        s = self.scheduler
        verdict = self.controls.quit_guard.offer(command)
        if verdict == "quit":
            self.recorder.emit("control", detail="quit")
            self.quit = True
            return
        if verdict == "ask":
            self._hold("quit", "quit asked")
            return
        if verdict == "cancel":  # the key takes the question back, and does nothing else
            if command.kind is Kind.MOVE:
                self.recorder.emit("input", action=command.direction, detail="paused")
            self._release("quit", "quit cancelled")
            return
        if self.lost_pause and command.kind not in (Kind.QUIT, Kind.PAUSE, Kind.DEVICE_ADDED,
                                                    Kind.DEVICE_LOST, Kind.FOCUS_LOST,
                                                    Kind.FOCUS_GAINED):
            # Any other key or button says the person is back after an unplug, and does
            # nothing else: a direction moves nothing (the person may not have looked at the
            # robot yet), but is logged. A pause taken with space before stays; space itself
            # (below) lifts every hold.
            if command.kind is Kind.MOVE:
                self.recorder.emit("input", action=command.direction, detail="resume")
            self._release("device", "key")
            return
        if command.kind is Kind.MOVE:
            if not s.paused and self.teacher.offer(command.direction):
                return
            detail = ("paused" if s.paused else "late" if s.missed_request is not None
                      else "unused")
            self.recorder.emit("input", action=command.direction, detail=detail)
        elif command.kind is Kind.PAUSE:
            if s.paused:
                self._release(None, "key")
            else:
                self._hold("key", "key")
        elif command.kind in (Kind.DEVICE_ADDED, Kind.DEVICE_LOST):
            self._device(self.controls.device(command), pause=True)
        elif command.kind is Kind.FOCUS_LOST:
            s.set_attending(False)
        elif command.kind is Kind.FOCUS_GAINED:
            s.set_attending(True)

    def _log_cleared(self, moves: list[Command]) -> None:
        """Moves pressed before this screen opened, dropped unseen: still in the log."""
        for move in moves:
            self.recorder.emit("input", action=move.direction, detail="cleared")

    def _device(self, change: DeviceChange, *, pause: bool) -> None:
        """Record a device plugged in or out; with ``pause``, losing an open joystick pauses
        the session and plugging one in resumes it."""
        if change.added:
            if change.known:
                return  # announced again (SDL announces the devices present at start-up)
            self.recorder.emit("device_added", detail=change.name,
                               value=None if change.instance_id is None
                               else float(change.instance_id))
            if pause and self.lost_pause and change.instance_id is not None:
                self._release("device", "device added")
            return
        self.recorder.emit("device_lost", detail=None if change.known else "not open",
                           value=None if change.instance_id is None
                           else float(change.instance_id))
        # Only a device in use pauses: one never opened sent no input to lose.
        if pause and change.known and not self.lost_pause:
            self._hold("device", "device lost")

    def refresh(self) -> None:
        """Bring the view up to date with the session (called before each frame is drawn)."""
        s = self.scheduler
        v = self.view
        world = s.world
        if not v.trail or v.trail[-1] != world.cell:
            v.trail.append(world.cell)
        v.cell = world.cell
        v.observation = world.observation
        v.mode = s.mode or "autonomous"
        v.clock_s = self.env.now
        v.taught = s.taught
        teaching = self.condition.teaching
        if teaching.timing is Timing.PRE:
            v.budget_left = None
        elif teaching.timing in (Timing.PASSIVE, Timing.ANYTIME):
            v.budget_left = max(0, teaching.budget - s.used)
        v.request = s.open_request is not None
        v.teacher_present = self._person_part()  # (a watched part is the person's too)
        v.problem = s.recorder.problem
        holds = self._holds
        v.paused = (QuitGuard.QUESTION if "quit" in holds
                    else "the joystick was unplugged: plug it in or press a key"
                    if "device" in holds
                    else "press space to go on" if s.paused else None)
        if v.request and s.open_request is not self._last_request and v.audible and self._beep:
            self._beep.play()
        self._last_request = s.open_request

    # --- after the session ------------------------------------------------------------------

    def questionnaire(self) -> dict | None:
        """The NASA-TLX, answered in the window; every answer is recorded with the session.

        None if the person quit before confirming the ratings (no default is taken for an
        answer); a quit in the pairs keeps the ratings (see :meth:`_recorded_answers`).
        """
        self.screen = "questionnaire"
        q = self.tlx = Questionnaire(weighted=self.protocol.live.weighted_tlx)
        commands, dropped = self.controls.clear()
        self.mapper.confirm_moves = False  # the confirm button ends the questionnaire
        self._log_cleared(dropped)
        while not q.done and not self.quit:
            guard = self.controls.quit_guard
            for command in commands:
                verdict = guard.offer(command)
                if verdict == "quit":
                    self.recorder.emit("control", detail="quit (questionnaire)")
                    self.quit = True
                    break
                if verdict is not None:
                    continue  # the question asked, or taken back
                if command.kind in (Kind.DEVICE_ADDED, Kind.DEVICE_LOST):
                    self._device(self.controls.device(command), pause=False)
                else:
                    q.apply(command)
            if self.quit:
                break
            if self.driver is not None:
                self.driver(self)
            self.window.questionnaire(q, notice=QuitGuard.QUESTION if guard.asked else None)
            commands = self.controls.read(FRAME_S)
        return self._recorded_answers()

    def _recorded_answers(self) -> dict | None:
        """The questionnaire's answers as ``questionnaire`` events, once; None before its
        ratings were confirmed. A person who quits in the pairs has answered the ratings (the
        raw TLX): they are kept, with the pairs so far, and no weighted TLX."""
        q = self.tlx
        if q is None or not q.rated:
            return None
        if self._answers is not None:
            return self._answers
        answers = self._answers = q.answers()
        for scale, rating in answers["ratings"].items():
            self.recorder.emit("questionnaire", detail=scale, value=float(rating))
        self.recorder.emit("questionnaire", detail="raw_tlx", value=answers["raw_tlx"])
        for scale in answers["unmoved"]:
            self.recorder.emit("questionnaire", detail=f"unmoved:{scale}", value=1.0)
        for pair in answers["unpicked"] or ():
            self.recorder.emit("questionnaire", detail=f"unpicked:{pair}", value=1.0)
        if answers["weighted_tlx"] is not None:
            for scale, weight in answers["weights"].items():
                self.recorder.emit("questionnaire", detail=f"weight:{scale}", value=float(weight))
            self.recorder.emit("questionnaire", detail="weighted_tlx",
                               value=answers["weighted_tlx"])
        elif q.weighted:
            self.recorder.emit("questionnaire", detail="pairs_unfinished",
                               value=float(answers["pairs_answered"]))
        return answers

    def _close(self, answers: dict | None, *, finished: bool, status: str | None = None) -> dict:
        """Close the recording and write the session's tables and record. ``finished``: the
        robot ran all its problems (the session is complete, whether or not the questionnaire
        was answered, unless ``status`` says otherwise)."""
        self.screen = "closed"
        self._closing = True
        # Ctrl-C or SIGTERM is held off until the files are written (delivered after, as an
        # interrupt of the run): cut in between, the folder was neither written nor a kill's.
        with _signals_held(signal.SIGINT, signal.SIGTERM):
            self.recorder.close(complete=finished)
            result = self.built.result()
            journal = self.folder / "session.events.arrows"
            finish_journal(journal, in_order(result.events),
                           self.folder / f"session{TABLE_SUFFIX}")
            # (each either whole or absent, as a sweep's: a full disk leaves no torn table)
            write_atomic(to_table(result.problems), self.folder / "problems.parquet")
            write_atomic(pa.Table.from_pylist([result.load], schema=LOAD_SCHEMA),
                         self.folder / "load.parquet")
            return self._write_record(status or ("complete" if finished else "quit"), answers,
                                      problems=int(len(result.problems)))

    def _write_record(self, status: str, answers: dict | None, problems: int = 0) -> dict:
        """``session.json``: ``running`` from the start (a killed session says so), then
        ``complete`` or ``quit``; ``tlx`` is None unless the questionnaire was answered."""
        running = status == "running"
        record = {"participant": self.participant, "protocol": self.protocol.name,
                  "condition": self.condition.name, "part": self.part,
                  "started": self._started,
                  "finished": None if running
                  else dt.datetime.now().isoformat(timespec="seconds"),
                  "status": status, "speed": self.speed, "problems": problems,
                  "tlx": answers, "quit": self.quit}
        path = self.folder / "session.json"
        staged = path.with_suffix(".json.tmp")
        staged.write_text(json.dumps(record, indent=2) + "\n")
        os.replace(staged, path)  # never a half-written record
        return record


def _beep():
    """A short tone for audible requests (silent with the dummy audio driver)."""
    try:
        import pygame

        if not pygame.mixer.get_init():
            pygame.mixer.init(frequency=22050, size=-16, channels=1)
        t = np.arange(int(22050 * 0.15)) / 22050
        wave = (0.4 * 32767 * np.sin(2 * np.pi * 880 * t)).astype(np.int16)
        return pygame.sndarray.make_sound(wave)
    except Exception:  # no audio device: the visual cue still shows
        return None


def confirm_screen(window, controls: Controls, title: str, lines: list[str], driver=None,
                   session_stub=None, footer: str = "press enter to go on") -> bool:
    """Show a screen until the person confirms (enter, or the confirm button); False if they
    quit. Joysticks plugged in or out meanwhile are opened or forgotten."""
    # (Moves dropped here came between two screens, with no session open to log them.)
    commands, _ = controls.clear()
    controls.mapper.confirm_moves = False  # the confirm button goes on, whatever the stick
    guard = controls.quit_guard
    while True:
        for command in commands:
            verdict = guard.offer(command)
            if verdict == "quit":
                return False
            if verdict is not None:
                continue  # the question asked, or taken back
            if command.kind in (Kind.DEVICE_ADDED, Kind.DEVICE_LOST):
                controls.device(command)
            elif command.kind is Kind.CONFIRM:
                return True
        if driver is not None:
            driver(session_stub)
        window.screen(title, lines, QuitGuard.QUESTION if guard.asked else footer)
        commands = controls.read(FRAME_S)


def participant_order(protocol: Protocol, participant: str, from_part: int = 1) -> list[int]:
    """The participant's order of the protocol's conditions (indices), checking that the run
    can start at part ``from_part``."""
    order = condition_order(len(protocol.conditions), participant_number(participant))
    if not 1 <= from_part <= len(order):
        raise StudyError(f"--from-part: expected a part from 1 to {len(order)} (the protocol "
                         f"has {len(order)} conditions), found {from_part}")
    return order


def run_live(protocol: Protocol, participant: str, out: Path, *, speed: float = 1.0,
             driver: Callable | None = None, from_part: int = 1) -> list[Path]:
    """Run every condition of the protocol with one participant; return the session folders.

    ``from_part`` (1-based, in the participant's order) starts the run at a later part, to go
    on after a run that was cut short; the order stays the participant's. The joysticks plugged
    in at the start are opened, and every one plugged in later, on any screen; they stay open
    for the whole run. A KeyboardInterrupt (Ctrl-C, or a signal the caller makes one) ends the
    run as :class:`LiveInterrupted`, a session it stopped written as :meth:`LiveSession.run`
    says.
    """
    why = missing_display()
    if why is not None and "SDL_VIDEODRIVER" not in os.environ:
        # SDL would fall back to an off-screen window and the session wait for a person who
        # cannot see it (SDL_VIDEODRIVER=dummy asks for exactly that, in tests)
        raise StudyError(f"{why}: a live session needs a screen the participant can see; run "
                         f"it at a desktop session")
    os.environ.setdefault("SDL_JOYSTICK_ALLOW_BACKGROUND_EVENTS", "1")
    # SDL would turn SIGINT and SIGTERM into a window close, which reads as the person quitting
    # (status quit, exit 0): left to Python, they interrupt the run (see study.cli)
    os.environ.setdefault("SDL_NO_SIGNAL_HANDLERS", "1")
    import pygame

    from study.live.window import Window

    order = participant_order(protocol, participant, from_part)
    window = Window(f"ics-study: {protocol.name}, participant {participant}")
    shown_by = pygame.display.get_driver()
    if shown_by in ("offscreen", "dummy") and "SDL_VIDEODRIVER" not in os.environ:
        # a display is named (DISPLAY, WAYLAND_DISPLAY) but SDL could not reach it, and fell
        # back to a window nobody sees: the session would wait for ever
        window.close()
        raise StudyError(f"no display could be reached (DISPLAY={os.environ.get('DISPLAY')!r}, "
                         f"WAYLAND_DISPLAY={os.environ.get('WAYLAND_DISPLAY')!r}; SDL fell back "
                         f"to its {shown_by} driver): a live session needs a screen the "
                         f"participant can see; run it at a desktop session")
    controls = Controls(protocol.live.input)
    controls.open_present()
    folders: list[Path] = []
    try:
        window.screen("Getting ready", ["One moment, please."], footer="")
        for condition in protocol.conditions:
            warm_up(condition, run_seed=protocol.seed)
        for position, index in enumerate(order):
            if position + 1 < from_part:
                continue
            condition = protocol.conditions[index]
            title = f"Part {position + 1} of {len(order)}"
            if not confirm_screen(window, controls, title,
                                  INSTRUCTIONS[condition.teaching.timing], driver,
                                  _Stub("instructions", condition)):
                break
            stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
            folder = out / f"{participant}__{protocol.name}__{condition.name}__{stamp}"
            try:
                session = LiveSession(protocol, condition, participant, folder, window,
                                      controls, speed=speed, driver=driver, part=position + 1)
            except KeyboardInterrupt:
                # Stopped while the session was set up (a second or so): the person saw none
                # of it, and its folder holds nothing of theirs - left, it would be a session
                # without a record, counted as one of theirs by the next run.
                shutil.rmtree(folder, ignore_errors=True)
                raise
            folders.append(folder)
            session.run()
            if session.quit:
                break
            if position + 1 < len(order) and not confirm_screen(
                    window, controls, "Break", ["Take a short break.",
                                                "Press enter when you are ready for the next "
                                                "part."],
                    driver, _Stub("break", condition)):
                break
    except KeyboardInterrupt as exc:
        raise LiveInterrupted(folders) from exc
    finally:
        window.close()
    return folders


@contextmanager
def _signals_held(*signums: int) -> Iterator[None]:
    """Hold the signals off while inside: one that arrives is acted on as it would have been,
    on the way out. (Python's handlers are swapped, not the threads' signal masks: a signal
    sent to the process reaches any thread that does not block it.)"""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    arrived: list[int] = []
    previous = {}
    for signum in signums:
        if signal.getsignal(signum) is not None:  # (None: a handler Python did not set)
            previous[signum] = signal.signal(signum, lambda number, _: arrived.append(number))
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        for signum in dict.fromkeys(arrived):
            handler = previous[signum]
            if callable(handler):
                handler(signum, None)  # (Python's SIGINT handler: KeyboardInterrupt)
            elif handler == signal.SIG_DFL:
                os.kill(os.getpid(), signum)  # the system's default, now


class LiveInterrupted(KeyboardInterrupt):
    """A live run stopped by Ctrl-C or SIGTERM; ``folders``: the sessions it started (the last
    written as :meth:`LiveSession.run` says, when the stop came during it)."""

    def __init__(self, folders: list[Path]) -> None:
        super().__init__()
        self.folders = folders


@dataclass
class _Stub:
    """What a driver sees on a screen between sessions."""

    screen: str
    condition: Condition
