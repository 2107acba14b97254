"""The methods of the paper's studies as data: each ablation changes only its switch, the
baselines not built yet say what they need."""

from __future__ import annotations

import pytest

from cwi.learning.train import TrainOptions
from cwi.variants import METHODS, method, stage_options


def test_ablations_change_one_switch_each() -> None:
  base = TrainOptions()
  changed = {
    name: {
      k
      for k, v in vars(stage_options(name, TrainOptions(stage="student", teacher="t.pt"))).items()
      if v != vars(TrainOptions(stage="student", teacher="t.pt"))[k]
    }
    for name in ("cwi", "no-mc", "no-distill", "single-amp", "no-amp", "no-amass-up")
  }
  assert changed == {
    "cwi": set(),
    "no-mc": {"single_critic"},
    "no-distill": {"distillation"},
    "single-amp": {"amp"},
    "no-amp": {"amp"},
    "no-amass-up": {"upper_reference"},
  }
  assert stage_options("no-amp", base).amp == "none"
  assert not METHODS["no-distill"].locomotion_comparable


def test_falcon_is_one_dual_agent_stage_without_amp() -> None:
  falcon = method("falcon")
  assert not falcon.two_stage
  options = stage_options("falcon", TrainOptions(stage="student"))
  assert (options.distillation, options.amp) == ("rl", "none")
  cfg = {"algorithm": {"class_name": "cwi.learning.mc_ppo:MultiCriticPPO"}}
  falcon.configure_agent(cfg, "student")
  assert cfg["algorithm"]["class_name"] == "cwi.learning.dual_agent:DualAgentPPO"


def test_single_stage_and_missing_methods_are_refused_by_name() -> None:
  with pytest.raises(ValueError, match="no teacher stage"):
    stage_options("no-distill", TrainOptions(stage="teacher"))
  for name in (n for n, m in METHODS.items() if not m.implemented):
    with pytest.raises(NotImplementedError, match=name):
      method(name)
  with pytest.raises(ValueError, match="known: cwi"):
    method("cwii")
