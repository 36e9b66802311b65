"""Entity paths and timelines of a cell recording, in one place: the writer (``rerun_log``), its
layout (``blueprint``), the experiment's simulator log (``cell.experiment.sim.scene_log``) and the
reader (``cell.replay.rrd``) all name them from here.

Everything the simulator alone knows (object meshes and poses, the bin, the ground-truth label)
lies under ``sim/``; a recording made on hardware has no ``sim/`` entity.
"""

from __future__ import annotations

# timelines
SIM_TIME = "sim_time"  # the backend's clock, seconds; each round after the previous one (RerunLog.stamp)
ATTEMPT = "attempt"  # grasp attempt number within its round
ROUND = "round"  # round index within the run
TIMELINES = (SIM_TIME, ATTEMPT, ROUND)

ROBOT = "robot"  # the URDF is logged under robot/<urdf name>/...; joints at robot/joint_transforms
ROBOT_JOINTS = "robot/joint_transforms"
COLLISION_GEOMETRIES = "collision_geometries"  # the URDF loader's name for a robot's collision meshes

CAMERA = "camera"
CAMERA_RGB = "camera/rgb"
CAMERA_DEPTH = "camera/depth"
CLOUD = "perception/cloud"
SCENE_CLOUD = "perception/scene"
CANDIDATES = "grasps/candidates"
CANDIDATE_ORIGINS = "grasps/candidate_origins"
CHOSEN = "grasps/chosen"
PLANNED = "motion/planned"
EXECUTED = "motion/executed"

STATE_ENTITY = "fsm/state"
TRANSITION_ENTITY = "fsm/transitions"
TIMELINE_FSM = "timeline/fsm"  # StateChange: the FSM state, for the state-timeline view
TIMELINE_VERIFY = "timeline/verify"  # StateChange: VERIFY's verdict of the attempt, until the next grasp

ATTEMPT_ENTITY = "attempts/row"  # each attempt as JSON (read back by ``cell replay``; not shown)
ROUND_ENTITY = "rounds/row"  # each round as JSON (idem)
VIEW_ENTITY = "view/eye"  # the 3D view's eye for this cell as JSON (static; read back by ``layout_for``)
ATTEMPT_LOG = "attempts/log"  # each attempt as one readable line
ATTEMPT_TABLE = "attempts/table"  # the round's attempts so far as a Markdown table
ROUND_LOG = "rounds/log"  # each round as one readable line
METRICS = "metrics"

SIM = "sim"  # the simulator's truth: never written on hardware
SIM_OBJECTS = "sim/objects"  # sim/objects/<name>: mesh once per round, pose at every state change
SIM_BIN = "sim/bin"
SIM_TABLE = "sim/table"
SIM_TRUTH_LOG = "sim/truth/log"  # the ground-truth label next to VERIFY's, one line per attempt
SIM_TRUTH_TIMELINE = "sim/truth/label"  # StateChange: the label, for the state-timeline view
SIM_TRUTH_SCALAR = "sim/truth/ground_truth_success"
