"""The learner cfg is parsed once (issue 16.4): rsl_rl's dict -> `CwiLearnerCfg`, whose dataclass
fields are the only defaults; the algorithm and the build read the typed cfg."""

from __future__ import annotations

from dataclasses import asdict, fields

import pytest

from cwi.learning.bc import BcSchedule
from cwi.learning.config import AmpCfg, CwiLearnerCfg, CwiPpoAlgorithmCfg
from cwi.tasks.rl_cfg import rl_cfg


def test_the_registered_cfgs_dict_parses_back_to_the_same_typed_cfg() -> None:
  for variant in ("teacher", "student"):
    alg = rl_cfg("oli", variant).algorithm
    parsed = CwiLearnerCfg.from_dict(asdict(alg))
    assert parsed == CwiLearnerCfg(**{f.name: getattr(alg, f.name) for f in fields(CwiLearnerCfg)})
  assert CwiLearnerCfg.from_dict(asdict(rl_cfg("oli", "student").algorithm)).bc == BcSchedule(
    kind="linear", start=1.0, end=0.1, end_iter=1000
  )


def test_missing_fields_take_the_dataclass_defaults() -> None:
  assert CwiLearnerCfg.from_dict({}) == CwiLearnerCfg()
  assert CwiLearnerCfg.from_dict({"amp": None, "reward_groups": None}) == CwiLearnerCfg()
  assert CwiLearnerCfg.from_dict(asdict(CwiPpoAlgorithmCfg())) == CwiLearnerCfg()
  amp = CwiLearnerCfg.from_dict({"amp": {"mode": "single", "hidden_dims": [64]}}).amp
  assert amp == AmpCfg(mode="single", hidden_dims=(64,))


def test_an_unknown_amp_field_is_named() -> None:
  with pytest.raises(ValueError, match=r"algorithm\.amp: unknown field\(s\) \['bacth_size'\]"):
    CwiLearnerCfg.from_dict({"amp": {"bacth_size": 8}})


def test_the_algorithm_cfg_keeps_ppos_fields_first_and_names_the_learner() -> None:
  keys = list(asdict(CwiPpoAlgorithmCfg()))
  cwi = [f.name for f in fields(CwiLearnerCfg)]
  assert keys[-len(cwi) :] == cwi and keys[keys.index("class_name") + 1] == cwi[0]
  assert CwiPpoAlgorithmCfg().class_name == "cwi.learning.mc_ppo:MultiCriticPPO"
