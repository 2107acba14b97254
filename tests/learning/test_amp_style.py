"""AmpStyle: routing of rewards, replay buffers and updates to the active discriminator only, the
single and none modes, pooling, checkpoints, and construction from a real dataset."""

from __future__ import annotations

import pytest
import torch

from cwi.learning.discriminator import AmpStyle, pooled_sampler, style_reward

W, D = 4, 5
DIM = W * D


def constant_sampler(value: float):
  gen = torch.Generator().manual_seed(int(value * 10) + 100)
  return lambda n: value + 0.1 * torch.randn(n, W, D, generator=gen)


def make(mode: str = "dual", **kwargs) -> AmpStyle:
  torch.manual_seed(0)
  expert = {"walk": constant_sampler(1.0), "squat": constant_sampler(-1.0)}
  return AmpStyle(mode, DIM, expert, hidden_dims=(16,), buffer_capacity=64, **kwargs)


def snapshot(amp: AmpStyle, name: str) -> dict[str, torch.Tensor]:
  return {k: v.clone() for k, v in amp.discriminators[name].state_dict().items()}


def same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
  return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_walk_batches_never_reach_d_squat():
  amp = make()
  squat_before, walk_before = snapshot(amp, "squat"), snapshot(amp, "walk")
  windows = torch.randn(12, DIM)
  amp.record(windows, torch.zeros(12, dtype=torch.bool))
  assert len(amp.buffers["squat"]) == 0
  assert len(amp.buffers["walk"]) == 12
  log = amp.update(num_steps=3, batch_size=8)
  assert same(snapshot(amp, "squat"), squat_before)  # parameters and normaliser
  assert not same(snapshot(amp, "walk"), walk_before)
  assert log and all(k.startswith("walk/") for k in log)
  assert len(amp.buffers["squat"]) == 0


def test_mixed_batches_split_exactly():
  amp = make()
  windows = torch.arange(8 * DIM, dtype=torch.float32).reshape(8, W, D)
  zero_velocity = torch.tensor([1, 0, 0, 1, 1, 0, 1, 0], dtype=torch.float32)[:, None]
  amp.record(windows, zero_velocity)  # the (N, 1) float `amp_cond` layout
  flat = windows.reshape(8, DIM)
  squat = zero_velocity[:, 0] == 1
  assert torch.equal(amp.buffers["squat"].latest(100), flat[squat])
  assert torch.equal(amp.buffers["walk"].latest(100), flat[~squat])


def test_reward_uses_each_envs_active_discriminator():
  amp = make()
  windows = torch.randn(10, DIM, requires_grad=True)
  zero_velocity = torch.tensor([True, False] * 5)
  reward = amp.reward(windows, zero_velocity)
  assert reward.shape == (10,) and not reward.requires_grad
  with torch.no_grad():
    for i in range(10):
      name = "squat" if zero_velocity[i] else "walk"
      expected = style_reward(amp.discriminators[name](windows[i : i + 1]))
      torch.testing.assert_close(reward[i : i + 1], expected)
  # Scoring neither records nor touches the normalisers.
  assert len(amp.buffers["walk"]) == len(amp.buffers["squat"]) == 0
  assert amp.discriminators["walk"].normalizer.count.item() == 0


def test_update_trains_each_discriminator_on_its_own_data():
  amp = make()
  amp.record(torch.randn(20, DIM), torch.tensor([True, False] * 10))
  log = amp.update(num_steps=2, batch_size=16)
  for name in ("walk", "squat"):
    for key in ("d_expert", "d_policy", "grad_penalty", "loss", "style_reward"):
      assert isinstance(log[f"{name}/{key}"], float)
    # Normaliser fed with 2 steps x (16 expert + 16 policy) windows.
    assert amp.discriminators[name].normalizer.count.item() == 2 * 32
  # Walk experts sit near +1, squat experts near -1: each normaliser saw only its own library.
  walk_mean = amp.discriminators["walk"].normalizer.mean.mean().item()
  squat_mean = amp.discriminators["squat"].normalizer.mean.mean().item()
  assert walk_mean > 0.2 and squat_mean < -0.2


def test_optimizers_are_the_discriminators_own():
  amp = make(lr=3e-4, head_weight_decay=0.01)
  for name, opt in amp.optimizers.items():
    params = {id(p) for g in opt.param_groups for p in g["params"]}
    assert params == {id(p) for p in amp.discriminators[name].parameters()}
    assert all(g["lr"] == 3e-4 and g["betas"] == (0.9, 0.999) for g in opt.param_groups)
    assert [g["weight_decay"] for g in opt.param_groups] == [0.0, 0.01]


def test_none_mode_has_no_style():
  amp = AmpStyle("none", DIM)
  assert amp.names == ()
  assert torch.equal(amp.reward(torch.randn(3, DIM), torch.ones(3)), torch.zeros(3))
  amp.record(torch.randn(3, DIM), torch.ones(3))
  assert amp.update(2, 4) == {}
  assert amp.state_dict()["discriminators"] == {}


def test_single_mode_pools_both_libraries():
  with pytest.raises(ValueError, match="pool_weights"):
    make("single")
  amp = make("single", pool_weights={"walk": 3.0, "squat": 1.0})
  assert amp.names == ("pooled",)
  amp.record(torch.randn(6, DIM), torch.tensor([True, False] * 3))
  assert len(amp.buffers["pooled"]) == 6
  expert = amp.samplers["pooled"](40)
  assert expert.shape == (40, DIM)
  assert (expert.mean(-1) > 0).sum().item() == 30  # 3 : 1 walk : squat
  assert set(amp.update(1, 8)) >= {"pooled/d_expert", "pooled/style_reward"}


def test_pooled_sampler_counts():
  pooled = pooled_sampler(
    [lambda n: torch.zeros(n, 2), lambda n: torch.ones(n, 2)], weights=[1.0, 1.0]
  )
  assert pooled(10)[:, 0].sum().item() == 5
  with pytest.raises(ValueError):
    pooled_sampler([lambda n: torch.zeros(n, 2)], weights=[0.0])


def test_state_dict_round_trip():
  amp = make()
  amp.record(torch.randn(20, DIM), torch.tensor([True, False] * 10))
  amp.update(num_steps=2, batch_size=8)
  restored = make()
  restored.load_state_dict(amp.state_dict())
  probe, zv = torch.randn(6, DIM), torch.tensor([True, False] * 3)
  torch.testing.assert_close(restored.reward(probe, zv), amp.reward(probe, zv))
  for name in ("walk", "squat"):
    assert same(snapshot(restored, name), snapshot(amp, name))
    saved = amp.optimizers[name].state_dict()["state"]
    loaded = restored.optimizers[name].state_dict()["state"]
    assert saved.keys() == loaded.keys()
    assert all(torch.equal(saved[k]["exp_avg"], loaded[k]["exp_avg"]) for k in saved)
  with pytest.raises(ValueError, match="mode"):
    make("single", pool_weights={"walk": 1.0, "squat": 1.0}).load_state_dict(amp.state_dict())


class FakeExpertWindows:
  """`cwi.env.data.ExpertWindows`' interface (window, feature_dim, starts, sample) without a disk
  library of 6 walk / 2 squat windows whose features are all +1 / -1."""

  def __init__(self, library: str, device: str = "cpu") -> None:
    self.window, self.feature_dim = W, D
    self.starts = torch.arange(6 if library == "walk" else 2)
    self.tag = 1.0 if library == "walk" else -1.0

  def sample(self, batch: int) -> torch.Tensor:
    return torch.full((batch, self.window, self.feature_dim), self.tag)


def test_from_libraries_pools_by_window_count(monkeypatch: pytest.MonkeyPatch):
  import cwi.learning.discriminator as module

  monkeypatch.setattr(module, "ExpertWindows", FakeExpertWindows)
  libraries = {"walk": "walk", "squat": "squat", "upper": "unused"}
  amp = AmpStyle.from_libraries("single", libraries, hidden_dims=(8,), buffer_capacity=8)
  assert amp.input_dim == DIM
  expert = amp.samplers["pooled"](80)
  assert (expert[:, 0] > 0).sum().item() == 60  # 6 : 2 windows
  dual = AmpStyle.from_libraries("dual", libraries, hidden_dims=(8,), buffer_capacity=8)
  assert torch.equal(dual.samplers["squat"](3), torch.full((3, W, D), -1.0))
