"""Standing check: many copies of a robot hold q0 under PD in mjlab; report whether they stay up.

This is the physical sanity check of a RobotSpec (gains, action scale, nominal pose, collision
geometry, base height) before any learning: with zero actions the policy target is q* = q0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from mjlab.envs import ManagerBasedRlEnv, ManagerBasedRlEnvCfg
from mjlab.envs.mdp import joint_pos_rel
from mjlab.envs.mdp.actions import JointPositionActionCfg
from mjlab.managers.observation_manager import ObservationGroupCfg, ObservationTermCfg
from mjlab.scene import SceneCfg
from mjlab.sim import MujocoCfg, SimulationCfg
from mjlab.terrains import TerrainEntityCfg

from cwi.robots.spec import RobotSpec

# A robot whose base sinks this far below its start has fallen (or collapsed into a squat).
FALL_DROP = 0.25


@dataclass(frozen=True)
class StandingReport:
  robot: str
  num_envs: int
  seconds: float
  start_base_height: float
  """Base height at q0 with the soles on the ground (m)."""
  max_height_deviation: float
  """Largest |h(t) - h(0)| over all envs and steps (m)."""
  final_base_height_mean: float
  max_horizontal_drift: float
  """Largest horizontal base displacement from the start (m)."""
  num_fallen: int

  def as_dict(self) -> dict[str, float | int | str]:
    return dict(self.__dict__)


def standing_env_cfg(spec: RobotSpec, num_envs: int) -> ManagerBasedRlEnvCfg:
  """A flat-ground scene with the robot driven by joint-position actions around q0."""
  return ManagerBasedRlEnvCfg(
    scene=SceneCfg(
      terrain=TerrainEntityCfg(terrain_type="plane"),
      entities={"robot": spec.entity_cfg()},
      num_envs=num_envs,
      env_spacing=2.0,
    ),
    observations={
      "actor": ObservationGroupCfg({"joint_pos": ObservationTermCfg(func=joint_pos_rel)}),
    },
    actions={
      "joint_pos": JointPositionActionCfg(
        entity_name="robot",
        actuator_names=(".*",),
        scale=dict(spec.action_scale),
        use_default_offset=True,
      )
    },
    sim=SimulationCfg(
      nconmax=64,
      njmax=512,
      mujoco=MujocoCfg(timestep=spec.physics_dt, iterations=10, ls_iterations=20),
    ),
    decimation=spec.decimation,
    episode_length_s=1.0e6,
  )


def run_standing_check(
  spec: RobotSpec, num_envs: int = 16, seconds: float = 5.0, device: str = "cpu"
) -> StandingReport:
  """Hold q0 (zero actions) for `seconds` of simulated time and measure the base."""
  env = ManagerBasedRlEnv(standing_env_cfg(spec, num_envs), device=device)
  try:
    env.reset()
    robot = env.scene["robot"]
    start = robot.data.root_link_pos_w.clone()
    start_height = start[:, 2] - env.scene.env_origins[:, 2]
    max_dev = torch.zeros(num_envs, device=device)
    actions = torch.zeros(num_envs, env.action_manager.total_action_dim, device=device)
    steps = math.ceil(seconds / (spec.physics_dt * spec.decimation))
    for _ in range(steps):
      env.step(actions)
      pos = robot.data.root_link_pos_w
      height = pos[:, 2] - env.scene.env_origins[:, 2]
      max_dev = torch.maximum(max_dev, (height - start_height).abs())
    pos = robot.data.root_link_pos_w
    final_height = pos[:, 2] - env.scene.env_origins[:, 2]
    drift = (pos[:, :2] - start[:, :2]).norm(dim=-1)
    fallen = (start_height - final_height) > FALL_DROP
    return StandingReport(
      robot=spec.name,
      num_envs=num_envs,
      seconds=steps * spec.physics_dt * spec.decimation,
      start_base_height=float(start_height.mean()),
      max_height_deviation=float(max_dev.max()),
      final_base_height_mean=float(final_height.mean()),
      max_horizontal_drift=float(drift.max()),
      num_fallen=int(fallen.sum()),
    )
  finally:
    env.close()
