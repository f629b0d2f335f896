"""Load worlds: bundled names, TOML files (polygons or grid text) and ROS map_server YAML.

Every problem is a ConfigError naming the file, the field (e.g. "obstacles[2][1]") and the reason.
The format is documented for users in docs/worlds.md.
"""

from __future__ import annotations

import math
import textwrap
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from tc_robot.core.geometry import (
    cells_to_squares,
    cross,
    ensure_ccw,
    point_in_polygon,
    polygon_area,
    segments_cross_properly,
    segments_intersect,
)
from tc_robot.errors import ConfigError
from tc_robot.world.model import Point, Polygon, World, grid_for

DATA_DIR = Path(__file__).resolve().parent / "data"
DEFAULT_WORLD = "small-room"
MAP_SUFFIXES = (".yaml", ".yml")

TOML_KEYS = {
    *("name", "description", "cell_size", "cable_length", "base"),
    *("boundary", "obstacles", "drops", "grid"),
}
GRID_CHARS = {"#": "obstacle", ".": "free", "S": "base", "v": "drop"}


def bundled_world_names() -> list[str]:
    # Stems with a dot are sidecars (e.g. lab-map.tcrobot.toml), not worlds of their own.
    names = {p.stem for p in DATA_DIR.iterdir() if p.suffix in (".toml", *MAP_SUFFIXES)}
    return sorted(n for n in names if "." not in n)


def default_world_name() -> str:
    return DEFAULT_WORLD


def bundled_path(name: str) -> Path | None:
    for suffix in (".toml", *MAP_SUFFIXES):
        p = DATA_DIR / f"{name}{suffix}"
        if p.is_file():
            return p
    return None


def load_world(
    name_or_path: str | Path,
    *,
    cell_size: float | None = None,
    cable_length: float | None = None,
    base: Point | None = None,
) -> World:
    """A bundled world name, a .toml world file, or a map_server .yaml (whose tc-robot keys
    cell_size/cable_length/base may instead come from a sidecar or these arguments)."""
    text = str(name_or_path)
    path = bundled_path(text) if "/" not in text and not text.endswith((".toml", *MAP_SUFFIXES)) else None
    if path is None:
        path = Path(text)
        if not path.is_file():
            known = ", ".join(bundled_world_names())
            raise ConfigError(text, "world", f"no bundled world or file of that name (bundled: {known})")
    if path.suffix in MAP_SUFFIXES:
        from tc_robot.world.mapserver import load_map_server

        return load_map_server(path, cell_size=cell_size, cable_length=cable_length, base=base)
    if path.suffix != ".toml":
        raise ConfigError(str(path), "world", "expected a .toml world file or a map_server .yaml")
    return load_toml_world(path)


def load_toml_world(path: str | Path) -> World:
    path = Path(path)
    src = str(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(src, "toml", f"syntax error: {e}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(src, "file", f"cannot read: {e}") from None
    return world_from_dict(data, src, default_name=path.stem)


def world_from_dict(data: dict[str, Any], src: str, default_name: str = "world") -> World:
    unknown = sorted(set(data) - TOML_KEYS)
    if unknown:
        raise ConfigError(src, unknown[0], f"unknown key (allowed: {', '.join(sorted(TOML_KEYS))})")
    name = _string(src, data, "name", default_name)
    description = _string(src, data, "description", "")
    for key in ("cell_size", "cable_length"):
        if key not in data:
            raise ConfigError(src, key, "missing (a positive number of metres)")
    d = positive(src, "cell_size", data["cell_size"])
    length = positive(src, "cable_length", data["cable_length"])
    base = point(src, "base", data["base"]) if "base" in data else None

    if "grid" in data:
        for key in ("boundary", "obstacles", "drops"):
            if key in data:
                raise ConfigError(src, key, "give either grid or boundary/obstacles/drops, not both")
        if not isinstance(data["grid"], str):
            raise ConfigError(src, "grid", "must be a string of '#', '.', 'S', 'v' rows")
        boundary, obstacles, drops, grid_base = parse_grid(src, data["grid"], d)
        if grid_base is not None and base is not None:
            raise ConfigError(src, "base", "the grid already has an 'S'; omit base")
        if grid_base is None:
            if base is None:
                raise ConfigError(src, "base", "missing: put an 'S' in the grid or give base = [x, y]")
            _check_on_centre(src, base, d)
        base = base or grid_base
        # Grid worlds keep their text frame: cell (c, r) spans [c*D, (c+1)*D) from the bottom row.
        return build_world(src, name, description, d, length, base, boundary, obstacles, drops, (0.0, 0.0))

    if "boundary" not in data:
        raise ConfigError(src, "boundary", "missing: give boundary = [[x, y], ...] or grid = '''...'''")
    if base is None:
        raise ConfigError(src, "base", "missing: base = [x, y] in metres")
    boundary = polygon(src, "boundary", data["boundary"])
    obstacles = polygon_list(src, "obstacles", data.get("obstacles", []))
    drops = polygon_list(src, "drops", data.get("drops", []))
    for key, polys in (("obstacles", obstacles), ("drops", drops)):
        for i, poly in enumerate(polys):
            check_inside(src, f"{key}[{i}]", poly, boundary)
    return build_world(src, name, description, d, length, base, boundary, obstacles, drops, None)


def build_world(
    src: str,
    name: str,
    description: str,
    d: float,
    length: float,
    base: Point,
    boundary: Polygon,
    obstacles: list[Polygon],
    drops: list[Polygon],
    origin: Point | None,
) -> World:
    """Fix the grid (aligned on S unless `origin` is given) and check S sits in a free cell."""
    if origin is None:
        origin, cols, rows = grid_for(base, d, boundary)
    else:
        xs = [p[0] for p in boundary]
        ys = [p[1] for p in boundary]
        cols = max(1, math.ceil((max(xs) - origin[0]) / d - 1e-9))
        rows = max(1, math.ceil((max(ys) - origin[1]) / d - 1e-9))
    world = World(
        name=name,
        cell_size=d,
        cable_length=length,
        base=(float(base[0]), float(base[1])),
        boundary=ensure_ccw(boundary),
        obstacles=tuple(ensure_ccw(p) for p in obstacles),
        drops=tuple(ensure_ccw(p) for p in drops),
        origin=(float(origin[0]), float(origin[1])),
        cols=cols,
        rows=rows,
        source=src,
        description=description,
    )
    cell = world.base_cell
    if not world.in_grid(cell) or not world.free_cells()[cell]:
        c = world.cell_center(cell)
        raise ConfigError(
            src,
            "base",
            f"S = ({base[0]:g}, {base[1]:g}) is not in a free cell: the D-square centred there "
            f"(cell {cell}, centre ({c[0]:g}, {c[1]:g})) leaves the boundary or overlaps an obstacle or drop",
        )
    return world


# ---------------------------------------------------------------- grid text


def parse_grid(src: str, text: str, d: float) -> tuple[Polygon, list[Polygon], list[Polygon], Point | None]:
    """Grid text -> (boundary rectangle, obstacle rectangles, drop rectangles, S or None).

    The first text row is the top of the world; row index counts from the bottom text row.
    """
    lines = [ln.rstrip() for ln in textwrap.dedent(text).splitlines()]
    while lines and not lines[0]:
        lines.pop(0)
    while lines and not lines[-1]:
        lines.pop()
    if not lines:
        raise ConfigError(src, "grid", "is empty")
    width = len(lines[0])
    rows = len(lines)
    kinds = np.full((width, rows), ".", dtype="<U1")
    base: Point | None = None
    for i, line in enumerate(lines):
        field_name = f"grid line {i + 1}"
        if len(line) != width:
            raise ConfigError(src, field_name, f"has {len(line)} cells, the first line has {width}")
        r = rows - 1 - i
        for c, ch in enumerate(line):
            if ch not in GRID_CHARS:
                raise ConfigError(src, f"{field_name} column {c + 1}", f"unknown cell {ch!r} (use # . S v)")
            if ch == "S":
                if base is not None:
                    raise ConfigError(src, f"{field_name} column {c + 1}", "a second 'S' (only one base)")
                base = ((c + 0.5) * d, (r + 0.5) * d)
            kinds[c, r] = ch
    boundary = ((0.0, 0.0), (width * d, 0.0), (width * d, rows * d), (0.0, rows * d))
    obstacles = cells_to_squares(kinds == "#", (0.0, 0.0), d)
    drops = cells_to_squares(kinds == "v", (0.0, 0.0), d)
    return boundary, obstacles, drops, base


def _check_on_centre(src: str, base: Point, d: float) -> None:
    for v in base:
        k = v / d - 0.5
        if abs(k - round(k)) > 1e-6:
            raise ConfigError(
                src,
                "base",
                f"({base[0]:g}, {base[1]:g}) is not a cell centre; the grid is fixed by the text "
                f"(cell (c, r) spans [c*D, (c+1)*D)), so S must be at ((c + 0.5) D, (r + 0.5) D)",
            )


# ---------------------------------------------------------------- value checks


def _string(src: str, data: dict, key: str, default: str) -> str:
    v = data.get(key, default)
    if not isinstance(v, str):
        raise ConfigError(src, key, f"must be a string, not {type(v).__name__}")
    return v


def number(src: str, field: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ConfigError(src, field, f"must be a number, not {type(v).__name__} {v!r}")
    if not math.isfinite(v):
        raise ConfigError(src, field, f"must be finite, not {v!r}")
    return float(v)


def positive(src: str, field: str, v: Any) -> float:
    x = number(src, field, v)
    if x <= 0:
        raise ConfigError(src, field, f"must be positive, not {x:g}")
    return x


def point(src: str, field: str, v: Any) -> Point:
    if not isinstance(v, list | tuple) or len(v) != 2:
        raise ConfigError(src, field, f"must be a point [x, y], not {v!r}")
    return (number(src, f"{field}[0]", v[0]), number(src, f"{field}[1]", v[1]))


def polygon_list(src: str, field: str, v: Any) -> list[Polygon]:
    if not isinstance(v, list):
        raise ConfigError(src, field, f"must be a list of polygons, not {type(v).__name__}")
    return [polygon(src, f"{field}[{i}]", p) for i, p in enumerate(v)]


def polygon(src: str, field: str, v: Any) -> Polygon:
    """A simple polygon: >= 3 distinct vertices, non-zero area, no self-intersection."""
    if not isinstance(v, list) or len(v) < 3:
        raise ConfigError(src, field, "must be a list of at least 3 points [[x, y], ...]")
    pts = [point(src, f"{field}[{i}]", p) for i, p in enumerate(v)]
    if len(pts) > 3 and pts[0] == pts[-1]:
        pts.pop()  # tolerate an explicitly closed ring
    n = len(pts)
    for i in range(n):
        if pts[i] == pts[i - 1]:
            raise ConfigError(src, f"{field}[{i}]", "repeats the previous vertex")
    scale = max(max(abs(x), abs(y)) for x, y in pts) or 1.0
    flat = 1e-12 * scale * scale
    for i in range(n):
        a, b = pts[i], pts[(i + 1) % n]
        for j in range(i + 2, n if i > 0 else n - 1):  # non-adjacent edges only
            c, e = pts[j], pts[(j + 1) % n]
            if segments_intersect(a, b, c, e):
                raise ConfigError(
                    src, field, f"is self-intersecting: edge {i} ({a} - {b}) meets edge {j} ({c} - {e})"
                )
    if abs(polygon_area(pts)) <= flat:
        raise ConfigError(src, field, "is degenerate (zero area)")
    for i in range(n):
        # Neighbouring edges share a vertex; they are bad only if they fold back over each other.
        prev, here, nxt = pts[i - 1], pts[i], pts[(i + 1) % n]
        if abs(cross(here, prev, nxt)) <= flat and _dot(here, prev, nxt) > 0:
            raise ConfigError(src, f"{field}[{i}]", "the edges at this vertex fold back over each other")
    return tuple(pts)


def check_inside(src: str, field: str, poly: Polygon, boundary: Polygon) -> None:
    """The polygon lies within the closed boundary (it may touch the wall, not stick out)."""
    for i, p in enumerate(poly):
        if not point_in_polygon(p, boundary):
            raise ConfigError(src, f"{field}[{i}]", f"vertex {p} lies outside the boundary")
    n, m = len(poly), len(boundary)
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        mid = ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2)
        if not point_in_polygon(mid, boundary):
            raise ConfigError(src, field, f"edge {i} ({a} - {b}) leaves the boundary")
        for j in range(m):
            if segments_cross_properly(a, b, boundary[j], boundary[(j + 1) % m]):
                raise ConfigError(src, field, f"edge {i} ({a} - {b}) crosses the boundary")


def _dot(o: Point, a: Point, b: Point) -> float:
    return (a[0] - o[0]) * (b[0] - o[0]) + (a[1] - o[1]) * (b[1] - o[1])
