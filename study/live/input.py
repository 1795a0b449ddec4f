"""From device events to commands: a pure mapping, tested without a window.

An analog stick is quantised to the eight directions: a radial dead zone, then 45-degree sectors
centred on north and going clockwise (y grows downwards, so the compass angle is
``atan2(x, -y)``). Axes arrive one event at a time, so a direction only counts once the stick
has stayed in its sector for ``dwell_s`` (or, with ``confirm`` on, when the confirm button is
pressed): a move from E to NE never sends a transient E. A d-pad (the hat) closes the two
contacts of a diagonal a few milliseconds apart, so a straight direction counts once it has
held for ``hat_settle_s`` (or when the hat is let go before that), a diagonal at once, and a
diagonal let go one contact at a time sends nothing more. A pushed stick counts as back in the
centre only below ``release_zone`` (under the dead zone), so a stick held near the dead zone's
edge, whose radius jitters across it, sends its move once. The hat gives directions at once,
and the keyboard is the fallback (numeric keypad, or Q W E / A D / Z X C).

:func:`InputMapper.handle` turns one pygame event into a :class:`Command` or ``None``; the
caller (the live window) never interprets raw events itself. :class:`Joysticks` is the table of
open devices (pygame sends the events of opened joysticks only).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields

from study.errors import ConfigError


class Kind(enum.Enum):
    """What a command asks for."""

    MOVE = "move"  #: a direction (``Command.direction``)
    PAUSE = "pause"  #: pause or resume
    QUIT = "quit"
    CONFIRM = "confirm"  #: go on (screens, questionnaire): enter, or the confirm button
    OTHER = "other"  #: a key or button that means nothing: it only says the person is there
    DEVICE_ADDED = "device_added"
    DEVICE_LOST = "device_lost"
    ADJUST = "adjust"  #: a questionnaire scale up or down (``Command.delta``)
    SELECT = "select"  #: the next or previous questionnaire item (``Command.delta``)
    FOCUS_LOST = "focus_lost"  #: the window lost the focus: the person looks away
    FOCUS_GAINED = "focus_gained"


@dataclass(frozen=True, slots=True)
class Command:
    """One thing the person asked for, with where it came from."""

    kind: Kind
    direction: int | None = None
    delta: int = 0
    source: str = ""
    """``keyboard``, ``hat``, ``stick``, ``button``, ``device`` or ``window``."""
    device: int | None = None


def stick_direction(x: float, y: float, dead_zone: float) -> int | None:
    """The direction of a stick position (x right, y down, both -1..1), or None in the dead zone.

    Sectors are 45 degrees wide and centred on the directions: north covers -22.5..22.5 degrees,
    a boundary angle belongs to the sector clockwise of it.
    """
    if math.hypot(x, y) < dead_zone:
        return None
    angle = math.degrees(math.atan2(x, -y)) % 360.0  # 0 = north, clockwise
    return int(((angle + 22.5) % 360.0) // 45.0)


@dataclass(frozen=True, kw_only=True, slots=True)
class InputConfig:
    """How devices map to commands (the protocol's ``[live.input]``)."""

    dead_zone: float = 0.5
    """Radial dead zone of the stick (0..1): a push counts beyond it."""
    release_zone: float = 0.35
    """The stick is back in the centre below this radius (at most ``dead_zone``): between the
    two it keeps what it was, so a push held at the dead zone's edge is one move."""
    dwell_s: float = 0.12
    """How long the stick must stay in one sector before it counts."""
    hat_settle_s: float = 0.03
    """How long a straight direction of the hat must hold before it counts (it may be the
    first contact of a diagonal); 0 sends it at once."""
    confirm: bool = False
    """Directions from the stick count only when the confirm button is pressed."""
    axis_x: int = 0
    axis_y: int = 1
    confirm_button: int = 0
    pause_button: int = 7
    quit_button: int = 6

    def __post_init__(self) -> None:
        if not 0.0 < self.dead_zone < 1.0:
            raise ConfigError(f"dead_zone: expected a number in (0, 1), found {self.dead_zone!r}")
        if not 0.0 <= self.release_zone <= self.dead_zone:
            raise ConfigError(f"release_zone: expected a number in [0, dead_zone = "
                              f"{self.dead_zone}], found {self.release_zone!r}")
        for name in ("dwell_s", "hat_settle_s"):
            if not 0 <= getattr(self, name) < math.inf:
                raise ConfigError(f"{name}: expected a finite number >= 0, found "
                                  f"{getattr(self, name)!r}")
        for name in ("axis_x", "axis_y", "confirm_button", "pause_button", "quit_button"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{name}: expected a device index >= 0, found "
                                  f"{getattr(self, name)!r}")
        if self.axis_x == self.axis_y:
            raise ConfigError(f"axis_y: expected an axis other than axis_x ({self.axis_x}), "
                              f"found the same")
        taken: dict[int, str] = {}  # one button, one command
        for name in ("confirm_button", "pause_button", "quit_button"):
            button = getattr(self, name)
            if button in taken:
                raise ConfigError(self._button_clash(taken[button], name))
            taken[button] = name

    def _button_clash(self, first: str, second: str) -> str:
        """The error for two commands on one button, naming the one set against the other
        (a protocol that sets ``confirm_button = 6`` meets ``quit_button``'s default)."""
        defaults = {f.name: f.default for f in fields(self)}
        button = getattr(self, first)
        blamed, other = ((first, second) if defaults[first] != button == defaults[second]
                         else (second, first))
        default = ", its default" if defaults[other] == button else ""
        return (f"{blamed}: expected a button other than {other}'s ({button}{default}), found "
                f"the same")

    def not_on(self, axes: int, buttons: int) -> list[str]:
        """The settings naming an axis or button that a device with ``axes`` axes and
        ``buttons`` buttons lacks (``"axis_x = 3"``): what on it will never send a command."""
        settings = [(name, axes) for name in ("axis_x", "axis_y")]
        settings += [(name, buttons) for name in ("confirm_button", "pause_button", "quit_button")]
        return [f"{name} = {getattr(self, name)}" for name, count in settings
                if getattr(self, name) >= count]


@dataclass(frozen=True, kw_only=True, slots=True)
class LiveConfig:
    """The protocol's ``[live]`` table: what ``study live`` does with a participant."""

    input: InputConfig = field(default_factory=InputConfig)
    """The joystick mapping (``[live.input]``)."""
    weighted_tlx: bool = False
    """Ask the NASA-TLX's 15 pairwise comparisons after the ratings (weighted TLX)."""


#: Keyboard fallback: key names as pygame spells them.
KEYS = {
    "[8]": 0, "[9]": 1, "[6]": 2, "[3]": 3, "[2]": 4, "[1]": 5, "[4]": 6, "[7]": 7,
    "w": 0, "e": 1, "d": 2, "c": 3, "x": 4, "z": 5, "a": 6, "q": 7,
    "up": 0, "right": 2, "down": 4, "left": 6,
}
#: Hat values (x, y with y up) to directions.
HAT = {(0, 1): 0, (1, 1): 1, (1, 0): 2, (1, -1): 3, (0, -1): 4, (-1, -1): 5, (-1, 0): 6,
       (-1, 1): 7}


@dataclass
class _HatPress:
    """A hat held away from the centre: its value, since when, and whether it has sent its
    move."""

    value: tuple[int, int]
    since: float
    sent: bool


def _diagonal(value: tuple[int, int]) -> bool:
    return value[0] != 0 and value[1] != 0


def _part_of(value: tuple[int, int], other: tuple[int, int]) -> bool:
    """Whether ``value`` is ``other`` with one of its contacts let go (N is part of NE)."""
    return value != other and all(v in (0, o) for v, o in zip(value, other))


@dataclass
class InputMapper:
    """Turns pygame events into commands; holds the little state the stick's dwell and the
    hat's settling need."""

    config: InputConfig = field(default_factory=InputConfig)
    _axes: dict[int, list[float]] = field(default_factory=dict)
    _candidate: dict[int, tuple[int | None, float]] = field(default_factory=dict)
    _sent: dict[int, int | None] = field(default_factory=dict)
    _hats: dict[tuple[int, int], _HatPress] = field(default_factory=dict)  # (device, hat)
    confirm_moves: bool = True
    """With ``confirm`` on: the confirm button sends the stick's direction (in a session).
    Screens that only go on set it off, so the button confirms there even with the stick
    pushed (or resting at the dead zone's edge)."""

    def handle(self, event, now: float) -> Command | None:
        """The command an event means at time ``now`` (seconds), or None."""
        import pygame

        kind = event.type
        if kind == pygame.QUIT:
            return Command(Kind.QUIT, source="window")
        if kind == pygame.KEYDOWN:
            return self._key(event)
        if kind == pygame.JOYHATMOTION:
            return self._hat(event.instance_id, event.hat, tuple(event.value), now)
        if kind == pygame.JOYAXISMOTION:
            return self._axis(event.instance_id, event.axis, event.value, now)
        if kind == pygame.JOYBUTTONDOWN:
            return self._button(event.instance_id, event.button, now)
        if kind == pygame.JOYDEVICEADDED:
            # an added device is known by its index; its events then carry its instance id
            return Command(Kind.DEVICE_ADDED, source="device", device=event.device_index)
        if kind == pygame.JOYDEVICEREMOVED:
            return Command(Kind.DEVICE_LOST, source="device", device=event.instance_id)
        if kind == pygame.WINDOWFOCUSLOST:
            return Command(Kind.FOCUS_LOST, source="window")
        if kind == pygame.WINDOWFOCUSGAINED:
            return Command(Kind.FOCUS_GAINED, source="window")
        return None

    def poll(self, now: float) -> Command | None:
        """A hat direction that has settled, or a stick direction whose dwell has elapsed, by
        ``now`` (call until it gives None, at the latest at :meth:`next_deadline`)."""
        for (device, _), press in self._hats.items():
            if not press.sent and now - press.since >= self.config.hat_settle_s:
                press.sent = True
                return Command(Kind.MOVE, direction=HAT[press.value], source="hat",
                               device=device)
        if self.config.confirm:
            return None
        for device, (direction, since) in list(self._candidate.items()):
            if (direction is not None and now - since >= self.config.dwell_s
                    and self._sent.get(device) != direction):
                self._sent[device] = direction
                return Command(Kind.MOVE, direction=direction, source="stick", device=device)
        return None

    def next_deadline(self) -> float | None:
        """The earliest time at which :meth:`poll` will have a direction to send (a hat
        settling, a stick's dwell), or None: the caller sleeps no longer than this, since no
        event marks it."""
        deadlines = [press.since + self.config.hat_settle_s
                     for press in self._hats.values() if not press.sent]
        if not self.config.confirm:
            deadlines += [since + self.config.dwell_s
                          for device, (direction, since) in self._candidate.items()
                          if direction is not None and self._sent.get(device) != direction]
        return min(deadlines, default=None)

    def pending(self) -> list[Command]:
        """The directions under way and not sent yet (a hat settling, a stick in its dwell):
        what a screen that opens now drops (see :meth:`settle`)."""
        moves = [Command(Kind.MOVE, direction=HAT[press.value], source="hat", device=device)
                 for (device, _), press in self._hats.items() if not press.sent]
        if not self.config.confirm:
            moves += [Command(Kind.MOVE, direction=direction, source="stick", device=device)
                      for device, (direction, _) in self._candidate.items()
                      if direction is not None and self._sent.get(device) != direction]
        return moves

    def _hat(self, device: int, hat: int, value: tuple[int, int],
             now: float) -> Command | None:
        key = (device, hat)
        press = self._hats.get(key)
        if value not in HAT:  # back in the centre
            self._hats.pop(key, None)
            if press is not None and not press.sent:
                # let go before it settled: a short tap is still a move
                return Command(Kind.MOVE, direction=HAT[press.value], source="hat",
                               device=device)
            return None
        if press is not None and press.value == value:
            return None  # nothing new
        if press is not None and press.sent and _part_of(value, press.value):
            # a diagonal let go one contact at a time: the contact still held sends nothing
            # (pressing the other again makes the diagonal again, which counts)
            self._hats[key] = _HatPress(value, now, sent=True)
            return None
        settled = _diagonal(value) or self.config.hat_settle_s == 0
        self._hats[key] = _HatPress(value, now, sent=settled)
        if settled:
            return Command(Kind.MOVE, direction=HAT[value], source="hat", device=device)
        return None

    def _key(self, event) -> Command | None:
        import pygame

        name = pygame.key.name(event.key)
        if name in KEYS:
            return Command(Kind.MOVE, direction=KEYS[name], source="keyboard")
        if name in ("space", "p"):
            return Command(Kind.PAUSE, source="keyboard")
        if name == "escape":
            return Command(Kind.QUIT, source="keyboard")
        if name in ("return", "enter", "[enter]"):
            return Command(Kind.CONFIRM, source="keyboard")
        if name in ("+", "=", "[+]", "page up"):
            return Command(Kind.ADJUST, delta=+5, source="keyboard")
        if name in ("-", "[-]", "page down"):
            return Command(Kind.ADJUST, delta=-5, source="keyboard")
        if name == "tab":
            return Command(Kind.SELECT, delta=+1, source="keyboard")
        # Any other key still says the person is there (it resumes a lost device's pause), but
        # confirms nothing: a stray key must not end a questionnaire or a break.
        return Command(Kind.OTHER, source="keyboard")

    def _axis(self, device: int, axis: int, value: float, now: float) -> Command | None:
        axes = self._axes.setdefault(device, [0.0, 0.0])
        if axis == self.config.axis_x:
            axes[0] = value
        elif axis == self.config.axis_y:
            axes[1] = value
        else:
            return None
        previous, since = self._candidate.get(device, (None, now))
        direction = stick_direction(axes[0], axes[1], self.config.dead_zone)
        if direction is None and math.hypot(*axes) >= self.config.release_zone:
            direction = previous  # between release and dead zone: hysteresis, nothing changes
        if direction != previous:
            self._candidate[device] = (direction, now)
            if direction is None:
                self._sent[device] = None  # back to the centre: the next push counts again
        elif direction is not None and not self.config.confirm:
            if now - since >= self.config.dwell_s and self._sent.get(device) != direction:
                self._sent[device] = direction
                return Command(Kind.MOVE, direction=direction, source="stick", device=device)
        return None

    def _button(self, device: int, button: int, now: float) -> Command | None:
        c = self.config
        if button == c.confirm_button:
            direction, _ = self._candidate.get(device, (None, now))
            if c.confirm and self.confirm_moves and direction is not None:
                return Command(Kind.MOVE, direction=direction, source="stick", device=device)
            return Command(Kind.CONFIRM, source="button", device=device)
        if button == c.pause_button:
            return Command(Kind.PAUSE, source="button", device=device)
        if button == c.quit_button:
            return Command(Kind.QUIT, source="button", device=device)
        return Command(Kind.OTHER, source="button", device=device)

    def forget(self, device: int) -> None:
        """Drop what is known of a device's stick (it was unplugged): a stale push held at the
        moment it was lost must not count when a device comes back under the same id."""
        self._axes.pop(device, None)
        self._candidate.pop(device, None)
        self._sent.pop(device, None)
        for key in [key for key in self._hats if key[0] == device]:
            del self._hats[key]

    def settle(self) -> None:
        """Take every stick and hat as it is now as already sent: a push held while a new
        screen opens counts only once it has been let go (or moved to another direction)."""
        for device, (direction, _) in self._candidate.items():
            self._sent[device] = direction
        for press in self._hats.values():
            press.sent = True


class Joysticks(Mapping):
    """The joysticks open for a participant's run, by instance id (SDL's id of a plugged device).

    pygame sends the events of opened joysticks only, so every device present at the start
    (:meth:`open_present`) and every device added later (:meth:`add`) is opened, and kept open
    here for the whole run: a joystick opened before one condition still works in the next.
    """

    def __init__(self) -> None:
        self._open: dict[int, object] = {}

    def __getitem__(self, instance_id: int):
        return self._open[instance_id]

    def __iter__(self):
        return iter(self._open)

    def __len__(self) -> int:
        return len(self._open)

    def open_present(self) -> list[int]:
        """Open every joystick plugged in now; return their instance ids."""
        import pygame

        pygame.joystick.init()
        opened = []
        for index in range(pygame.joystick.get_count()):
            instance_id, _, new = self.add(index)
            if new:
                opened.append(instance_id)
        return opened

    def add(self, index: int | None) -> tuple[int | None, str, bool]:
        """Open the device at ``index`` (a ``JOYDEVICEADDED``); return its instance id, its
        name and whether it is new here (SDL also announces the devices present at start-up,
        which :meth:`open_present` may have opened already).

        A device that cannot be opened (gone again, or an event with no device behind it) gives
        ``(None, "not openable", False)``.
        """
        import pygame

        try:
            joystick = pygame.joystick.Joystick(index)
            instance_id = joystick.get_instance_id()
        except (pygame.error, TypeError, ValueError):
            return None, "not openable", False
        new = instance_id not in self._open
        self._open[instance_id] = joystick
        return instance_id, joystick.get_name(), new

    def remove(self, instance_id: int | None) -> bool:
        """Forget an unplugged device; return whether it was one of the open ones."""
        return self._open.pop(instance_id, None) is not None

    def names(self) -> dict[int, str]:
        """The open devices' names by instance id."""
        return {instance_id: joystick.get_name() for instance_id, joystick in self._open.items()}
