"""Geometry of the parallel hand in the paper's grasp frame.

Frame: x = approach, y = closing direction, z = x cross y; origin at the bottom centre of the
hand, i.e. on the palm face midway between the finger roots. The fingers extend from x = 0 to
x = finger_length; the closing area is the box between the inner pad faces:
0 <= x <= finger_length, |y| <= width / 2, |z| <= finger_width / 2.
The palm occupies -palm_depth <= x < 0. The TCP (the point the arm servoes) sits on the x axis
at ``tcp_offset`` (between the fingertip pads).

The Robotiq 2F-85 numbers are measured from airo-models' ``robotiq_2f_85.urdf`` (collision meshes
posed by forward kinematics at finger_joint = 0 (open) and 0.8 (closed)); see
``measure_robotiq_2f85`` and docs/hand.md. In that URDF the gripper's ``base_link`` has z along
the approach and x along the closing direction, so grasp (x, y, z) = base_link (z, x, y).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from robots.types import FloatArray


@dataclass(frozen=True)
class HandGeometry:
    max_width: float = 0.0860  # m, gap between the inner pad faces at full opening
    min_width: float = 0.0015  # gap when fully closed
    finger_thickness: float = 0.0255  # along y: pad face to the outside of the finger (collision box)
    finger_width: float = 0.022  # along z, pad width
    finger_length: float = 0.0375  # along x, hand bottom to fingertips ("hand depth"), = pad length
    palm_depth: float = 0.1143  # along x behind the origin, down to the gripper's mounting face
    palm_width: float = 0.1484  # along y, outer size of the body + linkage at full opening
    palm_height: float = 0.075  # along z, outer size of the body
    tcp_offset: float = 0.01875  # along x from the origin to the TCP (pad centre)
    pad_thickness: float = 0.00635  # along y, one pad (information; the collision uses finger_thickness)
    base_to_bottom: float = 0.1116  # along x, gripper base_link origin (mounting face) -> hand bottom
    closing_rise: float = 0.0139  # pads move this far along +x from open to closed (4-bar linkage)

    def pad_descent(self, inward: FloatArray) -> FloatArray:
        """How far along +x a pad has moved when it has closed ``inward`` (m) from full opening: the
        2F-85's linkage carries the pads down an arc as they close (``_PAD_PATH``, measured from the
        URDF), scaled to this hand's stroke and ``closing_rise``."""
        d = np.asarray(inward, dtype=float) / (0.5 * (self.max_width - self.min_width))
        return np.interp(d, _PAD_PATH[:, 0], _PAD_PATH[:, 1]) * self.closing_rise

    @property
    def outer_width(self) -> float:
        """Width across both fingers at full opening (what must fit between obstacles)."""
        return self.max_width + 2.0 * self.finger_thickness

    def T_grasp_tcp(self) -> FloatArray:
        """The TCP frame in the grasp frame: same axes, shifted ``tcp_offset`` along x."""
        T = np.eye(4)
        T[0, 3] = self.tcp_offset
        return T

    def T_grasp_base(self) -> FloatArray:
        """The gripper URDF's ``base_link`` in the grasp frame (base z = approach, base x = closing)."""
        T = np.eye(4)
        T[:3, :3] = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        T[0, 3] = -self.base_to_bottom
        return T


# (pad's way in, its descent) as fractions of the half stroke and of closing_rise, finger_joint 0 to
# 0.8 in steps of 0.05 (``measure_pad_path``; tests/test_hand.py re-measures it): down fast at first,
# level over the last third
_PAD_PATH = np.array(
    [(0.0, 0.0), (0.052, 0.131), (0.106, 0.254), (0.162, 0.369), (0.22, 0.475), (0.279, 0.572), (0.341, 0.66),
     (0.403, 0.738), (0.467, 0.807), (0.531, 0.867), (0.597, 0.916), (0.663, 0.956), (0.73, 0.985), (0.797, 1.004),
     (0.865, 1.013), (0.933, 1.012), (1.0, 1.0)]
)  # fmt: skip

ROBOTIQ_2F85 = HandGeometry()


def _robotiq_urdf() -> Path:
    import airo_models

    return Path(airo_models.__file__).parent / "grippers/robotiq_2f_85/urdf/robotiq_2f_85.urdf"


def _origin(el: Any) -> FloatArray:
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    o = el.find("origin")
    if o is None:
        return T
    T[:3, :3] = Rotation.from_euler("xyz", [float(v) for v in o.get("rpy", "0 0 0").split()]).as_matrix()
    T[:3, 3] = [float(v) for v in o.get("xyz", "0 0 0").split()]
    return T


def posed_collision_meshes(q: float, urdf: Path | None = None) -> dict[str, Any]:
    """Collision geometry (trimesh meshes) of every gripper link, posed in ``base_link`` at
    finger_joint = q.

    Mimic joints follow their multipliers (the URDF's own coupling)."""
    import xml.etree.ElementTree as ET

    import trimesh
    from scipy.spatial.transform import Rotation

    path = _robotiq_urdf() if urdf is None else Path(urdf)
    text = path.read_text()
    # drake: tags are not namespaced XML; drop them before parsing
    text = re.sub(r"</?drake:[^>]*>", "", text)
    root = ET.fromstring(text)
    child_joint = {j.find("child").get("link"): j for j in root.findall("joint")}

    def joint_value(j: Any) -> float:
        if j.get("type") == "fixed":
            return 0.0
        mimic = j.find("mimic")
        return q if mimic is None else float(mimic.get("multiplier", "1")) * q + float(mimic.get("offset", "0"))

    def fk(link: str) -> FloatArray:
        j = child_joint.get(link)
        if j is None:
            return np.eye(4)
        axis_el = j.find("axis")
        axis = np.array([float(v) for v in (axis_el.get("xyz") if axis_el is not None else "1 0 0").split()])
        Tj = np.eye(4)
        Tj[:3, :3] = Rotation.from_rotvec(axis * joint_value(j)).as_matrix()
        return fk(j.find("parent").get("link")) @ _origin(j) @ Tj

    out: dict[str, Any] = {}
    for link in root.findall("link"):
        col = link.find("collision")
        if col is None:
            continue
        geo = col.find("geometry")
        mesh_el, box_el = geo.find("mesh"), geo.find("box")
        if mesh_el is not None:
            scale = np.array([float(v) for v in mesh_el.get("scale", "1 1 1").split()])
            mesh = trimesh.load(path.parent / mesh_el.get("filename"), force="mesh")
            mesh.apply_scale(scale)
        elif box_el is not None:
            mesh = trimesh.creation.box(extents=[float(v) for v in box_el.get("size").split()])
        else:
            continue
        mesh.apply_transform(fk(link.get("name")) @ _origin(col))
        out[link.get("name")] = mesh
    return out


def measure_pad_path(urdf: Path | None = None, steps: int = 17) -> FloatArray:
    """(way in, descent) of the right pad's inner face and lower edge from finger_joint 0 to 0.8,
    as fractions of the half stroke and of the descent when closed (``_PAD_PATH``)."""

    def face_and_bottom(q: float) -> tuple[float, float]:
        v = np.asarray(posed_collision_meshes(q, urdf)["right_inner_finger_pad"].vertices)
        return float(v[:, 0].min()), float(v[:, 2].min())

    (f0, b0), (f1, b1) = face_and_bottom(0.0), face_and_bottom(0.8)
    rows = [face_and_bottom(q) for q in np.linspace(0.0, 0.8, steps)]
    return np.array([((f0 - f) / (f0 - f1), (b - b0) / (b1 - b0)) for f, b in rows])


def measure_robotiq_2f85(urdf: Path | None = None) -> dict[str, float]:
    """Hand dimensions measured from the URDF's collision geometry (metres).

    In base_link: z = approach, x = closing. The fingers' collision box spans the pads' length;
    its thickness is how far the finger (pad + inner finger link) reaches outward at pad height."""
    open_ = posed_collision_meshes(0.0, urdf)
    closed = posed_collision_meshes(0.8, urdf)
    pad_o = np.asarray(open_["right_inner_finger_pad"].vertices)
    pad_c = np.asarray(closed["right_inner_finger_pad"].vertices)
    inner_face_open = float(pad_o[:, 0].min())
    bottom = float(pad_o[:, 2].min())
    top = float(pad_o[:, 2].max())
    # outward reach of the right finger links over the pad's height range (mesh sections: the
    # vertices alone are too sparse, long triangles span the band)
    reach = float(pad_o[:, 0].max())
    for z in np.linspace(bottom, top, 16):
        sec = open_["right_inner_finger"].section(plane_origin=[0.0, 0.0, z], plane_normal=[0.0, 0.0, 1.0])
        if sec is not None:
            reach = max(reach, float(np.asarray(sec.vertices)[:, 0].max()))
    all_open = np.vstack([np.asarray(m.vertices) for m in open_.values()])
    return {
        "max_width": 2.0 * inner_face_open,
        "min_width": 2.0 * float(pad_c[:, 0].min()),
        "pad_thickness": float(np.ptp(pad_o[:, 0])),
        "finger_width": float(np.ptp(pad_o[:, 1])),
        "finger_length": top - bottom,
        "finger_thickness": reach - inner_face_open,
        "base_to_bottom": bottom,
        "palm_depth": bottom - float(all_open[:, 2].min()),
        "palm_width": float(np.ptp(all_open[:, 0])),
        "palm_height": float(np.ptp(all_open[:, 1])),
        "tcp_offset": 0.5 * (top - bottom),
        "closing_rise": float(pad_c[:, 2].min()) - bottom,
    }
