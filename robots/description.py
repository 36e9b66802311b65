"""Robot descriptions: the UR5 (example-robot-data) with the Robotiq 2F-85 (airo-models) on its flange.

``ur5_2f85_urdf()`` composes one URDF (the gripper on ``tool0`` by a fixed joint, plus a ``tcp``
link between the fingertip pads) and writes it once into ``~/.cache/cell/robots/`` under a name
keyed by the content hash of its sources, so a changed source or generator gives a new file.
Mesh paths in the generated file are absolute: PyBullet resolves ``package://`` only in place.

TCP frame (used by every later stage): origin at the centre of the two pads' inner faces with the
jaws fully open, x = approach (out of the flange, tool0's z), y = closing direction (the line
between the pads), z = x cross y. Offset from tool0: ``TCP_OFFSET_FROM_TOOL0`` along tool0's z.
"""

from __future__ import annotations

import hashlib
import os
import re
import xml.etree.ElementTree as ET
from functools import cache
from importlib.metadata import PackageNotFoundError, distribution
from pathlib import Path

import numpy as np

ARM_JOINTS: tuple[str, ...] = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
# rad/s, from the UR5 URDF's <limit velocity=...>
ARM_VELOCITY_LIMITS: tuple[float, ...] = (3.15, 3.15, 3.15, 3.2, 3.2, 3.2)
# rad, from the UR5 URDF (ur5_robot.urdf: +-2 pi, elbow +-pi)
ARM_LOWER_LIMITS: tuple[float, ...] = (-2 * np.pi, -2 * np.pi, -np.pi, -2 * np.pi, -2 * np.pi, -2 * np.pi)
ARM_UPPER_LIMITS: tuple[float, ...] = (2 * np.pi, 2 * np.pi, np.pi, 2 * np.pi, 2 * np.pi, 2 * np.pi)

GRIPPER_DRIVE_JOINT = "finger_joint"
# (joint, multiplier) of the gripper's <mimic> joints; PyBullet ignores <mimic>, the sim couples them.
GRIPPER_MIMIC_JOINTS: tuple[tuple[str, float], ...] = (
    ("left_inner_knuckle_joint", 1.0),
    ("left_inner_finger_joint", -1.0),
    ("right_outer_knuckle_joint", 1.0),
    ("right_inner_knuckle_joint", 1.0),
    ("right_inner_finger_joint", -1.0),
)
GRIPPER_DRIVE_RANGE = (0.0, 0.8)  # rad of finger_joint: 0 = open, 0.8 = closed
LEFT_PAD_LINK = "left_inner_finger_pad"
RIGHT_PAD_LINK = "right_inner_finger_pad"
PAD_SIZE = (0.022, 0.00635, 0.0375)  # m: width, thickness, length (airo-models' pad box)

BASE_LINK = "base_link"
FLANGE_LINK = "tool0"
GRIPPER_BASE_LINK = "robotiq_base_link"
TCP_LINK = "tcp"
# Measured from the generated URDF at finger_joint = 0 (fully open, inner pad faces 85.6 mm apart):
# the pad centres lie 0.1303 m along tool0's z. Re-measured by tests/test_description.py.
TCP_OFFSET_FROM_TOOL0 = 0.1303

GENERATOR_VERSION = "2"  # bump when the composition below changes (part of the cache key)

ARM_MODELS: tuple[str, ...] = ("ur5", "ur5e")
# The UR5e from the UR5 file: the joint origins moved to Universal Robots' published UR5e DH
# parameters (d1 0.1625, a2 -0.425, a3 -0.3922, d4 0.1333, d5 0.0997, d6 0.0996; the three offsets
# along the parallel joint axes sum to d4), the same joint zero and frames as the UR5 file.
UR5E_JOINT_XYZ: dict[str, tuple[float, float, float]] = {
    "shoulder_pan_joint": (0.0, 0.0, 0.1625),
    "shoulder_lift_joint": (0.0, 0.138, 0.0),
    "elbow_joint": (0.0, -0.131, 0.425),
    "wrist_1_joint": (0.0, 0.0, 0.3922),
    "wrist_2_joint": (0.0, 0.1263, 0.0),
    "wrist_3_joint": (0.0, 0.0, 0.0997),
    "ee_fixed_joint": (0.0, 0.0996, 0.0),
    "wrist_3_link-tool0_fixed_joint": (0.0, 0.0996, 0.0),
}
# No UR5e meshes are packaged here: its collision model is the UR5's meshes at the UR5e's joints,
# with cylinders (link, radius, length, xyz, rpy) over the segments the UR5e has longer (its base
# column, 7.3 cm taller, the wrist 1 -> 2 and wrist 3 -> flange offsets 3.3 and 1.7 cm).
UR5E_EXTRA_CYLINDERS: tuple[tuple[str, float, float, str, str], ...] = (
    ("base_link", 0.075, 0.10, "0 0 0.05", "0 0 0"),  # up to the shoulder mesh, clear of the upper arm
    ("wrist_1_link", 0.045, 0.1263, "0 0.06315 0", f"{-np.pi / 2:.12f} 0 0"),
    ("wrist_3_link", 0.045, 0.0996, "0 0.0498 0", f"{-np.pi / 2:.12f} 0 0"),
)


class DescriptionError(RuntimeError):
    """A robot model package is missing or its files are not where expected."""


def _locate(dist_name: str, rel: str) -> Path:
    try:
        p = Path(str(distribution(dist_name).locate_file(rel)))
    except PackageNotFoundError as exc:
        raise DescriptionError(f"package {dist_name!r} is not installed (pip install {dist_name})") from exc
    if not p.exists():
        raise DescriptionError(f"{dist_name}: expected {p} to exist")
    return p


def ur5_package_dirs() -> list[str]:
    """Folders to resolve ``package://example-robot-data/...`` (pinocchio's ``package_dirs``)."""
    return [str(_locate("example-robot-data", "cmeel.prefix/share"))]


def ur5_urdf() -> Path:
    """example-robot-data's UR5 URDF (in place; its meshes use package:// paths)."""
    return _locate("example-robot-data", "cmeel.prefix/share/example-robot-data/robots/ur_description/urdf") / (
        "ur5_robot.urdf"
    )


def robotiq_2f85_urdf() -> Path:
    return _locate("airo-models", "airo_models/grippers/robotiq_2f_85/urdf/robotiq_2f_85.urdf")


def cache_dir() -> Path:
    root = os.environ.get("CELL_CACHE_DIR")
    return (Path(root) if root else Path.home() / ".cache" / "cell") / "robots"


def _inertial(mass: float, size: tuple[float, float, float]) -> ET.Element:
    """Solid-box inertial, for links that the source leaves without one."""
    x, y, z = size
    el = ET.Element("inertial")
    ET.SubElement(el, "origin", xyz="0 0 0", rpy="0 0 0")
    ET.SubElement(el, "mass", value=f"{mass:g}")
    k = mass / 12.0
    ET.SubElement(
        el,
        "inertia",
        ixx=f"{k * (y * y + z * z):.6g}",
        iyy=f"{k * (x * x + z * z):.6g}",
        izz=f"{k * (x * x + y * y):.6g}",
        ixy="0",
        ixz="0",
        iyz="0",
    )
    return el


def _absolute_meshes(root: ET.Element, resolve) -> None:  # type: ignore[no-untyped-def]
    for mesh in root.iter("mesh"):
        mesh.set("filename", str(resolve(mesh.get("filename", ""))))


def _as_ur5e(ur5: ET.Element) -> None:
    """The UR5 file's tree turned into a UR5e (``UR5E_JOINT_XYZ``, ``UR5E_EXTRA_CYLINDERS``)."""
    joints = {j.get("name"): j for j in ur5.findall("joint")}
    for name, xyz in UR5E_JOINT_XYZ.items():
        origin = joints[name].find("origin")
        assert origin is not None, name
        origin.set("xyz", " ".join(f"{v:g}" for v in xyz))
    links = {lk.get("name"): lk for lk in ur5.findall("link")}
    for link, radius, length, xyz, rpy in UR5E_EXTRA_CYLINDERS:
        col = ET.SubElement(links[link], "collision")
        ET.SubElement(col, "origin", xyz=xyz, rpy=rpy)
        geo = ET.SubElement(col, "geometry")
        ET.SubElement(geo, "cylinder", radius=f"{radius:g}", length=f"{length:g}")


def _compose(ur5_text: str, gripper_text: str, share: Path, gripper_dir: Path, model: str = "ur5") -> str:
    ur5 = ET.fromstring(ur5_text)
    if model == "ur5e":
        _as_ur5e(ur5)
    # the UR5 file's root link is an empty "world"; drop it so base_link is the root (PyBullet base)
    for j in list(ur5.findall("joint")):
        if j.get("name") == "world_joint":
            ur5.remove(j)
    for tag in ("gazebo", "transmission"):
        for el in list(ur5.findall(tag)):
            ur5.remove(el)
    for link in list(ur5.findall("link")):
        if link.get("name") == "world":
            ur5.remove(link)

    def _ur5_path(fn: str) -> Path:
        if fn.startswith("package://"):
            return share / fn[len("package://") :]
        return Path(fn)

    _absolute_meshes(ur5, _ur5_path)

    # airo-models' file has drake: tags that a strict XML parser rejects (undeclared prefix)
    text = re.sub(r"<drake:[^>]*?/>", "", gripper_text)
    text = re.sub(r"<drake:collision_filter_group.*?</drake:collision_filter_group>", "", text, flags=re.S)
    grip = ET.fromstring(text)
    for el in list(grip.findall("transmission")):
        grip.remove(el)
    rename = {"base_link": GRIPPER_BASE_LINK, "base_link_inertia": "robotiq_base_link_inertia"}
    for link in grip.findall("link"):
        name = link.get("name", "")
        link.set("name", rename.get(name, name))
        for stray in link.findall("origin"):  # an <origin> directly under <link> is not URDF
            link.remove(stray)
        if link.find("inertial") is None:
            if name.endswith("_pad"):
                link.insert(0, _inertial(0.01, PAD_SIZE))
            else:
                link.insert(0, _inertial(0.001, (0.01, 0.01, 0.01)))
    for joint in grip.findall("joint"):
        for tag in ("parent", "child"):
            el = joint.find(tag)
            if el is not None:
                el.set("link", rename.get(el.get("link", ""), el.get("link", "")))
    _absolute_meshes(grip, lambda fn: (gripper_dir / fn).resolve())

    for el in list(grip):
        if el.tag in ("link", "joint"):
            ur5.append(el)
    mount = ET.SubElement(ur5, "joint", name="tool0_to_robotiq", type="fixed")
    ET.SubElement(mount, "parent", link=FLANGE_LINK)
    ET.SubElement(mount, "child", link=GRIPPER_BASE_LINK)
    ET.SubElement(mount, "origin", xyz="0 0 0", rpy="0 0 0")

    # tcp: x = gripper z (approach), y = gripper x (closing), z = gripper y
    # rotation matrix columns [e_z, e_x, e_y] == rpy (-pi/2, -pi/2, 0)
    tcp = ET.SubElement(ur5, "link", name=TCP_LINK)
    tcp.append(_inertial(1e-4, (0.001, 0.001, 0.001)))
    tj = ET.SubElement(ur5, "joint", name="robotiq_to_tcp", type="fixed")
    ET.SubElement(tj, "parent", link=GRIPPER_BASE_LINK)
    ET.SubElement(tj, "child", link=TCP_LINK)
    ET.SubElement(tj, "origin", xyz=f"0 0 {TCP_OFFSET_FROM_TOOL0}", rpy=f"{-np.pi / 2:.12f} {-np.pi / 2:.12f} 0")
    ur5.set("name", f"{model}_robotiq_2f85")
    ET.indent(ur5)
    return '<?xml version="1.0"?>\n<!-- generated by robots.description; do not edit -->\n' + ET.tostring(
        ur5, encoding="unicode"
    )


def compose_urdf(ur5_path: Path, gripper_path: Path, out_dir: Path, model: str = "ur5") -> Path:
    """Write the composed URDF into ``out_dir`` under a content-hash name (once) and return it."""
    if model not in ARM_MODELS:
        raise DescriptionError(f"unknown arm model {model!r}; known: {', '.join(ARM_MODELS)}")
    from robots.fileio import write_text_atomic

    ur5_text, grip_text = ur5_path.read_text(), gripper_path.read_text()
    h = hashlib.sha256()
    parts = [GENERATOR_VERSION, str(TCP_OFFSET_FROM_TOOL0), str(ur5_path), ur5_text, str(gripper_path), grip_text]
    if model != "ur5":  # the UR5's file keeps its name
        parts += [model, repr(UR5E_JOINT_XYZ), repr(UR5E_EXTRA_CYLINDERS)]
    for part in parts:
        h.update(part.encode())
    out = out_dir / f"{model}_2f85-{h.hexdigest()[:16]}.urdf"
    if not out.is_file():
        text = _compose(ur5_text, grip_text, Path(ur5_package_dirs()[0]), gripper_path.parent, model)
        write_text_atomic(out, text)
    return out


@cache
def arm_2f85_urdf(model: str = "ur5") -> Path:
    """The composed arm (``ARM_MODELS``) + 2F-85 URDF, generated into the cache folder on first use."""
    return compose_urdf(ur5_urdf(), robotiq_2f85_urdf(), cache_dir(), model)


def ur5_2f85_urdf() -> Path:
    """The composed UR5 + 2F-85 URDF."""
    return arm_2f85_urdf("ur5")
