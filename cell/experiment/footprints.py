"""``cell report RUNS --footprints``: how wide each attempt's target lay, seen from above, against
the gripper's opening, and how those attempts went.

The measure is the narrowest width of the object's footprint (its visual mesh's convex hull,
projected on the table, at the attempt's start pose from the row's scene). A jaw gripper reaching
down from above spans an object only across a horizontal direction; when even the narrowest
horizontal width of a convex object (a box, a can) exceeds the opening, its pads can take an edge
or a corner and nothing else. For an object with narrower parts (a handle, a rim) the footprint is
a bound only: it says where to look, not that the object is beyond the gripper.
From the rows only (the simulator's scene record), so it is experiment-layer reading."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections import defaultdict
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from cell.experiment.metrics import attempt_success, countable_attempts

OPENING = 0.085  # m: a 2F-85's stroke, for rows that do not say what the gripper opened to


def _rpy_matrix(rpy: list[float]) -> np.ndarray:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _quat_matrix(q: list[float]) -> np.ndarray:
    x, y, z, w = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _primitive_points(geom: ET.Element) -> np.ndarray | None:
    """Points whose hull is a URDF primitive (box corners; a cylinder's rims; a sphere's shell)."""
    box, cyl, sph = geom.find("box"), geom.find("cylinder"), geom.find("sphere")
    if box is not None:
        s = np.array([float(v) for v in box.get("size", "0 0 0").split()]) / 2
        return np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)]) * s
    t = np.linspace(0.0, 2 * np.pi, 64, endpoint=False)
    if cyl is not None:
        r, h = float(cyl.get("radius", 0)), float(cyl.get("length", 0)) / 2
        ring = np.column_stack([r * np.cos(t), r * np.sin(t)])
        return np.vstack([np.column_stack([ring, np.full(64, z)]) for z in (-h, h)])
    if sph is not None:
        u = np.random.default_rng(0).normal(size=(512, 3))
        return float(sph.get("radius", 0)) * u / np.linalg.norm(u, axis=1, keepdims=True)
    return None


@lru_cache(maxsize=512)
def hull_points(urdf: str) -> np.ndarray | None:
    """The object's shape in its link frame (the first visual geometry, else the first collision
    one; mesh scale and origin applied), reduced to its convex hull's vertices; None when the URDF
    or its mesh cannot be read (a run folder moved away from its objects)."""
    import trimesh

    try:
        root = ET.parse(urdf).getroot()
    except (ET.ParseError, OSError):
        return None
    for kind in ("visual", "collision"):
        el = root.find(f"link/{kind}")
        if el is None or el.find("geometry") is None:
            continue
        geom = el.find("geometry")
        mesh = geom.find("mesh")
        if mesh is not None:
            path = Path(urdf).parent / mesh.get("filename", "")
            try:
                m = trimesh.load(path, force="mesh", process=False)
            except (OSError, ValueError):
                return None
            scale = np.array([float(v) for v in mesh.get("scale", "1 1 1").split()])
            pts = np.asarray(m.convex_hull.vertices, dtype=float) * scale
        else:
            pts = _primitive_points(geom)
            if pts is None:
                return None
        org = el.find("origin")
        if org is not None:
            pts = pts @ _rpy_matrix([float(v) for v in org.get("rpy", "0 0 0").split()]).T
        return pts
    return None


def _hull_2d(p: np.ndarray) -> np.ndarray:
    """Convex hull of 2-D points (monotone chain), counter-clockwise."""
    p = np.unique(p, axis=0)  # sorted by x, then y
    if len(p) < 3:
        return p
    pts = [(float(x), float(y)) for x, y in p]

    def half(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
        out: list[tuple[float, float]] = []
        for qx, qy in points:
            while len(out) >= 2:
                (ax, ay), (bx, by) = out[-2], out[-1]
                if (bx - ax) * (qy - ay) - (by - ay) * (qx - ax) > 0:
                    break
                out.pop()
            out.append((qx, qy))
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def narrowest_width(points_xy: np.ndarray) -> float:
    """The smallest width of a 2-D point set over all directions (the minimum is reached across
    one of its hull's edges)."""
    h = _hull_2d(np.asarray(points_xy, dtype=float))
    if len(h) < 3:
        return float(np.ptp(h, axis=0).min()) if len(h) else 0.0
    e = np.roll(h, -1, axis=0) - h
    n = np.column_stack([-e[:, 1], e[:, 0]]) / np.linalg.norm(e, axis=1, keepdims=True)
    d = h @ n.T  # vertices x edge normals
    return float((d.max(axis=0) - d.min(axis=0)).min())


def footprint_width(obj: dict[str, Any]) -> float | None:
    """Narrowest footprint width (m) of a scene row's object (``urdf``, ``scale``,
    ``quaternion_xyzw``), or None when its shape cannot be read."""
    pts, q = hull_points(str(obj.get("urdf", ""))), obj.get("quaternion_xyzw")
    if pts is None or q is None or len(q) != 4 or not np.isfinite(q).all() or not np.any(q):
        return None  # a row without a usable pose: nothing to say about how it lay
    world = (pts * float(obj.get("scale") or 1.0)) @ _quat_matrix(q).T
    return narrowest_width(world[:, :2])


def footprint_counts(folder: Path, opening: float = OPENING) -> dict[str, dict[str, list[int]]]:
    """object -> {"within", "wider"} -> [successes, attempts] of one run folder: each attempt by
    its target's footprint at the attempt's start against the gripper's opening then (the scene
    row's ``gripper_width``; ``opening`` where a row has none)."""
    attempts = countable_attempts(folder)  # those the main table counts (finished rounds, labelled)
    out: dict[str, dict[str, list[int]]] = defaultdict(lambda: {"within": [0, 0], "wider": [0, 0]})
    for row in attempts:
        extra = row.get("extra", {})
        name, scene = extra.get("object"), extra.get("scene_start") or {}
        obj = next((o for o in scene.get("objects", []) if o.get("name") == name), None)
        w = footprint_width(obj) if obj is not None else None
        if w is None:
            continue
        cell = out[str(name)]["wider" if w > float(scene.get("gripper_width") or opening) else "within"]
        cell[0] += int(attempt_success(row))
        cell[1] += 1
    return dict(out)


def footprints_table(runs: dict[str, Path], table: Any, markdown: bool = False) -> str:
    """Objects that lay wider than the opening in some attempt: per run, successes / attempts with
    the footprint within the opening and wider, then the same over all objects."""
    data = {label: footprint_counts(d) for label, d in runs.items()}
    names = sorted({n for per in data.values() for n, c in per.items() if c["wider"][1]})
    if not names:
        return "no attempt's target lay wider than the gripper's opening in every direction"
    rows = []
    for n in names:
        cells = []
        for per in data.values():
            c = per.get(n)
            cells.append("-" if c is None else f"{c['within'][0]}/{c['within'][1]}, {c['wider'][0]}/{c['wider'][1]}")
        rows.append([n, *cells])
    for key, label in (("within", "all objects, within"), ("wider", "all objects, wider")):
        tot = [sum(c[key][i] for c in per.values()) for per in data.values() for i in (0, 1)]
        rows.append([label, *(f"{tot[2 * k]}/{tot[2 * k + 1]}" for k in range(len(data)))])
    head = "object: held / attempts with the footprint within, wider than the opening"
    return table([head, *data], rows, markdown)
