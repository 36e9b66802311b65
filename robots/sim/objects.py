"""Object libraries for the simulated cell: ``procedural`` (pybullet_data's random_urdfs),
``primitives`` (boxes, cylinders, spheres generated for an 85 mm gripper) and ``ycb`` (a folder of
``<name>.urdf`` files, e.g. ``../shared/ycb``)."""

from __future__ import annotations

import hashlib
import logging
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from robots.errors import SetupError

LIBRARIES = ("procedural", "primitives", "ycb")
FOLDER_LIBRARY = "ycb"  # the set read from an objects folder (../shared/ycb, a lab's own URDFs)
log = logging.getLogger(__name__)
DEFAULT_FRICTION = 1.0  # field notes: 0.5 lets every YCB object slip out of the pads


class ObjectLibraryError(SetupError):
    """An object set is unknown, its folder is missing or empty, or one of its URDFs is malformed."""


@dataclass(frozen=True)
class ObjectSpec:
    name: str
    library: str
    urdf: Path
    collision_mesh: Path | None  # first collision mesh (None for URDF primitives)
    visual_mesh: Path | None
    scale: float = 1.0  # globalScaling applied when loading
    mass: float | None = None  # kg; None keeps the URDF's
    friction: float = DEFAULT_FRICTION  # lateral friction set after loading
    merge_links: bool = False  # links joined by fixed joints, loaded as one body (URDF_MERGE_FIXED_LINKS)


def _check_faces(p: Path, faces: list[bytes], nv: int) -> None:
    """Every OBJ face has 3 or more vertex references (``v``, ``v/t``, ``v//n``; negative counts
    back) within the file's ``nv`` vertices: PyBullet's reader crashed on one past them, or hung in
    V-HACD past every signal."""
    counts = np.array([len(f.split()) for f in faces])
    try:
        idx = np.array(re.sub(rb"/\S*", b"", b" ".join(faces)).split()).astype(np.int64)
    except ValueError:  # a reference that is not a number
        idx = np.zeros(int(counts.sum()), dtype=np.int64)
    wrong = ~(((idx >= 1) & (idx <= nv)) | ((idx <= -1) & (idx >= -nv)))
    short = np.flatnonzero(counts < 3)
    if not len(short) and not wrong.any():
        return
    k = int(short[0]) if len(short) else int(np.searchsorted(np.cumsum(counts), np.flatnonzero(wrong)[0], "right"))
    face = faces[min(k, len(faces) - 1)].decode(errors="replace").strip()
    raise ObjectLibraryError(f"mesh {p}: face 'f {face}' names no vertex of its {nv}, or fewer than 3")


def check_mesh_file(p: Path) -> None:
    """A mesh the simulator can build a body from: an OBJ with vertices and faces, an STL with
    triangles (binary or ASCII). Anything else is refused naming the file: a body without geometry
    would leave nothing on the table and a round that looks cleared."""
    suffix = p.suffix.lower()
    size = p.stat().st_size
    if suffix == ".stl":
        with open(p, "rb") as f:
            head = f.read(84)
        binary = size >= 84 and size == 84 + 50 * int.from_bytes(head[80:84], "little") > 84
        ok = binary or (head.lstrip().startswith(b"solid") and p.read_bytes().count(b"vertex") >= 3)
    elif suffix == ".obj":
        lines = p.read_bytes().split(b"\n")
        nv = sum(ln.startswith(b"v ") for ln in lines)
        faces = [ln[2:] for ln in lines if ln.startswith(b"f ")]
        ok = nv >= 3 and bool(faces)
        if ok:
            _check_faces(p, faces, nv)
    elif suffix == ".dae":
        ok = size > 0
    else:  # PyBullet reads no other mesh format (a .ply printed its own errors, then failed to load)
        raise ObjectLibraryError(f"mesh {p}: {suffix or 'no suffix'} is not a mesh PyBullet reads (.obj, .stl, .dae)")
    if not ok:
        raise ObjectLibraryError(f"mesh {p} is empty or not a {suffix or 'mesh'} file with triangles")


def _parse_urdf(
    path: Path, library: str, scale: float, mass: float | None, friction: float | None, root_dir: Path
) -> ObjectSpec:
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise ObjectLibraryError(f"malformed object URDF {path}: {exc}") from None
    if root.tag != "robot" or root.find("link") is None:
        raise ObjectLibraryError(f"malformed object URDF {path}: expected <robot> with at least one <link>")

    def _mesh_path(el: ET.Element, kind: str) -> Path:
        # every mesh must lie in the objects folder; the collision meshes (what the simulator
        # builds the body from) are also checked for content
        fn = el.get("filename", "")
        if not fn:
            raise ObjectLibraryError(f"malformed object URDF {path}: <{kind}> mesh without filename")
        p = (Path(fn) if Path(fn).is_absolute() else (path.parent / fn)).resolve()
        if not p.is_relative_to(root_dir):
            raise ObjectLibraryError(f"object URDF {path}: {kind} mesh {fn} lies outside the objects folder {root_dir}")
        if not p.is_file():
            raise ObjectLibraryError(f"object URDF {path}: {kind} mesh {fn} does not exist")
        if kind == "collision":
            check_mesh_file(p)
        return p

    meshes = {k: [_mesh_path(el, k) for el in root.findall(f"link/{k}/geometry/mesh")] for k in ("collision", "visual")}

    def _mesh(kind: str) -> Path | None:
        return meshes[kind][0] if meshes[kind] else None

    coll = _mesh("collision")
    if coll is None and root.find("link/collision/geometry") is None:
        raise ObjectLibraryError(f"malformed object URDF {path}: no <collision> geometry")
    urdf_friction = _check_dynamics(path, root, mass is not None)
    links = root.findall("link")
    fr = friction if friction is not None else (urdf_friction if urdf_friction is not None else DEFAULT_FRICTION)
    return ObjectSpec(
        name=path.stem,
        library=library,
        urdf=path.resolve(),
        collision_mesh=coll.resolve() if coll else None,
        visual_mesh=(_mesh("visual") or coll),
        scale=scale,
        mass=mass,
        friction=fr,
        merge_links=len(links) > 1,
    )


def _number(path: Path, what: str, value: str | None) -> float:
    try:
        return float(value or "")
    except ValueError:
        raise ObjectLibraryError(f"malformed object URDF {path}: {what} {value!r}") from None


def _check_dynamics(path: Path, root: ET.Element, mass_given: bool) -> float | None:
    """The URDF's lateral friction (None when it gives none), after checking that it is one rigid
    body (its links joined by fixed joints), every mass finite and not negative with a total above
    0 (PyBullet holds a massless body static in mid-air), and every friction finite and not
    negative: such values were loaded as they were and made a cube "wider than the opening" or a
    tracking fault in the lift."""
    for j in root.findall("joint"):
        if j.get("type") != "fixed":
            raise ObjectLibraryError(
                f"object URDF {path}: joint {j.get('name')!r} is {j.get('type')!r}: an object must be one rigid body"
                " (its links joined by fixed joints)"
            )
    links = root.findall("link")
    total = 0.0
    for link in links:
        m = link.find("inertial/mass")
        if m is None:
            if len(links) == 1 and not mass_given:
                log.warning("object URDF %s has no <inertial>: PyBullet weighs it 1 kg (give it one)", path)
            if len(links) > 1:
                raise ObjectLibraryError(
                    f"object URDF {path}: link {link.get('name')!r} has no <inertial> mass (PyBullet would weigh it"
                    " 1 kg): give it one, 0 for an empty frame"
                )
            continue
        v = _number(path, "mass", m.get("value"))
        if not (v >= 0.0 and v < float("inf")):
            raise ObjectLibraryError(
                f"object URDF {path}: mass {m.get('value')} of link {link.get('name')!r} is not a finite mass >= 0 kg"
            )
        total += v
    if not mass_given and not (total > 0.0) and any(link.find("inertial/mass") is not None for link in links):
        raise ObjectLibraryError(
            f"object URDF {path}: its mass is {total} kg: an object needs a mass > 0 (PyBullet holds a massless body"
            " static, where it cannot be lifted)"
        )
    lateral = None
    for link in links:
        for kind in ("lateral_friction", "rolling_friction", "spinning_friction"):
            el = link.find(f"contact/{kind}")
            if el is None:
                continue
            v = _number(path, kind, el.get("value"))
            if not (v >= 0.0 and v < float("inf")):
                raise ObjectLibraryError(f"object URDF {path}: {kind} {el.get('value')} is not a finite value >= 0")
            if kind == "lateral_friction" and lateral is None:
                lateral = v
    return lateral


# name, geometry tag, attributes, mass (kg), rgba. Sizes fit an 85 mm stroke in at least one axis.
_PRIMITIVES: tuple[tuple[str, str, dict[str, str], float, str], ...] = (
    ("cube_50", "box", {"size": "0.05 0.05 0.05"}, 0.10, "0.85 0.2 0.2 1"),
    ("cube_40", "box", {"size": "0.04 0.04 0.04"}, 0.06, "0.9 0.5 0.1 1"),
    ("box_30x50x80", "box", {"size": "0.03 0.05 0.08"}, 0.10, "0.2 0.6 0.9 1"),
    ("box_25x25x100", "box", {"size": "0.025 0.025 0.1"}, 0.06, "0.6 0.3 0.8 1"),
    ("box_60x60x40", "box", {"size": "0.06 0.06 0.04"}, 0.12, "0.3 0.8 0.4 1"),
    ("cylinder_60x80", "cylinder", {"radius": "0.03", "length": "0.08"}, 0.15, "0.9 0.8 0.2 1"),
    ("cylinder_40x100", "cylinder", {"radius": "0.02", "length": "0.1"}, 0.08, "0.2 0.8 0.8 1"),
    ("cylinder_70x50", "cylinder", {"radius": "0.035", "length": "0.05"}, 0.12, "0.8 0.4 0.6 1"),
    ("sphere_50", "sphere", {"radius": "0.025"}, 0.06, "0.9 0.3 0.5 1"),
    ("sphere_70", "sphere", {"radius": "0.035"}, 0.12, "0.5 0.5 0.9 1"),
)
_PRIMITIVES_VERSION = "2"


def _primitive_urdf(name: str, tag: str, attrs: dict[str, str], mass: float, rgba: str) -> str:
    geom = f"<{tag} {' '.join(f'{k}={chr(34)}{v}{chr(34)}' for k, v in attrs.items())}/>"
    return f"""<?xml version="1.0"?>
<!-- generated by robots.sim.objects -->
<robot name="{name}">
  <link name="base_link">
    <contact><lateral_friction value="{DEFAULT_FRICTION}"/><spinning_friction value="0.002"/>
      <rolling_friction value="0.0005"/></contact>
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{mass}"/>
      <inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry>{geom}</geometry><material name="m_{name}"><color rgba="{rgba}"/></material></visual>
    <collision><geometry>{geom}</geometry></collision>
  </link>
</robot>
"""


def primitives_dir() -> Path:
    """Generate the primitive URDFs (once per content hash) and return their folder."""
    from robots.description import cache_dir
    from robots.fileio import write_text_atomic

    h = hashlib.sha256((_PRIMITIVES_VERSION + repr(_PRIMITIVES)).encode()).hexdigest()[:12]
    out = cache_dir().parent / "objects" / f"primitives-{h}"
    for name, tag, attrs, mass, rgba in _PRIMITIVES:
        p = out / f"{name}.urdf"
        if not p.is_file():
            write_text_atomic(p, _primitive_urdf(name, tag, attrs, mass, rgba))
    return out


def procedural_dir() -> Path:
    import pybullet_data

    return Path(pybullet_data.getDataPath()) / "random_urdfs"


@cache
def _scan(
    library: str, folder: Path, scale: float, mass: float | None, friction: float | None
) -> tuple[ObjectSpec, ...]:
    files = sorted(folder.glob("*/*.urdf")) if library == "procedural" else sorted(folder.glob("*.urdf"))
    if not files:
        raise ObjectLibraryError(f"object set {library!r}: folder {folder} holds no *.urdf files")
    return tuple(_parse_urdf(f, library, scale, mass, friction, folder) for f in files)


def list_objects(
    library: str,
    objects_dir: Path | str | None = None,
    *,
    scale: float = 1.0,
    mass: float | None = None,
    friction: float | None = None,
) -> list[ObjectSpec]:
    """The objects of one library, sorted by name. ``objects_dir`` is required for ``ycb`` and
    replaces the default folder of the others. ``mass``/``friction`` override every URDF's."""
    if library not in LIBRARIES:
        raise ObjectLibraryError(f"unknown object set {library!r}; known sets: {', '.join(LIBRARIES)}")
    if objects_dir is not None:
        folder = Path(objects_dir).expanduser()
    elif library == "procedural":
        folder = procedural_dir()
    elif library == "primitives":
        folder = primitives_dir()
    else:
        raise ObjectLibraryError("object set 'ycb' needs an objects dir (scene.objects_dir or --objects-dir)")
    if not folder.exists():
        raise ObjectLibraryError(f"object set {library!r}: objects dir {folder} does not exist")
    if not folder.is_dir():
        raise ObjectLibraryError(f"object set {library!r}: objects dir {folder} is not a folder")
    if scale <= 0 or (mass is not None and mass <= 0) or (friction is not None and friction <= 0):
        raise ObjectLibraryError(f"object scale/mass/friction must be positive (got {scale}, {mass}, {friction})")
    return list(_scan(library, folder.resolve(), float(scale), mass, friction))


def find_object(specs: list[ObjectSpec], name: str) -> ObjectSpec:
    for s in specs:
        if s.name == name:
            return s
    sample = ", ".join(s.name for s in specs[:8])
    raise ObjectLibraryError(f"no object named {name!r} in this set ({len(specs)} objects, e.g. {sample})")
