"""Golden numbers of `cwi eval` (issue 16): a refactor must not change behaviour.

The checkpoint is the session's one-iteration Oli teacher (`oli_teacher_run`: seeded, 4 envs on the
CPU) on the synthetic dataset (seed 0); the protocol is seeded too. On one machine the figures
repeat exactly; between CPUs they differ by round-off (`EPISODE_S`), so any change beyond the
tolerance is a change in what training or evaluation computes: if it is intended (a fix), say so in
the commit and update the figures from the failure message. Pinned on 2026-12-17 (AMD EPYC, no
AVX-512) after Oli's action scale and sigma_p changed (docs/cpu_recipe.md); re-pinned the same day
after retargeting calibrated the pelvis (issue 15 item 16), which changes the synthetic clips.
"""

from __future__ import annotations

import math

import pytest

from cwi.evaluation.protocol import EvalOptions, run_eval

GOLDEN_METRICS = {
  "SR": 100.0,
  "p_err_mm": 219.92069965017436,
  "R_err_rad": 1.205641454819786,
  "p_ee_mm": 414.6538503060583,
  "R_ee_rad": 1.4032560541596255,
  "v_err": 0.7183963746763766,
  "omega_err": 0.6883234307169914,
  "h_err_mm": 488.31467628479004,
  "q_ddot_p95": 67.57468730211247,
  "d_dtw": None,
  "alive_s": 0.4,
}
GOLDEN_CI95 = {
  "SR": [100.0, 100.0],
  "p_err_mm": [192.3850357896299, 247.4563635107188],
  "R_err_rad": [0.9403269437381503, 1.4709559659014215],
  "p_ee_mm": [345.6680367817171, 483.6396638303995],
  "R_ee_rad": [1.0203887865815056, 1.7860528251305123],
  "v_err": [0.3987171771004796, 1.0380755722522736],
  "omega_err": [0.5010482519865036, 0.9754170477390289],
  "h_err_mm": [251.24377980828285, 664.0757098793983],
  "q_ddot_p95": [58.811306953430176, 71.4611634612083],
  "d_dtw": None,
  "alive_s": [0.4, 0.4],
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
