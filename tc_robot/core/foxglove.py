"""Pure builders of Foxglove well-known messages (JSON encoding) and their JSON schemas.

Foxglove recognises a message by its schema *name* (``foxglove.PoseInFrame`` ...); the JSON schemas
below are written from the field lists of the foxglove-sdk schemas. Every builder emits the full
object with every field the schema lists as required, because it is not verified that the app
accepts partial objects. Times are the daemon's float seconds; ``t`` (float s) is added to each
message as the flight recorder's convention.
"""

from __future__ import annotations

import base64
import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

Point = Sequence[float]
Color = tuple[float, float, float, float]

# Enumerations (values from the Foxglove schemas).
LINE_STRIP, LINE_LOOP, LINE_LIST = 0, 1, 2
NUMERIC_UINT8 = 1
DELETE_MATCHING_ID, DELETE_ALL = 0, 1
LOG_LEVELS = {"unknown": 0, "debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}

WHITE: Color = (1.0, 1.0, 1.0, 1.0)


# ---------------------------------------------------------------------------------------------
# value builders


def timestamp(t: float) -> dict[str, int]:
    """Foxglove time {sec, nsec}; clamped at 0 because the schema forbids negative seconds."""
    ns = max(0, int(round(t * 1e9)))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def duration(seconds: float) -> dict[str, int]:
    ns = int(round(seconds * 1e9))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def vec3(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> dict[str, float]:
    return {"x": float(x), "y": float(y), "z": float(z)}


def quat_yaw(theta: float) -> dict[str, float]:
    """Rotation about +z by theta (CCW from +x, the project's heading convention)."""
    return {"x": 0.0, "y": 0.0, "z": math.sin(theta / 2.0), "w": math.cos(theta / 2.0)}


def pose(x: float = 0.0, y: float = 0.0, theta: float = 0.0, z: float = 0.0) -> dict[str, Any]:
    return {"position": vec3(x, y, z), "orientation": quat_yaw(theta)}


def color(c: Color) -> dict[str, float]:
    r, g, b, a = c
    return {"r": float(r), "g": float(g), "b": float(b), "a": float(a)}


# ---------------------------------------------------------------------------------------------
# message builders


def pose_in_frame(t: float, x: float, y: float, theta: float, frame_id: str = "world") -> dict[str, Any]:
    return {"t": t, "timestamp": timestamp(t), "frame_id": frame_id, "pose": pose(x, y, theta)}


def frame_transform(
    t: float,
    parent_frame_id: str,
    child_frame_id: str,
    x: float = 0.0,
    y: float = 0.0,
    theta: float = 0.0,
) -> dict[str, Any]:
    return {
        "t": t,
        "timestamp": timestamp(t),
        "parent_frame_id": parent_frame_id,
        "child_frame_id": child_frame_id,
        "translation": vec3(x, y),
        "rotation": quat_yaw(theta),
    }


def grid(
    t: float,
    states: np.ndarray,
    origin: Point,
    cell_size: float,
    frame_id: str = "world",
) -> dict[str, Any]:
    """A foxglove.Grid of one UINT8 field ``state``.

    ``states`` is indexed [col, row] (the project's convention). Foxglove wants row-major data with
    x (columns) varying fastest from the bottom-left corner, i.e. the transpose in C order.
    """
    a = np.asarray(states)
    if a.ndim != 2:
        raise ValueError(f"grid states must be 2-D (cols, rows), got shape {a.shape}")
    cols, _rows = a.shape
    data = np.ascontiguousarray(a.T, dtype=np.uint8).tobytes()
    return {
        "t": t,
        "timestamp": timestamp(t),
        "frame_id": frame_id,
        "pose": pose(float(origin[0]), float(origin[1])),
        "column_count": int(cols),
        "cell_size": {"x": float(cell_size), "y": float(cell_size)},
        "row_stride": int(cols),
        "cell_stride": 1,
        "fields": [{"name": "state", "offset": 0, "type": NUMERIC_UINT8}],
        "data": base64.b64encode(data).decode("ascii"),
    }


def grid_states(msg: dict[str, Any]) -> np.ndarray:
    """Inverse of :func:`grid`: the uint8 [col, row] array back from a foxglove.Grid dict."""
    cols = int(msg["column_count"])
    raw = np.frombuffer(base64.b64decode(msg["data"]), dtype=np.uint8)
    stride, cell = int(msg["row_stride"]), int(msg["cell_stride"])
    rows = len(raw) // stride if stride else 0
    out = raw[: rows * stride].reshape(rows, stride)[:, : cols * cell : cell]
    return np.ascontiguousarray(out.T)


def line_primitive(
    points: Iterable[Point],
    rgba: Color = WHITE,
    thickness: float = 0.02,
    kind: int = LINE_STRIP,
    z: float = 0.0,
) -> dict[str, Any]:
    """A LinePrimitive in metres (not scale-invariant): LINE_STRIP for the cable polyline,
    LINE_LIST for independent segments such as saddle lines."""
    return {
        "type": kind,
        "pose": pose(),
        "thickness": float(thickness),
        "scale_invariant": False,
        "points": [vec3(p[0], p[1], z) for p in points],
        "color": color(rgba),
        "colors": [],
        "indices": [],
    }


def cube_primitive(center: Point, size: float, rgba: Color = WHITE, height: float = 0.01) -> dict[str, Any]:
    return {
        "pose": pose(center[0], center[1], 0.0, z=height / 2.0),
        "size": vec3(size, size, height),
        "color": color(rgba),
    }


def sphere_primitive(center: Point, diameter: float, rgba: Color = WHITE) -> dict[str, Any]:
    return {
        "pose": pose(center[0], center[1]),
        "size": vec3(diameter, diameter, diameter),
        "color": color(rgba),
    }


def text_primitive(at: Point, text: str, rgba: Color = WHITE, font_size: float = 14.0) -> dict[str, Any]:
    # Billboard + scale-invariant: readable at any zoom, font_size is then in pixels.
    return {
        "pose": pose(at[0], at[1], z=0.05),
        "billboard": True,
        "font_size": float(font_size),
        "scale_invariant": True,
        "color": color(rgba),
        "text": str(text),
    }


def scene_entity(
    t: float,
    entity_id: str,
    *,
    frame_id: str = "world",
    lines: Sequence[dict] = (),
    cubes: Sequence[dict] = (),
    spheres: Sequence[dict] = (),
    texts: Sequence[dict] = (),
    metadata: dict[str, str] | None = None,
) -> dict[str, Any]:
    """A SceneEntity; an entity replaces any earlier one with the same id on the topic, so each
    kind of drawing (cable, saddle lines, split cells, base) keeps a fixed id."""
    return {
        "timestamp": timestamp(t),
        "frame_id": frame_id,
        "id": entity_id,
        "lifetime": duration(0.0),  # 0 = until replaced
        "frame_locked": False,
        "metadata": [{"key": str(k), "value": str(v)} for k, v in (metadata or {}).items()],
        "arrows": [],
        "cubes": list(cubes),
        "spheres": list(spheres),
        "cylinders": [],
        "lines": list(lines),
        "triangles": [],
        "texts": list(texts),
        "models": [],
    }


def scene_update(t: float, entities: Sequence[dict], deletions: Sequence[dict] = ()) -> dict[str, Any]:
    return {"t": t, "deletions": list(deletions), "entities": list(entities)}


def scene_deletion(t: float, entity_id: str = "", delete_all: bool = False) -> dict[str, Any]:
    return {
        "timestamp": timestamp(t),
        "type": DELETE_ALL if delete_all else DELETE_MATCHING_ID,
        "id": entity_id,
    }


def log(
    t: float, level: int | str, message: str, name: str = "tc_robot", file: str = "", line: int = 0
) -> dict:
    lv = LOG_LEVELS.get(level.lower(), 0) if isinstance(level, str) else int(level)
    return {
        "t": t,
        "timestamp": timestamp(t),
        "level": lv,
        "message": str(message),
        "name": str(name),
        "file": str(file),
        "line": max(0, int(line)),
    }


def python_log_level(levelno: int) -> int:
    """Map a `logging` level number to foxglove.Log's level."""
    if levelno >= 50:
        return 5
    if levelno >= 40:
        return 4
    if levelno >= 30:
        return 3
    if levelno >= 20:
        return 2
    if levelno >= 10:
        return 1
    return 0


# ---------------------------------------------------------------------------------------------
# JSON schemas (written for these builders; names are what Foxglove keys on)


def _obj(title: str | None, props: dict[str, Any], required: bool = True) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "object", "properties": props}
    if title:
        out["title"] = title
    if required:
        out["required"] = list(props)
    return out


_NUM = {"type": "number"}
_INT = {"type": "integer"}
_UINT = {"type": "integer", "minimum": 0}
_STR = {"type": "string"}
_BOOL = {"type": "boolean"}
_T = {"type": "number", "description": "daemon clock, s (tc-robot convention)"}


def _enum(title: str, names: Sequence[str]) -> dict[str, Any]:
    return {"title": title, "oneOf": [{"title": n, "const": i} for i, n in enumerate(names)]}


def _array(items: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": items}


TIME = _obj("time", {"sec": _UINT, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}})
DURATION = _obj("duration", {"sec": _INT, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}})
VECTOR3 = _obj("foxglove.Vector3", {"x": _NUM, "y": _NUM, "z": _NUM})
VECTOR2 = _obj("foxglove.Vector2", {"x": _NUM, "y": _NUM})
QUATERNION = _obj("foxglove.Quaternion", {"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM})
POSE = _obj("foxglove.Pose", {"position": VECTOR3, "orientation": QUATERNION})
COLOR = _obj("foxglove.Color", {"r": _NUM, "g": _NUM, "b": _NUM, "a": _NUM})
KEY_VALUE = _obj("foxglove.KeyValuePair", {"key": _STR, "value": _STR})
PACKED_FIELD = _obj(
    "foxglove.PackedElementField",
    {
        "name": _STR,
        "offset": _UINT,
        "type": _enum(
            "foxglove.NumericType",
            ["UNKNOWN", "UINT8", "INT8", "UINT16", "INT16", "UINT32", "INT32", "FLOAT32", "FLOAT64"],
        ),
    },
)
LINE_PRIMITIVE = _obj(
    "foxglove.LinePrimitive",
    {
        "type": _enum("foxglove.LineType", ["LINE_STRIP", "LINE_LOOP", "LINE_LIST"]),
        "pose": POSE,
        "thickness": {"type": "number", "minimum": 0},
        "scale_invariant": _BOOL,
        "points": _array(VECTOR3),
        "color": COLOR,
        "colors": _array(COLOR),
        "indices": _array(_UINT),
    },
)
CUBE_PRIMITIVE = _obj("foxglove.CubePrimitive", {"pose": POSE, "size": VECTOR3, "color": COLOR})
SPHERE_PRIMITIVE = _obj("foxglove.SpherePrimitive", {"pose": POSE, "size": VECTOR3, "color": COLOR})
TEXT_PRIMITIVE = _obj(
    "foxglove.TextPrimitive",
    {
        "pose": POSE,
        "billboard": _BOOL,
        "font_size": _NUM,
        "scale_invariant": _BOOL,
        "color": COLOR,
        "text": _STR,
    },
)
# Primitive kinds we never emit: accept any object so the schema stays honest yet small.
_ANY_OBJECT = {"type": "object"}
SCENE_ENTITY = _obj(
    "foxglove.SceneEntity",
    {
        "timestamp": TIME,
        "frame_id": _STR,
        "id": _STR,
        "lifetime": DURATION,
        "frame_locked": _BOOL,
        "metadata": _array(KEY_VALUE),
        "arrows": _array(_ANY_OBJECT),
        "cubes": _array(CUBE_PRIMITIVE),
        "spheres": _array(SPHERE_PRIMITIVE),
        "cylinders": _array(_ANY_OBJECT),
        "lines": _array(LINE_PRIMITIVE),
        "triangles": _array(_ANY_OBJECT),
        "texts": _array(TEXT_PRIMITIVE),
        "models": _array(_ANY_OBJECT),
    },
)
SCENE_DELETION = _obj(
    "foxglove.SceneEntityDeletion",
    {
        "timestamp": TIME,
        "type": _enum("foxglove.SceneEntityDeletionType", ["MATCHING_ID", "ALL"]),
        "id": _STR,
    },
)


def _message(title: str, props: dict[str, Any]) -> dict[str, Any]:
    schema = _obj(title, props)
    schema["properties"] = {"t": _T, **props}  # "t" optional: not in "required"
    return schema


SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.PoseInFrame": _message(
        "foxglove.PoseInFrame", {"timestamp": TIME, "frame_id": _STR, "pose": POSE}
    ),
    "foxglove.FrameTransform": _message(
        "foxglove.FrameTransform",
        {
            "timestamp": TIME,
            "parent_frame_id": _STR,
            "child_frame_id": _STR,
            "translation": VECTOR3,
            "rotation": QUATERNION,
        },
    ),
    "foxglove.Grid": _message(
        "foxglove.Grid",
        {
            "timestamp": TIME,
            "frame_id": _STR,
            "pose": POSE,
            "column_count": _UINT,
            "cell_size": VECTOR2,
            "row_stride": _UINT,
            "cell_stride": _UINT,
            "fields": _array(PACKED_FIELD),
            "data": {"type": "string", "contentEncoding": "base64"},
        },
    ),
    "foxglove.SceneUpdate": _message(
        "foxglove.SceneUpdate", {"deletions": _array(SCENE_DELETION), "entities": _array(SCENE_ENTITY)}
    ),
    "foxglove.Log": _message(
        "foxglove.Log",
        {
            "timestamp": TIME,
            "level": _enum("foxglove.LogLevel", ["UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"]),
            "message": _STR,
            "name": _STR,
            "file": _STR,
            "line": _UINT,
        },
    ),
}


# ---------------------------------------------------------------------------------------------
# a small validator for the subset of JSON Schema used here (tests and a debug aid)


def validate(value: Any, schema: dict[str, Any], where: str = "$") -> list[str]:
    """Errors (empty when valid) for type/required/properties/items/oneOf-const/minimum/maximum."""
    errors: list[str] = []
    if "oneOf" in schema:
        if not any(
            "const" in alt and value == alt["const"] and type(value) is not bool for alt in schema["oneOf"]
        ):
            errors.append(f"{where}: {value!r} is none of {[a.get('const') for a in schema['oneOf']]}")
        return errors
    kind = schema.get("type")
    checks = {
        "object": lambda v: isinstance(v, dict),
        "array": lambda v: isinstance(v, list),
        "string": lambda v: isinstance(v, str),
        "boolean": lambda v: isinstance(v, bool),
        "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
        "number": lambda v: isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v),
        "null": lambda v: v is None,
    }
    kinds = kind if isinstance(kind, list) else [kind] if kind else []
    if kinds and not any(checks[k](value) for k in kinds):
        return [f"{where}: expected {kind}, got {type(value).__name__} {value!r:.60}"]
    if isinstance(value, int | float) and not isinstance(value, bool):
        if "minimum" in schema and value < schema["minimum"]:
            errors.append(f"{where}: {value} < minimum {schema['minimum']}")
        if "maximum" in schema and value > schema["maximum"]:
            errors.append(f"{where}: {value} > maximum {schema['maximum']}")
    if isinstance(value, dict):
        for key in schema.get("required", []):
            if key not in value:
                errors.append(f"{where}: missing required {key!r}")
        for key, sub in schema.get("properties", {}).items():
            if key in value:
                errors.extend(validate(value[key], sub, f"{where}.{key}"))
    if isinstance(value, list) and "items" in schema:
        for i, item in enumerate(value):
            errors.extend(validate(item, schema["items"], f"{where}[{i}]"))
    return errors


# ---------------------------------------------------------------------------------------------
# the coverage scene (/scene): fixed entity ids so each update replaces the previous drawing

CABLE_RGBA: Color = (1.0, 0.6, 0.0, 1.0)
SADDLE_RGBA: Color = (0.2, 0.5, 1.0, 1.0)
SPLIT_RGBA: Color = (0.9, 0.1, 0.6, 0.8)
BASE_RGBA: Color = (0.1, 0.9, 0.2, 1.0)


def coverage_scene(
    t: float,
    *,
    cable: Sequence[Point] = (),
    saddle_lines: Sequence[Sequence[Point]] = (),
    split_cells: Sequence[Point] = (),
    base: Point | None = None,
    cell_size: float = 0.3,
    frame_id: str = "world",
) -> dict[str, Any]:
    """foxglove.SceneUpdate with the cable (LINE_STRIP through the wrap corners), saddle lines
    (one LINE_STRIP per line, through cell centres), split cells (flat cubes) and S (sphere + text).
    All points are world metres (cell centres for cells)."""
    entities = [
        scene_entity(
            t, "cable", frame_id=frame_id, lines=[line_primitive(cable, CABLE_RGBA, 0.02)] if cable else []
        ),
        scene_entity(
            t,
            "saddle_lines",
            frame_id=frame_id,
            lines=[line_primitive(ln, SADDLE_RGBA, 0.03) for ln in saddle_lines if len(ln) >= 1],
        ),
        scene_entity(
            t,
            "split_cells",
            frame_id=frame_id,
            cubes=[cube_primitive(c, 0.8 * cell_size, SPLIT_RGBA) for c in split_cells],
        ),
    ]
    if base is not None:
        entities.append(
            scene_entity(
                t,
                "base",
                frame_id=frame_id,
                spheres=[sphere_primitive(base, 0.5 * cell_size, BASE_RGBA)],
                texts=[text_primitive(base, "S", BASE_RGBA)],
            )
        )
    return scene_update(t, entities)
