"""The Woods worlds: the exact Woods2 map, sensors, moves, shortest paths and map errors."""

from __future__ import annotations

import collections

import numpy as np
import pytest

from study.cli import main
from study.errors import MapError
from study.world import (
    FOOD_REWARD,
    MapInfo,
    Woods,
    grid_tables,
    load_map,
    parse_map,
    sensor_string,
)

WOODS2_ROWS = (
    "..............................",
    ".QQF..QQF..OQF..QQG..OQG..OQF.",
    ".OOO..QOO..OQO..OOQ..QQO..QQQ.",
    ".OOQ..OQQ..OQQ..QQO..OOO..QQO.",
    "..............................",
    "..............................",
    ".QOF..QOG..QOF..OOF..OOG..QOG.",
    ".QQO..QOO..OOO..OQO..QQO..QOO.",
    ".QQQ..OOO..OQO..QOQ..QOQ..OQO.",
    "..............................",
    "..............................",
    ".QOG..QOF..OOG..OQF..OOG..OOF.",
    ".OOQ..OQQ..QQO..OQQ..QQO..OQQ.",
    ".QQO..OOO..OQO..OOQ..OQQ..QQQ.",
    "..............................",
)


def test_woods2_is_the_published_map(woods2):
    assert woods2.rows == WOODS2_ROWS
    assert woods2.wrap is True
    assert (woods2.n_rows, woods2.n_cols) == (15, 30)


def test_woods2_free_cells_and_optimum(woods2):
    info = MapInfo.of(woods2)
    assert info.free_cells == 288
    assert info.optimal_steps == pytest.approx(1.6875, abs=1e-12)
    tables = grid_tables(woods2)
    distances = collections.Counter(tables.distance[tables.free_cells].tolist())
    assert distances == {1: 90, 2: 198}


def test_woods2_without_wrap_is_longer(woods2):
    text = "# wrap: no\n" + "\n".join(woods2.rows)
    flat = parse_map(text, source="flat")
    assert flat.wrap is False
    assert MapInfo.of(flat).optimal_steps == pytest.approx(1.8958, abs=1e-4)


def test_woods2_has_70_sensor_strings_and_aliased_cells_agree(woods2):
    tables = grid_tables(woods2)
    seen = collections.defaultdict(set)
    for cell in tables.free_cells:
        seen[int(tables.sensors[cell])].add((int(tables.distance[cell]),
                                             int(tables.optimal[cell]) != 0))
    assert len(seen) == 70
    assert all(len(v) == 1 for v in seen.values())


def test_sensor_bits_are_clockwise_from_north(woods2):
    # Row 0, col 3 sits above the F at (1, 3); its neighbours clockwise from north are
    # N (14,3) '.', NE (14,4) '.', E (0,4) '.', SE (1,4) '.', S (1,3) F, SW (1,2) Q,
    # W (0,2) '.', NW (14,2) '.'.
    tables = grid_tables(woods2)
    cell = woods2.cell(0, 3)
    assert sensor_string(int(tables.sensors[cell])) == \
        "000" "000" "000" "000" "110" "011" "000" "000"


def test_moving_into_rock_stays_and_costs_a_step(woods2):
    world = Woods(woods2, rng=np.random.default_rng(0))
    start = woods2.cell(0, 2)  # south of it is (1, 2) = Q
    world.reset(start)
    observation, reward, terminated, truncated = world.step(4)  # S
    assert world.cell == start
    assert world.steps == 1
    assert (reward, terminated, truncated) == (0.0, False, False)
    assert observation == world.observation


def test_food_ends_the_problem_with_1000(woods2):
    world = Woods(woods2, rng=np.random.default_rng(0))
    world.reset(woods2.cell(0, 3))
    _, reward, terminated, _ = world.step(4)  # S onto F at (1, 3)
    assert reward == FOOD_REWARD == 1000.0
    assert terminated
    assert world.position == (1, 3)


def test_edges_wrap_around(woods2):
    world = Woods(woods2, rng=np.random.default_rng(0))
    world.reset(woods2.cell(0, 0))
    world.step(7)  # NW from the corner
    assert world.position == (14, 29)


def test_problem_is_cut_at_max_steps(woods2):
    world = Woods(woods2, max_steps=3, rng=np.random.default_rng(0))
    world.reset(woods2.cell(0, 0))
    results = [world.step(6) for _ in range(3)]  # W along the blank top row
    assert [r[3] for r in results] == [False, False, True]
    assert not any(r[2] for r in results)


def test_start_cells_are_uniform_over_blank_cells(woods2):
    world = Woods(woods2, rng=np.random.default_rng(42))
    starts = np.array([world.draw_start() for _ in range(28800)])
    tables = grid_tables(woods2)
    assert set(starts.tolist()) <= set(tables.free_cells.tolist())
    counts = np.bincount(starts, minlength=tables.sensors.size)[tables.free_cells]
    # 100 expected per cell; a chi-square over 287 dof stays well below 400 for a fair draw.
    chi2 = float(((counts - 100.0) ** 2 / 100.0).sum())
    assert chi2 < 400


def test_optimal_actions_lead_one_step_closer(woods2):
    tables = grid_tables(woods2)
    for cell in tables.free_cells:
        mask = int(tables.optimal[cell])
        assert mask, f"blank cell {cell} has no optimal action"
        for action in range(8):
            target = tables.moves[cell, action]
            closer = target != cell and tables.distance[target] == tables.distance[cell] - 1
            assert bool(mask & (1 << action)) == closer


def test_builtin_and_file_maps_agree(woods2, tmp_path):
    path = tmp_path / "copy.txt"
    path.write_text("\n".join(woods2.rows) + "\n")
    assert load_map(path).rows == woods2.rows
    assert load_map(str(path)).name == "copy"


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("...\n..\nF..\n", "line 2: ragged rows: expected 3 cells like line 1, found 2"),
        ("..F\n.X.\n", "line 2, column 2: unknown cell 'X', expected one of . O Q F G"),
        ("...\n.O.\n", "expected at least one food cell ('F' or 'G'), found none"),
        ("OFO\nQQQ\n", "expected at least one blank cell ('.'), found none"),
        ("# wrap: no\nF.O..\nOOO..\n",
         "line 2, column 4: food is unreachable from this blank cell (4 blank cell(s) in all)"),
        ("# wrap: maybe\n.F.\n",
         "line 1: expected '# wrap: yes' or '# wrap: no', found '# wrap: maybe'"),
        ("# only comments\n", "expected rows of cells"),
    ],
)
def test_bad_maps_are_rejected_with_their_line(tmp_path, capsys, text, fragment):
    path = tmp_path / "bad.txt"
    path.write_text(text)
    with pytest.raises(MapError) as info:
        load_map(path)
    message = str(info.value)
    assert message.startswith(str(path))
    assert fragment in message
    # the command prints the same single line and exits 2
    assert main(["map", "info", str(path)]) == 2
    assert capsys.readouterr().err == f"study: error: {message}\n"


def test_unknown_map_name_lists_the_builtin_maps():
    with pytest.raises(MapError, match=r"map 'woods9': expected a built-in map name \(woods2\)"):
        load_map("woods9")


def test_a_folder_given_as_a_map_is_said_to_be_one(tmp_path):
    with pytest.raises(MapError, match=r"or a map file, found a folder$"):
        load_map(tmp_path)
