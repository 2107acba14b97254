"""Shared fixtures of the env tests."""

from collections.abc import Callable

import pytest
from mjlab.envs import ManagerBasedRlEnvCfg

from cwi.env.randomization import RandomizationCfg
from cwi.env.resets import DataResetCfg
from cwi.tasks.env_cfg import make_env_cfg


def exact_env_cfg(robot: str, variant: str, dataset, num_envs: int) -> ManagerBasedRlEnvCfg:
  """A task cfg whose states are exactly what the data says: no domain randomisation and no
  perturbation of the start state (only the start yaw stays random)."""
  cfg = make_env_cfg(
    robot, variant, dataset, num_envs, randomization=RandomizationCfg(enabled=False)
  )
  cfg.commands["upper"].reset = DataResetCfg(
    joint_pos_noise_rad=0.0, base_lin_vel_noise=0.0, base_ang_vel_noise=0.0
  )
  cfg.seed = 0
  return cfg


@pytest.fixture(scope="session")
def exact_cfg() -> Callable[..., ManagerBasedRlEnvCfg]:
  return exact_env_cfg


@pytest.fixture(scope="session")
def oli_teacher_env(oli_dataset):
  """One exact Oli teacher env (4 envs, CPU) shared by the modules that only read and step it;
  a test that changes a cfg field puts it back."""
  from cwi.env.grouped import CwiRlEnv

  env = CwiRlEnv(exact_env_cfg("oli", "teacher", oli_dataset, 4), device="cpu")
  yield env
  env.close()
