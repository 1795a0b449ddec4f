"""Woods-family grid maps: parsing and validation, sensor codes, moves and shortest paths to food.

A map is text, one row per line: ``.`` blank, ``O`` and ``Q`` rocks, ``F`` and ``G`` food. Lines
that start with ``#`` are comments; the comment ``# wrap: no`` turns the default toroidal
wrap-around off. Built-in maps (``woods2``) are referred to by name, any other map by its path.

Everything a learner or teacher needs from the map is precomputed once into flat tables indexed
by cell number ``row * cols + col`` (:class:`WorldTables`), so a step is a few list lookups and
the same tables can be handed to compiled code.
"""

from __future__ import annotations

import functools
import re
from collections import deque
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from study.errors import MapError

BLANK = "."
ROCKS = "OQ"
FOODS = "FG"
#: Three-bit sensor code of each cell type (Wilson 1995).
CELL_CODES = {".": 0b000, "O": 0b010, "Q": 0b011, "F": 0b110, "G": 0b111}
#: Without wrap-around, a neighbour beyond the edge is sensed as this (a rock) and blocks moves.
OUTSIDE = "O"
#: Moves 0..7 clockwise from north, as (row offset, column offset); rows grow downwards.
OFFSETS = ((-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1))
ACTION_NAMES = ("N", "NE", "E", "SE", "S", "SW", "W", "NW")
N_ACTIONS = len(OFFSETS)
SENSOR_BITS = 3 * N_ACTIONS
FOOD_REWARD = 1000.0

_WRAP_COMMENT = re.compile(r"^#\s*wrap\s*:\s*(\S+)\s*$", re.IGNORECASE)


@dataclass(frozen=True, slots=True)
class GridMap:
    """A validated map: its rows of cell characters and whether its edges wrap around."""

    name: str
    rows: tuple[str, ...]
    wrap: bool = True
    source: str = ""

    @property
    def n_rows(self) -> int:
        """Number of rows (the map's height)."""
        return len(self.rows)

    @property
    def n_cols(self) -> int:
        """Number of columns (the map's width)."""
        return len(self.rows[0])

    def cell(self, row: int, col: int) -> int:
        """Cell number of (row, col)."""
        return row * self.n_cols + col

    def position(self, cell: int) -> tuple[int, int]:
        """(row, col) of a cell number."""
        return divmod(cell, self.n_cols)

    def neighbour(self, row: int, col: int, action: int) -> tuple[int, int] | None:
        """The cell one move away, or None beyond the edge of a map without wrap-around."""
        d_row, d_col = OFFSETS[action]
        r, c = row + d_row, col + d_col
        if self.wrap:
            return r % self.n_rows, c % self.n_cols
        if 0 <= r < self.n_rows and 0 <= c < self.n_cols:
            return r, c
        return None


@dataclass(frozen=True, slots=True)
class WorldTables:
    """Flat per-cell tables of a map (cells numbered ``row * cols + col``).

    ``sensors[cell]`` is the 24-bit sensor string as an integer (north's three bits leftmost,
    i.e. most significant); ``moves[cell, action]`` is the cell the animat ends in (itself when
    the move hits a rock or the edge); ``food[cell]`` marks food; ``free_cells`` lists blank cells
    (start cells); ``distance[cell]`` is the number of moves to the nearest food (-1 for
    non-blank cells); ``optimal[cell]`` is a bit mask of the actions that start a shortest path.
    """

    sensors: np.ndarray
    moves: np.ndarray
    food: np.ndarray
    free_cells: np.ndarray
    distance: np.ndarray
    optimal: np.ndarray = field(repr=False)

    @property
    def optimal_steps(self) -> float:
        """Mean shortest number of steps to food over all blank start cells."""
        return float(self.distance[self.free_cells].mean())


def sensor_string(bits: int) -> str:
    """The 24-character 0/1 string of a sensor integer, north's bits first."""
    return format(bits, f"0{SENSOR_BITS}b")


@functools.lru_cache(maxsize=32)
def parse_map(text: str, *, name: str = "map", source: str = "<text>") -> GridMap:
    """Parse and validate map text; raise :class:`MapError` naming the line of any problem.

    Cached by text (a :class:`GridMap` is immutable): every session of a sweep loads its map,
    and the solvability search would otherwise cost each of them some milliseconds. Map files
    are still read each time, so an edited or deleted file is noticed.
    """
    wrap = True
    rows: list[str] = []
    row_lines: list[int] = []
    for line_no, raw in enumerate(text.splitlines(), start=1):
        line = raw.rstrip("\r\n").rstrip()
        if line.startswith("#"):
            match = _WRAP_COMMENT.match(line)
            if match:
                value = match.group(1).lower()
                if value not in ("yes", "no"):
                    raise MapError(
                        f"{source}, line {line_no}: expected '# wrap: yes' or '# wrap: no', "
                        f"found '# wrap: {match.group(1)}'"
                    )
                wrap = value == "yes"
            continue
        if not line:
            if rows:
                row_lines.append(line_no)
                rows.append("")
            continue
        row_lines.append(line_no)
        rows.append(line)
    while rows and not rows[-1]:  # trailing blank lines are not rows
        rows.pop()
        row_lines.pop()
    if not rows:
        raise MapError(f"{source}: expected rows of cells ('.', 'O', 'Q', 'F', 'G'), found none")
    width = len(rows[0])
    for row, line_no in zip(rows, row_lines):
        if len(row) != width:
            raise MapError(
                f"{source}, line {line_no}: ragged rows: expected {width} cells like line "
                f"{row_lines[0]}, found {len(row)}"
            )
        for col, char in enumerate(row, start=1):
            if char not in CELL_CODES:
                raise MapError(
                    f"{source}, line {line_no}, column {col}: unknown cell '{char}', "
                    f"expected one of . O Q F G"
                )
    grid = GridMap(name=name, rows=tuple(rows), wrap=wrap, source=source)
    _check_solvable(grid, row_lines)
    return grid


def _check_solvable(grid: GridMap, row_lines: list[int]) -> None:
    text = "".join(grid.rows)
    if not any(c in FOODS for c in text):
        raise MapError(f"{grid.source}: expected at least one food cell ('F' or 'G'), found none")
    if BLANK not in text:
        raise MapError(f"{grid.source}: expected at least one blank cell ('.'), found none")
    distance = _distances_to_food(grid)
    unreachable = [
        cell for cell, char in enumerate(text) if char == BLANK and distance[cell] < 0
    ]
    if unreachable:
        row, col = grid.position(unreachable[0])
        raise MapError(
            f"{grid.source}, line {row_lines[row]}, column {col + 1}: food is unreachable from "
            f"this blank cell ({len(unreachable)} blank cell(s) in all); every blank cell must "
            f"have a path to food"
        )


def _distances_to_food(grid: GridMap) -> np.ndarray:
    """Breadth-first search from all food cells over blank cells (moves are symmetric)."""
    n_rows, n_cols = grid.n_rows, grid.n_cols
    distance = np.full(n_rows * n_cols, -1, dtype=np.int64)
    queue: deque[tuple[int, int]] = deque()
    for r, row in enumerate(grid.rows):
        for c, char in enumerate(row):
            if char in FOODS:
                distance[r * n_cols + c] = 0
                queue.append((r, c))
    while queue:
        r, c = queue.popleft()
        here = distance[r * n_cols + c]
        for action in range(N_ACTIONS):
            nb = grid.neighbour(r, c, action)
            if nb is None:
                continue
            cell = nb[0] * n_cols + nb[1]
            if grid.rows[nb[0]][nb[1]] == BLANK and distance[cell] < 0:
                distance[cell] = here + 1
                queue.append(nb)
    return distance


def build_tables(grid: GridMap) -> WorldTables:
    """Precompute the per-cell tables of a validated map."""
    n_rows, n_cols = grid.n_rows, grid.n_cols
    n_cells = n_rows * n_cols
    sensors = np.zeros(n_cells, dtype=np.int64)
    moves = np.zeros((n_cells, N_ACTIONS), dtype=np.int64)
    food = np.zeros(n_cells, dtype=np.bool_)
    for r, row in enumerate(grid.rows):
        for c, char in enumerate(row):
            cell = r * n_cols + c
            food[cell] = char in FOODS
            bits = 0
            for action in range(N_ACTIONS):
                nb = grid.neighbour(r, c, action)
                seen = OUTSIDE if nb is None else grid.rows[nb[0]][nb[1]]
                bits = (bits << 3) | CELL_CODES[seen]
                blocked = nb is None or seen in ROCKS
                moves[cell, action] = cell if blocked else nb[0] * n_cols + nb[1]
            sensors[cell] = bits
    distance = _distances_to_food(grid)
    free = np.flatnonzero(np.frombuffer("".join(grid.rows).encode(), dtype=np.uint8) == ord(BLANK))
    optimal = np.zeros(n_cells, dtype=np.int64)
    for cell in free:
        for action in range(N_ACTIONS):
            target = moves[cell, action]
            if target != cell and distance[target] == distance[cell] - 1:
                optimal[cell] |= 1 << action
    return WorldTables(
        sensors=sensors,
        moves=moves,
        food=food,
        free_cells=free.astype(np.int64),
        distance=distance,
        optimal=optimal,
    )


def builtin_maps() -> list[str]:
    """Names of the maps shipped with the package."""
    folder = resources.files("study.world") / "maps"
    return sorted(p.name.removesuffix(".txt") for p in folder.iterdir() if p.name.endswith(".txt"))


def load_map(spec: str | Path) -> GridMap:
    """Load a built-in map by name (``woods2``) or any map file by path."""
    spec_str = str(spec)
    if spec_str in builtin_maps():
        resource = resources.files("study.world") / "maps" / f"{spec_str}.txt"
        return parse_map(resource.read_text(), name=spec_str, source=f"built-in map '{spec_str}'")
    path = Path(spec_str)
    if not path.is_file():
        raise MapError(
            f"map '{spec_str}': expected a built-in map name ({', '.join(builtin_maps())}) or a "
            f"map file, found {'a folder' if path.is_dir() else 'neither'}"
        )
    try:
        text = path.read_text(encoding="utf-8-sig")  # (a byte-order mark is no map cell)
    except (OSError, UnicodeDecodeError) as exc:
        raise MapError(f"{path}: cannot read the map file: {exc}") from None
    return parse_map(text, name=path.stem, source=str(path))


@dataclass(frozen=True, slots=True)
class MapInfo:
    """Summary figures of a map, as printed by ``study map info``."""

    rows: int
    cols: int
    wrap: bool
    free_cells: int
    optimal_steps: float

    @classmethod
    def of(cls, grid: GridMap) -> MapInfo:
        """Compute the figures of a map."""
        tables = grid_tables(grid)
        return cls(
            rows=grid.n_rows,
            cols=grid.n_cols,
            wrap=grid.wrap,
            free_cells=int(tables.free_cells.size),
            optimal_steps=tables.optimal_steps,
        )


_TABLES: dict[GridMap, WorldTables] = {}


def grid_tables(grid: GridMap) -> WorldTables:
    """The tables of a map, built once per map and shared (they are never written to)."""
    tables = _TABLES.get(grid)
    if tables is None:
        tables = build_tables(grid)
        for array in (tables.sensors, tables.moves, tables.food, tables.free_cells,
                      tables.distance, tables.optimal):
            array.flags.writeable = False
        _TABLES[grid] = tables
    return tables


__all__ = [
    "ACTION_NAMES",
    "CELL_CODES",
    "FOOD_REWARD",
    "GridMap",
    "MapInfo",
    "N_ACTIONS",
    "SENSOR_BITS",
    "WorldTables",
    "build_tables",
    "builtin_maps",
    "grid_tables",
    "load_map",
    "parse_map",
    "sensor_string",
]
