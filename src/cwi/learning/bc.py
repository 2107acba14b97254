"""Policy distillation's BC term (paper Sec. III-D, Eq. 8): lambda * E||mu_stu - mu_tea||^2, with
lambda annealed by a schedule that is a pure function of the iteration."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

if TYPE_CHECKING:  # bc_loss works on tensors; the schedule (a CLI option) needs no torch.
  import torch

ScheduleKind = Literal["constant", "linear", "exponential", "cosine"]
SCHEDULE_KINDS: tuple[ScheduleKind, ...] = ("constant", "linear", "exponential", "cosine")


@dataclass(frozen=True)
class BcSchedule:
  """lambda(it), a closed form of the iteration (no state, so resuming or calling out of order is
  safe).

  - "constant": `start`.
  - "linear": `start` until `begin_iter`, straight to `end` at `end_iter`, `end` after.
  - "cosine": as linear, along a half cosine.
  - "exponential": start * decay**(it - begin_iter) from `begin_iter` (default 0: start *
    decay**it), `start` before, floored at `end` (end <= start).
  """

  kind: ScheduleKind = "constant"
  start: float = 1.0
  end: float = 0.0
  begin_iter: int = 0
  end_iter: int = 1000
  decay: float = 0.999

  def __post_init__(self) -> None:
    if self.kind not in SCHEDULE_KINDS:
      raise ValueError(f"BcSchedule.kind must be one of {SCHEDULE_KINDS}, got {self.kind!r}")
    for name in ("start", "end"):
      v = getattr(self, name)
      if not (math.isfinite(v) and v >= 0):
        raise ValueError(f"BcSchedule.{name} must be finite and >= 0, got {v}")
    if self.begin_iter < 0:
      raise ValueError(f"BcSchedule.begin_iter must be >= 0, got {self.begin_iter}")
    if self.kind in ("linear", "cosine") and self.end_iter <= self.begin_iter:
      raise ValueError(
        f"BcSchedule({self.kind!r}) needs end_iter > begin_iter, got {self.begin_iter}, "
        f"{self.end_iter}"
      )
    if self.kind == "exponential":
      if not 0 < self.decay <= 1:
        raise ValueError(f"BcSchedule.decay must be in (0, 1], got {self.decay}")
      if self.end > self.start:
        raise ValueError(f"BcSchedule('exponential') floors at end <= start, got {self.end}")

  def value(self, it: int) -> float:
    """lambda at iteration `it` (>= 0)."""
    if it < 0:
      raise ValueError(f"iteration must be >= 0, got {it}")
    if self.kind == "constant":
      return self.start
    if self.kind == "exponential":
      return max(self.end, self.start * self.decay ** max(0, it - self.begin_iter))
    progress = min(max((it - self.begin_iter) / (self.end_iter - self.begin_iter), 0.0), 1.0)
    if self.kind == "linear":
      return self.start + (self.end - self.start) * progress
    return self.end + (self.start - self.end) * 0.5 * (1.0 + math.cos(math.pi * progress))


def bc_loss(mu_student: torch.Tensor, mu_teacher: torch.Tensor) -> torch.Tensor:
  """E ||mu_stu - mu_tea||^2: squared error summed over actions, mean over the batch (B, A).

  The teacher side is detached: only the student learns from it."""
  if mu_student.shape != mu_teacher.shape or mu_student.ndim != 2:
    raise ValueError(f"mu_student {mu_student.shape}, mu_teacher {mu_teacher.shape}: need (B, A)")
  return (mu_student - mu_teacher.detach()).square().sum(dim=-1).mean()
