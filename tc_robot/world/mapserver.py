"""ROS map_server maps (YAML + PGM/PNG occupancy image) as Worlds.

The boundary is the image extent; occupied and unknown pixels become obstacles (merged rectangles),
so the robot never plans into space the map does not vouch for. tc-robot's own keys (cell_size,
cable_length, base, name, description) come from the YAML, a sidecar `<stem>.tcrobot.toml`, or
the loader's arguments (arguments win, then the YAML, then the sidecar).
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from tc_robot.core.geometry import cells_to_squares
from tc_robot.errors import ConfigError
from tc_robot.world.load import build_world, number, point, positive
from tc_robot.world.model import Point, World

MAP_KEYS = {"image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh", "mode"}
TC_KEYS = {"cell_size", "cable_length", "base", "name", "description"}
MODES = ("trinary", "scale", "raw")


def load_map_server(
    path: str | Path,
    *,
    cell_size: float | None = None,
    cable_length: float | None = None,
    base: Point | None = None,
) -> World:
    path = Path(path)
    src = str(path)
    try:
        meta = parse_flat_yaml(path.read_text(encoding="utf-8"), src)
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(src, "file", f"cannot read: {e}") from None
    unknown = sorted(set(meta) - MAP_KEYS - TC_KEYS)
    if unknown:
        raise ConfigError(
            src,
            unknown[0],
            f"unknown key (map_server: {', '.join(sorted(MAP_KEYS))}; "
            f"tc-robot: {', '.join(sorted(TC_KEYS))})",
        )
    for key in ("image", "resolution", "origin"):
        if key not in meta:
            raise ConfigError(src, key, "missing (required by map_server)")
    if not isinstance(meta["image"], str):
        raise ConfigError(src, "image", "must be a file name")
    res = positive(src, "resolution", meta["resolution"])
    origin = meta["origin"]
    if not isinstance(origin, list) or len(origin) != 3:
        raise ConfigError(src, "origin", "must be [x, y, yaw]")
    ox, oy, yaw = (number(src, f"origin[{i}]", v) for i, v in enumerate(origin))
    if abs(yaw) > 1e-9:
        raise ConfigError(src, "origin[2]", "rotated maps (yaw != 0) are not supported; rotate the image")
    negate = meta.get("negate", 0)
    if negate not in (0, 1) or isinstance(negate, float):
        raise ConfigError(src, "negate", f"must be 0 or 1, not {negate!r}")
    occ_t = _fraction(src, "occupied_thresh", meta.get("occupied_thresh", 0.65))
    free_t = _fraction(src, "free_thresh", meta.get("free_thresh", 0.196))
    if free_t > occ_t:
        raise ConfigError(src, "free_thresh", f"{free_t:g} is above occupied_thresh {occ_t:g}")
    mode = meta.get("mode", "trinary")
    if mode not in MODES:
        raise ConfigError(src, "mode", f"must be one of {', '.join(MODES)}, not {mode!r}")

    tc = _sidecar(path)
    tc.update({k: meta[k] for k in TC_KEYS if k in meta})
    for key, arg in (("cell_size", cell_size), ("cable_length", cable_length), ("base", base)):
        if arg is not None:
            tc[key] = list(arg) if key == "base" else arg
        if key not in tc:
            where = "add it to the YAML, a .tcrobot.toml sidecar, or pass it to the loader"
            raise ConfigError(src, key, f"missing: {where}")
    d = positive(src, "cell_size", tc["cell_size"])
    length = positive(src, "cable_length", tc["cable_length"])
    s = point(src, "base", tc["base"])

    image_path = (path.parent / meta["image"]).resolve()
    pixels = read_image(image_path)  # [height, width], row 0 is the top
    blocked = occupancy_blocked(pixels, negate=bool(negate), occ_t=occ_t, free_t=free_t, mode=mode)
    h, w = blocked.shape
    mask = blocked[::-1, :].T  # -> [cols, rows] counted from the bottom, like the world grid
    boundary = ((ox, oy), (ox + w * res, oy), (ox + w * res, oy + h * res), (ox, oy + h * res))
    obstacles = cells_to_squares(mask, (ox, oy), res)
    name = tc.get("name", path.stem)
    description = tc.get("description", f"ROS map_server map {path.name}")
    return build_world(src, str(name), str(description), d, length, s, boundary, obstacles, [], None)


def occupancy_blocked(
    pixels: np.ndarray, *, negate: bool, occ_t: float, free_t: float, mode: str
) -> np.ndarray:
    """True where a pixel is occupied or unknown (map_server's thresholds)."""
    x = pixels.astype(float)
    if mode == "raw":
        # raw: the value is the occupancy in percent; anything else (e.g. 255) is unknown.
        free = x < free_t * 100.0
        return ~free
    p = x / 255.0 if negate else (255.0 - x) / 255.0
    free = p < free_t
    # scale mode's in-between values are partial occupancy; we cannot drive through them either.
    return ~free


def read_image(path: Path) -> np.ndarray:
    """8-bit grey [height, width]; PGM P5/P2 read here (strictly), other formats via Pillow."""
    src = str(path)
    if not path.is_file():
        raise ConfigError(src, "image", "file not found")
    if path.suffix.lower() == ".pgm":
        return read_pgm(path)
    try:
        from PIL import Image

        with Image.open(path) as im:
            if im.mode not in ("L", "LA", "RGB", "RGBA", "I;16", "I;16B"):
                im = im.convert("RGB")  # palette/bilevel: use the colours, not the indices
            arr = np.asarray(im)
    except Exception as e:  # Pillow raises many types for bad images
        raise ConfigError(src, "image", f"cannot read image: {e}") from None
    arr = arr.astype(float)
    if arr.ndim == 3:
        # map_server averages the colour channels and ignores alpha.
        arr = arr[..., :3].mean(axis=2) if arr.shape[2] >= 3 else arr[..., 0]
    if arr.max(initial=0) > 255:
        arr = arr * (255.0 / 65535.0)  # 16-bit grey
    return np.asarray(arr, dtype=float)


def read_pgm(path: Path) -> np.ndarray:
    src = str(path)
    data = path.read_bytes()
    tokens: list[bytes] = []
    pos = 0
    # Header: magic, width, height, maxval, separated by whitespace, '#' comments allowed.
    while len(tokens) < 4:
        m = re.compile(rb"\s*(?:#[^\n]*\n\s*)*").match(data, pos)
        pos = m.end() if m else pos
        m = re.compile(rb"[^\s#]+").match(data, pos)
        if not m:
            raise ConfigError(src, "image", "truncated PGM header")
        tokens.append(m.group())
        pos = m.end()
    magic = tokens[0]
    if magic not in (b"P5", b"P2"):
        raise ConfigError(src, "image", f"not a PGM (magic {magic!r}, expected P5 or P2)")
    try:
        w, h, maxval = (int(t) for t in tokens[1:])
    except ValueError:
        raise ConfigError(src, "image", "bad PGM header numbers") from None
    if w <= 0 or h <= 0 or not 0 < maxval < 65536:
        raise ConfigError(src, "image", f"bad PGM size {w}x{h} or maxval {maxval}")
    if magic == b"P5":
        pos += 1  # exactly one whitespace byte before the raster
        dtype = np.dtype(">u2") if maxval > 255 else np.dtype("u1")
        raster = data[pos : pos + w * h * dtype.itemsize]
        if len(raster) < w * h * dtype.itemsize:
            raise ConfigError(src, "image", f"PGM raster too short ({len(raster)} bytes for {w}x{h})")
        arr = np.frombuffer(raster, dtype=dtype).reshape(h, w).astype(float)
    else:
        body = re.sub(rb"#[^\n]*", b"", data[pos:]).split()
        if len(body) < w * h:
            raise ConfigError(src, "image", f"PGM has {len(body)} values for {w}x{h}")
        arr = np.array([int(v) for v in body[: w * h]], dtype=float).reshape(h, w)
    return arr * (255.0 / maxval)


def _fraction(src: str, field: str, v: Any) -> float:
    x = number(src, field, v)
    if not 0.0 <= x <= 1.0:
        raise ConfigError(src, field, f"must be in [0, 1], not {x:g}")
    return x


def _sidecar(path: Path) -> dict[str, Any]:
    side = path.with_name(path.stem + ".tcrobot.toml")
    if not side.is_file():
        return {}
    try:
        data = tomllib.loads(side.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(str(side), "toml", f"syntax error: {e}") from None
    unknown = sorted(set(data) - TC_KEYS)
    if unknown:
        raise ConfigError(str(side), unknown[0], f"unknown key (allowed: {', '.join(sorted(TC_KEYS))})")
    return data


# ---------------------------------------------------------------- flat YAML

_KEY = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)\s*:\s*(.*)$")


def parse_flat_yaml(text: str, src: str) -> dict[str, Any]:
    """The flat `key: value` subset map_server files use: scalars and [a, b, c] lists.

    Anything else (nesting, multi-line values, anchors) is rejected with its line number rather
    than guessed at; PyYAML is not a dependency.
    """
    out: dict[str, Any] = {}
    for i, raw in enumerate(text.splitlines(), start=1):
        line = _strip_comment(raw).rstrip()
        if not line.strip() or line.strip() in ("---", "..."):
            continue
        if line[0].isspace():
            raise ConfigError(src, f"line {i}", "nested or indented values are not supported")
        m = _KEY.match(line)
        if not m:
            raise ConfigError(src, f"line {i}", f"expected 'key: value', got {raw.strip()!r}")
        key, value = m.group(1), m.group(2).strip()
        if key in out:
            raise ConfigError(src, key, f"given twice (line {i})")
        if not value:
            raise ConfigError(src, key, f"has no value (line {i})")
        out[key] = _yaml_value(value, src, key, i)
    return out


def _strip_comment(line: str) -> str:
    quote = None
    for j, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (j == 0 or line[j - 1].isspace()):
            return line[:j]
    return line


def _yaml_value(v: str, src: str, key: str, line: int) -> Any:
    if v.startswith("["):
        if not v.endswith("]"):
            raise ConfigError(src, key, f"unterminated list (line {line})")
        inner = v[1:-1].strip()
        return [_yaml_value(p.strip(), src, key, line) for p in inner.split(",")] if inner else []
    if v[0] in "'\"":
        if len(v) < 2 or v[-1] != v[0]:
            raise ConfigError(src, key, f"unterminated string (line {line})")
        return v[1:-1]
    if v in ("true", "True", "false", "False"):
        return v.lower() == "true"
    if re.fullmatch(r"[-+]?\d+", v):
        return int(v)
    try:
        x = float(v)
    except ValueError:
        if re.search(r"[{}&*!|>]", v[0]):
            raise ConfigError(src, key, f"unsupported YAML syntax {v!r} (line {line})") from None
        return v
    if not math.isfinite(x):
        raise ConfigError(src, key, f"must be finite (line {line})")
    return x
