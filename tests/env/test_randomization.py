"""Domain randomisation on the Oli teacher env (CPU): off changes nothing and stays reproducible; on
samples physics within range per env (seen through the privileged terms), corrupts only the
teacher's proprioception and delays the actuators; constant observation and action lags are
exact; pushes move the base. Three envs in all (module fixtures)."""

from __future__ import annotations

import copy
from collections.abc import Iterator

import pytest
import torch
from mjlab.envs import ManagerBasedRlEnv, ManagerBasedRlEnvCfg
from mjlab.utils.noise import UniformNoiseCfg

from cwi.env.randomization import (
  PRIVILEGED_PHYSICS_TERMS,
  PROPRIO_NOISE,
  PROPRIO_TERMS,
  RandomizationCfg,
  apply_randomization,
  foot_geom_names,
)
from cwi.robots import get_robot
from cwi.tasks.env_cfg import make_env_cfg

SPEC = get_robot("oli")
ON = RandomizationCfg()
LAG = 2
DEFAULT_FOOT_FRICTION = 0.6  # Oli's foot collision geoms (cwi.robots.oli).


def _cfg(dataset, num_envs: int, rand: RandomizationCfg) -> ManagerBasedRlEnvCfg:
  """The Oli teacher task (teacher and critic groups carry the privileged physics terms)."""
  cfg = make_env_cfg("oli", "teacher", dataset, num_envs, randomization=rand)
  cfg.seed = 0
  return cfg


def _clean_cfg() -> ManagerBasedRlEnvCfg:
  # Cfg construction reads no data; the synthetic dataset is only built with an env.
  return make_env_cfg("oli", "teacher", "", 2, randomization=RandomizationCfg(enabled=False))


def _env(cfg: ManagerBasedRlEnvCfg) -> Iterator[ManagerBasedRlEnv]:
  env = ManagerBasedRlEnv(cfg, device="cpu")
  yield env
  env.close()


@pytest.fixture(scope="module")
def off_env(oli_dataset) -> Iterator[ManagerBasedRlEnv]:
  yield from _env(_cfg(oli_dataset, 2, RandomizationCfg(enabled=False)))


@pytest.fixture(scope="module")
def on_env(oli_dataset) -> Iterator[ManagerBasedRlEnv]:
  yield from _env(_cfg(oli_dataset, 4, ON))


@pytest.fixture(scope="module")
def lag_env(oli_dataset) -> Iterator[ManagerBasedRlEnv]:
  # Noise and encoder bias off, so the lagged teacher terms are exact copies of the critic's.
  # A constant one-policy-step action delay as well.
  rand = RandomizationCfg(
    observation_noise=False,
    encoder_bias_rad=None,
    observation_delay_steps=(LAG, LAG),
    action_delay_steps=(1, 1),
  )
  yield from _env(_cfg(oli_dataset, 2, rand))


def _term(env: ManagerBasedRlEnv, obs: dict, group: str, term: str) -> torch.Tensor:
  """One term's columns of a concatenated group."""
  manager = env.observation_manager
  start = 0
  for name, dims in zip(
    manager.active_terms[group], manager.group_obs_term_dim[group], strict=True
  ):
    if name == term:
      return obs[group][:, start : start + dims[0]]
    start += dims[0]
  raise KeyError(term)


# Cfg only.


def test_disabled_changes_nothing() -> None:
  cfg = _clean_cfg()
  before = copy.deepcopy(cfg)
  assert apply_randomization(cfg, SPEC, RandomizationCfg(enabled=False)) is cfg
  assert cfg == before


def test_each_piece_switches_off_alone() -> None:
  cfg = _clean_cfg()
  actuators = cfg.scene.entities["robot"].articulation.actuators
  rand = RandomizationCfg(
    friction_range=(0.0, 0.0),
    base_mass_scale_range=None,
    push_velocity_xy=0.0,
    observation_noise=False,
    observation_delay_steps=None,
    action_delay_steps=(0, 0),
  )
  apply_randomization(cfg, SPEC, rand)
  assert set(cfg.events) == {"reset_scene_to_default", "base_com", "encoder_bias"}
  teacher = cfg.observations["teacher"]
  assert not teacher.enable_corruption
  for name in PROPRIO_TERMS:
    assert teacher.terms[name].noise is None and teacher.terms[name].delay_max_lag == 0
  assert teacher.terms["joint_pos"].params["biased"]  # Encoder bias is still on.
  assert cfg.scene.entities["robot"].articulation.actuators is actuators


def test_unknown_or_clean_noisy_group_raises() -> None:
  cfg = _clean_cfg()
  with pytest.raises(ValueError, match=r"\['student'\].*\['teacher', 'critic', 'amp'"):
    apply_randomization(cfg, SPEC, ON, noisy_groups=("teacher", "student"))
  for clean in ("critic", "amp"):
    with pytest.raises(ValueError, match=clean):
      apply_randomization(cfg, SPEC, ON, noisy_groups=(clean,))


def test_foot_geoms_of_both_robots() -> None:
  assert foot_geom_names(SPEC) == ("left_foot_collision", "right_foot_collision")
  assert len(foot_geom_names(get_robot("g1"))) == 14


# Built envs.


def _physics(env: ManagerBasedRlEnv, obs: dict) -> dict[str, torch.Tensor]:
  """The privileged physics terms as the critic sees them."""
  return {name: _term(env, obs, "critic", name) for name in PRIVILEGED_PHYSICS_TERMS(SPEC)}


def test_off_env_is_clean_and_reproducible(off_env: ManagerBasedRlEnv) -> None:
  env = off_env
  assert set(env.event_manager.active_terms) == {"reset"}
  for group, names in env.observation_manager.active_terms.items():
    for name in names:
      term = env.observation_manager.get_term_cfg(group, name)
      assert term.noise is None and term.delay_max_lag == 0, (group, name)
  assert not any(a.has_delay for a in env.scene["robot"].actuators)
  assert SPEC.actuators == env.cfg.scene.entities["robot"].articulation.actuators

  actions = torch.rand(
    5, env.num_envs, SPEC.num_actions, generator=torch.Generator().manual_seed(1)
  )
  runs = []
  for _ in range(2):
    obs, _ = env.reset(seed=3)
    frames = [obs["teacher"], obs["critic"]]
    for action in actions * 2.0 - 1.0:
      obs, *_ = env.step(action)
      frames += [obs["teacher"], obs["critic"]]
    runs.append(torch.stack(frames))
  assert torch.equal(runs[0], runs[1])

  # The privileged terms without randomisation: the model's values.
  physics = _physics(env, obs)
  assert torch.allclose(physics["foot_friction"], torch.full((2, 1), DEFAULT_FOOT_FRICTION))
  assert torch.equal(physics["base_mass_ratio"], torch.ones(2, 1))
  assert torch.equal(physics["base_com_offset"], torch.zeros(2, 3))


def test_on_env_samples_physics_per_env(on_env: ManagerBasedRlEnv) -> None:
  env = on_env
  obs, _ = env.reset()
  physics = _physics(env, obs)
  friction = physics["foot_friction"]
  assert friction.shape == (4, 1)
  assert ((friction >= 0.3) & (friction <= 1.2)).all() and friction.unique().numel() > 1
  # Both feet share one value per env, and the term reads what the model simulates.
  robot = env.scene["robot"]
  foot_ids, _ = robot.find_geoms(foot_geom_names(SPEC))
  model_friction = env.sim.model.geom_friction[:, robot.indexing.geom_ids[foot_ids].long(), 0]
  assert torch.equal(model_friction, friction.expand(-1, 2))

  ratio = physics["base_mass_ratio"]
  assert ratio.shape == (4, 1)
  assert ((ratio > 0.9 - 1e-5) & (ratio < 1.1 + 1e-5)).all() and ratio.unique().numel() > 1
  offset = physics["base_com_offset"]
  assert offset.shape == (4, 3)
  assert (offset.abs() <= 0.03 + 1e-6).all() and (offset != 0.0).any()
  bias = robot.data.encoder_bias
  assert (bias.abs() <= 0.01).all() and (bias != 0.0).any()


def test_on_env_corrupts_only_the_teacher(on_env: ManagerBasedRlEnv) -> None:
  manager = on_env.observation_manager
  assert set(on_env.event_manager.active_terms["startup"]) == {
    "friction",
    "base_mass",
    "base_com",
    "encoder_bias",
  }
  assert on_env.event_manager.active_terms["interval"] == ["push"]
  for name in PROPRIO_TERMS:
    teacher = manager.get_term_cfg("teacher", name)
    assert isinstance(teacher.noise, UniformNoiseCfg)
    assert teacher.noise.n_max == PROPRIO_NOISE[name] == -teacher.noise.n_min
    assert (teacher.delay_min_lag, teacher.delay_max_lag) == (0, 2)
  for group in ("critic", "amp", "amp_cond"):
    for name in manager.active_terms[group]:
      term = manager.get_term_cfg(group, name)
      assert term.noise is None and term.delay_max_lag == 0, (group, name)
    assert not on_env.cfg.observations[group].enable_corruption
  assert on_env.cfg.observations["teacher"].enable_corruption
  # The teacher reads biased encoders, the critic the true angles.
  assert manager.get_term_cfg("teacher", "joint_pos").params["biased"]
  assert not manager.get_term_cfg("critic", "joint_pos").params.get("biased", False)


def test_on_env_delays_actuators_by_whole_policy_steps(on_env: ManagerBasedRlEnv) -> None:
  dec = SPEC.decimation
  for a in on_env.cfg.scene.entities["robot"].articulation.actuators:
    assert (a.delay_min_lag, a.delay_max_lag, a.delay_update_period) == (0, 2 * dec, dec)
  assert all(a.has_delay for a in on_env.scene["robot"].actuators)
  assert all(a.delay_max_lag == 0 for a in SPEC.actuators)  # The spec's cfgs are untouched.


def test_push_changes_base_velocity(on_env: ManagerBasedRlEnv) -> None:
  env = on_env
  env.reset()
  robot = env.scene["robot"]
  before = robot.data.root_link_lin_vel_w.clone()
  # A long dt makes every env's push timer expire now.
  env.event_manager.apply(mode="interval", dt=10.0)
  env.sim.forward()
  delta = robot.data.root_link_lin_vel_w - before
  assert (delta[:, :2].abs() <= 0.5 + 1e-4).all() and (delta[:, :2].abs() > 1e-3).any()
  assert torch.allclose(delta[:, 2], torch.zeros(4), atol=1e-4)


def test_constant_observation_lag_is_exact(lag_env: ManagerBasedRlEnv) -> None:
  env = lag_env
  for name in PROPRIO_TERMS:
    assert env.observation_manager.get_term_cfg("teacher", name).delay_max_lag == LAG
  obs, _ = env.reset(seed=0)
  clean = [obs]
  zero = torch.zeros(env.num_envs, SPEC.num_actions)
  for t in range(1, 9):
    obs, _, terminated, time_out, _ = env.step(zero)
    assert not (terminated | time_out).any()
    clean.append(obs)
    # Before LAG steps have passed the buffer holds the reset frame in every slot.
    earlier = clean[max(t - LAG, 0)]
    for name in PROPRIO_TERMS:
      delayed = _term(env, obs, "teacher", name)
      assert torch.equal(delayed, _term(env, earlier, "critic", name)), (t, name)
      if t > LAG and name != "projected_gravity":
        assert not torch.equal(delayed, _term(env, obs, "critic", name)), (t, name)


def test_constant_action_delay_is_one_policy_step(lag_env: ManagerBasedRlEnv) -> None:
  # The motors receive each target one policy step late: after the first step with a new action
  # they still hold the previous target (after a reset: action 0's, not mjlab's zeroed
  # targets), after the second the new one.
  env = lag_env
  env.reset(seed=0)
  zero = torch.zeros(env.num_envs, SPEC.num_actions)
  action = torch.full_like(zero, 0.5)
  ctrl = []
  for a in (zero, action, action):
    env.step(a)
    ctrl.append(env.sim.data.ctrl.clone())
  assert torch.equal(ctrl[0], ctrl[1])
  assert (ctrl[2] - ctrl[1]).abs().max() > 0.01
