"""The learner has exactly the value heads of the reward groups that carry rewards (issue 13,
defect 2): without AMP the style group has no head, so its zero reward adds nothing to the
advantage; the heads are derived once, recorded in checkpoints and checked when loading."""

from __future__ import annotations

import pytest
import torch
from rsl_rl.models import MLPModel
from rsl_rl.runners import OnPolicyRunner
from tensordict import TensorDict

from cwi.learning.advantages import combine_advantages, normalize_per_group
from cwi.learning.config import CwiLearnerCfg, active_reward_groups
from cwi.learning.mc_ppo import VALUE_HEADS_KEY, MultiCriticPPO
from cwi.learning.storage import GroupedRolloutStorage
from tests.learning.test_mc_ppo import TwoGoalEnv, _runner_cfg


class TwoGoalEnvWithStyle(TwoGoalEnv):
  """The toy task reporting, as `CwiRlEnv` does, a third, always-zero style column (the algorithm
  fills it from the discriminators, when there are any)."""

  reward_group_names = ("x", "y", "style")

  def step(self, actions: torch.Tensor):
    obs, reward, dones, extras = super().step(actions)
    groups = extras["reward_groups"]
    extras["reward_groups"] = torch.cat([groups, torch.zeros(len(groups), 1)], dim=-1)
    return obs, reward, dones, extras


def _rollout_advantages(
  env: TwoGoalEnv, groups: tuple[str, ...]
) -> tuple[MultiCriticPPO, torch.Tensor]:
  """(alg, combined advantage (T*N,)) of one rollout of a fresh learner, seeded identically."""
  torch.manual_seed(0)
  runner = OnPolicyRunner(env, _runner_cfg(env, False, groups), log_dir=None, device="cpu")
  alg: MultiCriticPPO = runner.alg
  obs = env.get_observations()
  with torch.inference_mode():
    for _ in range(runner.cfg["num_steps_per_env"]):
      obs, rewards, dones, extras = env.step(alg.act(obs))
      alg.process_env_step(obs, rewards, dones, extras)
    alg.compute_returns(obs)
  advantages = alg.storage.advantages.flatten(0, 1)
  return alg, combine_advantages(normalize_per_group(advantages), alg.advantage_weights)


def test_without_amp_the_combined_advantage_is_the_two_group_one() -> None:
  with_style, combined = _rollout_advantages(TwoGoalEnvWithStyle(num_envs=16), ("x", "y", "style"))
  two_groups, expected = _rollout_advantages(TwoGoalEnv(num_envs=16), ("x", "y"))
  assert with_style.reward_groups == ("x", "y") and with_style.num_heads == 2
  assert two_groups.num_heads == 2
  torch.testing.assert_close(combined, expected)


def test_active_groups_follow_the_amp_mode() -> None:
  groups = ("loco", "upper", "style")
  assert active_reward_groups(groups, "none") == ("loco", "upper")
  assert active_reward_groups(groups, "dual") == groups
  assert active_reward_groups(("loco", "upper"), "none") == ("loco", "upper")
  with pytest.raises(ValueError, match=r"reward_groups.*'style'"):
    active_reward_groups(("loco", "upper"), "single")


def _parts(n: int = 4, heads: int = 3):
  obs = TensorDict({"actor": torch.zeros(n, 3)}, batch_size=[n])
  groups = {"actor": ["actor"], "critic": ["actor"]}
  dist = {"class_name": "GaussianDistribution", "init_std": 1.0, "std_type": "scalar"}
  actor = MLPModel(obs, groups, "actor", 2, hidden_dims=(8,), distribution_cfg=dist)
  critic = MLPModel(obs, groups, "critic", heads, hidden_dims=(8,))
  return actor, critic, GroupedRolloutStorage(n, 2, obs, [2], heads)


def test_a_style_head_needs_a_discriminator_and_env_groups_need_heads() -> None:
  with pytest.raises(ValueError, match="'style' group has a reward"):
    MultiCriticPPO(*_parts(), learner=CwiLearnerCfg(reward_groups=("loco", "upper", "style")))
  with pytest.raises(ValueError, match=r"\['upper'\] carry rewards but have no value head"):
    MultiCriticPPO(
      *_parts(heads=1),
      learner=CwiLearnerCfg(reward_groups=("loco",)),
      env_reward_groups=("loco", "upper", "style"),
    )
  with pytest.raises(ValueError, match=r"\['arms'\] not among the env's reward groups"):
    MultiCriticPPO(
      *_parts(heads=2),
      learner=CwiLearnerCfg(reward_groups=("loco", "arms")),
      env_reward_groups=("loco",),
    )


def test_the_heads_are_recorded_and_a_checkpoint_of_other_heads_is_refused(tmp_path) -> None:
  env = TwoGoalEnvWithStyle(num_envs=8)
  runner = OnPolicyRunner(env, _runner_cfg(env, False, ("x", "y", "style")), None, "cpu")
  # The derived heads are written back into the cfg rsl_rl's runner keeps.
  assert tuple(runner.cfg["algorithm"]["reward_groups"]) == ("x", "y")
  path = tmp_path / "model.pt"
  runner.save(str(path))
  assert torch.load(path, weights_only=False)[VALUE_HEADS_KEY] == ["x", "y"]
  runner.load(str(path))  # the same heads load

  single = OnPolicyRunner(env, _runner_cfg(env, True, ("x", "y")), None, "cpu")
  with pytest.raises(ValueError, match=r"value heads \['x', 'y'\], this learner \['sum'\]"):
    single.load(str(path))
  # A checkpoint from before the heads were recorded is checked by the critic's shapes.
  saved = torch.load(path, weights_only=False)
  del saved[VALUE_HEADS_KEY]
  torch.save(saved, path)
  runner.load(str(path))
  with pytest.raises(ValueError, match="not recorded, of another size"):
    single.load(str(path))
