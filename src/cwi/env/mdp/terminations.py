"""Termination terms."""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from mjlab.envs import mdp as envs_mdp
from mjlab.managers.scene_entity_config import SceneEntityCfg

from cwi.env.mdp.quantities import base_height, id_list, links_b, robot_of, upper_reference

if TYPE_CHECKING:
  from mjlab.envs import ManagerBasedRlEnv


def fall(env: ManagerBasedRlEnv, minimum_height: float, limit_angle: float) -> torch.Tensor:
  """Base below `minimum_height` above the ground, or tilted more than `limit_angle`."""
  low = base_height(env, robot_of(env)) < minimum_height
  return low | envs_mdp.bad_orientation(env, limit_angle)


def upper_position_error(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg) -> torch.Tensor:
  """(N,) mean distance (m) of the K_u links to the reference, in the base frame."""
  pos, _ = links_b(robot_of(env), id_list(asset_cfg.body_ids, "body_ids"))
  return (pos - upper_reference(env).ref["body_pos"]).norm(dim=-1).mean(dim=-1)


def upper_far(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg, threshold: float) -> torch.Tensor:
  """The paper's failure criterion: the mean K_u distance to the reference exceeds `threshold`."""
  return upper_position_error(env, asset_cfg) > threshold
