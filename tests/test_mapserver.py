"""ROS map_server maps: YAML subset parser, PGM/PNG images, occupancy -> obstacles -> free cells."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from tc_robot.errors import ConfigError
from tc_robot.world import load_world
from tc_robot.world.mapserver import parse_flat_yaml, read_pgm

# A 6x4-pixel map, one pixel per cell (resolution = D = 0.5). Top image row first.
# 0 = occupied (black), 254 = free (white), 205 = unknown (grey).
PIXELS = np.array(
    [
        [254, 254, 254, 254, 205, 205],
        [254, 0, 0, 254, 254, 254],
        [254, 254, 254, 254, 0, 254],
        [254, 254, 254, 254, 254, 254],
    ],
    dtype=np.uint8,
)
# Expected free cells, top row first: occupied and unknown are both blocked.
EXPECTED = ["....##", ".##...", "....#.", "......"]

YAML = """\
# comment line
image: {image}
resolution: {res}
origin: [-1.0, 2.0, 0.0]   # x, y, yaw
negate: {negate}
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary
"""
TC = "cell_size: 0.5\ncable_length: 3.0\nbase: [-0.75, 2.25]\n"


def free_text(world) -> list[str]:
    f = world.free_cells()
    return ["".join("." if v else "#" for v in f[:, r]) for r in range(world.rows - 1, -1, -1)]


def write_pgm(path, pixels, ascii_=False):
    h, w = pixels.shape
    if ascii_:
        body = "\n".join(" ".join(str(int(v)) for v in row) for row in pixels)
        path.write_text(f"P2\n# made by a test\n{w} {h}\n255\n{body}\n")
    else:
        path.write_bytes(f"P5\n{w} {h}\n255\n".encode() + pixels.tobytes())


def write_map(tmp_path, pixels=PIXELS, *, image="m.pgm", res=0.5, negate=0, extra=TC, ascii_=False):
    img = tmp_path / image
    if image.endswith(".pgm"):
        write_pgm(img, pixels, ascii_)
    else:
        Image.fromarray(pixels).save(img)
    y = tmp_path / "m.yaml"
    y.write_text(YAML.format(image=image, res=res, negate=negate) + extra)
    return y


@pytest.mark.parametrize("ascii_", [False, True])
def test_round_trip_pgm(tmp_path, ascii_):
    w = load_world(str(write_map(tmp_path, ascii_=ascii_)))
    assert (w.cols, w.rows) == (6, 4)
    assert w.origin == pytest.approx((-1.0, 2.0))
    assert w.base_cell == (0, 0)
    assert free_text(w) == EXPECTED
    assert w.boundary == ((-1.0, 2.0), (2.0, 2.0), (2.0, 4.0), (-1.0, 4.0))
    # the two occupied pixels side by side merge into one rectangle
    assert ((-0.5, 3.0), (0.5, 3.0), (0.5, 3.5), (-0.5, 3.5)) in w.obstacles


def test_round_trip_png_negated(tmp_path):
    # negate: 1 means white is occupied.
    y = write_map(tmp_path, 255 - PIXELS, image="m.png", negate=1)
    assert free_text(load_world(str(y))) == EXPECTED


def test_png_rgb(tmp_path):
    rgb = np.repeat(PIXELS[:, :, None], 3, axis=2)
    y = write_map(tmp_path, rgb, image="m.png")
    assert free_text(load_world(str(y))) == EXPECTED


def test_fine_pixels_block_the_cell_they_touch(tmp_path):
    # 4 pixels per cell side; one occupied pixel (x in [0.625, 0.75)) blocks exactly cell (1, 0).
    px = np.full((8, 12), 254, np.uint8)
    px[7, 5] = 0  # bottom image row, column 5 -> x in [1.25, 1.5) relative to the origin
    y = write_map(tmp_path, px, res=0.125)
    w = load_world(str(y), cell_size=0.5, cable_length=3.0)
    f = w.free_cells()
    assert (w.cols, w.rows) == (3, 2)
    assert not f[1, 0] and f.sum() == 5


def test_tc_keys_from_arguments_or_sidecar(tmp_path):
    y = write_map(tmp_path, extra="")
    with pytest.raises(ConfigError) as e:
        load_world(str(y))
    assert e.value.field == "cell_size" and e.value.source == str(y)
    w = load_world(str(y), cell_size=0.5, cable_length=2.0, base=(-0.75, 2.25))
    assert w.cable_length == 2.0
    (tmp_path / "m.tcrobot.toml").write_text("cell_size = 0.5\ncable_length = 2.5\nbase = [-0.75, 2.25]\n")
    assert load_world(str(y)).cable_length == 2.5
    # the loader's arguments win over the sidecar
    assert load_world(str(y), cable_length=1.5).cable_length == 1.5


def test_bundled_map_example():
    w = load_world("lab-map")
    assert (w.cols, w.rows) == (15, 12)
    f = w.free_cells()
    # the 0.1 m border walls block the outer ring of cells; S sits just inside
    assert not f[0, :].any() and not f[:, 0].any() and f[w.base_cell]
    # the unknown corner (top right) is blocked
    assert not f[13, 10]


@pytest.mark.parametrize(
    ("extra", "field", "reason"),
    [
        ("colour: red\n", "colour", "unknown key"),
        ("  nested: 1\n", "line 12", "nested"),
        ("cell_size: 1\n", "cell_size", "given twice"),
        ("name [x]\n", "line 12", "expected 'key: value'"),
    ],
)
def test_bad_yaml(tmp_path, extra, field, reason):
    y = write_map(tmp_path, extra=TC + extra)
    with pytest.raises(ConfigError) as e:
        load_world(str(y))
    assert (e.value.source, e.value.field) == (str(y), field)
    assert reason in e.value.reason


def test_bad_map_values(tmp_path):
    y = write_map(tmp_path)
    y.write_text(y.read_text().replace("[-1.0, 2.0, 0.0]", "[0, 0, 0.5]"))
    with pytest.raises(ConfigError, match=r"origin\[2\]: rotated maps"):
        load_world(str(y))
    y = write_map(tmp_path, image="missing.pgm")
    (tmp_path / "missing.pgm").unlink()
    with pytest.raises(ConfigError, match="image: file not found"):
        load_world(str(y))
    y = write_map(tmp_path)
    (tmp_path / "m.pgm").write_bytes(b"P5\n6 4\n255\n" + b"\x00" * 5)
    with pytest.raises(ConfigError, match="raster too short"):
        load_world(str(y))


def test_flat_yaml_values():
    d = parse_flat_yaml("a: 1\nb: -2.5e-1\nc: 'x # y'\nd: [1, 2.0, z]\ne: true\nf: plain words # c\n", "t")
    assert d == {"a": 1, "b": -0.25, "c": "x # y", "d": [1, 2.0, "z"], "e": True, "f": "plain words"}


def test_read_pgm_16bit(tmp_path):
    p = tmp_path / "x.pgm"
    p.write_bytes(b"P5\n2 1\n65535\n" + np.array([0, 65535], ">u2").tobytes())
    assert read_pgm(p).tolist() == [[0.0, 255.0]]
