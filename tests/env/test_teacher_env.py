"""The teacher env on the synthetic Oli dataset: builds, resets, and a 50-step random rollout keeps
observations, rewards and commands where they should be."""

from __future__ import annotations

import pytest
import torch
from mjlab.envs import ManagerBasedRlEnv

from cwi.env.commands import GOAL_FIELDS
from cwi.env.rewards import PAPER_REWARD_TERMS
from cwi.env.teacher import (
  LOCO_COMMAND,
  UPPER_COMMAND,
  UpperReferenceCommand,
  make_teacher_env_cfg,
  tri_keypoint_term,
  upper_dof_pos_term,
  upper_keypoints_b,
)
from cwi.robots import get_robot
from cwi.robots.spec import UPPER_KEY_ROLES

NUM_ENVS = 4
STEPS = 50


@pytest.fixture(scope="module")
def env(oli_dataset):
  dataset = oli_dataset
  env = ManagerBasedRlEnv(make_teacher_env_cfg("oli", dataset, NUM_ENVS), device="cpu")
  yield env
  env.close()


def test_teacher_env_random_rollout(env: ManagerBasedRlEnv) -> None:
  spec = get_robot("oli")
  n, j = NUM_ENVS, spec.num_actions
  assert env.action_manager.get_term("joint_pos").target_names == list(spec.joint_names)
  upper: UpperReferenceCommand = env.command_manager.get_term(UPPER_COMMAND)
  k = len(spec.upper_key_bodies)
  # proprio (ang vel 3, gravity 3, q, qd, last action) + goal 4 + reference q_u and K_u keypoints.
  teacher_dim = 3 + 3 + 3 * j + len(GOAL_FIELDS) + len(spec.upper_joints) + k * 9
  obs, _ = env.reset()
  assert obs["teacher"].shape == (n, teacher_dim)
  assert obs["critic"].shape == (n, teacher_dim + 3)

  ranges = spec.command_ranges
  box = torch.tensor([getattr(ranges, f) for f in GOAL_FIELDS])
  max_reward = sum(t.weight for t in PAPER_REWARD_TERMS if t.group != "style") * env.step_dt
  frame = upper.frame.clone()
  advanced = 0
  for _ in range(STEPS):
    action = torch.rand(n, j) * 2.0 - 1.0
    obs, reward, terminated, time_out, _ = env.step(action)
    for group in ("teacher", "critic"):
      assert torch.isfinite(obs[group]).all(), group
    assert reward.shape == (n,) and torch.isfinite(reward).all()
    assert (reward <= max_reward + 1e-6).all() and (reward > -1.0).all()
    goal = env.command_manager.get_command(LOCO_COMMAND)
    assert ((goal >= box[:, 0] - 1e-6) & (goal <= box[:, 1] + 1e-6)).all()
    loco = env.command_manager.get_term(LOCO_COMMAND)
    assert (goal[loco.zero_velocity, :3] == 0.0).all()
    # Within a clip and an episode the reference moves exactly one frame per step.
    done = terminated | time_out
    same_clip = upper.reference.clip_end[frame] > frame + 1
    keep = ~done & same_clip
    assert torch.equal(upper.frame[keep], frame[keep] + 1)
    advanced += int(keep.sum())
    assert (upper.frame < upper.reference.num_frames).all()
    frame = upper.frame.clone()
    # The teacher sees the reference at the current frame.
    ref = upper.reference.frames(upper.frame)
    expected = torch.cat([ref["joint_pos"], ref["body_keypoints"].reshape(n, -1)], dim=-1)
    assert torch.allclose(obs["teacher"][:, -expected.shape[1] :], expected)
  assert advanced > STEPS * n // 2


def test_robot_at_the_reference_pose_matches_its_keypoints(env: ManagerBasedRlEnv) -> None:
  # Base-frame K_u keypoints depend on q_u only, so a robot with q_u = q_ref must reproduce the
  # library's keypoints (float16 storage: under 2 mm) and score ~1 on both upper terms.
  spec = get_robot("oli")
  env.reset()
  robot = env.scene["robot"]
  upper: UpperReferenceCommand = env.command_manager.get_term(UPPER_COMMAND)
  joint_ids = torch.tensor([robot.joint_names.index(name) for name in spec.upper_joints])
  q_ref = upper.ref["joint_pos"]
  robot.write_joint_state_to_sim(q_ref, torch.zeros_like(q_ref), joint_ids=joint_ids)
  env.sim.forward()
  body_ids, _ = robot.find_bodies(
    [spec.upper_key_bodies[r] for r in UPPER_KEY_ROLES], preserve_order=True
  )
  points = upper_keypoints_b(robot, body_ids, upper.reference.key_keypoint_offsets)
  assert (points - upper.ref["body_keypoints"]).norm(dim=-1).max() < 2e-3
  # The reward terms with the entity cfgs as the reward manager resolved them.
  rewards = env.reward_manager
  key_bodies = rewards.get_term_cfg("tri_keypoint_pos").params["asset_cfg"]
  upper_joints = rewards.get_term_cfg("upper_dof_pos").params["asset_cfg"]
  assert list(key_bodies.body_ids) == body_ids
  ones = torch.ones(NUM_ENVS)
  assert torch.allclose(tri_keypoint_term(env, key_bodies), ones, atol=1e-3)
  assert torch.allclose(upper_dof_pos_term(env, upper_joints), ones, atol=1e-4)


def test_reference_past_its_clip_end_draws_a_new_start(env: ManagerBasedRlEnv) -> None:
  env.reset()
  torch.manual_seed(0)
  upper: UpperReferenceCommand = env.command_manager.get_term(UPPER_COMMAND)
  last = upper.reference.clip_end[upper.frame] - 1
  upper.frame[:] = last
  env.step(torch.zeros(NUM_ENVS, env.action_manager.total_action_dim))
  assert not torch.equal(upper.frame, last)
  assert ((upper.frame >= 0) & (upper.frame < upper.reference.num_frames)).all()


def test_adaptive_start_frames_count_falls(env: ManagerBasedRlEnv) -> None:
  # Every env "falls" every step (the fall height is raised above the robot), so with adaptive
  # sampling the failure averages grow. The shared env is put back afterwards.
  upper: UpperReferenceCommand = env.command_manager.get_term(UPPER_COMMAND)
  fall = env.termination_manager.get_term_cfg("fall")
  height = fall.params["minimum_height"]
  env.reset()
  uniform_entropy = upper.sampler.entropy()
  upper.cfg.adaptive, fall.params["minimum_height"] = True, 10.0
  try:
    for _ in range(3):
      _, _, terminated, _, _ = env.step(torch.zeros(NUM_ENVS, env.action_manager.total_action_dim))
      assert terminated.all()
    assert upper.sampler.failed.sum() > 0.0
    assert upper.sampler.entropy() < uniform_entropy
  finally:
    upper.cfg.adaptive, fall.params["minimum_height"] = False, height
    env.reset()
