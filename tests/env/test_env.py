"""The Oli student task env (it computes every group but `student_joint`) on the synthetic dataset,
exact (no randomisation): observation groups by term and content, a 50-step random rollout,
episodes that start where the data says, the reference and the hands at the reference pose,
terminations and metrics as mjlab logs them."""

from __future__ import annotations

import math

import pytest
import torch
from mjlab.managers.scene_entity_config import SceneEntityCfg
from mjlab.utils.lab_api.math import matrix_from_quat

from cwi.datasets.lower import AMP_WINDOW, KINDS
from cwi.env import mdp
from cwi.env.commands import (
  GOAL_FIELDS,
  HEAD_COMMAND,
  LOCO_COMMAND,
  UPPER_COMMAND,
  UpperReferenceCommand,
)
from cwi.env.grouped import CwiRlEnv
from cwi.env.reference import rot6d_to_matrix_torch
from cwi.env.rewards import PAPER_REWARD_TERMS
from cwi.robots import get_robot
from cwi.robots.spec import UPPER_KEY_ROLES
from cwi.tasks.env_cfg import STUDENT_HISTORY

NUM_ENVS = 4
STEPS = 50
SPEC = get_robot("oli")
PROPRIO = ("base_ang_vel", "projected_gravity", "joint_pos", "joint_vel", "last_action")
PRIVILEGED = (
  "base_lin_vel",
  "foot_contact",
  "base_height",
  "foot_friction",
  "base_mass_ratio",
  "base_com_offset",
)
PROPRIO_DIM = 3 + 3 + 3 * SPEC.num_actions  # 99 for Oli
M_U_DIM = 17 + 8 * 3 + 8 * 6 + 8 * 9 + 18  # q_u, K_u pos / rot6d / keypoints, hand keypoints


@pytest.fixture(scope="module")
def env(oli_dataset, exact_cfg):
  env = CwiRlEnv(exact_cfg("oli", "student", oli_dataset, NUM_ENVS), device="cpu")
  yield env
  env.close()


def _upper(env: CwiRlEnv) -> UpperReferenceCommand:
  return env.command_manager.get_term(UPPER_COMMAND)


def _slice(env: CwiRlEnv, obs: dict, group: str, term: str) -> torch.Tensor:
  names = env.observation_manager.active_terms[group]
  dims = [math.prod(d) for d in env.observation_manager.group_obs_term_dim[group]]
  start = sum(dims[: names.index(term)])
  return obs[group][:, start : start + dims[names.index(term)]]


def test_groups_hold_exactly_their_terms(env: CwiRlEnv) -> None:
  terms = env.observation_manager.active_terms
  assert set(terms) == {"teacher", "critic", "student", "amp", "amp_cond"}
  goal = ("loco_command", "head_command")
  assert terms["teacher"] == [*PROPRIO, *PRIVILEGED, *goal, "upper_reference"]
  assert terms["critic"] == terms["teacher"]
  # The deployable student: proprioception, the two hand keypoints and the commands, nothing
  # privileged and no upper joint targets.
  assert terms["student"] == [*PROPRIO, "hand_keypoints", *goal]
  dims = env.observation_manager.group_obs_dim
  privileged_dim = 3 + 2 + 1 + 1 + 1 + 3
  assert dims["teacher"] == (PROPRIO_DIM + privileged_dim + 4 + 2 + M_U_DIM,)
  assert dims["student"] == (PROPRIO_DIM * STUDENT_HISTORY + 18 + 4 + 2,)
  assert dims["amp_cond"] == (1,)


def test_random_rollout(env: CwiRlEnv) -> None:
  n, j = NUM_ENVS, SPEC.num_actions
  torch.manual_seed(0)
  obs, _ = env.reset()
  upper = _upper(env)
  box = torch.tensor([getattr(SPEC.command_ranges, f) for f in GOAL_FIELDS])
  task_max = sum(t.weight for t in PAPER_REWARD_TERMS if t.group != "style") * env.step_dt
  frame, advanced = upper.frame.clone(), 0
  for _ in range(STEPS):
    obs, reward, terminated, time_out, extras = env.step(torch.rand(n, j) * 2.0 - 1.0)
    for group, value in obs.items():
      assert torch.isfinite(value).all(), group
    assert reward.shape == (n,) and (reward <= task_max + 1e-6).all() and (reward > -1.0).all()
    assert torch.allclose(extras["reward_groups"].sum(-1), reward, atol=1e-6)
    goal = env.command_manager.get_command(LOCO_COMMAND)
    assert ((goal >= box[:, 0] - 1e-6) & (goal <= box[:, 1] + 1e-6)).all()
    loco = env.command_manager.get_term(LOCO_COMMAND)
    assert (goal[loco.zero_velocity, :3] == 0.0).all()
    assert torch.equal(
      _slice(env, obs, "amp_cond", "zero_velocity")[:, 0] > 0.5, loco.zero_velocity
    )
    # Within a clip and an episode the reference moves exactly one frame per step.
    keep = ~(terminated | time_out) & (upper.reference.clip_end[frame] > frame + 1)
    assert torch.equal(upper.frame[keep], frame[keep] + 1)
    advanced += int(keep.sum())
    frame = upper.frame.clone()
    # The teacher sees the current frame's m_u, the student its hand keypoints.
    ref = upper.reference.frames(upper.frame)
    assert torch.allclose(_slice(env, obs, "teacher", "upper_reference")[:, :17], ref["joint_pos"])
    hands = ref["hand_keypoints"].reshape(n, -1)
    assert torch.allclose(_slice(env, obs, "teacher", "upper_reference")[:, -18:], hands)
    assert torch.allclose(_slice(env, obs, "student", "hand_keypoints"), hands)
    # The student's history is term-major, newest last: its newest joint_pos frame is the
    # critic's current one (no noise, no delay).
    history = _slice(env, obs, "student", "joint_pos").reshape(n, STUDENT_HISTORY, j)
    assert torch.allclose(history[:, -1], _slice(env, obs, "critic", "joint_pos"))
  assert advanced > STEPS * n // 2


def test_episodes_start_where_the_data_says(env: CwiRlEnv) -> None:
  torch.manual_seed(1)
  obs, _ = env.reset()
  upper = _upper(env)
  writer = upper.writer
  robot = env.scene["robot"]
  data = robot.data
  ids = lambda names: [robot.joint_names.index(n) for n in names]  # noqa: E731
  loco = env.command_manager.get_term(LOCO_COMMAND)
  assert torch.equal(writer.start_kind, loco.zero_velocity.long())
  for e in range(NUM_ENVS):
    lib = writer.libraries[KINDS[int(writer.start_kind[e])]]
    f = int(writer.start_frame[e])
    s = {k: v[f] for k, v in lib.fields.items()}
    assert torch.allclose(data.joint_pos[e, ids(SPEC.lower_joints)], s["joint_pos"], atol=1e-5)
    assert torch.allclose(data.joint_vel[e, ids(SPEC.lower_joints)], s["joint_vel"], atol=1e-5)
    soft = data.soft_joint_pos_limits[e, ids(SPEC.upper_joints)]
    q_u = torch.clamp(upper.ref["joint_pos"][e], soft[:, 0], soft[:, 1])
    assert torch.allclose(data.joint_pos[e, ids(SPEC.upper_joints)], q_u, atol=1e-5)
    head = env.command_manager.get_command(HEAD_COMMAND)[e]
    assert torch.allclose(data.joint_pos[e, ids(SPEC.head_joints)], head, atol=1e-5)
    base_z = data.root_link_pos_w[e, 2] - env.scene.env_origins[e, 2]
    assert torch.isclose(base_z, s["base_height"], atol=1e-5)
    # Roll and pitch from the data, any yaw: the base orientation in its heading frame matches.
    rot = matrix_from_quat(data.root_link_quat_w[e])
    yaw = torch.atan2(rot[1, 0], rot[0, 0])
    c, sn = torch.cos(yaw), torch.sin(yaw)
    heading = torch.tensor([[c, -sn, 0.0], [sn, c, 0.0], [0.0, 0.0, 1.0]])
    assert torch.allclose(heading.T @ rot, rot6d_to_matrix_torch(s["base_rot6d"]), atol=1e-5)
    assert torch.allclose(heading.T @ data.root_link_lin_vel_w[e], s["base_lin_vel"], atol=1e-4)
    assert torch.allclose(heading.T @ data.root_link_ang_vel_w[e], s["base_ang_vel"], atol=1e-4)
    # The AMP window at the start is the expert window ending at the start frame.
    window = obs["amp"][e].reshape(AMP_WINDOW, -1)
    expert = lib.stacked[f - AMP_WINDOW + 1 : f + 1]
    assert torch.allclose(window, expert, atol=2e-3), (window - expert).abs().max()
  # Nobody falls at step 0 (the mix of an M_l lower body and an M_u upper body is consistent).
  _, _, terminated, _, _ = env.step(torch.zeros(NUM_ENVS, SPEC.num_actions))
  assert not terminated.any()


def test_robot_at_the_reference_pose_matches_it(env: CwiRlEnv) -> None:
  # Base-frame K_u and hand keypoints depend on q_u only, so a robot with q_u = q_ref reproduces
  # the library's (float16 storage: under 2 mm) and scores ~1 on both upper terms.
  env.reset()
  robot = env.scene["robot"]
  upper = _upper(env)
  joint_ids = torch.tensor([robot.joint_names.index(name) for name in SPEC.upper_joints])
  q_ref = upper.ref["joint_pos"]
  robot.write_joint_state_to_sim(q_ref, torch.zeros_like(q_ref), joint_ids=joint_ids)
  env.sim.forward()
  body_ids, _ = robot.find_bodies(
    [SPEC.upper_key_bodies[r] for r in UPPER_KEY_ROLES], preserve_order=True
  )
  points = mdp.upper_keypoints_b(robot, body_ids, upper.reference.key_keypoint_offsets)
  assert (points - upper.ref["body_keypoints"]).norm(dim=-1).max() < 2e-3
  rewards = env.reward_manager
  key_bodies = rewards.get_term_cfg("tri_keypoint_pos").params["asset_cfg"]
  upper_joints = rewards.get_term_cfg("upper_dof_pos").params["asset_cfg"]
  assert list(key_bodies.body_ids) == body_ids
  ones = torch.ones(NUM_ENVS)
  assert torch.allclose(mdp.tri_keypoint_term(env, key_bodies), ones, atol=1e-3)
  assert torch.allclose(mdp.upper_dof_pos_term(env, upper_joints), ones, atol=1e-4)
  hands = SceneEntityCfg("robot", site_names=tuple(f.site for f in SPEC.hand_frames))
  hands.resolve(env.scene)
  assert (mdp.hand_position_error(env, hands) < 2e-3).all()
  assert (mdp.hand_rotation_error(env, hands) < 1e-2).all()
  assert (mdp.upper_position_error(env, key_bodies) < 2e-3).all()
  assert (mdp.upper_rotation_error(env, key_bodies) < 1e-2).all()


def test_head_command_within_the_neck_range(env: CwiRlEnv) -> None:
  env.reset()
  head = env.command_manager.get_term(HEAD_COMMAND)
  assert ((head.command >= head.low) & (head.command <= head.high)).all()
  # Tracking at the start: the neck was put at the command.
  cfg = env.reward_manager.get_term_cfg("head_tracking")
  assert torch.allclose(mdp.head_error_sq(env, cfg.params["asset_cfg"]), torch.zeros(NUM_ENVS))


def test_reference_past_its_clip_end_draws_a_new_start(env: CwiRlEnv) -> None:
  env.reset()
  torch.manual_seed(0)
  upper = _upper(env)
  last = upper.reference.clip_end[upper.frame] - 1
  upper.frame[:] = last
  env.step(torch.zeros(NUM_ENVS, SPEC.num_actions))
  assert not torch.equal(upper.frame, last)
  assert ((upper.frame >= 0) & (upper.frame < upper.reference.num_frames)).all()


def test_adaptive_start_frames_count_falls(env: CwiRlEnv) -> None:
  # Every env "falls" every step (the fall height is raised above the robot), so with adaptive
  # sampling the failure averages grow. The env is put back afterwards.
  upper = _upper(env)
  fall = env.termination_manager.get_term_cfg("fall")
  height = fall.params["minimum_height"]
  env.reset()
  uniform_entropy = upper.sampler.entropy()
  upper.cfg.adaptive, fall.params["minimum_height"] = True, 10.0
  try:
    for _ in range(3):
      _, _, terminated, _, _ = env.step(torch.zeros(NUM_ENVS, SPEC.num_actions))
      assert terminated.all()
    assert upper.sampler.failed.sum() > 0.0
    assert upper.sampler.entropy() < uniform_entropy
  finally:
    upper.cfg.adaptive, fall.params["minimum_height"] = False, height
    env.reset()


def test_upper_far_terminates_and_is_logged_apart(env: CwiRlEnv) -> None:
  far = env.termination_manager.get_term_cfg("upper_far")
  threshold = far.params["threshold"]
  assert threshold == 0.5
  env.reset()
  far.params["threshold"] = -1.0  # every env is "too far"
  try:
    _, _, terminated, time_out, extras = env.step(torch.zeros(NUM_ENVS, SPEC.num_actions))
  finally:
    far.params["threshold"] = threshold
  assert terminated.all() and not time_out.any()
  log = extras["log"]
  assert float(log["Episode_Termination/upper_far"]) == NUM_ENVS
  # Metrics of the ended episodes, as mjlab logs them.
  for name in (
    "upper_pos_error_m",
    "upper_rot_error_rad",
    "hand_pos_error_m",
    "hand_rot_error_rad",
    "lin_vel_error",
    "yaw_rate_error",
    "height_error_m",
    "head_error_rad",
  ):
    assert torch.isfinite(torch.as_tensor(log[f"Episode_Metrics/{name}"])), name
  env.reset()


def test_kabsch_recovers_a_known_rotation() -> None:
  torch.manual_seed(0)
  axis = torch.nn.functional.normalize(torch.randn(5, 3), dim=-1)
  angle = torch.rand(5) * 3.0
  k = torch.zeros(5, 3, 3)
  k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
  k = k - k.transpose(1, 2)
  rot = torch.linalg.matrix_exp(angle[:, None, None] * k)
  points = torch.randn(5, 3, 3)
  moved = points @ rot.transpose(1, 2) + torch.randn(5, 1, 3)
  found = mdp.kabsch_rotation(points, moved)
  assert torch.allclose(found, rot, atol=1e-5)
  assert torch.allclose(mdp.rotation_angle(found), angle, atol=1e-4)


def test_the_nominal_upper_reference_holds_the_nominal_pose(oli_dataset, exact_cfg):
  # The legs-first stage: every env's upper reference is q0 with zero velocity, at every step,
  # and its hand keypoints (what the student would see) do not move; an M_u env's differ from q0.
  cfg = exact_cfg("oli", "teacher", oli_dataset, 2)
  cfg.commands[UPPER_COMMAND].source = "nominal"
  env = CwiRlEnv(cfg, device="cpu")
  try:
    env.reset()
    upper = _upper(env)
    first = upper.ref["hand_keypoints"].clone()
    nominal = SPEC.nominal_pose()
    q0 = torch.tensor([nominal.get(j, 0.0) for j in SPEC.upper_joints])
    for _ in range(3):
      env.step(torch.zeros(2, SPEC.num_actions))
      assert torch.allclose(upper.ref["joint_pos"], q0.expand(2, -1))
      assert torch.count_nonzero(upper.ref["joint_vel"]) == 0
      assert torch.allclose(upper.ref["hand_keypoints"], first)
    m_u = exact_cfg("oli", "teacher", oli_dataset, 2)
    m_u_env = CwiRlEnv(m_u, device="cpu")
    try:
      m_u_env.reset()
      assert not torch.allclose(_upper(m_u_env).ref["joint_pos"], q0.expand(2, -1))
    finally:
      m_u_env.close()
  finally:
    env.close()


def test_an_unknown_upper_reference_source_is_named(oli_dataset, exact_cfg):
  cfg = exact_cfg("oli", "teacher", oli_dataset, 2)
  cfg.commands[UPPER_COMMAND].source = "arms_up"
  with pytest.raises(ValueError, match="source must be 'm_u', 'random_joints' or 'nominal'"):
    CwiRlEnv(cfg, device="cpu")


def test_random_joint_targets_reference_is_the_robots_own_kinematics(oli_dataset, exact_cfg):
  # The w/o AMASS-up reference: interpolated random targets within the soft limits, and K_u /
  # hand keypoints that a robot holding those joints reproduces.
  cfg = exact_cfg("oli", "teacher", oli_dataset, 2)
  cfg.commands[UPPER_COMMAND].source = "random_joints"
  env = CwiRlEnv(cfg, device="cpu")
  try:
    env.reset()
    upper = _upper(env)
    targets = upper.random_targets
    robot = env.scene["robot"]
    joint_ids = torch.tensor([robot.joint_names.index(name) for name in SPEC.upper_joints])
    soft = robot.data.soft_joint_pos_limits[0, joint_ids]
    for _ in range(3):
      env.step(torch.zeros(2, SPEC.num_actions))
    q_ref = upper.ref["joint_pos"]
    assert ((q_ref >= soft[:, 0] - 1e-6) & (q_ref <= soft[:, 1] + 1e-6)).all()
    alpha = targets.phase.float()[:, None] / targets.steps_per_target
    assert torch.allclose(q_ref, targets.previous + alpha * (targets.next - targets.previous))
    robot.write_joint_state_to_sim(q_ref, torch.zeros_like(q_ref), joint_ids=joint_ids)
    env.sim.forward()
    body_ids, _ = robot.find_bodies(
      [SPEC.upper_key_bodies[r] for r in UPPER_KEY_ROLES], preserve_order=True
    )
    points = mdp.upper_keypoints_b(robot, body_ids, upper.reference.key_keypoint_offsets)
    assert (points - upper.ref["body_keypoints"]).norm(dim=-1).max() < 1e-4
    hands = SceneEntityCfg("robot", site_names=tuple(f.site for f in SPEC.hand_frames))
    hands.resolve(env.scene)
    assert (mdp.hand_position_error(env, hands) < 1e-4).all()
  finally:
    env.close()
