"""The trained Oli student shipped in the package (`cwi.examples.shipped_policy`): it loads and
validates as an export, says where it comes from, accepts the mixed script, and runs in sim2sim."""

from __future__ import annotations

import json

import pytest

from cwi.deploy.sim2sim import Sim2sim, Sim2simOptions, load_export, run_sim2sim
from cwi.deploy.sources import ScriptLimits, ScriptSource
from cwi.examples import MIXED_SCRIPT, shipped_policy


def test_the_shipped_policy_is_a_valid_export_with_its_provenance() -> None:
  folder = shipped_policy("oli")
  _, policy = load_export(folder)
  assert policy.task == "Cwi-Student-Oli" and len(policy.joints) == 31
  provenance = json.loads((folder / "provenance.json").read_text())
  assert {"code_commit", "commands", "data", "hours", "cwi_eval", "targets", "reached"} <= set(
    provenance
  )
  assert provenance["cwi_eval"]["metrics_ci95"]["SR"] is not None
  ScriptSource(MIXED_SCRIPT, Sim2sim(Sim2simOptions()).nominal, ScriptLimits.of(policy))


def test_the_shipped_policy_runs_the_mixed_script(tmp_path) -> None:
  summary = run_sim2sim(
    Sim2simOptions(
      commands=str(MIXED_SCRIPT), duration_s=5.0, log_file=str(tmp_path / "log.json"), quiet=True
    ),
    log=lambda _: None,
  )
  # The first 5 s are standing and neck motion: the shipped policy stands through them.
  assert summary["falls"] == [] and summary["policy_steps"] == 250
  assert summary["metrics"]["h_err_mm"] == pytest.approx(1000 * summary["height_error_mean"])
