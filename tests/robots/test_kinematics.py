"""Batched forward kinematics (numpy and torch) against MuJoCo's own, and the ancestor mask."""

import mujoco
import numpy as np
import pytest
import torch

from cwi.robots import get_robot
from cwi.robots.kinematics import KinematicTree, RobotKinematics


@pytest.mark.parametrize("backend", ["torch", "numpy"])
@pytest.mark.parametrize("robot", ["oli", "g1"])
def test_forward_kinematics_matches_mujoco(robot: str, backend: str) -> None:
  model = get_robot(robot).compile_raw_model()
  data = mujoco.MjData(model)
  tree = KinematicTree(model)
  kin = RobotKinematics(model, torch.float64) if backend == "torch" else tree
  rng = np.random.default_rng(0)
  n = 6
  q = rng.uniform(tree.joint_lower, tree.joint_upper, (n, kin.num_joints))
  root_pos = rng.normal(size=(n, 3))
  quat = rng.normal(size=(n, 4))
  quat /= np.linalg.norm(quat, axis=1, keepdims=True)
  root_rot = np.zeros((n, 9))
  for i in range(n):
    mujoco.mju_quat2Mat(root_rot[i], quat[i])
  inputs = (root_pos, root_rot.reshape(n, 3, 3), q)
  if backend == "torch":
    pos, rot = (x.numpy() for x in kin.forward(*(torch.tensor(x) for x in inputs)))
  else:
    pos, rot = tree.forward(*inputs)
  for i in range(n):
    data.qpos[:3], data.qpos[3:7], data.qpos[7:] = root_pos[i], quat[i], q[i]
    mujoco.mj_kinematics(model, data)
    np.testing.assert_allclose(pos[i], data.xpos[1:], atol=1e-12)
    np.testing.assert_allclose(rot[i].reshape(-1, 9), data.xmat[1:], atol=1e-12)


def test_ancestor_mask_follows_the_tree() -> None:
  kin = RobotKinematics(get_robot("oli").compile_raw_model())
  mask = kin.ancestor_mask.numpy()
  knee = kin.joint_names.index("left_knee_joint")
  assert mask[kin.body_index("left_ankle_roll_link"), knee]
  assert not mask[kin.body_index("right_ankle_roll_link"), knee]
  assert not mask[kin.body_index("base_link")].any()
  elbow = kin.joint_names.index("left_elbow_joint")
  assert mask[kin.body_index("left_hand_manip"), elbow]
