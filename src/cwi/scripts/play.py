"""`cwi play`: a CWI task under a zero, random or trained policy, in mjlab's viewers or headless.

Mirrors mjlab's `run_play` (mjlab/scripts/play.py) on `CwiRlEnv` and the task's play cfg. Under a
viewer the commands draw their debug markers and (viser) show their controls; `viewer="none"`
steps the env headless and prints one summary line per second of sim time.

A script at the face level (as mjlab's scripts): it opens a trained run (`cwi.runs`), so it sits
above the task layer, the env and the learner.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Protocol

if TYPE_CHECKING:
  import torch
  from mjlab.rl import RslRlVecEnvWrapper

Agent = Literal["zero", "random"]
Viewer = Literal["auto", "viser", "native", "none"]
UPPER_ERROR_METRIC = "upper_pos_error_m"
HAND_ERROR_METRIC = "hand_pos_error_m"


class Policy(Protocol):
  """What the viewers and `run_headless` step with: observations (mjlab's viewers pass the
  wrapper's TensorDict, whatever their protocol says) to actions; the parameter is named `obs`
  as in mjlab's `PolicyProtocol`."""

  def __call__(self, obs: Any) -> torch.Tensor: ...


@dataclass(frozen=True)
class PlayOptions:
  agent: Agent | None = None
  """Dummy policy: zero or uniform random actions in [-1, 1]; default zero, or the checkpoint's
  policy when `checkpoint` is given (the two exclude each other)."""
  checkpoint: str | None = None
  """An rsl_rl checkpoint (.pt) of this task's policy."""
  dataset: str | None = None
  """CWI dataset folder (`cwi dataset build`); default: the robot's synthetic one."""
  num_envs: int | None = None
  """Default: the task's play cfg (16)."""
  device: str | None = None
  """Default: cuda:0 when available, else cpu."""
  viewer: Viewer = "auto"
  """auto = native with a display, viser (browser) otherwise; none = headless, `steps` steps."""
  steps: int = 500
  """Env steps to run headless (viewer none only)."""


@dataclass
class StepSummary:
  """What the headless run accumulates between two summary lines."""

  steps: int = 0
  reward: float = 0.0
  terminations: int = 0
  upper_error: float = 0.0
  hand_error: float = 0.0

  def add(self, reward: float, terminations: int, upper_error: float, hand_error: float) -> None:
    self.steps += 1
    self.reward += reward
    self.terminations += terminations
    self.upper_error += upper_error
    self.hand_error += hand_error

  def line(self, sim_time_s: float) -> str:
    n = max(self.steps, 1)
    return (
      f"t={sim_time_s:6.2f} s  reward/step {self.reward / n:+.4f}  "
      f"terminations {self.terminations}  K_u error {self.upper_error / n:.3f} m  "
      f"hand error {self.hand_error / n:.3f} m"
    )


def run_play(task: str, options: PlayOptions) -> int:
  """Play `task`; returns the exit status. An unknown task is a ValueError listing the CWI ids,
  a missing checkpoint a FileNotFoundError naming it (both before anything is built)."""
  # Imported here so that `cwi` can build its parser from `PlayOptions` without the env stack.
  from cwi.env.commands import LOCO_COMMAND, UPPER_COMMAND, UpperReferenceCommandCfg, command_cfg
  from cwi.tasks.ids import parse_task_id

  parse_task_id(task)
  if options.agent is not None and options.checkpoint is not None:
    raise ValueError("give either --agent or --checkpoint, not both")
  checkpoint = Path(options.checkpoint) if options.checkpoint is not None else None
  if checkpoint is not None and not checkpoint.is_file():
    raise FileNotFoundError(f"checkpoint file not found: {checkpoint}")
  if options.viewer == "none" and options.steps < 1:
    raise ValueError(f"--steps must be at least 1 without a viewer, got {options.steps}")

  import torch
  from mjlab.rl import RslRlVecEnvWrapper
  from mjlab.utils.torch import configure_torch_backends

  from cwi.env.grouped import CwiRlEnv
  from cwi.tasks.registry import registered_env_cfg, registered_rl_cfg

  configure_torch_backends()
  device = options.device or ("cuda:0" if torch.cuda.is_available() else "cpu")
  agent_cfg = registered_rl_cfg(task)
  run = None
  if checkpoint is not None:
    from cwi.runs import TrainedRun

    # Read (safely) before anything is built; played on the task given, with the checkpoint's
    # method's actions and observations (a baseline's, as `cwi eval`).
    run = TrainedRun.open(checkpoint, task)
    env_cfg = run.env_cfg("play", options.num_envs, options.dataset)
  else:
    env_cfg = registered_env_cfg(task, play=True)
    if options.dataset is not None:
      upper = command_cfg(env_cfg.commands, UPPER_COMMAND, UpperReferenceCommandCfg)
      upper.dataset = options.dataset
    if options.num_envs is not None:
      env_cfg.scene.num_envs = options.num_envs
  if options.viewer != "none":
    # Play cfg only: the training cfg keeps debug drawing off.
    for name in (LOCO_COMMAND, UPPER_COMMAND):
      env_cfg.commands[name].debug_vis = True

  env = RslRlVecEnvWrapper(
    CwiRlEnv(cfg=env_cfg, device=device), clip_actions=agent_cfg.clip_actions
  )
  try:
    if run is not None:
      print(f"[INFO]: Loading checkpoint: {checkpoint}")
      groups = agent_cfg.obs_groups["actor"]
      policy: Policy = run.actor(env.get_observations(), env.num_actions, device, groups)
    else:
      policy = dummy_policy(env, options.agent or "zero")
    _run_viewer(env, policy, options)
  finally:
    env.close()
  return 0


def dummy_policy(env: RslRlVecEnvWrapper, agent: Agent) -> Policy:
  import torch

  shape = env.unwrapped.action_space.shape
  device = env.unwrapped.device
  if agent == "zero":
    return lambda obs: torch.zeros(shape, device=device)
  return lambda obs: 2 * torch.rand(shape, device=device) - 1


def _run_viewer(env: RslRlVecEnvWrapper, policy: Policy, options: PlayOptions) -> None:
  viewer = options.viewer
  if viewer == "auto":
    has_display = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    viewer = "native" if has_display else "viser"
  if viewer == "none":
    run_headless(env, policy, options.steps)
    return
  from mjlab.viewer import NativeMujocoViewer, ViserPlayViewer

  if viewer == "native":
    NativeMujocoViewer(env, policy).run()
  else:
    ViserPlayViewer(env, policy).run()


def run_headless(env: RslRlVecEnvWrapper, policy: Policy, steps: int) -> None:
  """`steps` env steps; a line per second of sim time (and one for a final partial second): mean
  reward per step, failures (terminations other than time-outs), mean K_u and hand errors."""
  import torch

  base = env.unwrapped
  metrics = base.metrics_manager.cfg
  if metrics is None:
    raise TypeError("cwi play (headless) needs the task's metrics; the env has no metrics manager")
  # The metrics manager's cfg terms hold the resolved entity cfgs, so they can be evaluated as is.
  upper, hands = metrics[UPPER_ERROR_METRIC], metrics[HAND_ERROR_METRIC]
  per_second = max(1, round(1.0 / base.step_dt))
  summary = StepSummary()
  obs = env.get_observations()
  with torch.inference_mode():
    for step in range(1, steps + 1):
      obs, reward, _, _ = env.step(policy(obs))
      summary.add(
        float(reward.mean()),
        # Failures only (time-outs are `truncated`); still this step's value after the auto-reset.
        int(base.termination_manager.terminated.sum()),
        float(upper.func(base, **upper.params).mean()),
        float(hands.func(base, **hands.params).mean()),
      )
      if step % per_second == 0 or step == steps:
        print(summary.line(step * base.step_dt), flush=True)
        summary = StepSummary()
