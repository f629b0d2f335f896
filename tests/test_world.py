"""World files: bundled worlds, the TOML format (polygons and grid text) and its errors."""

from __future__ import annotations

import json
import textwrap

import numpy as np
import pytest

from tc_robot.errors import ConfigError
from tc_robot.world import World, bundled_world_names, default_world_name, load_world
from tc_robot.world.model import cover_fraction, polygon_area
from tc_robot.world.random_worlds import KINDS, random_world

EXPECTED = {
    "paper-fig4",
    "paper-fig6",
    "paper-experiment",
    "empty-room",
    "comb",
    "office",
    "cluttered",
    "small-room",
    "lab-map",
}


def write(tmp_path, text: str, name: str = "w.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def ascii_free(world: World) -> str:
    """The free-cell raster as text, top row first (how a user reads the grid)."""
    f = world.free_cells()
    return "\n".join("".join("." if v else "#" for v in f[:, r]) for r in range(world.rows - 1, -1, -1))


# ---------------------------------------------------------------- bundled worlds


def test_bundled_names_cover_the_issue():
    assert EXPECTED <= set(bundled_world_names())
    assert default_world_name() in bundled_world_names()


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_each_bundled_world_loads_valid(name):
    w = load_world(name)
    assert w.name == name and w.description
    assert w.cell_size > 0 and w.cable_length > 0
    # S is a cell centre of a free cell
    assert np.allclose(w.cell_center(w.base_cell), w.base)
    assert w.free_cells()[w.base_cell]
    assert polygon_area(w.boundary) > 0 and all(polygon_area(p) > 0 for p in w.obstacles)
    assert w.free_cells().shape == (w.cols, w.rows)


def test_paper_worlds_follow_the_paper():
    fig4 = load_world("paper-fig4")
    assert (fig4.cols, fig4.rows) == (20, 14)
    assert len(fig4.obstacles) == 2
    assert fig4.cable_length == pytest.approx(15 * fig4.cell_size)
    exp = load_world("paper-experiment")
    assert exp.cell_size == 0.34 and exp.cable_length == 5.0
    xs = [p[0] for p in exp.boundary]
    assert max(xs) - min(xs) == pytest.approx(2.5)
    assert exp.base_cell == (0, 0)
    # 2.5 m is not a multiple of 0.34 m: the 8th column pokes out of the frame and is not free
    assert exp.cols == 8 and not exp.free_cells()[7, :].any() and exp.free_cells()[6, 0]


def test_default_world_is_small():
    w = load_world(default_world_name())
    assert 40 <= int(w.free_cells().sum()) <= 60


def test_load_by_path(tmp_path):
    p = write(tmp_path, 'cell_size = 1.0\ncable_length = 3\ngrid = """\n..\nS.\n"""\n', "mine.toml")
    w = load_world(str(p))
    assert w.name == "mine" and w.source == str(p) and (w.cols, w.rows) == (2, 2)


def test_unknown_world_name():
    with pytest.raises(ConfigError, match="no bundled world"):
        load_world("no-such-world")


# ---------------------------------------------------------------- grid text


def test_grid_first_text_row_is_the_top(tmp_path):
    p = write(
        tmp_path,
        '''
        cell_size = 0.5
        cable_length = 4
        grid = """
        #..
        ...
        S.v
        """
        ''',
    )
    w = load_world(p)
    assert (w.cols, w.rows) == (3, 3)
    assert w.base == (0.25, 0.25) and w.base_cell == (0, 0)
    # '#' is at the top-left: column 0, row 2 (rows count from the bottom), spanning x [0, .5), y [1, 1.5)
    assert w.obstacles == (((0.0, 1.0), (0.5, 1.0), (0.5, 1.5), (0.0, 1.5)),)
    assert w.drops == (((1.0, 0.0), (1.5, 0.0), (1.5, 0.5), (1.0, 0.5)),)
    free = w.free_cells()
    assert not free[0, 2] and not free[2, 0] and free[0, 0] and free[2, 2]
    assert ascii_free(w) == "#..\n...\n..#"
    assert w.cell_of(0.6, 1.2) == (1, 2)


def test_grid_with_base_key(tmp_path):
    p = write(tmp_path, 'cell_size = 1.0\ncable_length = 3\nbase = [1.5, 0.5]\ngrid = """\n..\n..\n"""\n')
    assert load_world(p).base_cell == (1, 0)


def test_grid_obstacles_are_merged_rectangles(tmp_path):
    p = write(tmp_path, 'cell_size = 1.0\ncable_length = 3\ngrid = """\n.##.\n.##.\nS..#\n"""\n')
    w = load_world(p)
    assert sorted(w.obstacles) == sorted(
        [((1.0, 1.0), (3.0, 1.0), (3.0, 3.0), (1.0, 3.0)), ((3.0, 0.0), (4.0, 0.0), (4.0, 1.0), (3.0, 1.0))]
    )


# ---------------------------------------------------------------- polygons


def test_polygon_world_free_cells_off_grid(tmp_path):
    # D = 1, S at (0.5, 0.5); a triangle and a box that does not sit on cell edges.
    p = write(
        tmp_path,
        """
        cell_size = 1.0
        cable_length = 10
        base = [0.5, 0.5]
        boundary = [[0, 0], [4, 0], [4, 3.5], [0, 3.5]]
        obstacles = [
          [[2.2, 0.2], [2.8, 0.2], [2.8, 0.8]],
          [[0, 2], [1, 2], [1, 3], [0, 3]],
        ]
        """,
    )
    w = load_world(p)
    assert (w.cols, w.rows) == (4, 4)
    # top row sticks out of the boundary (y up to 4 > 3.5); the box sits exactly on cell (0, 2) and
    # must not block its neighbours (touching is not overlapping)
    assert ascii_free(w) == "####\n#...\n....\n..#."


def test_cw_polygons_are_made_ccw(tmp_path):
    p = write(
        tmp_path,
        """
        cell_size = 1.0
        cable_length = 5
        base = [0.5, 0.5]
        boundary = [[0, 0], [0, 3], [3, 3], [3, 0]]
        obstacles = [[[1, 1], [1, 2], [2, 2], [2, 1]]]
        """,
    )
    w = load_world(p)
    assert polygon_area(w.boundary) == pytest.approx(9)
    assert polygon_area(w.obstacles[0]) == pytest.approx(1)


def test_cover_fraction_of_a_diamond():
    diamond = ((1.0, 0.0), (2.0, 1.0), (1.0, 2.0), (0.0, 1.0))
    f = cover_fraction(diamond, (0.0, 0.0), 1.0, 2, 2)
    assert np.allclose(f, 0.5)


# ---------------------------------------------------------------- errors


BASE_OK = "cell_size = 1.0\ncable_length = 5\nbase = [0.5, 0.5]\nboundary = [[0,0],[4,0],[4,4],[0,4]]\n"


@pytest.mark.parametrize(
    ("text", "field", "reason"),
    [
        (BASE_OK + "colour = 'red'\n", "colour", "unknown key"),
        (BASE_OK.replace("1.0", "0"), "cell_size", "positive"),
        (BASE_OK.replace("= 5", "= -2"), "cable_length", "positive"),
        (BASE_OK.replace("= 5", "= 'long'"), "cable_length", "number"),
        (BASE_OK.replace("= 5", "= true"), "cable_length", "number"),
        (
            BASE_OK
            + "obstacles = [[[1,1],[2,1],[2,2],[1,2]], [[1,1],[3,1],[1,3]], [[1,1],[3,3],[3,1],[1,3]]]\n",
            "obstacles[2]",
            "self-intersecting",
        ),
        (BASE_OK + "obstacles = [[[1,1],[2,1],[3,1]]]\n", "obstacles[0]", "degenerate"),
        (BASE_OK + "obstacles = [[[1,1],[2,1],[2,1],[1,2]]]\n", "obstacles[0][2]", "repeats"),
        (BASE_OK + "obstacles = [[[1,1],[2,1],[2,'x']]]\n", "obstacles[0][2][1]", "number"),
        (
            BASE_OK + "obstacles = [[[1,1],[2,1],[2,2],[1,2]], [[3,3],[5,3],[5,5]]]\n",
            "obstacles[1][1]",
            "outside",
        ),
        (BASE_OK + "obstacles = [[[0,0],[1,0],[1,1],[0,1]]]\n", "base", "not in a free cell"),
        (BASE_OK.replace("[0.5, 0.5]", "[9, 9]"), "base", "not in a free cell"),
        (BASE_OK + 'grid = """\nS.\n"""\n', "boundary", "not both"),
        ("cell_size = 1.0\ncable_length = 5\nbase = [0.5, 0.5]\n", "boundary", "missing"),
        ("cable_length = 5\nbase = [0.5, 0.5]\n", "cell_size", "missing"),
        ('cell_size = 1.0\ncable_length = 5\ngrid = """\n..\n"""\n', "base", "missing"),
        (
            'cell_size = 1.0\ncable_length = 5\nbase = [0.4, 0.5]\ngrid = """\n..\n"""\n',
            "base",
            "not a cell centre",
        ),
        (
            'cell_size = 1.0\ncable_length = 5\ngrid = """\nS..\n.x.\n"""\n',
            "grid line 2 column 2",
            "unknown cell",
        ),
        ('cell_size = 1.0\ncable_length = 5\ngrid = """\nS..\n..\n"""\n', "grid line 2", "has 2 cells"),
        (
            'cell_size = 1.0\ncable_length = 5\ngrid = """\nS..\n.S.\n"""\n',
            "grid line 2 column 2",
            "second 'S'",
        ),
        ('cell_size = 1.0\ncable_length = 5\ngrid = """\n#S\n"""\nbase=[0.5,0.5]\n', "base", "already"),
        ("cell_size = 1.0\ncable_length = \n", "toml", "line 2"),
    ],
)
def test_bad_files_name_file_field_and_reason(tmp_path, text, field, reason):
    p = write(tmp_path, text, "bad.toml")
    with pytest.raises(ConfigError) as e:
        load_world(p)
    assert e.value.source == str(p)
    assert e.value.field == field, str(e.value)
    assert reason in e.value.reason
    assert str(e.value).startswith(f"{p}: {field}: ")


# ---------------------------------------------------------------- random worlds


@pytest.mark.parametrize("kind", KINDS)
def test_random_worlds_are_valid_and_seeded(kind):
    for seed in range(6):
        w = random_world(seed, kind)
        assert 6 <= w.cols <= 26 and 6 <= w.rows <= 26
        assert 3 * w.cell_size - 1e-9 <= w.cable_length <= 25 * w.cell_size + 1e-9
        assert w.free_cells()[w.base_cell]
        again = random_world(seed, kind)
        assert again.obstacles == w.obstacles and again.cable_length == w.cable_length


def test_random_world_kind_from_seed():
    kinds = {random_world(s).name.split("-")[1] for s in range(30)}
    assert kinds == set(KINDS)


# ---------------------------------------------------------------- tc-robot worlds


def test_worlds_command_json(capsys):
    from tc_robot.cli import main

    assert main(["worlds", "--json", "small-room", "paper-fig4"]) == 0
    rows = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert [r["name"] for r in rows] == ["small-room", "paper-fig4"]
    small = rows[0]
    assert (small["cols"], small["rows"], small["free_cells"], small["accessible_cells"]) == (9, 6, 50, 50)
    assert rows[1]["l_over_d"] == 15.0 and rows[1]["accessible_cells"] < rows[1]["free_cells"]


def test_worlds_command_table_and_errors(capsys):
    from tc_robot.cli import main

    assert main(["worlds", "--show", "small-room"]) == 0
    out = capsys.readouterr().out
    assert "small-room" in out and "S........" in out
    assert main(["worlds", "nope"]) == 2
    assert "nope: world: no bundled world" in capsys.readouterr().err


# (cols, rows, free, accessible): the accessible counts were cross-checked against an independent
# (sampled visibility-graph) geodesic computation when the worlds were made.
BUNDLED_TABLE = {
    "small-room": (9, 6, 50, 50),
    "paper-fig4": (20, 14, 248, 235),
    "paper-fig6": (20, 14, 253, 242),
    "paper-experiment": (8, 8, 45, 45),
    "empty-room": (12, 10, 120, 109),
    "comb": (17, 10, 98, 73),
    "office": (24, 16, 328, 259),
    "cluttered": (15, 12, 121, 118),
    "lab-map": (15, 12, 107, 99),
}


def test_bundled_world_table():
    from tc_robot.emulator.referee import accessible_cells

    for name, expected in BUNDLED_TABLE.items():
        w = load_world(name)
        got = (w.cols, w.rows, int(w.free_cells().sum()), int(accessible_cells(w).sum()))
        assert got == expected, name


def test_paper_fig6_b2_can_be_circumnavigated():
    from tc_robot.emulator.referee import accessible_cells

    w = load_world("paper-fig6")
    acc, free = accessible_cells(w), w.free_cells()
    b1, b2 = sorted(w.obstacles, key=lambda p: p[0][1])  # B1 is the lower one, near S
    # B1 starts two rows above S, so the first ring of BFS coverage meets it
    assert b1[0][1] - w.base[1] < 3 * w.cell_size
    # every free cell touching B2 (the ring the robot drives round it) is within reach ...
    (x0, y0), (x1, y1) = b2[0], b2[2]
    c0, r0 = w.cell_of(x0, y0)
    c1, r1 = w.cell_of(x1, y1)
    ring = [(c, r) for c in range(c0 - 1, c1 + 1) for r in range(r0 - 1, r1 + 1) if free[c, r]]
    assert len(ring) == 2 * (c1 - c0 + 2) + 2 * (r1 - r0)
    assert all(acc[cell] for cell in ring)
    # ... while part of the room is beyond the cable
    assert acc.sum() < free.sum()
