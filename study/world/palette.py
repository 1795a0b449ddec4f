"""Colours of the Woods cells and the animat, shared by every view (Rerun, the live window)."""

import numpy as np

CELL_COLOURS = {".": (236, 236, 228), "O": (95, 95, 105), "Q": (150, 100, 55),
                "F": (60, 170, 75), "G": (225, 185, 35)}
ANIMAT_COLOUR = (215, 40, 40)
#: The animat where the teacher moved it (a taught step), in the Rerun trail.
TEACHER_COLOUR = (30, 110, 230)
#: Colours by three-bit sensor code (unused codes magenta).
CODE_COLOURS = {0b000: CELL_COLOURS["."], 0b010: CELL_COLOURS["O"], 0b011: CELL_COLOURS["Q"],
                0b110: CELL_COLOURS["F"], 0b111: CELL_COLOURS["G"]}
UNUSED_CODE_COLOUR = (255, 0, 255)
#: (row, col) of the neighbours N, NE, E, SE, S, SW, W, NW in a 3 x 3 panel.
PANEL_POSITIONS = ((0, 1), (0, 2), (1, 2), (2, 2), (2, 1), (2, 0), (1, 0), (0, 0))
#: Steps of the animat's trail in every view.
TRAIL = 12

_CODE_COLOURS = np.full((8, 3), UNUSED_CODE_COLOUR, dtype=np.uint8)
for _code, _colour in CODE_COLOURS.items():
    _CODE_COLOURS[_code] = _colour


def neighbour_images(observations: np.ndarray) -> np.ndarray:
    """3 x 3 RGB panels of the eight neighbours for a column of 24-bit sensor strings."""
    n = len(observations)
    panels = np.zeros((n, 3, 3, 3), dtype=np.uint8)
    panels[:, 1, 1] = ANIMAT_COLOUR
    for k, (r, c) in enumerate(PANEL_POSITIONS):
        codes = (observations >> (3 * (7 - k))) & 0b111
        panels[:, r, c] = _CODE_COLOURS[codes]
    return panels
