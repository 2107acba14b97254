"""Does the teacher track the height command at all, for a given height-kernel scale sigma_h?

  python benchmarks/height_sigma.py --sigmas 1.0 0.1 --num-envs 128 --iterations 60

For each sigma_h (`cwi.env.rewards.BASE_HEIGHT_SIGMA_M`, the `sigma` param of the task's
`base_height` reward term) this trains `Cwi-Teacher-<robot>` from scratch with the same seed and
options, then rolls the trained mean policy out for `--eval-s` seconds on held-out references and
uniform goals (one per episode, as `cwi eval`), and reports over the alive steps after the first
`--settle-s` of each episode:

- `h_err_mm`: mean |h - h_cmd|;
- `slope`: least-squares slope of the achieved base height on the commanded one (1 = follows the
  command, 0 = ignores it), with the correlation `r`;
- `h_err_constant_mm`: the error of the best constant height (the achieved heights' mean), the
  error a policy that ignores the command would have;
- the mean episode length of the last training iterations and the share of episodes that fell.

The height reward's scale is the only difference between the runs, so the comparison says whether
the kernel's shape teaches height tracking at this budget. Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch


def train(sigma: float, args: argparse.Namespace, log_root: Path) -> dict:
  import cwi.tasks.env_cfg as env_cfg_module
  from cwi.learning.options import TrainOptions
  from cwi.scripts.train import run_training

  # The task cfg reads the module constant when it is built: one run per value.
  default = env_cfg_module.BASE_HEIGHT_SIGMA_M
  env_cfg_module.BASE_HEIGHT_SIGMA_M = sigma
  try:
    start = time.time()
    result = run_training(
      TrainOptions(
        stage="teacher",
        robot=args.robot,
        dataset=args.dataset,
        num_envs=args.num_envs,
        max_iterations=args.iterations,
        save_interval=args.iterations,
        seed=args.seed,
        randomization=False,
        log_root=str(log_root),
        run_name=f"sigma_{sigma:g}",
      ),
      log=lambda _msg: None,
    )
  finally:
    env_cfg_module.BASE_HEIGHT_SIGMA_M = default
  return {
    "checkpoint": str(result.checkpoint),
    "train_s": round(time.time() - start, 1),
    "mean_episode_length": result.mean_episode_length,
    "mean_episode_reward": result.mean_episode_reward,
  }


def evaluate(checkpoint: str, args: argparse.Namespace) -> dict:
  from mjlab.rl import RslRlVecEnvWrapper
  from mjlab.tasks.registry import load_rl_cfg

  from cwi.env import mdp
  from cwi.env.commands import LOCO_COMMAND, UPPER_COMMAND
  from cwi.env.grouped import CwiRlEnv
  from cwi.env.randomization import RandomizationCfg
  from cwi.learning.build import load_actor
  from cwi.tasks.env_cfg import make_env_cfg
  from cwi.tasks.ids import ACTOR_GROUP, task_id

  cfg = make_env_cfg(
    args.robot, "teacher", args.dataset, args.eval_envs, randomization=RandomizationCfg(False)
  )
  cfg.seed = args.seed + 1
  cfg.episode_length_s = args.eval_s
  cfg.commands[UPPER_COMMAND].split = "eval"
  cfg.commands[LOCO_COMMAND].resampling_time_range = (1.0e9, 1.0e9)
  env = RslRlVecEnvWrapper(CwiRlEnv(cfg, device="cpu"))
  try:
    base = env.unwrapped
    robot = base.scene["robot"]
    task = task_id(args.robot, "teacher")
    policy = load_actor(
      checkpoint,
      env.get_observations(),
      (ACTOR_GROUP["teacher"],),
      env.num_actions,
      "cpu",
      fallback_cfg=asdict(load_rl_cfg(task).actor),
    )
    steps = round(args.eval_s / base.step_dt)
    settle = round(args.settle_s / base.step_dt)
    alive = torch.ones(base.num_envs, dtype=torch.bool)
    age = torch.zeros(base.num_envs, dtype=torch.long)
    height, command, mask = [], [], []
    falls = 0
    obs = env.get_observations()
    with torch.inference_mode():
      for _ in range(steps):
        goal = base.command_manager.get_command(LOCO_COMMAND)
        height.append(mdp.base_height(base, robot).clone())
        command.append(goal[:, 3].clone())
        mask.append(alive & (age >= settle))
        obs, _, dones, _ = env.step(policy(obs))
        falls += int((base.termination_manager.terminated & alive).sum())
        alive &= dones == 0
        age += 1
  finally:
    env.close()
  h = torch.stack(height).numpy()
  c = torch.stack(command).numpy()
  m = torch.stack(mask).numpy()
  h, c = h[m], c[m]
  if h.size < 2:
    return {"alive_steps": int(h.size), "fell_share": falls / args.eval_envs}
  slope, _ = np.polyfit(c, h, 1)
  return {
    "alive_steps": int(h.size),
    "fell_share": round(falls / args.eval_envs, 3),
    "h_err_mm": round(1000 * float(np.mean(np.abs(h - c))), 1),
    "h_err_constant_mm": round(1000 * float(np.mean(np.abs(h.mean() - c))), 1),
    "slope": round(float(slope), 3),
    "r": round(float(np.corrcoef(c, h)[0, 1]), 3),
    "achieved_m": [round(float(h.min()), 3), round(float(h.max()), 3)],
    "commanded_m": [round(float(c.min()), 3), round(float(c.max()), 3)],
  }


def main() -> None:
  parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  parser.add_argument("--sigmas", type=float, nargs="+", default=[1.0, 0.1])
  parser.add_argument("--robot", default="oli")
  parser.add_argument("--dataset", default="")
  parser.add_argument("--num-envs", type=int, default=128)
  parser.add_argument("--iterations", type=int, default=60)
  parser.add_argument("--seed", type=int, default=0)
  parser.add_argument("--eval-envs", type=int, default=64)
  parser.add_argument("--eval-s", type=float, default=4.0)
  parser.add_argument("--settle-s", type=float, default=1.0)
  parser.add_argument("--torch-threads", type=int, default=1)
  parser.add_argument("--log-root", default="")
  parser.add_argument("--out", default="")
  args = parser.parse_args()
  torch.set_num_threads(args.torch_threads)
  log_root = Path(args.log_root or tempfile.mkdtemp(prefix="cwi_height_sigma_"))
  runs = {}
  for sigma in args.sigmas:
    run = train(sigma, args, log_root)
    run.update(evaluate(run["checkpoint"], args))
    runs[f"{sigma:g}"] = run
    print(json.dumps({"sigma_h": sigma, **run}), flush=True)
  result = {"robot": args.robot, "num_envs": args.num_envs, "iterations": args.iterations}
  result["runs"] = runs
  text = json.dumps(result, indent=2)
  if args.out:
    Path(args.out).write_text(text + "\n")
  print(text)


if __name__ == "__main__":
  main()
