"""The discriminator, Eq. 4's loss and Eq. 5's reward vs closed forms and an independent
re-implementation, the replay buffer, and a small learning test."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from cwi.learning.discriminator import (
  AmpStyle,
  Discriminator,
  ReplayBuffer,
  lsgan_gp_loss,
  style_reward,
)

W, D = 4, 6


def set_normalizer(disc: Discriminator, mean: torch.Tensor, std: torch.Tensor) -> None:
  disc.normalizer._mean.copy_(mean[None])
  disc.normalizer._var.copy_(std[None] ** 2)
  disc.normalizer._std.copy_(std[None])


def normalizer_state(disc: Discriminator) -> dict[str, torch.Tensor]:
  return {k: v.clone() for k, v in disc.normalizer.state_dict().items()}


def test_linear_discriminator_loss_is_the_closed_form():
  gen = torch.Generator().manual_seed(0)
  disc = Discriminator(W * D, hidden_dims=(), normalizer_eps=0.0)  # identity normaliser
  a = torch.randn(W * D, generator=gen)
  b = 0.3
  with torch.no_grad():
    disc.head.weight.copy_(a[None])
    disc.head.bias.fill_(b)
  expert = torch.randn(16, W, D, generator=gen)
  policy = torch.randn(16, W * D, generator=gen)
  w_gp = 10.0
  loss, stats = lsgan_gp_loss(disc, expert, policy, w_gp)
  d_e = expert.reshape(16, -1) @ a + b
  d_p = policy @ a + b
  expected = ((d_e - 1) ** 2).mean() + ((d_p + 1) ** 2).mean() + w_gp / 2 * (a @ a)
  torch.testing.assert_close(loss, expected)
  torch.testing.assert_close(stats["grad_penalty"], a @ a)
  torch.testing.assert_close(stats["d_expert"], d_e.mean())
  torch.testing.assert_close(stats["d_policy"], d_p.mean())
  torch.testing.assert_close(stats["expert_loss"] + stats["policy_loss"], expected - 5 * (a @ a))


def test_grad_penalty_is_taken_on_the_normalised_input():
  gen = torch.Generator().manual_seed(1)
  disc = Discriminator(W * D, hidden_dims=())
  mean, std = torch.randn(W * D, generator=gen), torch.rand(W * D, generator=gen) * 3 + 0.1
  set_normalizer(disc, mean, std)
  a = disc.head.weight.detach()[0]
  expert, policy = torch.randn(8, W * D, generator=gen), torch.randn(8, W * D, generator=gen)
  _, stats = lsgan_gp_loss(disc, expert, policy)
  # D = a . (x - m) / (s + eps) + b: d D / d(normalised x) = a, d D / dx = a / (s + eps).
  torch.testing.assert_close(stats["grad_penalty"], a @ a)
  assert not torch.allclose(stats["grad_penalty"], ((a / (std + 1e-2)) ** 2).sum())


def reference_loss(params, x_e, x_p, mean, std, eps, w_gp):
  """Eq. 4 for a 1-hidden-layer ReLU MLP written from scratch; the penalty's gradient is taken on
  the raw window and mapped to the normalised one by the chain rule (dD/dz = dD/dx * (s + eps))."""
  w1, b1, w2, b2 = params

  def d(x):
    return F.linear(F.relu(F.linear((x - mean) / (std + eps), w1, b1)), w2, b2)[:, 0]

  x_e = x_e.clone().requires_grad_(True)
  d_e = d(x_e)
  (grad_x,) = torch.autograd.grad(d_e.sum(), x_e, create_graph=True)
  grad_z = grad_x * (std + eps)
  return (
    ((d_e - 1) ** 2).mean() + ((d(x_p) + 1) ** 2).mean() + w_gp / 2 * (grad_z**2).sum(-1).mean()
  )


def test_parameter_gradients_match_an_independent_implementation():
  gen = torch.Generator().manual_seed(2)
  disc = Discriminator(W * D, hidden_dims=(16,)).double()
  mean = torch.randn(W * D, generator=gen, dtype=torch.float64)
  std = torch.rand(W * D, generator=gen, dtype=torch.float64) + 0.5
  set_normalizer(disc, mean, std)
  x_e = torch.randn(32, W, D, generator=gen, dtype=torch.float64)
  x_p = torch.randn(32, W * D, generator=gen, dtype=torch.float64)
  loss, _ = lsgan_gp_loss(disc, x_e, x_p, w_gp=7.0)
  loss.backward()
  ours = [disc.trunk[0].weight, disc.trunk[0].bias, disc.head.weight, disc.head.bias]
  params = [p.detach().clone().requires_grad_(True) for p in ours]
  ref = reference_loss(params, x_e.reshape(32, -1), x_p, mean, std, 1e-2, 7.0)
  torch.testing.assert_close(loss, ref)
  for p, g in zip(ours, torch.autograd.grad(ref, params), strict=True):
    torch.testing.assert_close(p.grad, g)


def test_loss_and_forward_never_update_the_normalizer():
  gen = torch.Generator().manual_seed(3)
  disc = Discriminator(W * D, hidden_dims=(8,))
  before = normalizer_state(disc)
  x = torch.randn(10, W, D, generator=gen) * 5 + 2
  disc(x)
  loss, _ = lsgan_gp_loss(disc, x, x + 1)
  loss.backward()
  after = normalizer_state(disc)
  assert all(torch.equal(before[k], after[k]) for k in before)
  disc.update_normalizer(x)
  torch.testing.assert_close(disc.normalizer.mean, x.reshape(10, -1).mean(0))


def test_normalizer_learns_from_expert_and_policy_batches():
  gen = torch.Generator().manual_seed(4)
  disc = Discriminator(W * D, hidden_dims=(8,))
  e, p = torch.randn(20, W * D, generator=gen), torch.randn(30, W * D, generator=gen) + 3
  disc.update_normalizer(e)
  disc.update_normalizer(p)
  both = torch.cat([e, p])
  torch.testing.assert_close(disc.normalizer.mean, both.mean(0))
  torch.testing.assert_close(disc.normalizer.std, both.std(0, unbiased=False))


def test_forward_accepts_windows_and_flat_inputs():
  disc = Discriminator(W * D, hidden_dims=(8,))
  x = torch.randn(5, W, D)
  assert disc(x).shape == (5,)
  torch.testing.assert_close(disc(x), disc(x.reshape(5, -1)))
  with pytest.raises(ValueError, match="expected"):
    disc(torch.randn(5, W * D + 1))


@pytest.mark.parametrize(
  ("d", "r"), [(1.0, 1.0), (0.0, 0.75), (-1.0, 0.0), (3.0, 0.0), (2.0, 0.75)]
)
def test_style_reward_values(d: float, r: float):
  assert style_reward(torch.tensor([d])).item() == pytest.approx(r)


def test_replay_buffer_is_a_fifo_ring():
  buf = ReplayBuffer(capacity=5, dim=2)
  assert len(buf) == 0
  with pytest.raises(RuntimeError):
    buf.sample(1)
  rows = torch.arange(14, dtype=torch.float32).reshape(7, 2)
  buf.insert(rows[:3])
  assert len(buf) == 3
  assert torch.equal(buf.latest(10), rows[:3])
  buf.insert(rows[3:7])  # wraps: the two oldest are overwritten
  assert len(buf) == 5
  assert torch.equal(buf.latest(5), rows[2:7])
  assert torch.equal(buf.latest(2), rows[5:7])
  gen = torch.Generator().manual_seed(0)
  sample = buf.sample(200, generator=gen)
  assert sample.shape == (200, 2)
  stored = {tuple(r.tolist()) for r in rows[2:7]}
  assert {tuple(r.tolist()) for r in sample} == stored
  big = torch.arange(24, dtype=torch.float32).reshape(12, 2) + 100
  buf.insert(big.reshape(12, 1, 2))  # more than the capacity: the last 5 stay
  assert torch.equal(buf.latest(5), big[-5:])
  with pytest.raises(ValueError):
    buf.insert(torch.zeros(3, 3))


@pytest.mark.parametrize("stored", [3, 7])  # before and after the ring wraps
def test_a_replay_buffers_state_restores_it_exactly(stored: int):
  rows = torch.arange(2 * stored, dtype=torch.float32).reshape(stored, 2)
  buf = ReplayBuffer(capacity=5, dim=2)
  buf.insert(rows)
  state = buf.state_dict()
  # Only the stored rows travel (a buffer that never filled is small on disk).
  assert state["data"].shape == (min(stored, 5), 2)
  restored = ReplayBuffer(capacity=5, dim=2)
  restored.load_state_dict(state)
  assert len(restored) == len(buf) and torch.equal(restored.latest(5), buf.latest(5))
  draw = [b.sample(50, generator=torch.Generator().manual_seed(3)) for b in (buf, restored)]
  assert torch.equal(*draw)  # the same rows at the same indices: sampling goes on as before
  more = torch.full((2, 2), -1.0)
  buf.insert(more)
  restored.insert(more)
  assert torch.equal(restored.latest(5), buf.latest(5))


def test_a_replay_state_of_another_capacity_keeps_the_newest_windows():
  rows = torch.arange(14, dtype=torch.float32).reshape(7, 2)
  buf = ReplayBuffer(capacity=5, dim=2)
  buf.insert(rows)
  smaller = ReplayBuffer(capacity=3, dim=2)
  smaller.load_state_dict(buf.state_dict())
  assert torch.equal(smaller.latest(3), rows[-3:])
  larger = ReplayBuffer(capacity=8, dim=2)
  larger.load_state_dict(buf.state_dict())
  assert len(larger) == 5 and torch.equal(larger.latest(8), rows[-5:])


def test_a_replay_state_that_does_not_fit_is_named():
  state = ReplayBuffer(capacity=5, dim=2).state_dict()
  with pytest.raises(ValueError, match=r"model_3\.replay\.pt: .*'data'.* 4 values per window"):
    ReplayBuffer(capacity=5, dim=4).load_state_dict(
      {**state, "data": torch.zeros(2, 2)}, source="model_3.replay.pt"
    )
  with pytest.raises(ValueError, match=r"'size'"):
    ReplayBuffer(capacity=5, dim=2).load_state_dict({**state, "size": 9})


def sine_windows(n: int, gen: torch.Generator) -> torch.Tensor:
  """(n, W, D) smooth expert windows: D phase-shifted sines of one random phase and speed."""
  phase = torch.rand(n, 1, 1, generator=gen) * 2 * math.pi
  speed = 0.2 + 0.1 * torch.rand(n, 1, 1, generator=gen)
  t = torch.arange(W).reshape(1, W, 1)
  shift = torch.arange(D).reshape(1, 1, D) * (2 * math.pi / D)
  return torch.sin(phase + speed * t + shift)


def test_discriminator_learns_expert_from_corrupted_windows():
  torch.manual_seed(0)
  gen = torch.Generator().manual_seed(5)

  def corrupt(x: torch.Tensor) -> torch.Tensor:
    return x + 1.0 * torch.randn(x.shape, generator=gen)

  amp = AmpStyle(
    "dual",
    W * D,
    {"walk": lambda n: sine_windows(n, gen), "squat": lambda n: sine_windows(n, gen)},
    hidden_dims=(64, 64),
    lr=1e-3,
  )
  policy = corrupt(sine_windows(4096, gen)).reshape(4096, -1)
  amp.record(policy, torch.zeros(4096, dtype=torch.bool))
  log = amp.update(num_steps=300, batch_size=128)
  assert set(log) == {
    f"walk/{k}"
    for k in (
      "d_expert",
      "d_policy",
      "expert_loss",
      "policy_loss",
      "grad_penalty",
      "loss",
      "style_reward",
    )
  }
  disc = amp.discriminators["walk"]
  expert, fake = sine_windows(1000, gen), corrupt(sine_windows(1000, gen))
  with torch.no_grad():
    d_expert, d_fake = disc(expert).mean().item(), disc(fake).mean().item()
  assert d_expert > 0.5 > d_fake
  walking = torch.zeros(1000, dtype=torch.bool)
  assert amp.reward(expert, walking).mean() > amp.reward(fake, walking).mean() + 0.3
