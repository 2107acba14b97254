"""How well can the teacher's task be done at all? The tracking metrics of `Cwi-Teacher-<robot>`
when the upper joints are commanded to the reference's own angles q_u^ref (the reference BC's
target, `cwi.learning.reference_bc`) against the zero action (the nominal pose), the legs at their
nominal targets in both. Prints one JSON object: per policy, the mean of every metric term over
the steps after the first `--settle` ones, and the mean |q_u - q_u^ref|.

  python benchmarks/reference_oracle.py --dataset oli_dataset --num-envs 16 --steps 200

Measured on the CMU example dataset (16 envs, 200 steps, standing starts, no randomisation):
reference K_u error 0.037-0.044 m, hands 0.064-0.075 m, |q_u - q_u^ref| 0.060-0.061 rad; zero
action 0.28-0.32 m, 0.51-0.55 m, 0.45-0.52 rad (two runs; docs/cpu_recipe.md section 7).
"""

from __future__ import annotations

import argparse
import json

import torch


def main() -> None:
  parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  parser.add_argument("--robot", default="oli")
  parser.add_argument("--dataset", default="", help="a CWI dataset folder ('' = synthetic)")
  parser.add_argument("--num-envs", type=int, default=16)
  parser.add_argument("--steps", type=int, default=200)
  parser.add_argument("--settle", type=int, default=20)
  args = parser.parse_args()

  from cwi.env.grouped import CwiRlEnv
  from cwi.env.mdp.quantities import upper_reference
  from cwi.learning.options import TrainOptions
  from cwi.learning.reference_bc import ACTION_TERM, ReferenceUpperActions
  from cwi.scripts.train import training_env_cfg

  options = TrainOptions(
    robot=args.robot,
    dataset=args.dataset,
    num_envs=args.num_envs,
    start_state="standing",
    randomization=False,
  )
  result: dict[str, dict[str, float]] = {}
  for policy in ("reference", "zero"):
    env = CwiRlEnv(training_env_cfg(options), device="cpu")
    env.reset()
    reference = ReferenceUpperActions(env)
    upper_ids = env.action_manager.get_term(ACTION_TERM).target_ids[reference.dims]
    metrics = env.metrics_manager
    sums = torch.zeros(len(metrics.active_terms))
    joint_error, counted = 0.0, 0
    for step in range(args.steps):
      actions = reference(None)
      env.step(actions if policy == "reference" else torch.zeros_like(actions))
      if step >= args.settle:
        # The metric terms' values of this step (mjlab averages them per episode for the logs).
        sums += metrics._step_values.mean(dim=0).cpu()
        q = env.scene["robot"].data.joint_pos[:, upper_ids]
        joint_error += float((q - upper_reference(env).ref["joint_pos"]).abs().mean())
        counted += 1
    env.close()
    means = {
      name: round(float(v) / counted, 4) for name, v in zip(metrics.active_terms, sums, strict=True)
    }
    means["upper_joint_error_rad"] = round(joint_error / counted, 4)
    result[policy] = means
  print(json.dumps({"robot": args.robot, "dataset": args.dataset, **vars(args), **result}))


if __name__ == "__main__":
  main()
