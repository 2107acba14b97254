"""The BC schedule (hand-computed values, monotone, pure) and the BC loss (closed form, detached
teacher, and a student MLP that learns a fixed teacher)."""

from __future__ import annotations

import math
from itertools import pairwise

import pytest
import torch
from torch import nn

from cwi.learning.bc import BcSchedule, bc_loss


@pytest.mark.parametrize(
  ("schedule", "expected"),
  [
    (BcSchedule("constant", start=0.3), {0: 0.3, 10: 0.3, 10_000: 0.3}),
    (
      BcSchedule("linear", start=1.0, end=0.2, begin_iter=10, end_iter=50),
      {0: 1.0, 10: 1.0, 20: 0.8, 30: 0.6, 50: 0.2, 1000: 0.2},
    ),
    (
      BcSchedule("exponential", start=2.0, end=0.5, decay=0.5),
      {0: 2.0, 1: 1.0, 2: 0.5, 3: 0.5, 100: 0.5},
    ),
    (
      BcSchedule("exponential", start=1.0, end=0.0, decay=0.9, begin_iter=5),
      {0: 1.0, 5: 1.0, 7: 0.81},
    ),
    (
      BcSchedule("cosine", start=1.0, end=0.0, begin_iter=0, end_iter=100),
      {0: 1.0, 25: 0.5 + 0.5 * math.cos(math.pi / 4), 50: 0.5, 100: 0.0, 200: 0.0},
    ),
  ],
)
def test_schedule_values_by_hand(schedule: BcSchedule, expected: dict[int, float]):
  for it, value in expected.items():
    assert schedule.value(it) == pytest.approx(value, abs=1e-12)


@pytest.mark.parametrize(
  "schedule",
  [
    BcSchedule("linear", start=1.0, end=0.1, begin_iter=3, end_iter=40),
    BcSchedule("exponential", start=1.0, end=0.05, decay=0.93),
    BcSchedule("cosine", start=0.8, end=0.1, begin_iter=5, end_iter=60),
  ],
)
def test_schedules_are_monotone_and_pure(schedule: BcSchedule):
  values = [schedule.value(it) for it in range(100)]
  assert all(a >= b for a, b in pairwise(values))
  assert values[0] == schedule.start and values[-1] == pytest.approx(schedule.end, abs=1e-3)
  # Same answers twice, out of order and backwards: no state.
  assert schedule.value(10) == schedule.value(10) == values[10]
  assert [schedule.value(it) for it in reversed(range(100))] == values[::-1]
  assert [schedule.value(it) for it in (70, 3, 70, 0)] == [
    values[70],
    values[3],
    values[70],
    values[0],
  ]


def test_increasing_linear_schedule():
  schedule = BcSchedule("linear", start=0.0, end=1.0, begin_iter=0, end_iter=4)
  assert [schedule.value(i) for i in range(6)] == [0.0, 0.25, 0.5, 0.75, 1.0, 1.0]


@pytest.mark.parametrize(
  ("kwargs", "match"),
  [
    ({"kind": "step"}, "kind"),
    ({"start": -1.0}, "start"),
    ({"end": math.nan}, "end"),
    ({"kind": "linear", "begin_iter": 10, "end_iter": 10}, "end_iter"),
    ({"kind": "cosine", "begin_iter": -1}, "begin_iter"),
    ({"kind": "exponential", "decay": 1.5}, "decay"),
    ({"kind": "exponential", "decay": 0.0}, "decay"),
    ({"kind": "exponential", "start": 0.1, "end": 0.5}, "end"),
  ],
)
def test_schedule_validation(kwargs: dict, match: str):
  with pytest.raises(ValueError, match=match):
    BcSchedule(**kwargs)


def test_schedule_rejects_negative_iterations():
  with pytest.raises(ValueError, match="iteration"):
    BcSchedule().value(-1)


def test_bc_loss_closed_form_and_detached_teacher():
  student = torch.tensor([[1.0, 2.0], [0.0, -1.0]], requires_grad=True)
  teacher = torch.tensor([[0.0, 0.0], [1.0, 1.0]], requires_grad=True)
  loss = bc_loss(student, teacher)
  torch.testing.assert_close(loss, torch.tensor((1.0 + 4.0 + 1.0 + 4.0) / 2))
  loss.backward()
  torch.testing.assert_close(student.grad, (student - teacher).detach())  # d/ds of mean sum sq
  assert teacher.grad is None
  with pytest.raises(ValueError):
    bc_loss(student, teacher[:, :1])


def mlp(obs: int, act: int, hidden: int) -> nn.Module:
  return nn.Sequential(
    nn.Linear(obs, hidden), nn.ELU(), nn.Linear(hidden, hidden), nn.ELU(), nn.Linear(hidden, act)
  )


def test_student_learns_a_fixed_teacher():
  torch.manual_seed(0)
  obs_dim, act_dim = 8, 4
  teacher, student = mlp(obs_dim, act_dim, 32), mlp(obs_dim, act_dim, 64)
  for p in teacher.parameters():
    p.requires_grad_(False)
  gen = torch.Generator().manual_seed(1)
  held_out = torch.randn(512, obs_dim, generator=gen)
  with torch.no_grad():
    start_error = (student(held_out) - teacher(held_out)).abs().mean().item()
    scale = teacher(held_out).abs().mean().item()
  opt = torch.optim.Adam(student.parameters(), lr=3e-3)
  for _ in range(600):
    obs = torch.randn(256, obs_dim, generator=gen)
    loss = bc_loss(student(obs), teacher(obs))
    opt.zero_grad()
    loss.backward()
    opt.step()
  with torch.no_grad():
    error = (student(held_out) - teacher(held_out)).abs().mean().item()
  assert error < 0.02 and error < 0.1 * start_error, (error, start_error, scale)
