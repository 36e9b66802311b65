"""Named object sets for experiments: fixed lists of objects of one library, so that a run says
``--object-set ycb-train`` instead of a list of names, and two runs on the same set compare.

Pure data (no simulator import), so config validation can check a name cheaply.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ObjectSet:
    name: str
    library: str  # an object library of robots.sim.objects: "ycb", "procedural", "primitives"
    names: tuple[str, ...]
    description: str


# The YCB objects (of ../shared/ycb) of the first training dataset's train split that were used (not
# skipped as too large or not watertight). Fixed, so that runs on this set compare across weights;
# a later dataset that repairs more meshes adds objects to each split but moves none between them.
# A test keeps this inside the train split of cell/scoring/weights/dataset-manifest.json (and the
# novel set inside its test split).
_YCB_TRAIN = (
    "a_cups",
    "a_lego_duplo",
    "a_marbles",
    "apple",
    "b_cups",
    "b_marbles",
    "b_toy_airplane",
    "banana",
    "bleach_cleanser",
    "c_lego_duplo",
    "c_toy_airplane",
    "chain",
    "cracker_box",
    "d_lego_duplo",
    "dice",
    "f_cups",
    "f_lego_duplo",
    "flat_screwdriver",
    "foam_brick",
    "fork",
    "g_lego_duplo",
    "h_cups",
    "hammer",
    "large_marker",
    "medium_clamp",
    "orange",
    "plate",
    "plum",
    "potted_meat_can",
    "racquetball",
    "skillet_lid",
    "sugar_box",
)

# The YCB objects of the same dataset's test split: never seen in training.
_YCB_NOVEL = (
    "b_colored_wood_blocks",
    "b_lego_duplo",
    "c_cups",
    "d_toy_airplane",
    "e_cups",
    "e_toy_airplane",
    "phillips_screwdriver",
    "rubiks_cube",
    "tennis_ball",
)

# The paper's Set 1 / Set 2 procedure (cell.experiment.object_selection) applied to single-object
# trials of the 41 objects above (3 trials each, seed 300, all five scorers with the shipped weights):
#   cell run --protocol single --rounds 123 --seed 300 --objects-dir ../shared/ycb \
#     --object-names <ycb-train,ycb-novel> --scorer pointnetgpd-2,pointnetgpd-3,gpd,antipodal,random --out R
#   cell report R --sets 8
# Set 1: grasped in every trial by every scorer (18 objects were; the first 8 by name).
# Set 2: the 8 hardest that every scorer still grasped at least once (none at 100% for all).
_YCB_SET1 = (
    "a_cups",
    "a_lego_duplo",
    "b_colored_wood_blocks",
    "b_lego_duplo",
    "banana",
    "c_lego_duplo",
    "c_toy_airplane",
    "d_toy_airplane",
)
_YCB_SET2 = (
    "f_cups",
    "rubiks_cube",
    "c_cups",
    "b_toy_airplane",
    "apple",
    "foam_brick",
    "h_cups",
    "large_marker",
)

OBJECT_SETS: dict[str, ObjectSet] = {
    s.name: s
    for s in (
        ObjectSet("ycb-train", "ycb", _YCB_TRAIN, "YCB objects in the training split of the shipped weights (32)"),
        ObjectSet("ycb-novel", "ycb", _YCB_NOVEL, "YCB objects of the dataset's test split, unseen in training (9)"),
        ObjectSet("ycb-set1", "ycb", _YCB_SET1, "8 YCB objects every scorer grasped in every isolated trial (Set 1)"),
        ObjectSet("ycb-set2", "ycb", _YCB_SET2, "8 harder YCB objects every scorer grasped at least once (Set 2)"),
    )
}


class UnknownObjectSetError(ValueError):
    pass


def get_object_set(name: str) -> ObjectSet:
    try:
        return OBJECT_SETS[name]
    except KeyError:
        raise UnknownObjectSetError(
            f"unknown named object set {name!r}; known sets: {', '.join(OBJECT_SETS)}"
        ) from None
