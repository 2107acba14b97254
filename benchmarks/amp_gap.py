"""Why do the discriminators separate a teacher's windows from the expert's? Where its lower-body
windows differ from M_l's, feature group by feature group, one JSON object out.

  python benchmarks/amp_gap.py --checkpoint recipes/oli_cpu/teacher12/model_3802.pt \
    --num-envs 32 --steps 150 --out gap.json

The teacher's deterministic policy runs `--steps` env steps (standing starts, no randomisation,
as `benchmarks/reference_oracle.py`); its `amp` windows after the first `--settle` steps are
split by the discriminator that scores them (D_squat for zero-velocity goals, D_walk otherwise)
and compared with as many expert windows of that library. Per discriminator: its mean output on
both and the mean style reward (Eq. 5) of the policy windows; per feature group
(`cwi.features.LOWER_STATE_FEATURES`, all four frames): `z_gap`, the mean over the group's
inputs of |mean_policy - mean_expert| / std_expert; `std_ratio`, std_policy / std_expert; and
`probe_accuracy`, the held-out accuracy of a logistic regression on that group alone (0.5: the
group cannot tell them apart, 1.0: it alone separates them). `largest_gaps`: the single inputs
of the newest frame with the largest z gap, by name (joint and body names from the robot spec).

Measured on piece 4's teacher (model_854, 32 envs x 150 steps, standing starts): D_walk +0.96 /
-0.93 on expert / policy windows (style reward 0.07), D_squat +0.95 / -0.69 (0.26). What separates
them for D_walk: the speed (expert 1.09 m/s, the policy 0.10: it does not walk; base_lin_vel
probe 0.97), the link orientations (body_rot6d probe 0.98; knee and ankle links turned out about
35 degrees from the heading, the hip yaw joints at -0.42 / +0.47 rad where the clips hold -0.10),
not the joint velocities (probe 0.53) (docs/cpu_recipe.md section 10).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace

import torch


def input_names(shapes: dict[str, tuple[int, ...]], joints, bodies) -> list[str]:
  """A readable name for each column of one stacked frame."""
  from cwi.features import LOWER_STATE_FEATURES

  names: list[str] = []
  for group in LOWER_STATE_FEATURES:
    if group in ("joint_pos", "joint_vel"):
      names += [f"{group}[{j}]" for j in joints]
    elif group in ("body_pos", "body_rot6d"):
      width = shapes[group][-1]
      names += [f"{group}[{b}][{i}]" for b in bodies for i in range(width)]
    else:
      names += [f"{group}[{i}]" for i in range(shapes[group][-1])]
  return names


def probe_accuracy(policy: torch.Tensor, expert: torch.Tensor, steps: int = 300) -> float:
  """Held-out accuracy of a logistic regression telling policy (0) from expert (1) rows."""
  x = torch.cat([policy, expert])
  y = torch.cat([torch.zeros(len(policy)), torch.ones(len(expert))])
  x = (x - x.mean(0)) / (x.std(0) + 1e-3)
  order = torch.randperm(len(x), generator=torch.Generator().manual_seed(0))
  x, y = x[order], y[order]
  half = len(x) // 2
  model = torch.nn.Linear(x.shape[1], 1)
  optimizer = torch.optim.Adam(model.parameters(), lr=1e-2)
  for _ in range(steps):
    loss = torch.nn.functional.binary_cross_entropy_with_logits(model(x[:half])[:, 0], y[:half])
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
  with torch.no_grad():
    return float(((model(x[half:])[:, 0] > 0).float() == y[half:]).float().mean())


def main() -> None:
  parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  parser.add_argument("--checkpoint", required=True, help="a teacher run's checkpoint")
  parser.add_argument("--start-state", choices=("standing", "data"), default="standing")
  parser.add_argument("--num-envs", type=int, default=32)
  parser.add_argument("--steps", type=int, default=150)
  parser.add_argument("--settle", type=int, default=10)
  parser.add_argument("--top", type=int, default=8, help="how many single inputs to name")
  parser.add_argument("--out", help="also write the JSON here (mjlab prints its tables first)")
  args = parser.parse_args()

  from mjlab.rl import RslRlVecEnvWrapper

  from cwi.datasets.lower import AMP_WINDOW, LowerLayout
  from cwi.env.grouped import CwiRlEnv
  from cwi.learning.discriminator import style_reward
  from cwi.learning.options import TrainOptions
  from cwi.learning.runner import CwiRunner
  from cwi.robots import get_robot
  from cwi.scripts.train import agent_cfg, from_checkpoint_runs, training_env_cfg

  torch.manual_seed(0)
  options = from_checkpoint_runs(TrainOptions(resume=args.checkpoint, randomization=False))
  options = replace(options, num_envs=args.num_envs, start_state=args.start_state, reference_bc=0)
  env = CwiRlEnv(training_env_cfg(options), device="cpu")
  wrapped = RslRlVecEnvWrapper(env)
  runner = CwiRunner(wrapped, agent_cfg(options), None, "cpu")
  runner.load(args.checkpoint, map_location="cpu")
  act = runner.get_inference_policy("cpu")
  amp = runner.alg.amp
  if amp is None:
    parser.error(f"--checkpoint {args.checkpoint}: a run without AMP has no discriminators")
  windows, squat = [], []
  obs = wrapped.get_observations()
  with torch.inference_mode():
    for step in range(args.steps):
      obs, _, _, _ = wrapped.step(act(obs))
      if step >= args.settle:
        windows.append(obs["amp"].clone())
        squat.append(obs["amp_cond"][:, 0] > 0.5)
  env.close()
  policy_all, squat_all = torch.cat(windows), torch.cat(squat)

  layout = LowerLayout.from_spec(get_robot(options.robot))
  shapes = layout.feature_shapes()
  slices = layout.stacked_slices()
  names = input_names(shapes, layout.joints, layout.key_bodies)
  width = len(names)
  result: dict = {"checkpoint": args.checkpoint, "start_state": args.start_state}
  for name, disc in amp.discriminators.items():
    # D_squat scores zero-velocity goals, D_walk the others, the single ablation's D all.
    rows = {"squat": squat_all, "walk": ~squat_all}.get(name, torch.ones_like(squat_all))
    policy = policy_all[rows]
    if len(policy) < 20:
      result[name] = {"windows": len(policy)}
      continue
    expert = amp.samplers[name](len(policy)).reshape(len(policy), -1)
    with torch.no_grad():
      d_policy, d_expert = disc(policy), disc(expert)
    entry: dict = {
      "windows": len(policy),
      "d_expert": round(float(d_expert.mean()), 3),
      "d_policy": round(float(d_policy.mean()), 3),
      "style_reward": round(float(style_reward(d_policy).mean()), 3),
      "groups": {},
    }
    p = policy.reshape(-1, AMP_WINDOW, width)
    e = expert.reshape(-1, AMP_WINDOW, width)
    for group, cols in slices.items():
      pg, eg = p[:, :, cols].reshape(len(p), -1), e[:, :, cols].reshape(len(e), -1)
      std = eg.std(0) + 1e-3
      entry["groups"][group] = {
        "z_gap": round(float(((pg.mean(0) - eg.mean(0)) / std).abs().mean()), 2),
        "std_ratio": round(float((pg.std(0) / std).mean()), 2),
        "probe_accuracy": round(probe_accuracy(pg, eg), 3),
      }
    newest_gap = ((p[:, -1].mean(0) - e[:, -1].mean(0)) / (e[:, -1].std(0) + 1e-3)).abs()
    top = torch.argsort(newest_gap, descending=True)[: args.top]
    entry["largest_gaps"] = {
      names[i]: {
        "z_gap": round(float(newest_gap[i]), 1),
        "policy_mean": round(float(p[:, -1, i].mean()), 3),
        "expert_mean": round(float(e[:, -1, i].mean()), 3),
        "expert_std": round(float(e[:, -1, i].std()), 3),
      }
      for i in top.tolist()
    }
    result[name] = entry
  if args.out:
    from cwi.files import write_json

    write_json(args.out, result)
  print(json.dumps(result))


if __name__ == "__main__":
  main()
