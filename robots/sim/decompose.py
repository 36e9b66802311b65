"""Collision shapes from an object's visual mesh (``sim.object_collision = "vhacd"``).

PyBullet builds a mesh body from the convex hull of each piece its URDF names. The YCB models
ship at most four coarse pieces, so a cup, a mug or a bowl is solid in the physics while the camera
sees its cavity: a grasp on a cup's wall (one finger inside) lands a finger on the fill. V-HACD
(PyBullet's built-in ``vhacd``) cuts the visual mesh into many convex pieces that keep the cavity
(f_cups: 28 pieces, a ray down its middle hits the bottom at 12 mm instead of the fill at 75 mm).

The decomposition and a copy of the URDF that names it are written to ``folder`` under a name that
carries a hash of the mesh's bytes and the parameters, so that a folder may be shared between
runs; each file is written under a temporary name and moved into place (a crash leaves no half
file behind)."""

from __future__ import annotations

import contextlib
import hashlib
import os
import sys
import uuid
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path

import pybullet as p

from robots.sim.objects import ObjectLibraryError, ObjectSpec, check_mesh_file

FORMAT = 1  # bump when what is written changes: the hash changes with it


def _key(mesh: Path, resolution: int) -> str:
    h = hashlib.sha1(f"{FORMAT}:{resolution}:".encode())
    h.update(mesh.read_bytes())
    return h.hexdigest()[:12]


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def _tmp_name(path: Path, suffix: str) -> Path:
    """A temporary name beside ``path`` that no other process (another host sharing the folder too)
    picks: a leading dot, a random part."""
    return path.with_name(f".{path.name}.{uuid.uuid4().hex}{suffix}")


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = _tmp_name(path, ".tmp")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _has_pieces(path: Path) -> bool:
    """A decomposition with at least one vertex (V-HACD writes an 'o' line and nothing else for an
    empty mesh; a file cut short by a crash is caught the same way)."""
    with path.open("rb") as f:
        return any(line.startswith(b"v ") for line in f)


def decompose_mesh(mesh: Path, folder: Path, resolution: int, client: int) -> Path:
    """The V-HACD pieces of ``mesh`` (a Wavefront .obj) as one .obj in ``folder`` (reused when there)."""
    if mesh.suffix.lower() != ".obj":
        raise ObjectLibraryError(f"sim.object_collision = 'vhacd' needs an .obj visual mesh, got {mesh}")
    check_mesh_file(mesh)  # V-HACD crashes the process on an OBJ without faces
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / f"{mesh.parent.name}_{mesh.stem}_{_key(mesh, resolution)}.obj"
    if out.is_file() and _has_pieces(out):
        return out
    tmp, log = _tmp_name(out, ".obj"), _tmp_name(out, ".log")
    try:
        with quiet_stdout():  # V-HACD prints its progress from C, a hundred lines per mesh
            p.vhacd(str(mesh), str(tmp), str(log), resolution=int(resolution), physicsClientId=client)
        if not tmp.is_file() or not _has_pieces(tmp):
            raise ObjectLibraryError(f"V-HACD produced no pieces for {mesh}")
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
        log.unlink(missing_ok=True)
    return out


def decomposed_urdf(spec: ObjectSpec, folder: Path, resolution: int, client: int) -> Path:
    """A copy of ``spec.urdf`` whose links collide with the V-HACD pieces of their visual meshes (one
    collision per mesh visual, at that visual's origin and scale) instead of the packaged collision
    shapes; mesh paths made absolute. A URDF without a mesh visual (a primitive) is returned as is."""
    tree = ET.parse(spec.urdf)
    base = spec.urdf.parent
    for mesh in tree.getroot().iter("mesh"):  # the copy lives elsewhere: every path absolute
        fn = mesh.get("filename", "")
        if fn and not Path(fn).is_absolute():
            mesh.set("filename", str((base / fn).resolve()))
    changed = False
    for link in tree.getroot().findall("link"):
        visuals = [(v.find("geometry/mesh"), v.find("origin")) for v in link.findall("visual")]
        visuals = [(m, o) for m, o in visuals if m is not None]
        if not visuals:
            continue
        for col in link.findall("collision"):
            link.remove(col)
        for mesh, origin in visuals:  # each visual's own origin with its own mesh
            pieces = decompose_mesh(Path(mesh.get("filename", "")), folder, resolution, client)
            col = ET.SubElement(link, "collision")
            if origin is not None:
                ET.SubElement(col, "origin", dict(origin.attrib))
            geom = ET.SubElement(col, "geometry")
            ET.SubElement(geom, "mesh", {"filename": str(pieces), "scale": mesh.get("scale", "1 1 1")})
        changed = True
    if not changed:
        return spec.urdf
    data = ET.tostring(tree.getroot(), encoding="utf-8")
    out = folder / f"{spec.urdf.stem}_{hashlib.sha1(data).hexdigest()[:12]}_vhacd.urdf"  # named by its content
    if not out.is_file():
        _atomic_write(out, data)
    return out
