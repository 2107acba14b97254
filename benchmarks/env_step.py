"""Env-steps per second of the CWI training tasks against mjlab's own G1 velocity task, same run.

  python benchmarks/env_step.py --num-envs 64 --steps 100            # CPU
  python benchmarks/env_step.py --device cuda:0 --out step.json      # GPU, 4096 envs
  python benchmarks/env_step.py --profile                            # + cProfile of each CWI task

Each task's training cfg (`load_env_cfg`) is built at `--num-envs`, reset, warmed up (which also
compiles the Warp kernels), then `--steps` steps of uniform random actions in [-1, 1] are timed
(only `env.step`; the actions are drawn beforehand). One env is alive at a time. The baseline
`Mjlab-Velocity-Flat-Unitree-G1` runs first and again last, so drift on a shared machine shows; the
ratios are to the mean of its two runs. Target: a CWI step costs at most `TARGET_RATIO` x the
baseline's. `--profile` runs cProfile over a second, separately timed loop of each CWI task and
prints the functions of `cwi` and of mjlab's managers / env / sim by cumulative time per step
(cProfile inflates Python-heavy code, so read its figures as shares, not as timings). On a small
shared CPU machine, `--torch-threads 1` gives steadier figures (see the option's help).
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import gc
import io
import json
import pstats
import re
import time
import warnings
from pathlib import Path

import torch

warnings.filterwarnings("ignore", message=r".*torch\.jit\.script.*", category=FutureWarning)

BASELINE = "Mjlab-Velocity-Flat-Unitree-G1"
DEFAULT_TASKS = ("Cwi-Teacher-Oli", "Cwi-Student-Oli")
TARGET_RATIO = 1.3
"""A CWI env step may cost at most this many baseline env steps (same num_envs, device)."""
PROFILE_FILTER = r"/cwi/|/mjlab/(managers|envs|sim)/"
"""Files whose functions the profile table lists (cwi, and mjlab's managers / env / sim)."""


def _sync(device: str) -> None:
  if device.startswith("cuda"):
    torch.cuda.synchronize()


def _make_env(task: str, num_envs: int, device: str):
  from mjlab.envs import ManagerBasedRlEnv
  from mjlab.tasks.registry import load_env_cfg

  from cwi.env.grouped import CwiRlEnv

  cfg = load_env_cfg(task)
  cfg.scene.num_envs = num_envs
  cls = CwiRlEnv if task.startswith("Cwi-") else ManagerBasedRlEnv
  return cls(cfg, device=device)


def _random_actions(env, steps: int, seed: int) -> torch.Tensor:
  gen = torch.Generator(device=env.device).manual_seed(seed)
  shape = (steps, env.num_envs, env.action_manager.total_action_dim)
  return torch.rand(shape, generator=gen, device=env.device) * 2.0 - 1.0


def _time_steps(env, actions: torch.Tensor) -> float:
  """Seconds per env.step over `actions` (steps, N, A)."""
  _sync(env.device)
  start = time.perf_counter()
  for a in actions:
    env.step(a)
  _sync(env.device)
  return (time.perf_counter() - start) / len(actions)


def _profile_steps(env, actions: torch.Tensor, top: int) -> list[dict]:
  profiler = cProfile.Profile()
  _sync(env.device)
  profiler.enable()
  for a in actions:
    env.step(a)
  _sync(env.device)
  profiler.disable()
  stats = pstats.Stats(profiler).stats  # {(file, line, func): (cc, ncalls, tottime, cumtime, _)}
  steps = len(actions)
  keep = re.compile(PROFILE_FILTER)
  rows = []
  for (file, line, func), (_, ncalls, tottime, cumtime, _) in stats.items():
    if not keep.search(file):
      continue
    short = re.sub(r"^.*?/(cwi|mjlab)/", r"\1/", file)
    rows.append(
      {
        "function": f"{short}:{line}({func})",
        "calls_per_step": round(ncalls / steps, 2),
        "cum_ms_per_step": round(1e3 * cumtime / steps, 3),
        "own_ms_per_step": round(1e3 * tottime / steps, 3),
      }
    )
  rows.sort(key=lambda r: -r["cum_ms_per_step"])
  return rows[:top]


def run_task(task: str, args: argparse.Namespace, profile: bool) -> dict:
  start = time.perf_counter()
  # mjlab prints every manager's term table while building; --verbose keeps them.
  quiet = contextlib.nullcontext() if args.verbose else contextlib.redirect_stdout(io.StringIO())
  with quiet:
    env = _make_env(task, args.num_envs, args.device)
  build_s = time.perf_counter() - start
  print(f"{task}: built in {build_s:.1f} s", flush=True)
  try:
    env.reset()
    warm = _random_actions(env, args.warmup, seed=1)
    start = time.perf_counter()
    for a in warm:  # includes Warp kernel compilation on first use
      env.step(a)
    _sync(env.device)
    warmup_s = time.perf_counter() - start
    s_per_step = _time_steps(env, _random_actions(env, args.steps, seed=2))
    result = {
      "task": task,
      "num_envs": env.num_envs,
      "device": str(env.device),
      "steps": args.steps,
      "env_steps_per_s": env.num_envs / s_per_step,
      "s_per_step": s_per_step,
      "build_s": build_s,
      "warmup_s": warmup_s,
    }
    print(f"{task}: {result['env_steps_per_s']:,.0f} env-steps/s", flush=True)
    if profile:
      result["profile"] = _profile_steps(env, _random_actions(env, args.steps, seed=3), args.top)
  finally:
    env.close()
    del env
    gc.collect()
    if args.device.startswith("cuda"):
      torch.cuda.empty_cache()
  return result


def _print_table(rows: list[dict]) -> None:
  head = (
    f"{'task':38} {'num_envs':>8} {'device':>7} {'env-steps/s':>12} {'ms/step':>9} {'ratio':>6}"
  )
  print(head)
  print("-" * len(head))
  for r in rows:
    ratio = f"{r['cost_ratio']:.2f}" if "cost_ratio" in r else "-"
    print(
      f"{r['label']:38} {r['num_envs']:>8} {r['device']:>7} {r['env_steps_per_s']:>12,.0f} "
      f"{1e3 * r['s_per_step']:>9.2f} {ratio:>6}"
    )


def _print_profile(task: str, rows: list[dict]) -> None:
  print(f"\ncProfile of {task} (per env step, top {len(rows)} by cumulative time):")
  print(f"{'cum ms':>8} {'own ms':>8} {'calls':>7}  function")
  for r in rows:
    print(
      f"{r['cum_ms_per_step']:>8.2f} {r['own_ms_per_step']:>8.2f} {r['calls_per_step']:>7g}  "
      f"{r['function']}"
    )


def main() -> dict:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--num-envs", type=int, help="default 64 on cpu, 4096 on cuda")
  parser.add_argument("--steps", type=int, default=100, help="timed env steps per task")
  parser.add_argument("--warmup", type=int, default=20, help="untimed env steps before timing")
  parser.add_argument("--tasks", nargs="+", default=list(DEFAULT_TASKS))
  parser.add_argument("--device", default="cpu", help="cpu or cuda:0")
  parser.add_argument("--out", type=Path, help="write the results as JSON here")
  parser.add_argument("--profile", action="store_true", help="cProfile each CWI task's loop")
  parser.add_argument("--top", type=int, default=25, help="rows of each profile table")
  parser.add_argument("--verbose", action="store_true", help="keep mjlab's manager tables")
  parser.add_argument(
    "--torch-threads",
    type=int,
    help="torch.set_num_threads (CPU); on a busy machine torch's OpenMP threads can make small "
    "indexing ops take milliseconds, which costs Python-heavy tasks most",
  )
  args = parser.parse_args()
  if args.num_envs is None:
    args.num_envs = 4096 if args.device.startswith("cuda") else 64
  if args.device.startswith("cuda") and not torch.cuda.is_available():
    parser.error(f"--device {args.device}: no CUDA device is available")
  if args.torch_threads:
    torch.set_num_threads(args.torch_threads)

  import mjlab.tasks  # noqa: F401  (registers mjlab's tasks)
  from mjlab.tasks.registry import list_tasks

  import cwi.tasks.registry  # noqa: F401  (registers the CWI tasks)

  unknown = [t for t in [BASELINE, *args.tasks] if t not in list_tasks()]
  if unknown:
    parser.error(f"unknown tasks {unknown}")

  first = run_task(BASELINE, args, profile=False)
  ours = [run_task(t, args, profile=args.profile and t.startswith("Cwi-")) for t in args.tasks]
  last = run_task(BASELINE, args, profile=False)
  base_s = (first["s_per_step"] + last["s_per_step"]) / 2.0
  first["label"], last["label"] = f"{BASELINE} (first)", f"{BASELINE} (last)"
  for r in ours:
    r["label"] = r["task"]
    r["cost_ratio"] = r["s_per_step"] / base_s
  baseline = {
    "task": BASELINE,
    "num_envs": args.num_envs,
    "device": first["device"],
    "env_steps_per_s": args.num_envs / base_s,
    "s_per_step": base_s,
    "drift": last["s_per_step"] / first["s_per_step"] - 1.0,
    "runs": [first, last],
  }
  result = {
    "num_envs": args.num_envs,
    "device": first["device"],
    "steps": args.steps,
    "warmup": args.warmup,
    "torch_threads": torch.get_num_threads(),
    "target_ratio": TARGET_RATIO,
    "baseline": baseline,
    "tasks": ours,
    "target_met": all(r["cost_ratio"] <= TARGET_RATIO for r in ours),
  }
  print()
  _print_table([first, *ours, last])
  print(
    f"torch threads {result['torch_threads']}; "
    f"baseline mean {baseline['env_steps_per_s']:,.0f} env-steps/s (drift first -> last "
    f"{100 * baseline['drift']:+.1f} %); ratio = step cost / baseline's; target <= "
    f"{TARGET_RATIO}: {'met' if result['target_met'] else 'NOT met'}"
  )
  for r in ours:
    if "profile" in r:
      _print_profile(r["task"], r["profile"])
  if args.out:
    args.out.write_text(json.dumps(result, indent=2))
    print(f"\nwrote {args.out}")
  return result


if __name__ == "__main__":
  main()
