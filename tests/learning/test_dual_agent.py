"""FALCON*'s dual-agent PPO: the split models put each agent's outputs where they belong, each
agent's loss reaches only its own networks, the surrogate equals a hand computation, the two agents
learn a two-part toy task together, and `cwi train --method falcon` trains, evaluates and exports
on Oli."""

from __future__ import annotations

import json
from types import SimpleNamespace

import pytest
import torch
from rsl_rl.runners import OnPolicyRunner
from tensordict import TensorDict

from cwi.learning.dual_agent import Agent, DualAgentPPO, SplitMLP, SplitMLPModel, agents_for
from cwi.learning.mc_ppo import clipped_surrogate
from tests.helpers import small_run
from tests.learning.test_mc_ppo import TwoGoalEnv, _mean_group_reward, _runner_cfg


def test_split_mlp_writes_each_part_to_its_indices() -> None:
  torch.manual_seed(0)
  mlp = SplitMLP(3, [[0, 2], [1]], [8], "elu")
  x = torch.randn(5, 3)
  out = mlp(x)
  assert torch.allclose(out[:, [0, 2]], mlp.parts[0](x)) and torch.allclose(
    out[:, 1], mlp.parts[1](x)[:, 0]
  )
  with pytest.raises(ValueError, match="exactly once"):
    SplitMLP(3, [[0, 1], [1]], [8], "elu")


def test_agents_follow_the_action_order_and_the_reward_groups() -> None:
  lower, upper = agents_for(12, 31, ("loco", "upper", "style"))
  assert lower == Agent("lower", tuple(range(12)), (0, 2))
  assert upper == Agent("upper", tuple(range(12, 31)), (1,))
  with pytest.raises(ValueError, match="lack"):
    agents_for(12, 31, ("x", "y"))


def _dual_runner(env: TwoGoalEnv) -> OnPolicyRunner:
  cfg = _runner_cfg(env, single_critic=False, groups=("loco", "upper"))
  cfg["algorithm"]["class_name"] = "cwi.learning.dual_agent:DualAgentPPO"
  cfg["algorithm"]["num_lower_actions"] = 1
  return OnPolicyRunner(env, cfg, log_dir=None, device="cpu")


def test_each_agent_s_loss_reaches_only_its_own_networks_and_matches_ppo() -> None:
  torch.manual_seed(0)
  env = TwoGoalEnv(num_envs=8)
  alg: DualAgentPPO = _dual_runner(env).alg
  assert isinstance(alg.actor, SplitMLPModel) and isinstance(alg.critic, SplitMLPModel)
  obs = env.get_observations()
  actions = torch.randn(8, 2)
  alg.actor(obs, stochastic_output=True)
  old_mean = alg.actor.output_mean.detach() + 0.1 * torch.randn(8, 2)
  old_std = alg.actor.output_std.detach()
  batch = SimpleNamespace(actions=actions, old_distribution_params=(old_mean, old_std))
  advantages = torch.randn(8, 2)
  advantages[:, 1] = 0.0  # the upper agent's group has no advantage
  loss = alg._surrogate_loss(batch, advantages)

  normal = torch.distributions.Normal
  mean, std = alg.actor.output_mean, alg.actor.output_std
  lower_ratio = torch.exp(
    normal(mean[:, 0], std[:, 0]).log_prob(actions[:, 0])
    - normal(old_mean[:, 0], old_std[:, 0]).log_prob(actions[:, 0])
  )
  expected = clipped_surrogate(advantages[:, 0], lower_ratio, alg.clip_param)
  expected = expected + clipped_surrogate(advantages[:, 1], torch.ones(8), alg.clip_param)
  assert torch.allclose(loss, expected, atol=1e-6)

  loss.backward()
  lower_grad = sum(p.grad.abs().sum() for p in alg.actor.mlp.parts[0].parameters())
  upper_grads = [p.grad for p in alg.actor.mlp.parts[1].parameters()]
  assert lower_grad > 0 and all(g is None or not g.any() for g in upper_grads)
  assert len(alg.optimizer.param_groups) == 3


def test_dual_agents_learn_the_two_goal_task() -> None:
  torch.manual_seed(0)
  env = TwoGoalEnv()
  runner = _dual_runner(env)
  before = _mean_group_reward(TwoGoalEnv(seed=1), runner)
  runner.learn(60)
  after = _mean_group_reward(TwoGoalEnv(seed=1), runner)
  # As the multi-critic test: random play about 0.1 of the best 0.2 per step.
  assert after > 0.14 and after > before + 0.05, (before, after)
  # Each agent's rate was adapted on its own, within rsl_rl's bounds.
  rates = runner.alg.agent_learning_rates
  assert len(rates) == 2 and all(1e-5 <= r <= 1e-2 for r in rates), rates


def test_falcon_trains_evaluates_and_exports_on_oli(tmp_path, oli_dataset) -> None:
  from cwi.deploy.export import ExportOptions, export_policy
  from cwi.evaluation.protocol import EvalOptions, run_eval
  from cwi.scripts.train import run_training

  options = small_run(
    tmp_path / "logs", oli_dataset, stage="student", method="falcon", max_iterations=2
  )
  result = run_training(options, log=lambda _: None)
  saved = torch.load(result.checkpoint, weights_only=False)
  assert any(k.startswith("mlp.parts.1.") for k in saved["actor_state_dict"])
  assert "amp_state_dict" not in saved
  # Without AMP the lower agent has the loco head only: no style head fitted to a zero reward.
  assert saved["cwi_value_heads"] == ["loco", "upper"]
  summary = json.loads((result.run_dir / "summary.json").read_text())
  assert summary["iterations"] == 2 and summary["options"]["method"] == "falcon"

  scores = run_eval(
    EvalOptions(
      checkpoint=str(result.checkpoint), episodes=2, episode_s=0.2, dataset=str(oli_dataset)
    ),
    log=lambda _: None,
  )
  assert 0.0 <= scores["metrics"]["SR"] <= 100.0
  meta = export_policy(
    ExportOptions(str(result.checkpoint), out=str(tmp_path / "export"), dataset=str(oli_dataset)),
    log=lambda _: None,
  )
  assert meta["onnx_check_max_abs_error"] <= 1e-5


def test_split_model_rebuilds_from_a_checkpoint_cfg() -> None:
  obs = TensorDict({"policy": torch.zeros(2, 4)}, batch_size=[2])
  model = SplitMLPModel(
    obs, {"actor": ["policy"]}, "actor", 3, parts=[[0], [1, 2]], hidden_dims=[4]
  )
  assert model(obs).shape == (2, 3)
  with pytest.raises(ValueError, match="do not cover"):
    SplitMLPModel(obs, {"actor": ["policy"]}, "actor", 3, parts=[[0]], hidden_dims=[4])
