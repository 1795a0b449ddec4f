"""The live window: what the paper's interface shows, and what a participant needs.

Drawn at 1280 x 720 (legible there): the Woods world with the robot and its recent trail, the
eight-neighbour sensor panel, the mode (teaching or autonomous) and the timing, a clear cue when
the system asks for teaching, counters of teaching done and budget left, the session clock, and
overlays for pause, a lost device, instructions, breaks and the NASA-TLX questionnaire. The
window only draws a :class:`View`; it never steps the learner.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np
import pygame

from study.live.tlx import PAIRS, QUESTIONS, SCALES, Questionnaire
from study.world import GridMap
from study.world.palette import ANIMAT_COLOUR, CELL_COLOURS, TRAIL, neighbour_images

SIZE = (1280, 720)
BACKGROUND = (24, 26, 32)
TEXT = (235, 235, 235)
DIM = (150, 155, 165)
CUE = (255, 140, 0)


@dataclass
class View:
    """Everything the window shows, refreshed by the live app every frame."""

    grid: GridMap
    cell: int = 0
    observation: int = 0
    trail: deque = field(default_factory=lambda: deque(maxlen=TRAIL))
    condition: str = ""
    timing: str = ""
    mode: str = "autonomous"
    clock_s: float = 0.0
    taught: int = 0
    budget_left: int | None = None
    request: bool = False
    audible: bool = False
    teacher_present: bool = True
    paused: str | None = None  # why, when paused
    problem: int = 0
    message: str = ""


class Window:
    """A pygame window (or an off-screen surface with ``SDL_VIDEODRIVER=dummy``)."""

    def __init__(self, title: str = "ics-study") -> None:
        pygame.init()
        pygame.display.set_caption(title)
        self.surface = pygame.display.set_mode(SIZE)
        self.font = pygame.font.Font(None, 30)
        self.big = pygame.font.Font(None, 64)
        self.small = pygame.font.Font(None, 24)
        self.frame = 0
        self._map: tuple[GridMap, int, pygame.Surface] | None = None

    def close(self) -> None:
        """Close the window."""
        pygame.display.quit()

    def save(self, path) -> None:
        """Save what the window shows as a PNG."""
        pygame.image.save(self.surface, str(path))

    # --- the session --------------------------------------------------------------------

    def draw(self, view: View) -> None:
        """Draw one frame of the session."""
        self.frame += 1
        s = self.surface
        s.fill(BACKGROUND)
        grid = view.grid
        cell_px = min(960 // grid.n_cols, 560 // grid.n_rows)
        origin = (20, 90)
        s.blit(self._map_surface(grid, cell_px), origin)
        for age, cell in enumerate(reversed(view.trail)):
            r, c = grid.position(cell)
            fade = max(0.2, 1.0 - age / TRAIL)
            colour = tuple(int(ANIMAT_COLOUR[i] * fade + CELL_COLOURS["."][i] * (1 - fade))
                           for i in range(3))
            centre = (origin[0] + c * cell_px + cell_px // 2,
                      origin[1] + r * cell_px + cell_px // 2)
            pygame.draw.circle(s, colour, centre, max(3, cell_px // 6))
        r, c = grid.position(view.cell)
        centre = (origin[0] + c * cell_px + cell_px // 2, origin[1] + r * cell_px + cell_px // 2)
        pygame.draw.circle(s, ANIMAT_COLOUR, centre, cell_px // 2 - 2)
        self._text(f"{view.condition}: {view.timing} teaching", (20, 20), self.font)
        self._text(f"mode: {view.mode}    problem {view.problem}", (20, 52), self.small, DIM)
        self._panel(view.observation, (1010, 90))
        x = 1000
        clock = f"{int(view.clock_s // 60):02d}:{int(view.clock_s % 60):02d}"
        self._text(f"clock {clock}", (x, 300), self.font)
        self._text(f"taught {view.taught}", (x, 340), self.font)
        if view.budget_left is not None:
            self._text(f"budget left {view.budget_left}", (x, 380), self.font)
        if not view.teacher_present:
            self._text("your part is done", (x, 420), self.font, DIM)
        self._text("space: pause   esc esc: quit", (x, 680), self.small, DIM)
        if view.request:
            self._cue(view)
        if view.message:
            self._text(view.message, (20, 660), self.font, CUE)
        if view.paused:
            self._overlay("PAUSED", view.paused)
        pygame.display.flip()

    def _map_surface(self, grid: GridMap, cell_px: int) -> pygame.Surface:
        """The map's cells, drawn once (they never change) and blitted every frame."""
        if self._map is None or self._map[0] is not grid or self._map[1] != cell_px:
            surface = pygame.Surface((grid.n_cols * cell_px, grid.n_rows * cell_px))
            surface.fill(BACKGROUND)
            for r, row in enumerate(grid.rows):
                for c, char in enumerate(row):
                    pygame.draw.rect(surface, CELL_COLOURS[char],
                                     (c * cell_px, r * cell_px, cell_px - 1, cell_px - 1))
            self._map = (grid, cell_px, surface)
        return self._map[2]

    def _panel(self, observation: int, at: tuple[int, int]) -> None:
        px = 60
        self._text("what the robot senses", (at[0] - 10, at[1] - 30), self.small, DIM)
        panel = neighbour_images(np.array([observation], dtype=np.int64))[0]
        for r in range(3):
            for c in range(3):  # (the animat in the middle)
                colour = tuple(int(v) for v in panel[r, c])
                pygame.draw.rect(self.surface, colour, (at[0] + c * px, at[1] + r * px, px - 2,
                                                        px - 2))

    def _cue(self, view: View) -> None:
        on = (self.frame // 15) % 2 == 0  # flashes twice a second at 60 fps
        colour = CUE if on else (120, 70, 0)
        pygame.draw.rect(self.surface, colour, (4, 4, SIZE[0] - 8, SIZE[1] - 8), 8)
        banner = self.big.render("THE ROBOT ASKS: SHOW ME A MOVE", True, colour)
        self.surface.blit(banner, (SIZE[0] // 2 - banner.get_width() // 2, 600))

    def _overlay(self, title: str, detail: str) -> None:
        shade = pygame.Surface(SIZE, pygame.SRCALPHA)
        shade.fill((0, 0, 0, 170))
        self.surface.blit(shade, (0, 0))
        text = self.big.render(title, True, TEXT)
        self.surface.blit(text, (SIZE[0] // 2 - text.get_width() // 2, 280))
        self._text(detail, (SIZE[0] // 2 - 300, 360), self.font)

    def _text(self, text: str, at: tuple[int, int], font, colour=TEXT) -> None:
        self.surface.blit(font.render(text, True, colour), at)

    # --- screens between conditions ---------------------------------------------------------

    def screen(self, title: str, lines: list[str], footer: str = "press enter to go on") -> None:
        """An instruction or break screen."""
        s = self.surface
        s.fill(BACKGROUND)
        heading = self.big.render(title, True, TEXT)
        s.blit(heading, (SIZE[0] // 2 - heading.get_width() // 2, 120))
        for i, line in enumerate(lines):
            self._text(line, (160, 240 + 40 * i), self.font)
        self._text(footer, (160, 620), self.font, CUE)
        pygame.display.flip()

    def questionnaire(self, q: Questionnaire, notice: str | None = None) -> None:
        """The NASA-TLX screen in its current state (``notice``: a question to the person, such
        as whether to quit, shown at the bottom)."""
        s = self.surface
        s.fill(BACKGROUND)
        self._text("How was it? (NASA-TLX)", (80, 40), self.big)
        if q.stage == "ratings":
            for i, scale in enumerate(SCALES):
                y = 140 + 80 * i
                colour = CUE if i == q.selected else TEXT
                unset = "   (not set yet)" if scale not in q.moved else ""
                self._text(f"{scale}: {q.ratings[scale]}{unset}", (80, y), self.font, colour)
                self._text(QUESTIONS[scale], (80, y + 28), self.small, DIM)
                pygame.draw.rect(s, DIM, (760, y + 8, 400, 16), 1)
                pygame.draw.rect(s, colour, (760, y + 8, 4 * q.ratings[scale], 16))
            self._text("up/down: choose a scale   left/right: 0-100   enter: done", (80, 640),
                       self.font, CUE)
        else:
            a, b = PAIRS[min(q.pair, len(PAIRS) - 1)]
            self._text(f"Which added more to your workload? ({q.pair + 1} of {len(PAIRS)})",
                       (80, 200), self.font)
            for side, (label, x) in enumerate(((a, 200), (b, 700))):
                colour = CUE if side == q.choice else TEXT
                self._text(label, (x, 320), self.big, colour)
            self._text("left/right: choose   enter: next", (80, 640), self.font, CUE)
        if notice:
            self._text(notice, (80, 680), self.font, CUE)
        pygame.display.flip()
