"""`cell bench dataset`: grasp-dataset generation speed on one core.

Rows: Q_fc + Q_gws scoring of sampled contact pairs (grasps scored per second per core), the
fcl hand collision check (approach + closing) per candidate, and rendered clouds per second
(one 640 x 480 noisy depth view -> object-frame cloud, TinyRenderer). Objects: a primitive box,
a 96-section cylinder and, where ../shared/ycb (or $CELL_YCB_DIR) exists, the YCB banana
(16k-face scan).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import trimesh

from cell.bench.timing import best_time


def _ycb_banana() -> Path | None:
    env = os.environ.get("CELL_YCB_DIR")
    for d in ([Path(env)] if env else []) + [Path(__file__).resolve().parents[2].parent / "shared" / "ycb"]:
        if (d / "banana.urdf").is_file():
            return d / "banana.urdf"
    return None


def run(n: int = 2000, views: int = 5, repeats: int = 3) -> str:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    from cell.config.dataset import DatasetConfig
    from cell.dataset.mesh import MeshQuery, load_object_mesh, prepare_mesh
    from cell.dataset.quality import score_contacts
    from cell.dataset.render import ObjectRenderer
    from cell.dataset.sampling import HandCollision, sample_candidates
    from cell.grasping.hand import ROBOTIQ_2F85 as hand

    cfg = DatasetConfig()
    meshes: list[tuple[str, trimesh.Trimesh]] = [
        ("box 40x50x30", trimesh.creation.box(extents=[0.04, 0.05, 0.03])),
        ("cylinder r20", trimesh.creation.cylinder(radius=0.02, height=0.08, sections=96)),
    ]
    banana = _ycb_banana()
    if banana is not None:
        meshes.append(("ycb banana", prepare_mesh(load_object_mesh(banana), hand)))
    lines = [
        f"grasp dataset generation, one process (threads 1); {n} candidates, best of {repeats}",
        "",
        f"{'object':14s} {'faces':>6s} {'scored/s':>9s} {'collision/s':>11s} {'clouds/s':>9s} {'pts/view':>9s}",
    ]
    with ObjectRenderer(cfg.camera) as renderer:
        for name, mesh in meshes:
            q = MeshQuery.build(mesh, cfg.normal_smoothing_radius)
            c = sample_candidates(
                q,
                n,
                1,
                np.random.default_rng(0),
                hand,
                cone_deg=cfg.contact_cone_deg,
                contact_depth=cfg.contact_depth,
                gammas=cfg.gammas,
            )
            t_score = best_time(lambda c=c, q=q: score_contacts(q, c.p1, c.p2, c.n1, c.n2), repeats)
            coll = HandCollision(q, hand)
            m = min(len(c), 300)

            def check(c=c, coll=coll, m=m) -> None:  # type: ignore[no-untyped-def]
                for i in range(m):
                    coll.collides(
                        c.T[i],
                        float(c.width[i]),
                        cfg.approach_distance,
                        cfg.approach_steps,
                        cfg.closing_clearance,
                        depth=cfg.contact_depth[0],
                    )

            t_coll = best_time(check, 1)
            renderer.set_mesh(mesh)
            rng = np.random.default_rng(0)
            from cell.dataset.render import view_poses

            poses = view_poses(
                np.asarray(mesh.bounding_box.centroid), views, rng, cfg.view_distance, cfg.view_elevation_deg
            )
            pts: list[int] = []

            def render(poses=poses, rng=rng, pts=pts) -> None:  # type: ignore[no-untyped-def]
                pts.clear()
                for eye, target in poses:
                    pts.append(len(renderer.cloud(eye, target, rng)))

            t_render = best_time(render, repeats)
            lines.append(
                f"{name:14s} {len(mesh.faces):6d} {len(c) / t_score:9.0f} {m / t_coll:11.0f} "
                f"{views / t_render:9.1f} {int(np.mean(pts)):9d}"
            )
    if banana is None:
        lines.append("(YCB not found: set CELL_YCB_DIR for the scan row)")
    return "\n".join(lines)


if __name__ == "__main__":
    print(run())
