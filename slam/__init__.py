"""Key frames, place recognition, loop verification and a GTSAM pose graph.

from slam import run_log, write_outputs, Vocabulary
result, slam = run_log("LOGDIR", read_tum("traj.tum"))    # batch over a flight log
write_outputs(result, slam, "traj_slam.tum")

live = LoopClosingSlam(rig, Vocabulary.default())         # live: frame by frame
T_world_body = live.process(t_ns, left, right, T_world_body_vio, T_prev_cur, cov_rel)
"""

from slam.backend import PoseGraph
from slam.config import SlamConfig
from slam.correction import LiveCorrector, correct_trajectory, keyframe_corrections
from slam.features import StereoRig
from slam.metrics import ate_rmse_m, precision_recall
from slam.runner import live_iter, load_vio_states, run_log, stereo_rig, training_images, write_outputs
from slam.system import LoopClosingSlam, SlamResult, max_correction
from slam.verification import LoopMeasurement, PnpVerifier
from slam.vocabulary import Vocabulary, train_vocabulary

__all__ = [
    "LiveCorrector",
    "LoopClosingSlam",
    "LoopMeasurement",
    "PnpVerifier",
    "PoseGraph",
    "SlamConfig",
    "SlamResult",
    "StereoRig",
    "Vocabulary",
    "ate_rmse_m",
    "correct_trajectory",
    "keyframe_corrections",
    "live_iter",
    "load_vio_states",
    "max_correction",
    "precision_recall",
    "run_log",
    "stereo_rig",
    "train_vocabulary",
    "training_images",
    "write_outputs",
]
