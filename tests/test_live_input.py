"""The event-to-command mapping of live sessions: a pure function, no window needed."""

from __future__ import annotations

import math

import pygame
import pytest

from study.live.input import Command, InputConfig, InputMapper, Kind, stick_direction
from study.live.tlx import PAIRS, SCALES, Questionnaire


@pytest.fixture(scope="module", autouse=True)
def initialised():
    pygame.init()
    yield


def axis(x: float, y: float, device: int = 0):
    return [pygame.event.Event(pygame.JOYAXISMOTION, instance_id=device, axis=0, value=x),
            pygame.event.Event(pygame.JOYAXISMOTION, instance_id=device, axis=1, value=y)]


def polar(degrees: float, r: float = 1.0) -> tuple[float, float]:
    """Stick position at a compass angle (0 = north, clockwise); y grows downwards."""
    return r * math.sin(math.radians(degrees)), -r * math.cos(math.radians(degrees))


@pytest.mark.parametrize(("degrees", "direction"), [
    (0, 0), (22.4, 0), (22.5, 1), (45, 1), (67.4, 1), (67.5, 2), (90, 2), (135, 3), (180, 4),
    (225, 5), (270, 6), (315, 7), (337.4, 7), (337.5, 0), (359.9, 0)])
def test_sectors_are_45_degrees_centred_on_the_directions(degrees, direction):
    assert stick_direction(*polar(degrees), dead_zone=0.5) == direction


def test_the_dead_zone_is_radial():
    assert stick_direction(*polar(45, 0.49), dead_zone=0.5) is None
    assert stick_direction(*polar(45, 0.51), dead_zone=0.5) == 1
    assert stick_direction(0.0, 0.0, dead_zone=0.5) is None


def test_a_direction_counts_after_its_dwell_and_transients_never_do():
    mapper = InputMapper(InputConfig(dwell_s=0.1))
    # pushing to NE arrives as x first (E for a moment), then y: E must not be sent
    first, second = axis(*polar(45))
    assert mapper.handle(first, now=0.00) is None
    assert mapper.poll(now=0.02) is None
    assert mapper.handle(second, now=0.03) is None  # now NE, its dwell starts
    assert mapper.poll(now=0.09) is None
    command = mapper.poll(now=0.14)
    assert command == Command(Kind.MOVE, direction=1, source="stick", device=0)
    assert mapper.poll(now=0.5) is None  # held: sent once
    for event in axis(0.0, 0.0):  # back to the centre, then the same push counts again
        mapper.handle(event, now=0.6)
    for event in axis(*polar(45)):
        mapper.handle(event, now=0.7)
    assert mapper.poll(now=0.85).direction == 1


def test_a_push_held_at_the_dead_zone_edge_is_one_move():
    """Hysteresis: the stick is back in the centre only below release_zone, so a held push
    whose radius dips under the dead zone now and then does not repeat its move."""
    mapper = InputMapper(InputConfig(dead_zone=0.5, release_zone=0.35, dwell_s=0.12))
    sent = []
    for i in range(120):  # 2 s at 60 Hz: radius 0.53, dipping to 0.48 for 2 of every 12
        now = i / 60
        radius = 0.53 if i % 12 < 10 else 0.48
        event = pygame.event.Event(pygame.JOYAXISMOTION, instance_id=0, axis=1, value=-radius)
        sent += [c for c in (mapper.handle(event, now), mapper.poll(now)) if c is not None]
    assert [c.direction for c in sent] == [0]
    # let go (below the release zone) and push again: a second move
    for i, radius in enumerate((0.2, 0.6, 0.6)):
        event = pygame.event.Event(pygame.JOYAXISMOTION, instance_id=0, axis=1, value=-radius)
        mapper.handle(event, now=3.0 + i * 0.1)
    assert mapper.poll(now=3.5).direction == 0
    # from the centre, the band between the zones is still the centre
    fresh = InputMapper(InputConfig(dead_zone=0.5, release_zone=0.35, dwell_s=0.0))
    for event in axis(*polar(90, 0.45)):
        assert fresh.handle(event, now=0.0) is None
    assert fresh.poll(now=1.0) is None


def test_a_lost_device_is_forgotten_and_a_new_screen_wants_a_new_push():
    mapper = InputMapper(InputConfig(dwell_s=0.0))
    for event in axis(*polar(90)):
        mapper.handle(event, now=0.0)
    mapper.forget(0)  # unplugged while pushed east: nothing of it is left to send
    assert mapper.poll(now=1.0) is None
    for event in axis(*polar(180)):
        mapper.handle(event, now=2.0)
    mapper.settle()  # a screen opens while the stick is held south
    assert mapper.poll(now=3.0) is None
    for event in axis(*polar(270)):  # moved on to west: that counts
        mapper.handle(event, now=4.0)
    assert mapper.poll(now=4.0).direction == 6


def test_with_confirm_the_stick_only_points_and_the_button_moves():
    mapper = InputMapper(InputConfig(confirm=True, confirm_button=0))
    for event in axis(*polar(180)):
        mapper.handle(event, now=0.0)
    assert mapper.poll(now=5.0) is None
    press = pygame.event.Event(pygame.JOYBUTTONDOWN, instance_id=0, button=0)
    assert mapper.handle(press, now=5.0) == Command(Kind.MOVE, direction=4, source="stick",
                                                    device=0)


def test_hat_buttons_keyboard_and_devices():
    mapper = InputMapper(InputConfig(pause_button=7, quit_button=6))
    hat = pygame.event.Event(pygame.JOYHATMOTION, instance_id=2, hat=0, value=(-1, 1))
    assert mapper.handle(hat, 0.0) == Command(Kind.MOVE, direction=7, source="hat", device=2)
    centred = pygame.event.Event(pygame.JOYHATMOTION, instance_id=2, hat=0, value=(0, 0))
    assert mapper.handle(centred, 0.0) is None
    for key, direction in ((pygame.K_KP8, 0), (pygame.K_KP3, 3), (pygame.K_q, 7),
                           (pygame.K_d, 2), (pygame.K_x, 4)):
        event = pygame.event.Event(pygame.KEYDOWN, key=key, mod=0, unicode="", scancode=0)
        assert mapper.handle(event, 0.0).direction == direction
    space = pygame.event.Event(pygame.KEYDOWN, key=pygame.K_SPACE, mod=0, unicode=" ",
                               scancode=0)
    assert mapper.handle(space, 0.0).kind is Kind.PAUSE
    button = pygame.event.Event(pygame.JOYBUTTONDOWN, instance_id=0, button=7)
    assert mapper.handle(button, 0.0).kind is Kind.PAUSE
    added = pygame.event.Event(pygame.JOYDEVICEADDED, device_index=0, instance_id=4)
    removed = pygame.event.Event(pygame.JOYDEVICEREMOVED, instance_id=4)
    assert mapper.handle(added, 0.0) == Command(Kind.DEVICE_ADDED, source="device", device=0)
    assert mapper.handle(removed, 0.0) == Command(Kind.DEVICE_LOST, source="device", device=4)
    enter = pygame.event.Event(pygame.KEYDOWN, key=pygame.K_RETURN, mod=0, unicode="\r",
                               scancode=0)
    assert mapper.handle(enter, 0.0).kind is Kind.CONFIRM
    confirm = pygame.event.Event(pygame.JOYBUTTONDOWN, instance_id=0, button=0)
    assert mapper.handle(confirm, 0.0).kind is Kind.CONFIRM


def hat_at(value, device: int = 2, hat: int = 0):
    return pygame.event.Event(pygame.JOYHATMOTION, instance_id=device, hat=hat, value=value)


def test_a_dpad_diagonal_whose_contacts_close_apart_is_one_diagonal_move():
    """A d-pad closes the two contacts of a diagonal a few ms apart: N then NE 5 ms later is
    one move NE, not N then NE; letting it go one contact at a time sends nothing more."""
    mapper = InputMapper(InputConfig(hat_settle_s=0.03))
    sent = [mapper.handle(hat_at((0, 1)), 0.000), mapper.poll(0.004),
            mapper.handle(hat_at((1, 1)), 0.005), mapper.poll(0.040),
            mapper.handle(hat_at((1, 0)), 0.200), mapper.poll(0.300),
            mapper.handle(hat_at((0, 0)), 0.305)]
    moves = [c.direction for c in sent if c is not None]
    assert moves == [1]


def test_a_straight_hat_direction_counts_once_settled_or_let_go():
    mapper = InputMapper(InputConfig(hat_settle_s=0.03))
    assert mapper.handle(hat_at((1, 0)), 1.0) is None
    assert mapper.next_deadline() == pytest.approx(1.03)
    assert mapper.poll(1.02) is None
    assert mapper.poll(1.03) == Command(Kind.MOVE, direction=2, source="hat", device=2)
    assert mapper.poll(1.5) is None and mapper.next_deadline() is None  # sent once
    assert mapper.handle(hat_at((1, 0)), 1.6) is None  # the same value again: nothing new
    assert mapper.handle(hat_at((0, 0)), 1.7) is None  # let go after it counted
    # a tap shorter than the settle time is still a move, sent as it is let go
    assert mapper.handle(hat_at((0, -1)), 2.0) is None
    assert mapper.handle(hat_at((0, 0)), 2.01).direction == 4
    # rolled on to another straight direction while held: that one counts too
    assert mapper.handle(hat_at((-1, 0)), 3.0) is None
    assert mapper.poll(3.05).direction == 6
    assert mapper.handle(hat_at((0, 1)), 3.1) is None and mapper.poll(3.2).direction == 0
    # with no settle time, every direction counts at once
    instant = InputMapper(InputConfig(hat_settle_s=0.0))
    assert instant.handle(hat_at((0, 1)), 0.0).direction == 0


def test_a_diagonal_made_again_after_one_contact_was_let_go_counts():
    mapper = InputMapper(InputConfig(hat_settle_s=0.03))
    assert mapper.handle(hat_at((1, 1)), 0.0).direction == 1  # NE
    assert mapper.handle(hat_at((0, 1)), 0.1) is None and mapper.poll(1.0) is None  # E let go
    assert mapper.handle(hat_at((1, 1)), 1.1).direction == 1  # E pressed again: NE again
    assert mapper.handle(hat_at((0, 1)), 1.2) is None
    assert mapper.handle(hat_at((-1, 1)), 1.3).direction == 7  # rolled on to NW


def test_two_hats_of_one_pad_are_apart():
    mapper = InputMapper(InputConfig(hat_settle_s=0.03))
    assert mapper.handle(hat_at((0, 1), hat=0), 0.0) is None  # hat 0: N, settling
    assert mapper.handle(hat_at((0, 0), hat=1), 0.01) is None  # hat 1 centred: not hat 0's
    assert mapper.poll(0.02) is None
    assert mapper.poll(0.03) == Command(Kind.MOVE, direction=0, source="hat", device=2)


def test_directions_under_way_are_pending_until_sent_and_settle_cancels_them():
    mapper = InputMapper(InputConfig(hat_settle_s=0.03, dwell_s=0.12))
    mapper.handle(hat_at((1, 0)), 0.0)
    for event in axis(*polar(180)):
        mapper.handle(event, now=0.0)
    assert sorted((c.source, c.direction) for c in mapper.pending()) == [("hat", 2),
                                                                        ("stick", 4)]
    mapper.settle()
    assert mapper.pending() == [] and mapper.poll(1.0) is None
    assert mapper.handle(hat_at((0, 0)), 1.1) is None  # let go: nothing (it was dropped)


def test_with_confirm_on_the_button_confirms_where_directions_mean_nothing():
    mapper = InputMapper(InputConfig(confirm=True, confirm_button=0))
    for event in axis(*polar(90, r=0.45)):  # resting between release and dead zone ...
        mapper.handle(event, now=0.0)
    for event in axis(*polar(90)):  # ... after a push east
        mapper.handle(event, now=0.1)
    for event in axis(*polar(90, r=0.45)):
        mapper.handle(event, now=0.2)
    button = pygame.event.Event(pygame.JOYBUTTONDOWN, instance_id=0, button=0)
    assert mapper.handle(button, 0.3) == Command(Kind.MOVE, direction=2, source="stick",
                                                  device=0)  # in a session: the move
    mapper.confirm_moves = False  # an instruction screen, a break, the questionnaire
    assert mapper.handle(button, 0.4).kind is Kind.CONFIRM


def test_the_next_deadline_is_when_a_stick_dwell_ends():
    mapper = InputMapper(InputConfig(dwell_s=0.12))
    assert mapper.next_deadline() is None
    for event in axis(*polar(90)):
        mapper.handle(event, now=2.0)
    assert mapper.next_deadline() == pytest.approx(2.12)
    assert mapper.poll(2.12).direction == 2 and mapper.next_deadline() is None


def test_a_key_or_button_that_means_nothing_confirms_nothing():
    mapper = InputMapper(InputConfig())
    stray = pygame.event.Event(pygame.KEYDOWN, key=pygame.K_b, mod=0, unicode="b", scancode=0)
    assert mapper.handle(stray, 0.0) == Command(Kind.OTHER, source="keyboard")
    button = pygame.event.Event(pygame.JOYBUTTONDOWN, instance_id=1, button=3)
    assert mapper.handle(button, 0.0) == Command(Kind.OTHER, source="button", device=1)
    q = Questionnaire()
    q.apply(mapper.handle(stray, 0.0))
    q.apply(mapper.handle(button, 0.0))
    assert not q.done


def test_the_input_mapping_is_checked():
    with pytest.raises(Exception, match=r"dead_zone: expected a number in \(0, 1\)"):
        InputConfig(dead_zone=1.5)
    with pytest.raises(Exception, match=r"release_zone: expected a number in \[0, dead_zone"):
        InputConfig(dead_zone=0.4, release_zone=0.45)


def test_raw_and_weighted_tlx_by_hand():
    q = Questionnaire(weighted=True)
    q.ratings = dict(zip(SCALES, (80, 20, 60, 40, 70, 30)))
    q.apply(Command(Kind.CONFIRM))
    assert q.stage == "pairs"
    # always pick the first scale of each pair: weights 5, 4, 3, 2, 1, 0
    for _ in PAIRS:
        q.apply(Command(Kind.CONFIRM))
    assert q.done
    assert q.raw_tlx == pytest.approx((80 + 20 + 60 + 40 + 70 + 30) / 6)
    assert q.weights == dict(zip(SCALES, (5, 4, 3, 2, 1, 0)))
    assert q.weighted_tlx == pytest.approx((5 * 80 + 4 * 20 + 3 * 60 + 2 * 40 + 1 * 70) / 15)
    # every pair was confirmed without a side chosen: each is said so, as unmoved scales are
    assert q.answers()["unpicked"] == [" / ".join(pair) for pair in PAIRS]
    again = Questionnaire(weighted=True)
    again.apply(Command(Kind.CONFIRM))
    again.apply(Command(Kind.MOVE, direction=2))  # E: the second side of the first pair
    again.apply(Command(Kind.MOVE, direction=6))  # W: back to the first, chosen this time
    for _ in PAIRS:
        again.apply(Command(Kind.CONFIRM))
    assert again.choices == q.choices and again.answers()["unpicked"] == [
        " / ".join(pair) for pair in PAIRS[1:]]


def test_the_questionnaire_is_driven_by_directions():
    q = Questionnaire()
    q.apply(Command(Kind.MOVE, direction=2))  # E: +5 on the selected scale
    q.apply(Command(Kind.MOVE, direction=4))  # S: next scale
    q.apply(Command(Kind.MOVE, direction=6))  # W: -5
    assert q.ratings["mental demand"] == 55 and q.ratings["physical demand"] == 45
    for _ in range(30):
        q.apply(Command(Kind.ADJUST, delta=-5))
    assert q.ratings["physical demand"] == 0  # clipped at 0
    q.apply(Command(Kind.CONFIRM))
    assert q.done and q.weighted_tlx is None
    # the four scales never moved are said so: their 50 may be an answer or a skipped scale
    assert q.answers()["unmoved"] == ["temporal demand", "performance", "effort",
                                      "frustration"]
