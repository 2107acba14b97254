"""Env-steps per second of a cwi robot scene against mjlab's own G1 velocity task, same process.

  python benchmarks/env_throughput.py --num-envs 256 --steps 100 --device cpu

Prints one JSON object. The baseline is mjlab's `Mjlab-Velocity-Flat-Unitree-G1` task (full
manager stack); ours is the standing scene of `cwi.robots.standing` (PD at q0, minimal managers), so
the ratio measures robot-model cost (contacts, DoF) plus manager overhead, not learning.
"""

from __future__ import annotations

import json
import time
import warnings
from dataclasses import dataclass

import torch
import tyro

warnings.filterwarnings("ignore", message=r".*torch\.jit\.script.*", category=FutureWarning)


@dataclass
class Args:
  num_envs: int = 256
  steps: int = 100
  warmup: int = 10
  device: str = "cpu"
  robots: tuple[str, ...] = ("oli", "g1")


def _steps_per_second(env, steps: int, warmup: int) -> float:
  env.reset()
  dim = env.action_manager.total_action_dim
  actions = torch.zeros(env.num_envs, dim, device=env.device)
  for _ in range(warmup):  # includes Warp kernel compilation on first use
    env.step(actions)
  if env.device.startswith("cuda"):
    torch.cuda.synchronize()
  start = time.perf_counter()
  for _ in range(steps):
    env.step(0.1 * torch.randn_like(actions))
  if env.device.startswith("cuda"):
    torch.cuda.synchronize()
  return env.num_envs * steps / (time.perf_counter() - start)


def main(args: Args) -> dict:
  import mjlab.tasks  # noqa: F401  (registers mjlab's tasks)
  from mjlab.envs import ManagerBasedRlEnv
  from mjlab.tasks.registry import load_env_cfg

  from cwi.robots import get_robot
  from cwi.robots.standing import standing_env_cfg

  baseline_cfg = load_env_cfg("Mjlab-Velocity-Flat-Unitree-G1")
  baseline_cfg.scene.num_envs = args.num_envs
  env = ManagerBasedRlEnv(baseline_cfg, device=args.device)
  baseline = _steps_per_second(env, args.steps, args.warmup)
  env.close()
  result: dict = {
    "device": args.device,
    "num_envs": args.num_envs,
    "steps": args.steps,
    "baseline": {"task": "Mjlab-Velocity-Flat-Unitree-G1", "env_steps_per_s": round(baseline, 1)},
  }
  for name in args.robots:
    env = ManagerBasedRlEnv(standing_env_cfg(get_robot(name), args.num_envs), device=args.device)
    ours = _steps_per_second(env, args.steps, args.warmup)
    env.close()
    result[f"{name}_standing"] = {
      "env_steps_per_s": round(ours, 1),
      "ratio_to_baseline": round(ours / baseline, 3),
    }
  print(json.dumps(result, indent=2))
  return result


if __name__ == "__main__":
  main(tyro.cli(Args))
