"""How well can the teacher's task be done at all, and what makes a teacher fall? The tracking
metrics and falls of `Cwi-Teacher-<robot>` under fixed policies, one JSON object out.

Without `--checkpoint`: the upper joints commanded to the reference's own angles q_u^ref (the
reference BC's target, `cwi.learning.reference_bc`) against the zero action (the nominal pose),
the legs at their nominal targets in both. With `--checkpoint CKPT` (a teacher run's): the
policy's own deterministic actions against its legs with the reference's arms. Per policy: the
mean of every metric term over the steps after the first `--settle` ones, the mean
|q_u - q_u^ref|, and the falls: in all, split by the loco goal the env had when it fell (zero
velocity, whose data starts come from the squat library, or moving, from the walk library), and
those in an episode's first second (the start state's falls).

  python benchmarks/reference_oracle.py --dataset oli_dataset --num-envs 16 --steps 200
  python benchmarks/reference_oracle.py --checkpoint recipes/oli_cpu/teacher2/model_222.pt \
    --num-envs 32 --steps 400

Measured on the CMU example dataset (16 envs, 200 steps, standing starts, no randomisation):
reference K_u error 0.037-0.044 m, hands 0.064-0.075 m, |q_u - q_u^ref| 0.060-0.061 rad; zero
action 0.28-0.32 m, 0.51-0.55 m, 0.45-0.52 rad (two runs). Piece 2's teacher (model_222, 32 x
400): 1 fall with its own arms, 138 with the reference's (docs/cpu_recipe.md section 7).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace

import torch


def main() -> None:
  parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  parser.add_argument("--robot", default="oli")
  parser.add_argument("--dataset", default="", help="a CWI dataset folder ('' = synthetic)")
  parser.add_argument("--checkpoint", default=None, help="a teacher run's checkpoint")
  parser.add_argument("--start-state", choices=("standing", "data"), default="standing")
  parser.add_argument(
    "--upper-reference",
    choices=("m_u", "nominal", "random_joints"),
    default="m_u",
    help="the arms' reference (m_u, as cwi eval; nominal: a legs-first stage's)",
  )
  parser.add_argument(
    "--upper-amplitude",
    type=float,
    default=None,
    help="M_u's arm motion scaled about q0 by this fixed amplitude (the ramp's, held; "
    "default: M_u as it is)",
  )
  parser.add_argument(
    "--walk-start-candidates",
    type=int,
    default=None,
    help="data starts: the walk frame nearest the goal's (v_x, v_y) of this many draws "
    "(default: one uniform frame, as cwi eval draws)",
  )
  parser.add_argument("--num-envs", type=int, default=16)
  parser.add_argument("--steps", type=int, default=200)
  parser.add_argument("--settle", type=int, default=20)
  parser.add_argument(
    "--seed",
    type=int,
    default=None,
    help="the env's seed (goals, start frames); default: unseeded",
  )
  args = parser.parse_args()

  from mjlab.rl import RslRlVecEnvWrapper

  from cwi.env.amplitude_ramp import CURRICULUM_TERM as RAMP_TERM
  from cwi.env.amplitude_ramp import AmplitudeRampCommand
  from cwi.env.commands import LOCO_COMMAND
  from cwi.env.grouped import CwiRlEnv
  from cwi.env.mdp.quantities import upper_reference
  from cwi.learning.options import TrainOptions
  from cwi.learning.reference_bc import ACTION_TERM, ReferenceUpperActions
  from cwi.learning.runner import CwiRunner
  from cwi.scripts.train import agent_cfg, from_checkpoint_runs, training_env_cfg

  options = TrainOptions(
    robot=args.robot, dataset=args.dataset, num_envs=args.num_envs, randomization=False
  )
  if args.checkpoint:  # The run's robot, dataset and learner; the env as asked.
    options = from_checkpoint_runs(replace(options, resume=args.checkpoint))
  options = replace(
    options,
    num_envs=args.num_envs,
    start_state=args.start_state,
    upper_reference=args.upper_reference,
    upper_amplitude=args.upper_amplitude,
    walk_start_candidates=args.walk_start_candidates,
    reference_bc=0.0,
  )
  policies = ("policy", "policy_legs_reference_arms") if args.checkpoint else ("reference", "zero")
  result: dict[str, dict[str, float]] = {}
  for name in policies:
    env_cfg = training_env_cfg(options)
    env_cfg.curriculum.pop(RAMP_TERM, None)  # A probe holds the amplitude it is given.
    if args.seed is not None:
      env_cfg.seed = args.seed
    env = CwiRlEnv(env_cfg, device="cpu")
    wrapped = RslRlVecEnvWrapper(env)
    act = None
    if args.checkpoint:
      runner = CwiRunner(wrapped, agent_cfg(options), None, "cpu")
      runner.load(args.checkpoint, map_location="cpu")
      act = runner.get_inference_policy("cpu")
    upper = upper_reference(env)
    if isinstance(upper, AmplitudeRampCommand) and args.upper_amplitude is not None:
      upper.set_amplitude(args.upper_amplitude)  # Not the one the checkpoint restored.
    reference = ReferenceUpperActions(env)
    upper_ids = env.action_manager.get_term(ACTION_TERM).target_ids[reference.dims]
    metrics = env.metrics_manager
    sums = torch.zeros(len(metrics.active_terms))
    joint_error, counted = 0.0, 0
    falls = {"falls": 0, "falls_zero_velocity_goal": 0, "falls_moving_goal": 0, "falls_first_1s": 0}
    first_second = round(1.0 / env.step_dt)
    obs = wrapped.get_observations()
    with torch.inference_mode():
      for step in range(args.steps):
        target = reference(None)
        if act is not None:
          actions = act(obs)
          if name == "policy_legs_reference_arms":
            actions[:, reference.dims] = target[:, reference.dims]
        else:
          actions = target if name == "reference" else torch.zeros_like(target)
        # Read before the step: an env that falls is reset inside it.
        zero_velocity = env.command_manager.get_term(LOCO_COMMAND).zero_velocity.clone()
        early = env.episode_length_buf < first_second
        obs, _, _, _ = wrapped.step(actions)
        fell = env.termination_manager.get_term("fall")
        falls["falls"] += int(fell.sum())
        falls["falls_zero_velocity_goal"] += int((fell & zero_velocity).sum())
        falls["falls_moving_goal"] += int((fell & ~zero_velocity).sum())
        falls["falls_first_1s"] += int((fell & early).sum())
        if step >= args.settle:
          # The metric terms' values of this step (mjlab averages them per episode for the logs).
          sums += metrics._step_values.mean(dim=0).cpu()
          q = env.scene["robot"].data.joint_pos[:, upper_ids]
          joint_error += float((q - upper_reference(env).ref["joint_pos"]).abs().mean())
          counted += 1
    env.close()
    means = {
      term: round(float(v) / counted, 4) for term, v in zip(metrics.active_terms, sums, strict=True)
    }
    result[name] = {**means, "upper_joint_error_rad": round(joint_error / counted, 4)}
    result[name].update(falls)
  print(json.dumps({**vars(args), "dataset": options.dataset, **result}))


if __name__ == "__main__":
  main()
