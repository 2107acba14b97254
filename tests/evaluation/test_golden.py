"""Golden numbers of `cwi eval` (issue 16): a refactor must not change behaviour.

The checkpoint is the session's one-iteration Oli teacher (`oli_teacher_run`: seeded, 4 envs on the
CPU) on the synthetic dataset (seed 0); the protocol is seeded too. On one machine the figures
repeat exactly; between CPUs they differ by round-off (`EPISODE_S`), so any change beyond the
tolerance is a change in what training or evaluation computes: if it is intended (a fix), say so in
the commit and update the figures from the failure message. Pinned on 2026-12-17 (AMD EPYC, no
AVX-512) after Oli's action scale and sigma_p changed (docs/cpu_recipe.md).
"""

from __future__ import annotations

import math

import pytest

from cwi.evaluation.protocol import EvalOptions, run_eval

GOLDEN_METRICS = {
  "SR": 100.0,
  "p_err_mm": 220.53506337397266,
  "R_err_rad": 1.20776552317417,
  "p_ee_mm": 415.6770991452504,
  "R_ee_rad": 1.4032560541596255,
  "v_err": 0.7421592253143899,
  "omega_err": 0.6853295192122459,
  "h_err_mm": 489.60312232375145,
  "q_ddot_p95": 70.68523764610286,
  "d_dtw": None,
}
GOLDEN_CI95 = {
  "SR": [100.0, 100.0],
  "p_err_mm": [192.98988864102284, 248.08023810692248],
  "R_err_rad": [0.943512212862528, 1.4720188334858122],
  "p_ee_mm": [346.7357377172448, 484.618460573256],
  "R_ee_rad": [1.023159104692883, 1.783353003626368],
  "v_err": [0.42368109279777855, 1.0606373578310013],
  "omega_err": [0.5035251826047897, 0.9665467441082001],
  "h_err_mm": [250.42937770485878, 664.1210839152336],
  "q_ddot_p95": [58.83194273337719, 79.7000927850604],
  "d_dtw": None,
}
EPISODE_S = 0.4
"""Short enough that the untrained robot has not fallen: a falling robot's rollout is chaotic, and
float round-off that differs between CPUs (the 2.5 s episodes first pinned here moved by 1-30 %
between two AMD EPYC machines, one with AVX-512, one without) would grow into different falls."""
RELATIVE_TOLERANCE = 1e-3
"""Round-off between CPUs, grown over 20 policy steps; far below any change a refactor makes."""


def _close(found, expected) -> bool:
  if expected is None or found is None:
    return found is expected
  if isinstance(expected, list):
    return len(found) == len(expected) and all(map(_close, found, expected))
  return math.isclose(found, expected, rel_tol=RELATIVE_TOLERANCE, abs_tol=1e-9)


def test_eval_numbers_are_unchanged(tmp_path, oli_dataset, oli_teacher_run) -> None:
  options = EvalOptions(
    checkpoint=str(oli_teacher_run.checkpoint),
    episodes=4,
    episode_s=EPISODE_S,
    dataset=str(oli_dataset),
    out=str(tmp_path / "eval.json"),
  )
  result = run_eval(options)
  changed = {
    name: (result["metrics"][name], value)
    for name, value in GOLDEN_METRICS.items()
    if not _close(result["metrics"][name], value)
  }
  changed |= {
    f"{name} CI": (result["metrics_ci95"][name], value)
    for name, value in GOLDEN_CI95.items()
    if not _close(result["metrics_ci95"][name], value)
  }
  assert not changed, f"(found, golden): {changed}"
  assert set(result["metrics"]) == set(GOLDEN_METRICS)


@pytest.mark.parametrize(
  ("value", "other"), [(None, 0.0), (0.0, None), (1.0, 1.01), ([1.0, 2.0], [1.0, 2.01])]
)
def test_the_comparison_can_fail(value, other) -> None:
  assert _close(value, value)
  assert not _close(value, other)
