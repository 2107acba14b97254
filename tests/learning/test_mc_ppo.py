"""MultiCriticPPO through rsl_rl's runner on a toy task with two reward groups (it learns, in both
the multi-critic and the single-critic mode), and its env-step bookkeeping: the style column, the
routing by the pre-step zero-velocity flag, terminal AMP windows, the teacher's actions."""

from __future__ import annotations

from dataclasses import asdict

import pytest
import torch
from rsl_rl.runners import OnPolicyRunner
from rsl_rl.storage import RolloutStorage
from tensordict import TensorDict

from cwi.learning.build import without_unset_options
from cwi.learning.config import CwiLearnerCfg
from cwi.learning.mc_ppo import MultiCriticPPO
from cwi.learning.storage import TEACHER_ACTIONS_KEY, GroupedRolloutStorage
from cwi.tasks.rl_cfg import cwi_runner_cfg

DT = 0.1


class TwoGoalEnv:
  """A point on the plane that must reach a target: reaching it in x is one reward group, in y
  the other (each exp(-d^2) x dt). Episodes of 30 steps, with time-outs."""

  def __init__(self, num_envs: int = 64, seed: int = 0) -> None:
    self.num_envs, self.num_actions = num_envs, 2
    self.max_episode_length = 30
    self.device = torch.device("cpu")
    self.cfg: dict = {}
    self.step_dt = DT
    self.generator = torch.Generator().manual_seed(seed)
    self.episode_length_buf = torch.zeros(num_envs, dtype=torch.long)
    self.pos = torch.zeros(num_envs, 2)
    self.target = torch.zeros(num_envs, 2)
    self._reset(torch.arange(num_envs))

  @property
  def unwrapped(self) -> TwoGoalEnv:
    return self

  def _reset(self, ids: torch.Tensor) -> None:
    n = len(ids)
    self.pos[ids] = torch.rand(n, 2, generator=self.generator) * 2.0 - 1.0
    self.target[ids] = torch.rand(n, 2, generator=self.generator) * 2.0 - 1.0
    self.episode_length_buf[ids] = 0

  def get_observations(self) -> TensorDict:
    obs = torch.cat([self.pos, self.target - self.pos], dim=-1)
    return TensorDict({"policy": obs}, batch_size=[self.num_envs])

  def step(self, actions: torch.Tensor):
    self.pos += 0.2 * torch.clamp(actions, -1.0, 1.0)
    error = (self.pos - self.target) ** 2
    groups = torch.exp(-4.0 * error) * DT
    self.episode_length_buf += 1
    time_outs = self.episode_length_buf >= self.max_episode_length
    ids = time_outs.nonzero().flatten()
    if len(ids):
      self._reset(ids)
    extras = {"reward_groups": groups, "time_outs": time_outs, "log": {}}
    return self.get_observations(), groups.sum(-1), time_outs.long(), extras


def _runner_cfg(env: TwoGoalEnv, single_critic: bool, groups: tuple[str, ...] = ("x", "y")) -> dict:
  """The CWI learner's runner dict for the toy task (small MLPs, no AMP)."""
  del env
  cfg = cwi_runner_cfg("policy", "toy")
  cfg.obs_groups = {"actor": ("policy",), "critic": ("policy",)}
  cfg.actor.hidden_dims = cfg.critic.hidden_dims = (32, 32)
  cfg.num_steps_per_env = 16
  alg = cfg.algorithm
  alg.reward_groups = groups
  alg.single_critic = single_critic
  alg.amp.mode = "none"
  alg.learning_rate = 3e-3
  return _train_dict(cfg)


def _runner(env: TwoGoalEnv, single_critic: bool) -> OnPolicyRunner:
  return OnPolicyRunner(env, _runner_cfg(env, single_critic), log_dir=None, device="cpu")


def _train_dict(cfg) -> dict:
  train = asdict(cfg)
  for key in ("actor", "critic"):
    train[key] = without_unset_options(train[key])
  return train


def _mean_group_reward(env: TwoGoalEnv, runner: OnPolicyRunner, steps: int = 60) -> float:
  policy = runner.get_inference_policy()
  obs, total = env.get_observations(), 0.0
  with torch.inference_mode():
    for _ in range(steps):
      obs, reward, _, _ = env.step(policy(obs))
      total += float(reward.mean())
  return total / steps


@pytest.mark.parametrize("single_critic", [False, True])
def test_multi_critic_ppo_learns_a_two_group_task(single_critic: bool) -> None:
  torch.manual_seed(0)
  env = TwoGoalEnv()
  runner = _runner(env, single_critic)
  alg: MultiCriticPPO = runner.alg
  assert isinstance(alg, MultiCriticPPO) and isinstance(alg.storage, GroupedRolloutStorage)
  assert alg.num_heads == (1 if single_critic else 2)
  before = _mean_group_reward(TwoGoalEnv(seed=1), runner)
  runner.learn(60)
  after = _mean_group_reward(TwoGoalEnv(seed=1), runner)
  # Random play scores about 0.1 of the best (2 x dt = 0.2 per step); a learned policy reaches
  # the target within a few steps and stays.
  assert after > 0.14 and after > before + 0.05, (before, after)


class FakeAmp:
  def __init__(self) -> None:
    self.recorded: list[tuple[torch.Tensor, torch.Tensor]] = []

  def reward(self, windows: torch.Tensor, zero_velocity: torch.Tensor) -> torch.Tensor:
    # Distinguishable per env and per flag.
    return windows[:, 0] + 10.0 * zero_velocity.float()

  def record(self, windows: torch.Tensor, zero_velocity: torch.Tensor) -> None:
    self.recorded.append((windows.clone(), zero_velocity.clone()))


def test_style_column_uses_the_pre_step_flag_and_terminal_windows() -> None:
  n, groups = 4, ("loco", "upper", "style")
  obs = TensorDict(
    {
      "actor": torch.zeros(n, 3),
      "amp": torch.arange(n).float()[:, None].repeat(1, 8),
      "amp_cond": torch.zeros(n, 1),
    },
    batch_size=[n],
  )
  from rsl_rl.models import MLPModel

  obs_groups = {"actor": ["actor"], "critic": ["actor"]}
  dist = {"class_name": "GaussianDistribution", "init_std": 1.0, "std_type": "scalar"}
  actor = MLPModel(obs, obs_groups, "actor", 2, hidden_dims=(8,), distribution_cfg=dist)
  critic = MLPModel(obs, obs_groups, "critic", 3, hidden_dims=(8,))
  storage = GroupedRolloutStorage(n, 2, obs, [2], 3)
  amp = FakeAmp()
  learner = CwiLearnerCfg(reward_groups=groups)
  alg = MultiCriticPPO(actor, critic, storage, learner=learner, amp=amp, step_dt=0.02)
  pre = obs.clone()
  pre["amp_cond"][1] = 1.0  # env 1 stands during the transition
  alg.act(pre)
  post = obs.clone()
  post["amp_cond"][:] = 1.0  # after the step every goal is "zero velocity": must not matter
  extras = {
    "reward_groups": torch.ones(n, 3),
    "amp_terminal": torch.full((1, 8), 7.0),
    "amp_terminal_ids": torch.tensor([2]),
    "time_outs": torch.zeros(n, dtype=torch.bool),
  }
  alg.process_env_step(post, torch.zeros(n), torch.zeros(n, dtype=torch.long), extras)
  style = storage.rewards[0, :, 2]
  expected = 2.0 * 0.02 * torch.tensor([0.0, 1.0 + 10.0, 7.0, 3.0])
  assert torch.allclose(style, expected)
  assert torch.equal(storage.rewards[0, :, :2], torch.ones(n, 2))
  windows, flags = amp.recorded[0]
  assert torch.equal(flags, torch.tensor([False, True, False, False]))
  assert windows[2, 0] == 7.0
  # The env's own buffers were not modified.
  assert torch.equal(extras["reward_groups"], torch.ones(n, 3))


def test_grouped_storage_hands_out_the_teacher_actions_of_each_row() -> None:
  n, t = 6, 3
  obs = TensorDict({"actor": torch.zeros(n, 2)}, batch_size=[n])
  storage = GroupedRolloutStorage(n, t, obs, [2], 3, with_teacher_actions=True)
  for step in range(t):
    tr = RolloutStorage.Transition()
    ident = (step * n + torch.arange(n)).float()
    tr.observations = TensorDict({"actor": ident[:, None].repeat(1, 2)}, batch_size=[n])
    tr.actions = torch.zeros(n, 2)
    tr.rewards = torch.zeros(n, 3)
    tr.dones = torch.zeros(n)
    tr.values = torch.zeros(n, 3)
    tr.actions_log_prob = torch.zeros(n)
    tr.distribution_params = (torch.zeros(n, 2), torch.ones(n, 2))
    tr.privileged_actions = -ident[:, None].repeat(1, 2)
    storage.add_transition(tr)
  seen = 0
  for batch in storage.mini_batch_generator(num_mini_batches=3, num_epochs=1):
    assert batch.advantages.shape[1] == 3
    assert torch.equal(batch.privileged_actions, -batch.observations["actor"])
    seen += len(batch.privileged_actions)
  assert seen == n * t
  assert TEACHER_ACTIONS_KEY not in storage.observations
  with pytest.raises(ValueError, match="grouped rewards"):
    tr.rewards = torch.zeros(n, 1)
    storage.clear()
    storage.add_transition(tr)


def _distilling_runner(tmp_path, teacher) -> OnPolicyRunner:
  """A pure-BC (rl_coef 0) runner on the toy task whose teacher is `teacher` (saved as a teacher
  run's checkpoint)."""
  from cwi.learning.bc import BcSchedule
  from cwi.learning.build import TEACHER_ACTOR_CFG

  actor_cfg = {"class_name": "MLPModel", "hidden_dims": [16], "activation": "elu"}
  path = tmp_path / "teacher.pt"
  torch.save(
    {"actor_state_dict": teacher.state_dict(), "infos": {TEACHER_ACTOR_CFG: actor_cfg}}, path
  )
  cfg = cwi_runner_cfg("policy", "toy")
  cfg.obs_groups = {"actor": ("policy",), "critic": ("policy",), "teacher": ("policy",)}
  cfg.actor.hidden_dims = cfg.critic.hidden_dims = (32, 32)
  cfg.num_steps_per_env = 16
  alg = cfg.algorithm
  alg.reward_groups, alg.amp.mode, alg.learning_rate = ("x", "y"), "none", 3e-3
  alg.teacher_checkpoint, alg.rl_coef = str(path), 0.0
  alg.bc = BcSchedule(kind="constant", start=1.0)
  alg.schedule = "fixed"
  return OnPolicyRunner(TwoGoalEnv(), _train_dict(cfg), log_dir=None, device="cpu")


def _random_teacher():
  from rsl_rl.models import MLPModel

  obs = TwoGoalEnv().get_observations()
  return MLPModel(obs, {"actor": ["policy"]}, "actor", 2, hidden_dims=[16])


def test_pure_bc_distils_a_teacher_through_the_runner(tmp_path) -> None:
  # A fixed random "teacher" actor on the same observations; the student, trained by pure BC
  # (rl_coef 0) on its own rollouts, must reproduce the teacher's mean actions.
  torch.manual_seed(0)
  teacher = _random_teacher()
  runner = _distilling_runner(tmp_path, teacher)
  held_out = TwoGoalEnv(seed=3).get_observations()
  with torch.inference_mode():
    before = (runner.alg.actor(held_out) - teacher(held_out)).abs().mean()
  runner.learn(40)
  with torch.inference_mode():
    after = (runner.alg.actor(held_out) - teacher(held_out)).abs().mean()
  assert after < 0.05 and after < 0.2 * before, (float(before), float(after))


def test_bc_on_some_action_dims_imitates_only_those(tmp_path) -> None:
  # The teacher's reference BC imitates the upper joints only: with bc_action_dims = [0] the
  # student matches the teacher on action 0 and is not pulled toward it on action 1.
  torch.manual_seed(0)
  teacher = _random_teacher()
  with torch.no_grad():
    teacher.mlp[-1].bias[1] += 3.0  # action 1 far from the student's start
  runner = _distilling_runner(tmp_path, teacher)
  runner.alg.bc_action_dims = torch.tensor([0])
  held_out = TwoGoalEnv(seed=3).get_observations()
  with torch.inference_mode():
    before = (runner.alg.actor(held_out) - teacher(held_out)).abs().mean(dim=0)
  runner.learn(40)
  with torch.inference_mode():
    after = (runner.alg.actor(held_out) - teacher(held_out)).abs().mean(dim=0)
  assert after[0] < 0.05 and after[0] < 0.2 * before[0], (before.tolist(), after.tolist())
  assert after[1] > 0.8 * before[1], (before.tolist(), after.tolist())


def test_non_finite_actions_stop_the_run_and_keep_earlier_checkpoints(tmp_path) -> None:
  torch.manual_seed(0)
  env = TwoGoalEnv(num_envs=8)
  runner = _runner(env, single_critic=False)
  runner.learn(1)
  good = tmp_path / "model_0.pt"
  runner.save(str(good))
  before = good.read_bytes()
  with torch.no_grad():
    # The MLP's weights only: the policy's mean goes NaN, its std stays valid.
    for p in runner.alg.actor.mlp.parameters():
      p.fill_(float("nan"))
  with pytest.raises(FloatingPointError, match="non-finite actions"):
    runner.learn(1)
  assert good.read_bytes() == before
