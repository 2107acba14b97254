"""Reference check: a human motion made from the robot's own trajectory retargets back to it."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cwi.retarget.pipeline import RetargetPipeline

from .robot_motion import human_from_robot, standing_upper_body_trajectory

# Rotations about the forearm can be shared between shoulder yaw and wrist yaw/roll when the
# elbow is nearly straight; the hand pose fixes only their sum, so those joints are not compared.
FOREARM_TWIST = ("shoulder_yaw", "wrist_yaw", "wrist_roll")


@pytest.fixture(scope="module", params=["oli", "g1"])
def roundtrip(request):
  pipeline = RetargetPipeline(request.param)
  truth = standing_upper_body_trajectory(pipeline.points, frames=150, fps=50.0)
  clip = pipeline.retarget(human_from_robot(pipeline.points, *truth, fps=50.0))
  return pipeline, truth, clip


def test_key_points_and_hands_come_back(roundtrip) -> None:
  pipeline, truth, clip = roundtrip
  solver = pipeline.solver
  got = solver._evaluate(clip.body_pos_w[:, 0], clip.body_rot_w[:, 0], clip.joint_pos)[2]
  want = solver._evaluate(*truth)[2]
  error = np.linalg.norm(got - want, axis=-1)[:, : solver.num_key]
  assert error.mean() < 0.003 and error.max() < 0.012, (error.mean(), error.max())
  hands = solver._hand_frames(clip.body_rot_w)
  true_hands = solver._hand_frames(pipeline.points.forward(*truth)[1])
  angle = Rotation.from_matrix((hands @ np.swapaxes(true_hands, -1, -2)).reshape(-1, 3, 3))
  assert angle.magnitude().max() < 0.03


def test_joint_angles_come_back(roundtrip) -> None:
  pipeline, truth, clip = roundtrip
  names = pipeline.points.kinematics.joint_names
  compared = [i for i, n in enumerate(names) if not any(p in n for p in FOREARM_TWIST)]
  error = np.abs(clip.joint_pos - truth[2])[:, compared]
  assert error.mean() < 0.01 and error.max() < 0.06, (error.mean(), error.max())
  assert clip.quality["joint_limit_violations"] == 0
  assert clip.quality["foot_penetration_mm"] == 0.0
  assert clip.quality["stance_sole_height_max_mm"] < 1.0
  assert clip.quality["foot_skating_mm_per_step"] < 0.1
