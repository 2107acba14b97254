"""The student is scored by its teacher's discriminators (issue 13, defect 3): they start as the
teacher's (weights and normalisers), frozen by default or fine-tuned; a teacher of another AMP
mode is refused by name."""

from __future__ import annotations

import pytest
import torch

from cwi.learning import mc_ppo
from cwi.learning.build import start_from_teacher_discriminators, teacher_amp_state
from cwi.learning.discriminator import AmpStyle
from tests.helpers import small_run
from tests.learning.test_amp_style import DIM, make, same


def _trained(amp: AmpStyle, seed: int = 1) -> AmpStyle:
  """`amp` after a few updates on random policy windows (weights and normalisers moved)."""
  gen = torch.Generator().manual_seed(seed)
  amp.record(torch.randn(32, DIM, generator=gen), torch.arange(32) % 2 == 0)
  amp.update(num_steps=3, batch_size=8)
  return amp


def _states(amp: AmpStyle) -> dict[str, dict[str, torch.Tensor]]:
  return {
    k: {n: t.clone() for n, t in d.state_dict().items()} for k, d in amp.discriminators.items()
  }


def _same_states(a: dict, b: dict) -> bool:
  return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)


def test_a_student_starts_from_the_teacher_s_discriminators_frozen_or_fine_tuned(tmp_path) -> None:
  teacher = _trained(make())
  path = tmp_path / "teacher.pt"
  torch.save({"amp_state_dict": teacher.state_dict()}, path)
  expected = _states(teacher)
  assert "normalizer._mean" in expected["walk"]  # the normalisers are part of the state

  frozen = make()
  assert not _same_states(_states(frozen), expected)
  start_from_teacher_discriminators(frozen, path, "dual", "frozen", "cpu")
  assert _same_states(_states(frozen), expected)
  log = _trained(frozen, seed=2).update(num_steps=2, batch_size=8)
  assert _same_states(_states(frozen), expected)  # the teacher's reward, unchanged
  assert set(log) == {"walk/style_reward", "squat/style_reward"}

  tuned = make()
  start_from_teacher_discriminators(tuned, path, "dual", "fine-tune", "cpu")
  assert _same_states(_states(tuned), expected)
  _trained(tuned, seed=2)
  assert not _same_states(_states(tuned), expected)

  with pytest.raises(ValueError, match="teacher_discriminators is 'thaw'"):
    start_from_teacher_discriminators(make(), path, "dual", "thaw", "cpu")


def test_a_teacher_of_another_amp_mode_is_refused_by_name() -> None:
  dual = {"amp_state_dict": {"mode": "dual", "discriminators": {}, "optimizers": {}}}
  assert teacher_amp_state(dual, "t.pt", "dual") is dual["amp_state_dict"]
  assert teacher_amp_state({}, "t.pt", "none") is None
  with pytest.raises(ValueError, match=r"t\.pt: trained with AMP mode 'dual'.* is 'single'"):
    teacher_amp_state(dual, "t.pt", "single")
  with pytest.raises(ValueError, match=r"t\.pt: trained with AMP mode 'none'.* is 'dual'"):
    teacher_amp_state({}, "t.pt", "dual")
  with pytest.raises(ValueError, match=r"mode 'dual'.* is 'none'"):
    teacher_amp_state(dual, "t.pt", "none")


def test_the_student_s_first_update_sees_the_teacher_s_discriminators(
  tmp_path, oli_dataset, oli_teacher_run, monkeypatch
) -> None:
  from cwi.scripts.train import run_training

  seen: list[dict] = []
  update = mc_ppo.MultiCriticPPO.update

  def recording_update(self):
    if self.amp is not None:
      seen.append(_states(self.amp))
    return update(self)

  monkeypatch.setattr(mc_ppo.MultiCriticPPO, "update", recording_update)
  teacher = torch.load(oli_teacher_run.checkpoint, weights_only=False)["amp_state_dict"]
  options = small_run(
    tmp_path / "logs",
    oli_dataset,
    stage="student",
    teacher=str(oli_teacher_run.checkpoint),
    teacher_discriminators="fine-tune",
  )
  result = run_training(options, log=lambda _: None)
  assert len(seen) == 1 and _same_states(seen[0], teacher["discriminators"])
  # Fine-tuned: the student's update trained them on from there.
  student = torch.load(result.checkpoint, weights_only=False)["amp_state_dict"]
  assert not _same_states(student["discriminators"], teacher["discriminators"])
