"""`cwi eval`: one protocol for every method (paper Sec. IV).

N episodes, one per env, of at most `episode_s` seconds: upper-body references from M_u's held-out
split (`eval`, 15 % of the clips), one locomotion goal per episode drawn uniformly in the robot's
command box (with the task's share of zero-velocity goals), no domain randomisation, fixed seeds.
The policy acts with its mean action. Every step of every running episode is recorded and scored
by `cwi.evaluation.metrics`; the JSON carries the protocol and the checkpoint's provenance.

Every metric comes with a 95 % confidence interval (`metrics_ci95`): a percentile bootstrap over
episodes, seeded with the protocol's seed (`metrics.bootstrap_intervals`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cwi.evaluation import metrics
from cwi.files import write_json
from cwi.metric_catalogue import CATALOGUE
from cwi.runs import TrainedRun, method_of_checkpoint, task_of_checkpoint

__all__ = ["method_of_checkpoint", "task_of_checkpoint"]  # their home is cwi.runs

PROTOCOL_VERSION = 2
"""2: d_dtw scores each episode against the clip kind of the goal it started with (version 1
read the goal kind after the rollout, when fallen and timed-out envs had drawn new goals)."""

CPU_EPISODES = 64
GPU_EPISODES = 4096
"""The default episode counts (`EvalProtocol.episodes`); their resolution is stated there."""
CI_LEVEL = 0.95
"""The confidence level of `metrics_ci95`."""
STATISTICS_KEYS = frozenset({"bootstrap"})
"""Protocol keys that set how intervals are computed, not what is measured: results that differ
only there are comparable (`cwi compare`)."""


@dataclass
class EvalProtocol:
  """What every method of a study is evaluated with (`cwi compare` evaluates runs with one).

  Resolution of the episode count: SR is a binomial proportion, so its 95 % interval is about
  +-1.96 sqrt(p (1 - p) / n). The CPU default n = 64 gives SR to +-12.2 % at p = 0.5 and +-7.4 %
  at p = 0.9 (enough to tell a broken policy from a working one); the GPU default n = 4096 gives
  +-1.5 % at p = 0.5, +-0.9 % at p = 0.9 and +-0.3 % at p = 0.99, which resolves the paper's
  error-metric gaps between methods. The paper's SR gaps (< 0.1 %) need both intervals within
  +-0.05 %: n = 1.96^2 p (1 - p) / 0.0005^2, about 152 000 episodes at p = 0.99 (15 000 at
  p = 0.999): beyond one rollout here (one env per episode) and out of reach on a CPU.
  """

  episodes: int | None = None
  """Episodes, one env each; default 64 on the CPU, 4096 on a GPU (`--device cuda:0`)."""
  episode_s: float = 10.0
  seed: int = 0
  dataset: str = ""
  """The dataset whose held-out M_u split is replayed; "" = the synthetic one."""
  device: str = "cpu"
  ci_resamples: int = metrics.DEFAULT_BOOTSTRAP_RESAMPLES
  """Bootstrap resamples of the episodes for the 95 % intervals (seeded with `seed`)."""

  def num_episodes(self) -> int:
    """`episodes`, or the device's default when it is None."""
    if self.episodes is not None:
      return self.episodes
    return CPU_EPISODES if self.device == "cpu" else GPU_EPISODES


@dataclass(kw_only=True)
class EvalOptions(EvalProtocol):
  checkpoint: str
  task: str | None = None
  """The task the checkpoint was trained on; read from its run's summary.json when not given."""
  out: str | None = None
  """Metrics JSON path; default `<checkpoint>.eval.json` next to the checkpoint."""


def run_eval(options: EvalOptions, log: Callable[[str], None] = print) -> dict:
  import torch
  from mjlab.rl import RslRlVecEnvWrapper

  from cwi.env.commands import LOCO_COMMAND, UPPER_COMMAND, UpperReferenceCommand
  from cwi.env.data import library_paths
  from cwi.env.grouped import CwiRlEnv

  episodes = options.num_episodes()
  if episodes < 1 or options.episode_s <= 0:
    raise ValueError("--episodes must be at least 1 and --episode-s positive")
  if options.ci_resamples < 1:
    raise ValueError(f"--ci-resamples must be at least 1, got {options.ci_resamples}")
  # Read (safely) and checked before any env is built.
  run = TrainedRun.open(options.checkpoint, options.task)
  task = run.require_task()
  torch.manual_seed(options.seed)

  def protocol(cfg) -> None:
    cfg.seed = options.seed
    cfg.episode_length_s = options.episode_s
    cfg.commands[UPPER_COMMAND].split = "eval"
    # One goal per episode, so each episode is scored against one curated clip kind.
    cfg.commands[LOCO_COMMAND].resampling_time_range = (1.0e9, 1.0e9)

  # The method's own actions / observations (a baseline's) come last; the protocol stays shared.
  cfg = run.env_cfg("eval", episodes, options.dataset, adjust=protocol)
  env = RslRlVecEnvWrapper(CwiRlEnv(cfg, device=options.device))
  try:
    base = env.unwrapped
    policy = run.actor(env.get_observations(), env.num_actions, options.device)
    steps = round(options.episode_s / base.step_dt)
    log(f"[eval] {task}: {episodes} episodes x {options.episode_s} s on {options.device}")
    record = rollout(env, policy, steps)
    upper = base.command_manager.get_term(UPPER_COMMAND)
    if not isinstance(upper, UpperReferenceCommand):
      raise TypeError(f"{task}: commands['upper'] is a {type(upper).__name__}, not CWI's")
    dataset = upper.dataset
  finally:
    env.close()
  clips = reference_clips(library_paths(dataset))
  # What the metrics read: the record bar the goal kind (zero_velocity, dtw_by_kind's).
  measured = metrics.MetricArrays(**{k: v for k, v in record.items() if k != "zero_velocity"})
  # d_dtw is None (JSON null) where no episode had a finite DTW distance.
  scores: dict[str, float | None] = {**metrics.summarize(**measured, dt=base.step_dt)}
  dtw = dtw_by_kind(record, clips)
  scored = dtw[np.isfinite(dtw)]
  scores["d_dtw"] = float(scored.mean()) if scored.size else None
  statistics = metrics.episode_statistics(**measured, dt=base.step_dt, per_episode={"d_dtw": dtw})
  intervals = metrics.bootstrap_intervals(statistics, options.ci_resamples, CI_LEVEL, options.seed)
  result = {
    "task": task,
    "metrics": scores,
    "metrics_ci95": {name: intervals.get(name) for name in scores},
    "protocol": {
      "version": PROTOCOL_VERSION,
      "episodes": episodes,
      "episode_s": options.episode_s,
      "seed": options.seed,
      "upper_reference_split": "eval",
      "goals": "uniform in the command box, one per episode, task's zero-velocity share",
      "randomization": False,
      "policy": "mean action",
      "dataset": str(dataset),
      "bootstrap": {
        "method": "percentile bootstrap over episodes (metrics.bootstrap_intervals)",
        "level": CI_LEVEL,
        "resamples": options.ci_resamples,
        "seed": options.seed,
      },
    },
    "checkpoint": run.provenance(),
  }
  out = Path(options.out) if options.out else run.metrics_file()
  write_json(out, result)
  log(format_table(result))
  log(f"written: {out}")
  return result


def rollout(env, policy, steps: int) -> dict[str, np.ndarray]:
  """Run every env for one episode of at most `steps` steps; record what the metrics read. An
  env whose episode ended is masked out (`alive` False) for the rest of the horizon."""
  import torch

  from cwi.env import mdp
  from cwi.env.commands import LOCO_COMMAND, UPPER_COMMAND

  base = env.unwrapped
  robot = base.scene["robot"]
  upper = base.command_manager.get_term(UPPER_COMMAND)
  loco = base.command_manager.get_term(LOCO_COMMAND)
  spec_ids = _ids(base)
  alive = torch.ones(base.num_envs, dtype=torch.bool, device=base.device)
  rows: dict[str, list[torch.Tensor]] = {}

  def put(name: str, value: torch.Tensor) -> None:
    rows.setdefault(name, []).append(value.detach().float().cpu())

  obs = env.get_observations()
  with torch.inference_mode():
    for _ in range(steps):
      # State at the start of the step, against the reference of this step.
      pos, rot = mdp.links_b(robot, spec_ids["key_bodies"])
      hand_pos, hand_rot = mdp.hand_frames_b(robot, spec_ids["hand_sites"])
      ref_hand_pos, ref_hand_rot = mdp.hand_frames_from_keypoints(
        upper.ref["hand_keypoints"], upper.reference.hand_keypoint_offsets
      )
      goal = base.command_manager.get_command(LOCO_COMMAND)
      put("alive", alive.clone())
      # The goal kind of this step's episode, read now: an env that ends is reset inside
      # env.step and draws its next goal there.
      put("zero_velocity", loco.zero_velocity)
      put("body_pos", pos)
      put("ref_body_pos", upper.ref["body_pos"])
      put("body_rot", rot)
      put("ref_body_rot", upper.ref["body_rot"])
      put("hand_pos", hand_pos)
      put("ref_hand_pos", ref_hand_pos)
      put("hand_rot", hand_rot)
      put("ref_hand_rot", ref_hand_rot)
      put("lin_vel_xy", mdp.heading_frame_lin_vel_xy(robot))
      put("cmd_lin_vel_xy", goal[:, :2])
      put("yaw_rate", robot.data.root_link_ang_vel_w[:, 2])
      put("cmd_yaw_rate", goal[:, 2])
      put("height", mdp.base_height(base, robot))
      put("cmd_height", goal[:, 3])
      put("joint_pos", robot.data.joint_pos[:, spec_ids["joints"]])
      put("lower_joint_pos", robot.data.joint_pos[:, spec_ids["lower_joints"]])
      obs, _, dones, _ = env.step(policy(obs))
      fell = base.termination_manager.terminated & alive
      put("fell", fell)
      alive &= dones == 0
  record = {k: torch.stack(v).numpy() for k, v in rows.items()}
  record["alive"] = record["alive"].astype(bool)
  record["fell"] = record["fell"].astype(bool)
  record["zero_velocity"] = record["zero_velocity"].astype(bool)
  record["episode_id"] = np.broadcast_to(np.arange(base.num_envs), record["alive"].shape).copy()
  return record


def _ids(base) -> dict[str, list[int]]:
  from cwi.env.commands import UPPER_COMMAND
  from cwi.robots import get_robot
  from cwi.robots.spec import UPPER_KEY_ROLES

  robot = base.scene["robot"]
  spec = get_robot(base.command_manager.get_term(UPPER_COMMAND).cfg.robot)
  keys = [spec.upper_key_bodies[r] for r in UPPER_KEY_ROLES]
  bodies, _ = robot.find_bodies(keys, preserve_order=True)
  sites, _ = robot.find_sites([f.site for f in spec.hand_frames], preserve_order=True)
  joints, _ = robot.find_joints(spec.joint_names, preserve_order=True)
  lower, _ = robot.find_joints(spec.lower_joints, preserve_order=True)
  return {"key_bodies": bodies, "hand_sites": sites, "joints": joints, "lower_joints": lower}


def reference_clips(libraries: dict[str, Path]) -> dict[str, list[np.ndarray]]:
  """The curated clips' lower joint trajectories (M_l walk / squat), one array per clip."""
  from cwi.datasets.lower import KINDS, LowerBodyLibrary

  out: dict[str, list[np.ndarray]] = {}
  for kind in KINDS:
    lib = LowerBodyLibrary(libraries[kind])
    out[kind] = [np.asarray(lib.clip(c)["joint_pos"]) for c in range(lib.num_clips)]
  return out


def dtw_by_kind(record: dict[str, np.ndarray], clips: dict[str, list[np.ndarray]]) -> np.ndarray:
  """(n,) each episode's d_dtw (order of `metrics.episode_index`; NaN when not scored): an
  episode started with a walking goal against the walk clips, one started with a zero-velocity
  (height) goal against the squat clips. The kind is the recorded `zero_velocity` (T, E) at the
  episode's first step, so a goal drawn later (by an env that ended and restarted) is not its."""
  alive, ids = record["alive"], record["episode_id"]
  index, n = metrics.episode_index(alive, ids)
  squat = metrics.episode_start_values(record["zero_velocity"], alive, ids).astype(bool)
  out = np.full(n, np.nan)
  for kind, episodes in (("walk", ~squat), ("squat", squat)):
    if not episodes.any() or not clips.get(kind):
      continue
    steps = (index >= 0) & episodes[np.maximum(index, 0)]  # every step of those episodes
    # Numbered in the same (env, id) order on the subset, so the values map back in order.
    out[episodes] = metrics.lower_body_dtw_per_episode(
      record["lower_joint_pos"], steps, ids, clips[kind]
    )
  return out


def provenance(checkpoint: Path) -> dict:
  """What an evaluation records about a checkpoint (`TrainedRun.provenance`)."""
  return TrainedRun.open(checkpoint).provenance()


def format_interval(interval: object) -> str:
  """`[lo, hi]` of a `metrics_ci95` entry, or "n/a" (none, or an older JSON without them)."""
  if not isinstance(interval, list | tuple) or len(interval) != 2:
    return "n/a"
  if not all(isinstance(v, int | float) and np.isfinite(v) for v in interval):
    return "n/a"
  return f"[{interval[0]:.4g}, {interval[1]:.4g}]"


def format_table(result: dict) -> str:
  intervals = result.get("metrics_ci95") or {}
  episodes = result.get("protocol", {}).get("episodes", "?")
  lines = [
    f"{result['task']}  ({result['checkpoint']['path']})",
    f"{'metric':<12} {'value':>10} {'unit':<8} 95 % CI (bootstrap over {episodes} episodes)",
  ]
  for name, info in CATALOGUE.items():
    value = result["metrics"].get(name)
    text = "n/a" if value is None else f"{value:10.4g}"
    lines.append(f"{name:<12} {text:>10} {info.unit:<8} {format_interval(intervals.get(name))}")
  return "\n".join(lines)
