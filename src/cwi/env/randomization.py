"""Domain randomisation for the CWI tasks (docs/env.md D8): physics (foot friction, base mass and
COM, encoder bias), pushes, proprioceptive noise, observation and action latency, plus the
privileged observations that let the teacher and critic see the sampled physics.

The paper (Sec. IV-A) applies "standard domain randomization (mass, friction, sensor noise,
latency)" without numbers; every number here is ours, mostly mjlab's velocity-task values. Pushes
and encoder bias are not in the paper either.

`apply_randomization(cfg, spec, RandomizationCfg())` edits an env cfg in place. Only the groups
named in `noisy_groups` are corrupted; `critic` and `amp*` groups always stay clean.
"""

from __future__ import annotations

import math
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import torch
from mjlab.entity import Entity
from mjlab.envs import ManagerBasedRlEnvCfg
from mjlab.envs import mdp as envs_mdp
from mjlab.envs.mdp import dr
from mjlab.managers.event_manager import EventTermCfg, RecomputeLevel, requires_model_fields
from mjlab.managers.observation_manager import ObservationTermCfg
from mjlab.managers.scene_entity_config import SceneEntityCfg
from mjlab.utils.noise import UniformNoiseCfg

from cwi.robots.spec import RobotSpec

if TYPE_CHECKING:
  from mjlab.envs import ManagerBasedRlEnv

ENTITY = "robot"
_ROBOT = SceneEntityCfg(ENTITY)
PROPRIO_NOISE: dict[str, float] = {
  "base_ang_vel": 0.2,
  "projected_gravity": 0.05,
  "joint_pos": 0.01,
  "joint_vel": 1.5,
}
"""Proprioceptive term -> half-width of its additive uniform noise (mjlab's velocity task)."""
PROPRIO_TERMS: tuple[str, ...] = tuple(PROPRIO_NOISE)
"""The sensor terms that get noise and observation delay (`last_action` is not a sensor)."""


@dataclass
class RandomizationCfg:
  """What to randomise. All numbers are ours (the paper gives none). A piece is off when its
  range is all zeros, its value is 0 / False / None; `enabled=False` turns everything off."""

  enabled: bool = True
  friction_range: tuple[float, float] | None = (0.3, 1.2)
  """Absolute sliding friction of the foot collision geoms, one value per env (startup)."""
  base_mass_scale_range: tuple[float, float] | None = (0.9, 1.1)
  """Scale of the base body's mass, with its inertia scaled alike (startup)."""
  base_com_offset_m: float | None = 0.03
  """Uniform +- offset of the base COM on each axis, in the body frame (m, startup)."""
  encoder_bias_rad: float | None = 0.01
  """Uniform +- constant bias per joint encoder (rad, startup)."""
  push_interval_s: tuple[float, float] | None = (1.0, 3.0)
  """Time between two pushes, drawn per env (s)."""
  push_velocity_xy: float | None = 0.5
  """A push adds a uniform +- velocity to the base on x and y (m/s)."""
  observation_noise: bool = True
  """Additive uniform noise on the proprioceptive terms (`PROPRIO_NOISE`)."""
  observation_delay_steps: tuple[int, int] | None = (0, 2)
  """Lag of the proprioceptive terms, drawn per env each step (env steps)."""
  action_delay_steps: tuple[int, int] | None = (0, 2)
  """Lag between the policy and the motors (policy steps; drawn once per policy step)."""
  hand_payload_kg: tuple[float, float] | None = None
  """Mass added to each hand body, drawn independently per hand and env (kg, startup; a point
  mass at the body's COM). Off for CWI; HOMIE* uses HOMIE's (-0.1, 0.3) (`HAND_PAYLOAD_KG`)."""

  def __post_init__(self) -> None:
    for name in ("friction_range", "base_mass_scale_range", "push_interval_s"):
      _check_range(name, getattr(self, name), minimum=0.0)
    for name in ("observation_delay_steps", "action_delay_steps"):
      steps = getattr(self, name)
      _check_range(name, steps, minimum=0)
      if steps is not None and not all(isinstance(s, int) for s in steps):
        raise ValueError(f"{name} must be whole steps, got {steps}")
    for name in ("base_com_offset_m", "encoder_bias_rad", "push_velocity_xy"):
      value = getattr(self, name)
      if value is not None and value < 0.0:
        raise ValueError(f"{name} must be >= 0, got {value}")


def _check_range(name: str, bounds: tuple[float, float] | None, minimum: float) -> None:
  if bounds is not None and not minimum <= bounds[0] <= bounds[1]:
    raise ValueError(f"{name} must satisfy {minimum} <= low <= high, got {bounds}")


def _on(bounds: tuple[float, float] | None) -> bool:
  return bounds is not None and any(b != 0 for b in bounds)


# Privileged observations of the randomised physics. Model fields are per world only once a DR
# event expanded them; otherwise the model bridge shows one shared row (expanded to N with stride
# 0 when N > 1), so every read below goes through `_per_env`.


def _per_env(env: ManagerBasedRlEnv, value: torch.Tensor) -> torch.Tensor:
  return value.expand(env.num_envs, *value.shape[1:])


def _global_ids(ids: torch.Tensor, local: list[int] | slice) -> torch.Tensor:
  return ids[local].long()


def foot_friction(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg) -> torch.Tensor:
  """(N, 1) mean sliding friction of the selected (foot) geoms."""
  asset: Entity = env.scene[asset_cfg.name]
  ids = _global_ids(asset.indexing.geom_ids, asset_cfg.geom_ids)
  friction = env.sim.model.geom_friction[:, ids, 0]
  return _per_env(env, friction.mean(dim=-1, keepdim=True))


def base_mass_ratio(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg) -> torch.Tensor:
  """(N, B) mass of each selected body over its default mass; (N, 1) for the base alone."""
  asset: Entity = env.scene[asset_cfg.name]
  ids = _global_ids(asset.indexing.body_ids, asset_cfg.body_ids)
  mass = env.sim.model.body_mass[:, ids]
  return _per_env(env, mass / env.sim.get_default_field("body_mass")[ids])


def base_com_offset(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg) -> torch.Tensor:
  """(N, 3 B) COM position (`body_ipos`, body frame) minus its default, per selected body."""
  asset: Entity = env.scene[asset_cfg.name]
  ids = _global_ids(asset.indexing.body_ids, asset_cfg.body_ids)
  offset = env.sim.model.body_ipos[:, ids] - env.sim.get_default_field("body_ipos")[ids]
  return _per_env(env, offset.reshape(offset.shape[0], -1))


def PRIVILEGED_PHYSICS_TERMS(spec: RobotSpec) -> dict[str, ObservationTermCfg]:
  """Observation terms for foot friction (1), base mass ratio (1) and base COM offset (3) of
  `spec`, for the teacher and critic groups; valid with and without randomisation."""
  feet = SceneEntityCfg(ENTITY, geom_names=_exact(foot_geom_names(spec)))
  base = SceneEntityCfg(ENTITY, body_names=_exact((spec.base_body,)))
  return {
    "foot_friction": ObservationTermCfg(func=foot_friction, params={"asset_cfg": feet}),
    "base_mass_ratio": ObservationTermCfg(func=base_mass_ratio, params={"asset_cfg": base}),
    "base_com_offset": ObservationTermCfg(func=base_com_offset, params={"asset_cfg": base}),
  }


_FOOT_GEOMS: dict[str, tuple[str, ...]] = {}


def foot_geom_names(spec: RobotSpec) -> tuple[str, ...]:
  """Named colliding geoms attached to the robot's foot bodies (cached per robot name)."""
  if spec.name not in _FOOT_GEOMS:
    # The entity's MjSpec has the CollisionCfg applied, so contype / conaffinity are final.
    mj_spec = Entity(spec.entity_cfg()).spec
    names = tuple(
      g.name
      for body in spec.foot_bodies
      for g in mj_spec.body(body).geoms
      if g.name and (g.contype or g.conaffinity)
    )
    if not names:
      raise ValueError(f"robot '{spec.name}': no colliding geoms on {spec.foot_bodies}")
    _FOOT_GEOMS[spec.name] = names
  return _FOOT_GEOMS[spec.name]


def _exact(names: Sequence[str]) -> tuple[str, ...]:
  # SceneEntityCfg names are regular expressions.
  return tuple(re.escape(n) for n in names)


# The cfg edit.


def apply_randomization(
  cfg: ManagerBasedRlEnvCfg,
  spec: RobotSpec,
  rand: RandomizationCfg,
  noisy_groups: Sequence[str] = ("teacher",),
) -> ManagerBasedRlEnvCfg:
  """Add `rand` to `cfg` (in place; returned too): startup events `friction`, `base_mass`,
  `base_com`, `encoder_bias` (and `hand_payload` when set), interval event `push`; noise and delay
  on the proprioceptive terms of `noisy_groups` (whose `joint_pos` then reads the biased
  encoders); delayed copies of the robot's actuators with the reset event `action_delay_prefill`.

  Raises ValueError if a noisy group does not exist or is one that must stay clean.
  """
  missing = [g for g in noisy_groups if g not in cfg.observations]
  if missing:
    raise ValueError(
      f"noisy_groups {missing} are not observation groups; groups: {list(cfg.observations)}"
    )
  clean = [g for g in noisy_groups if g == "critic" or g.startswith("amp")]
  if clean:
    raise ValueError(f"groups {clean} must stay clean (privileged / discriminator inputs)")
  if not rand.enabled:
    return cfg
  cfg.events.update(_events(spec, rand))
  for name in noisy_groups:
    _corrupt_group(cfg, name, rand)
  if _on(rand.action_delay_steps):
    _delay_actuators(cfg, spec, rand.action_delay_steps)  # type: ignore[arg-type]
    cfg.events["action_delay_prefill"] = EventTermCfg(func=hold_default_targets, mode="reset")
  return cfg


def hold_default_targets(
  env: ManagerBasedRlEnv,
  env_ids: torch.Tensor | None,
  asset_cfg: SceneEntityCfg = _ROBOT,
) -> None:
  """Reset event: the reset envs' position targets become those of action 0 (default pose).

  mjlab zeroes the targets on reset and the env then writes them to the actuators once before
  the first step; a delayed actuator backfills its whole history with that write, so without
  this the first `lag` physics steps of every episode would drive all joints to 0 rad.
  """
  asset: Entity = env.scene[asset_cfg.name]
  ids = slice(None) if env_ids is None else env_ids
  # The action term subtracts the encoder bias from every target; do the same.
  asset.data.joint_pos_target[ids] = (
    asset.data.default_joint_pos[ids] - asset.data.encoder_bias[ids]
  )


def _events(spec: RobotSpec, rand: RandomizationCfg) -> dict[str, EventTermCfg]:
  base = SceneEntityCfg(ENTITY, body_names=_exact((spec.base_body,)))
  events: dict[str, EventTermCfg] = {}
  if _on(rand.friction_range):
    events["friction"] = EventTermCfg(
      func=dr.geom_friction,
      mode="startup",
      params={
        "asset_cfg": SceneEntityCfg(ENTITY, geom_names=_exact(foot_geom_names(spec))),
        "ranges": rand.friction_range,
        "operation": "abs",
        "shared_random": True,  # One ground contact per env: both feet alike.
      },
    )
  if _on(rand.base_mass_scale_range):
    lo, hi = rand.base_mass_scale_range  # type: ignore[misc]
    # pseudo_inertia scales mass and inertia by exp(2 alpha) and keeps the COM.
    events["base_mass"] = EventTermCfg(
      func=dr.pseudo_inertia,
      mode="startup",
      params={"asset_cfg": base, "alpha_range": (0.5 * math.log(lo), 0.5 * math.log(hi))},
    )
  if rand.base_com_offset_m:
    d = rand.base_com_offset_m
    # After base_mass (dict order): it writes default + offset, keeping the scaled inertia.
    events["base_com"] = EventTermCfg(
      func=dr.body_com_offset,
      mode="startup",
      params={"asset_cfg": base, "ranges": (-d, d), "operation": "add"},
    )
  if rand.encoder_bias_rad:
    b = rand.encoder_bias_rad
    events["encoder_bias"] = EventTermCfg(
      func=dr.encoder_bias,
      mode="startup",
      params={
        "asset_cfg": SceneEntityCfg(ENTITY, joint_names=spec.joint_names, preserve_order=True),
        "bias_range": (-b, b),
      },
    )
  if _on(rand.hand_payload_kg):
    events["hand_payload"] = hand_payload_event(spec, rand.hand_payload_kg)  # type: ignore[arg-type]
  if _on(rand.push_interval_s) and rand.push_velocity_xy:
    v = rand.push_velocity_xy
    events["push"] = EventTermCfg(
      func=envs_mdp.push_by_setting_velocity,
      mode="interval",
      interval_range_s=rand.push_interval_s,
      params={"velocity_range": {"x": (-v, v), "y": (-v, v)}},
    )
  return events


HAND_PAYLOAD_KG = (-0.1, 0.3)
"""HOMIE's per-hand payload range (its G1 config's `hand_payload_mass_range`)."""
HAND_BODY_MIN_MASS_KG = 0.05
"""A hand frame's body lighter than this is a marker frame (Oli's `*_hand_manip`, 1 g): the
payload goes on its first ancestor with real mass instead."""


def hand_payload_bodies(spec: RobotSpec) -> tuple[str, str]:
  """(left, right) the bodies a hand payload is added to: each hand frame's body, or its first
  ancestor of at least `HAND_BODY_MIN_MASS_KG` when the frame's body is a massless marker."""
  model = spec.compile_raw_model()
  names = []
  for frame in spec.hand_frames:
    body = model.body(frame.body).id
    while model.body_mass[body] < HAND_BODY_MIN_MASS_KG and model.body_parentid[body] > 0:
      body = int(model.body_parentid[body])
    names.append(model.body(body).name)
  return names[0], names[1]


@requires_model_fields("body_mass", recompute=RecomputeLevel.set_const)
def hand_payload(env: ManagerBasedRlEnv, env_ids: torch.Tensor | None, **kwargs) -> None:
  """mjlab's `dr.body_mass` (operation "add") without its warning: a payload held in the hand is
  the point mass at the COM that warning says body_mass alone models (the inertia stays)."""
  with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message=r".*body_mass only randomizes mass.*")
    dr.body_mass(env, env_ids, operation="add", **kwargs)


def hand_payload_event(spec: RobotSpec, kg: tuple[float, float]) -> EventTermCfg:
  """Startup event: a uniform mass in `kg` added to each hand body (`hand_payload_bodies`),
  independently per hand and env. Raises ValueError if a hand would get a mass <= 0."""
  model = spec.compile_raw_model()
  bodies = hand_payload_bodies(spec)
  lightest = min(float(model.body(b).mass[0]) for b in bodies)
  if kg[0] > kg[1] or lightest + kg[0] <= 0.0:
    raise ValueError(f"hand payload {kg} kg: needs low <= high and a positive mass ({lightest} kg)")
  return EventTermCfg(
    func=hand_payload,
    mode="startup",
    params={
      "asset_cfg": SceneEntityCfg(ENTITY, body_names=_exact(bodies), preserve_order=True),
      "ranges": kg,
      "shared_random": False,
    },
  )


def _corrupt_group(cfg: ManagerBasedRlEnvCfg, name: str, rand: RandomizationCfg) -> None:
  group = cfg.observations[name]
  delay = rand.observation_delay_steps if _on(rand.observation_delay_steps) else None
  for term_name in PROPRIO_TERMS:
    term = group.terms.get(term_name)
    if term is None:
      continue
    # Groups share term cfg objects (the critic is built from the teacher's dict): copy, never
    # mutate, so the clean groups keep theirs.
    changes: dict[str, object] = {}
    if rand.observation_noise:
      width = PROPRIO_NOISE[term_name]
      changes["noise"] = UniformNoiseCfg(n_min=-width, n_max=width)
    if delay is not None:
      changes["delay_min_lag"], changes["delay_max_lag"] = delay
    if term_name == "joint_pos" and rand.encoder_bias_rad and term.func is envs_mdp.joint_pos_rel:
      # The bias only models a miscalibrated encoder if the policy reads the biased angle
      # (mjlab subtracts it from the position target either way).
      changes["params"] = {**term.params, "biased": True}
    group.terms[term_name] = replace(term, **changes)  # type: ignore[arg-type]
  if rand.observation_noise:
    group.enable_corruption = True


def _delay_actuators(
  cfg: ManagerBasedRlEnvCfg, spec: RobotSpec, policy_steps: tuple[int, int]
) -> None:
  if cfg.decimation != spec.decimation:
    raise ValueError(f"cfg.decimation {cfg.decimation} != {spec.name}'s {spec.decimation}")
  entity = cfg.scene.entities[ENTITY]
  if entity.articulation is None:
    raise ValueError(f"entity '{ENTITY}' has no articulation to delay")
  dec = spec.decimation
  # mjlab's actuator lag is in physics steps; resampling every `dec` steps, in phase with the
  # policy step (no per-env stagger), holds one lag for a whole policy step.
  actuators = tuple(
    replace(
      a,
      delay_min_lag=policy_steps[0] * dec,
      delay_max_lag=policy_steps[1] * dec,
      delay_update_period=dec,
      delay_per_env_phase=False,
    )
    for a in entity.articulation.actuators
  )
  cfg.scene.entities[ENTITY] = replace(
    entity, articulation=replace(entity.articulation, actuators=actuators)
  )
