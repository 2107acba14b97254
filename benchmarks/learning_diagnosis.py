"""Why does (or doesn't) a short CPU training run learn? Per-iteration learning diagnostics of
`cwi train` and of mjlab's own `train` script, with cfg overrides applied at run time.

Both runs go through rsl_rl's `Logger.log` and `MLPModel.get_kl_divergence`; this script wraps
those two (logging only: nothing the learner computes changes) and writes one JSON line per
iteration: learning rate (at the start and end of the update, and its minimum), the KL of every
mini-batch (mean, max, and the KL after the first optimizer step: mini-batch 2's), the action std,
the mean episode length (rsl_rl's last-100-episode buffer, and the mean of the episodes that ended
in this iteration), the losses the learner returns (per-head value losses, per-group rewards, AMP
losses), and the env's episode extras (terminations, tracking metrics, reward terms).

  # CWI teacher, today's defaults, 128 envs, 40 iterations
  python benchmarks/learning_diagnosis.py cwi --num-envs 128 --iterations 40 --out base.jsonl
  # the same with overrides of the runner's dict cfg and of the env cfg (Python literals)
  python benchmarks/learning_diagnosis.py cwi --num-envs 128 --iterations 40 --out lr.jsonl \
    --agent algorithm.schedule='"fixed"' --agent algorithm.learning_rate=3e-4 \
    --env terminations.upper_far=None -- --no-randomization
  # mjlab's own G1 velocity task with its own train script (extra args go to it)
  python benchmarks/learning_diagnosis.py mjlab --num-envs 128 --iterations 40 --out g1.jsonl

Everything after `--` goes to `cwi train teacher` (cwi) or to mjlab's `train` (mjlab).
"""

from __future__ import annotations

import argparse
import ast
import json
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

MJLAB_TASK = "Mjlab-Velocity-Flat-Unitree-G1"
EXTRA_PREFIXES = (
  "Episode_Termination/",
  "Episode_Metrics/",
  "Episode_Reward/",
  "Episode_RewardGroup/",
  "Metrics/",
  "Curriculum/",
)


def parse_override(text: str) -> tuple[list[str], Any]:
  """'a.b.c=LITERAL' -> (['a', 'b', 'c'], value); a value that is no Python literal stays a
  string."""
  path, sep, raw = text.partition("=")
  if not sep:
    raise argparse.ArgumentTypeError(f"{text!r}: expected PATH=VALUE")
  try:
    value = ast.literal_eval(raw)
  except (ValueError, SyntaxError):
    value = raw
  return path.split("."), value


def set_path(root: Any, path: list[str], value: Any) -> None:
  """Set `root.path` where each step is a dict key or an attribute (cfg dataclasses); a dict
  key that is missing is refused (a typo must not pass silently)."""
  node = root
  for i, key in enumerate(path):
    last = i == len(path) - 1
    if isinstance(node, dict):
      if key not in node:
        raise KeyError(f"{'.'.join(path)}: no key {key!r} (has {sorted(node)})")
      if last:
        if value is None and key in node and ".".join(path[:1]) in ("terminations", "rewards"):
          del node[key]  # a term set to None is removed from its manager
        else:
          node[key] = value
      else:
        node = node[key]
    else:
      if not hasattr(node, key):
        raise AttributeError(f"{'.'.join(path)}: {type(node).__name__} has no field {key!r}")
      if last:
        setattr(node, key, value)
      else:
        node = getattr(node, key)


class Recorder:
  """Collects what rsl_rl computes in an iteration and writes one row per `Logger.log`."""

  def __init__(self, out: Path, trace_iterations: int) -> None:
    self.out = out
    self.trace_iterations = trace_iterations
    self.kls: list[float] = []
    self.lrs: list[float] = []
    self.lr_start: float | None = None
    self.lengths: list[float] = []
    self.alg: Any = None
    self.started = time.time()
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("")

  def on_kl(self, kl_mean: float) -> None:
    self.kls.append(kl_mean)
    if self.alg is not None:
      self.lrs.append(float(self.alg.learning_rate))

  def row(self, logger: Any, kwargs: dict[str, Any]) -> dict[str, Any]:
    it = int(kwargs["it"])
    loss = {k: float(v) for k, v in (kwargs.get("loss_dict") or {}).items() if v is not None}
    std = kwargs["action_std"]
    row: dict[str, Any] = {
      "it": it,
      "wall_s": round(time.time() - self.started, 1),
      "collect_s": round(float(kwargs["collect_time"]), 2),
      "learn_s": round(float(kwargs["learn_time"]), 2),
      "lr_start": self.lr_start,
      "lr": float(kwargs["learning_rate"]),
      "lr_min": min(self.lrs) if self.lrs else None,
      "lr_max": max(self.lrs) if self.lrs else None,
      "kl_mean": statistics.mean(self.kls) if self.kls else None,
      "kl_max": max(self.kls) if self.kls else None,
      "kl_first": self.kls[0] if self.kls else None,
      "kl_step1": self.kls[1] if len(self.kls) > 1 else None,
      "std": float(std.mean()),
      "std_min": float(std.min()),
      "std_max": float(std.max()),
      "ep_len_buf": statistics.mean(logger.lenbuffer) if logger.lenbuffer else None,
      "ep_len_it": statistics.mean(self.lengths) if self.lengths else None,
      "episodes_it": len(self.lengths),
      "ep_rew_buf": statistics.mean(logger.rewbuffer) if logger.rewbuffer else None,
      "loss": loss,
      "extras": episode_extras(logger.ep_extras),
    }
    if it < self.trace_iterations:
      row["kl_trace"] = [round(k, 5) for k in self.kls]
      row["lr_trace"] = [float(f"{x:.3g}") for x in self.lrs]
    return row

  def write(self, row: dict[str, Any]) -> None:
    with self.out.open("a") as f:
      f.write(json.dumps(row) + "\n")
    length = row["ep_len_it"] if row["ep_len_it"] is not None else float("nan")
    extras = row["extras"]
    fall = extras.get("Episode_Termination/fall", extras.get("Episode_Termination/fell_over"))
    print(
      f"[diag] it {row['it']:4d} lr {row['lr_start'] or 0:.2e}->{row['lr']:.2e} "
      f"kl mean {row['kl_mean'] or 0:.4f} max {row['kl_max'] or 0:.4f} "
      f"std {row['std']:.3f} len {length:6.1f} (buf {row['ep_len_buf'] or 0:6.1f}) "
      f"fall {fall if fall is not None else float('nan'):.2f} "
      + " ".join(f"{k} {v:.4g}" for k, v in row["loss"].items() if k.startswith("reward_")),
      flush=True,
    )

  def next_iteration(self) -> None:
    self.kls, self.lrs, self.lengths = [], [], []
    self.lr_start = float(self.alg.learning_rate) if self.alg is not None else None


def episode_extras(ep_extras: list[dict]) -> dict[str, float]:
  """The means of the env's episode extras, as rsl_rl's logger takes them."""
  import torch

  sums: dict[str, list[float]] = {}
  for info in ep_extras:
    for key, value in info.items():
      if not key.startswith(EXTRA_PREFIXES):
        continue
      t = value if isinstance(value, torch.Tensor) else torch.tensor([float(value)])
      sums.setdefault(key, []).extend(t.reshape(-1).float().cpu().tolist())
  return {k: round(statistics.mean(v), 5) for k, v in sums.items() if v}


def install(recorder: Recorder) -> None:
  """Wrap rsl_rl's logger and KL (both only observed)."""
  import torch
  from rsl_rl.models import MLPModel
  from rsl_rl.runners import OnPolicyRunner
  from rsl_rl.utils.logger import Logger

  kl_original = MLPModel.get_kl_divergence

  def get_kl_divergence(self, old_params, new_params):
    kl = kl_original(self, old_params, new_params)
    recorder.on_kl(float(kl.mean()))
    return kl

  MLPModel.get_kl_divergence = get_kl_divergence  # type: ignore[method-assign]

  log_original = Logger.log

  def log(self, *args, **kwargs):
    recorder.write(recorder.row(self, kwargs))
    out = log_original(self, *args, **kwargs)
    recorder.next_iteration()
    return out

  Logger.log = log  # type: ignore[method-assign]

  step_original = Logger.process_env_step

  def process_env_step(self, rewards, dones, extras, intrinsic_rewards=None):
    if self.writer is not None:
      ended = (dones > 0).nonzero(as_tuple=False)[:, 0]
      if len(ended):
        # cur_episode_length is incremented inside; the ended episodes' lengths are +1.
        recorder.lengths.extend((self.cur_episode_length[ended] + 1).reshape(-1).tolist())
    return step_original(self, rewards, dones, extras, intrinsic_rewards)

  Logger.process_env_step = process_env_step  # type: ignore[method-assign]

  init_original = OnPolicyRunner.__init__

  def init(self, *args, **kwargs):
    init_original(self, *args, **kwargs)
    recorder.alg = self.alg
    recorder.lr_start = float(self.alg.learning_rate)

  OnPolicyRunner.__init__ = init  # type: ignore[method-assign]
  del torch


def apply(overrides: list[tuple[list[str], Any]]) -> Callable[[Any], Any]:
  def patch(cfg: Any) -> Any:
    for path, value in overrides:
      set_path(cfg, path, value)
    return cfg

  return patch


def narrow_goal_box(box: dict[str, tuple[float, float]]) -> None:
  """Sample the locomotion goals in the command box intersected with `box` (a curriculum's first
  stage: e.g. base heights near standing); the robot's box itself (observations, clamps,
  viewer) is left as it is."""
  from dataclasses import replace

  import cwi.env.commands as commands

  original = commands.sample_locomotion_goals

  def sample(num, ranges, zero_velocity_share, generator=None):
    narrowed = {}
    for name, (lo, hi) in box.items():
      low, high = getattr(ranges, name)
      narrowed[name] = (max(low, lo), min(high, hi))
    return original(num, replace(ranges, **narrowed), zero_velocity_share, generator)

  commands.sample_locomotion_goals = sample  # type: ignore[assignment]


def parse_box(text: str) -> tuple[str, tuple[float, float]]:
  name, sep, rng = text.partition("=")
  lo, comma, hi = rng.partition(",")
  if not sep or not comma:
    raise argparse.ArgumentTypeError(f"{text!r}: expected FIELD=LOW,HIGH (base_height=0.7,0.9)")
  return name, (float(lo), float(hi))


def train_module() -> Any:
  """`cwi train`'s module: cwi.scripts.train after the package restructuring, before it
  cwi.learning.train (this script runs on either tree)."""
  import importlib

  try:
    return importlib.import_module("cwi.scripts.train")
  except ModuleNotFoundError:
    return importlib.import_module("cwi.learning.train")


def set_oli_effort_fraction(fraction: float) -> None:
  """Oli's action scale = `fraction` x effort limit / stiffness (default 1.0; G1's rule: 0.25),
  set before the robot spec is first built (it is cached), so the env, the reset writer and an
  export in this process all see the same scale."""
  import cwi.robots as robots
  import cwi.robots.oli as oli

  if robots.get_robot.cache_info().currsize:  # type: ignore[attr-defined]
    raise RuntimeError("the robot spec was built before the action scale could be set")
  oli.OLI_ACTION_SCALE_EFFORT_FRACTION = fraction


def run_cwi(args: argparse.Namespace, rest: list[str]) -> None:
  if args.oli_effort_fraction is not None:
    set_oli_effort_fraction(args.oli_effort_fraction)
  from cwi.cli import main as cwi_main

  train = train_module()
  if args.goal_box:
    narrow_goal_box(dict(args.goal_box))

  agent_patch = apply(args.agent)
  env_patch = apply(args.env)
  agent_cfg_original = train.agent_cfg
  make_env_cfg_original = train.make_env_cfg

  def agent_cfg(options):
    return agent_patch(agent_cfg_original(options))

  def make_env_cfg(*a, **kw):
    return env_patch(make_env_cfg_original(*a, **kw))

  train.agent_cfg = agent_cfg  # type: ignore[assignment]
  train.make_env_cfg = make_env_cfg  # type: ignore[assignment]
  argv = ["train", "teacher", "--num-envs", str(args.num_envs)]
  argv += ["--max-iterations", str(args.iterations), "--log-root", args.log_root, *rest]
  code = cwi_main(argv)
  if code:
    raise SystemExit(code)


def run_mjlab(args: argparse.Namespace, rest: list[str]) -> None:
  import mjlab.scripts.train as mjlab_train

  if args.agent or args.env:
    raise SystemExit("mjlab: pass overrides as its own flags after -- (--agent.algorithm....)")
  sys.argv = [
    "train",
    MJLAB_TASK,
    "--env.scene.num-envs",
    str(args.num_envs),
    "--agent.max-iterations",
    str(args.iterations),
    "--gpu-ids",
    "None",
    "--log-root",
    args.log_root,
    *rest,
  ]
  mjlab_train.main()


def main() -> None:
  argv = sys.argv[1:]
  rest: list[str] = []
  if "--" in argv:
    i = argv.index("--")
    argv, rest = argv[:i], argv[i + 1 :]
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
  p.add_argument("which", choices=["cwi", "mjlab"])
  p.add_argument("--num-envs", type=int, default=128)
  p.add_argument("--iterations", type=int, default=40)
  p.add_argument("--out", type=Path, required=True, help="JSON lines, one per iteration")
  p.add_argument("--log-root", default="/tmp/cwi_diag_logs")
  p.add_argument("--trace-iterations", type=int, default=3, help="full KL / lr trace of these")
  p.add_argument("--agent", type=parse_override, action="append", default=[])
  p.add_argument("--env", type=parse_override, action="append", default=[])
  p.add_argument(
    "--goal-box",
    type=parse_box,
    action="append",
    default=[],
    help="cwi: sample goals in the box narrowed to FIELD=LOW,HIGH (lin_vel_x, lin_vel_y, "
    "ang_vel_z, base_height); repeatable",
  )
  p.add_argument(
    "--oli-effort-fraction",
    type=float,
    default=None,
    help="cwi: Oli's action scale as this fraction of effort limit / stiffness (default 1.0)",
  )
  p.add_argument("--threads", type=int, default=0, help="torch threads (0: leave as is)")
  args = p.parse_args(argv)
  if args.threads:
    import torch

    torch.set_num_threads(args.threads)
  install(Recorder(args.out, args.trace_iterations))
  (run_cwi if args.which == "cwi" else run_mjlab)(args, rest)


if __name__ == "__main__":
  main()
