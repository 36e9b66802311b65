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
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path

import pybullet as p

from robots.sim.objects import ObjectLibraryError, ObjectSpec

FORMAT = 1  # bump when what is written changes: the hash changes with it


def _key(mesh: Path, resolution: int) -> str:
    h = hashlib.sha1(f"{FORMAT}:{resolution}:".encode())
    h.update(mesh.read_bytes())
    return h.hexdigest()[:12]


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def decompose_mesh(mesh: Path, folder: Path, resolution: int, client: int) -> Path:
    """The V-HACD pieces of ``mesh`` (a Wavefront .obj) as one .obj in ``folder`` (reused when there)."""
    if mesh.suffix.lower() != ".obj":
        raise ObjectLibraryError(f"sim.object_collision = 'vhacd' needs an .obj visual mesh, got {mesh}")
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / f"{mesh.parent.name}_{mesh.stem}_{_key(mesh, resolution)}.obj"
    if out.is_file():
        return out
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp.obj")
    log = out.with_name(f".{out.name}.{os.getpid()}.log")
    with _quiet_stdout():  # V-HACD prints its progress from C, a hundred lines per mesh
        p.vhacd(str(mesh), str(tmp), str(log), resolution=int(resolution), physicsClientId=client)
    log.unlink(missing_ok=True)
    if not tmp.is_file() or tmp.stat().st_size == 0:
        tmp.unlink(missing_ok=True)
        raise ObjectLibraryError(f"V-HACD produced no pieces for {mesh}")
    os.replace(tmp, out)
    return out


def decomposed_urdf(spec: ObjectSpec, folder: Path, resolution: int, client: int) -> Path:
    """A copy of ``spec.urdf`` whose links collide with the V-HACD pieces of their visual mesh (at the
    visual's origin and scale) instead of the packaged collision shapes; mesh paths made absolute.
    An object without a visual mesh (a URDF primitive) is returned as it is."""
    if spec.visual_mesh is None:
        return spec.urdf
    tree = ET.parse(spec.urdf)
    base = spec.urdf.parent
    for mesh in tree.getroot().iter("mesh"):  # the copy lives elsewhere: every path absolute
        fn = mesh.get("filename", "")
        if fn and not Path(fn).is_absolute():
            mesh.set("filename", str((base / fn).resolve()))
    for link in tree.getroot().findall("link"):
        vis = link.find("visual/geometry/mesh")
        if vis is None:
            continue
        for col in link.findall("collision"):
            link.remove(col)
        pieces = decompose_mesh(Path(vis.get("filename", "")), folder, resolution, client)
        col = ET.SubElement(link, "collision")
        origin = link.find("visual/origin")
        if origin is not None:
            ET.SubElement(col, "origin", dict(origin.attrib))
        geom = ET.SubElement(col, "geometry")
        ET.SubElement(geom, "mesh", {"filename": str(pieces), "scale": vis.get("scale", "1 1 1")})
    data = ET.tostring(tree.getroot(), encoding="utf-8")
    out = folder / f"{spec.urdf.stem}_{hashlib.sha1(data).hexdigest()[:12]}_vhacd.urdf"  # named by its content
    if not out.is_file():
        _atomic_write(out, data)
    return out
