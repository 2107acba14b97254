"""The `amp` observation group: the policy side of the AMP discriminators (docs/env.md).

Each env step the robot's lower-body state goes through `cwi.features.lower_body_state` and
`stack_features`, the same functions M_l is built with, so policy and expert windows share one
feature definition. The term keeps its own rolling window of the last `AMP_WINDOW` frames (the
group has no mjlab history), because the window must be filled on reset, not zero-padded.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from mjlab.managers.observation_manager import ObservationGroupCfg, ObservationTermCfg
from mjlab.utils.lab_api.math import matrix_from_quat

from cwi.datasets.lower import AMP_WINDOW, LowerLayout
from cwi.env.commands import UPPER_COMMAND
from cwi.features import lower_body_state, stack_features
from cwi.robots import get_robot

if TYPE_CHECKING:
  from mjlab.entity import Entity
  from mjlab.envs import ManagerBasedRlEnv

  from cwi.env.resets import DataResetWriter

AMP_GROUP = "amp"
AMP_TERM = "window"


def robot_lower_body_frame(
  env: ManagerBasedRlEnv, robot: Entity, joint_ids: torch.Tensor, body_ids: torch.Tensor
) -> torch.Tensor:
  """(N, D) the current stacked lower-body state of every env's robot.

  Positions are taken relative to the env origin so the base height is above the env's ground
  (as M_l stores it); link positions enter relative to the base, so the shift cancels there.
  """
  data = robot.data
  origins = env.scene.env_origins
  state = lower_body_state(
    data.root_link_pos_w - origins,
    matrix_from_quat(data.root_link_quat_w),
    data.root_link_lin_vel_w,
    data.root_link_ang_vel_w,
    data.joint_pos[:, joint_ids],
    data.joint_vel[:, joint_ids],
    data.body_link_pos_w[:, body_ids] - origins[:, None],
    matrix_from_quat(data.body_link_quat_w[:, body_ids]),
  )
  return stack_features(state)


class AmpWindow:
  """Class-based observation term: the last `window` lower-body frames per env, (N, window * D),
  oldest first.

  The window advances once per env step (`common_step_counter`), however often the manager
  evaluates the term within a step: the reset path re-evaluates every env after a partial reset,
  and those envs must not shift twice. Envs reset since the last call get their whole window
  filled, so the discriminator never sees a jump from zeros or from the previous episode: with
  the expert frames that led to the start state when the episode started from M_l
  (`cwi.env.resets.DataResetWriter.amp_history`, found through the command named
  `params["reset_command"]`), and with the current (post-reset) frame repeated otherwise.
  """

  def __init__(self, cfg: ObservationTermCfg, env: ManagerBasedRlEnv) -> None:
    self._env = env
    layout = LowerLayout.from_spec(get_robot(cfg.params["robot"]))
    self.robot: Entity = env.scene[cfg.params["entity_name"]]
    joint_ids, _ = self.robot.find_joints(layout.joints, preserve_order=True)
    body_ids, _ = self.robot.find_bodies(layout.key_bodies, preserve_order=True)
    self.joint_ids = torch.tensor(joint_ids, device=env.device)
    self.body_ids = torch.tensor(body_ids, device=env.device)
    self.window = int(cfg.params.get("window", AMP_WINDOW))
    if self.window > AMP_WINDOW:
      raise ValueError(f"AMP window {self.window} is longer than M_l's start history allows")
    self._reset_command: str | None = cfg.params.get("reset_command")
    dim = self.current_frame().shape[1]
    self.buffer = torch.zeros(env.num_envs, self.window, dim, device=env.device)
    # Every env starts "just reset": the first evaluation fills whole windows.
    self._pending = torch.ones(env.num_envs, dtype=torch.bool, device=env.device)
    self._step: int | None = None

  @property
  def feature_dim(self) -> int:
    return self.buffer.shape[2]

  def current_frame(self) -> torch.Tensor:
    """(N, D) the frame the robot is in now; does not touch the window."""
    return robot_lower_body_frame(self._env, self.robot, self.joint_ids, self.body_ids)

  def terminal_window(self, env_ids: torch.Tensor) -> torch.Tensor:
    """(n, window * D) the windows envs `env_ids` ended their episode with: the stored frames
    shifted by one and the current (terminal) frame. Called before their reset replaces the
    state; like rewards, it sees kinematics one physics substep stale."""
    frame = self.current_frame()[env_ids]
    window = torch.cat([self.buffer[env_ids, 1:], frame[:, None]], dim=1)
    return window.reshape(len(env_ids), -1)

  def _reset_writer(self) -> DataResetWriter | None:
    name = self._reset_command
    if name is None or name not in self._env.command_manager.active_terms:
      return None
    return getattr(self._env.command_manager.get_term(name), "writer", None)

  def reset(self, env_ids: torch.Tensor | slice | None = None) -> None:
    # The reset state is not written to the sim yet (the manager resets before the env writes and
    # forwards), so only mark the envs; the next evaluation fills them from the new state.
    if env_ids is None:
      env_ids = slice(None)
    self._pending[env_ids] = True

  def __call__(self, env: ManagerBasedRlEnv, **params: object) -> torch.Tensor:
    del params  # Resolved at construction.
    frame = self.current_frame()
    step = env.common_step_counter
    if step != self._step:
      self.buffer = torch.roll(self.buffer, shifts=-1, dims=1)
      self._step = step
    # Within a step the state of running envs does not change, so re-writing the newest frame is
    # idempotent for them.
    self.buffer[:, -1] = frame
    if self._pending.any():
      ids = self._pending.nonzero().flatten()
      self.buffer[ids] = frame[ids, None].expand(-1, self.window, -1)
      writer = self._reset_writer()
      if writer is not None:
        ids = ids[writer.has_history[ids]]
        self.buffer[ids, :-1] = writer.amp_history[ids, -(self.window - 1) :]
      self._pending[:] = False
    return self.buffer.reshape(env.num_envs, -1)


def amp_group_cfg(robot: str, entity_name: str = "robot") -> ObservationGroupCfg:
  """The `amp` group: one `AmpWindow` term, no noise and no mjlab history (the term keeps its
  own window)."""
  term = ObservationTermCfg(
    func=AmpWindow,
    params={
      "robot": robot,
      "entity_name": entity_name,
      "window": AMP_WINDOW,
      "reset_command": UPPER_COMMAND,
    },
  )
  return ObservationGroupCfg({AMP_TERM: term}, enable_corruption=False, history_length=None)
