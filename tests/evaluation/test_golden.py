"""Golden numbers of `cwi eval` (issue 16): a refactor must not change behaviour.

The checkpoint is the session's one-iteration Oli teacher (`oli_teacher_run`: seeded, 4 envs on the
CPU) on the synthetic dataset (seed 0); the protocol is seeded too. Both were run twice in separate
processes with identical results, so any change in these figures is a change in what training or
evaluation computes: if it is intended (a fix), say so in the commit and update the figures from
the failure message.
"""

from __future__ import annotations

import math

import pytest

from cwi.evaluation.protocol import EvalOptions, run_eval

GOLDEN_METRICS = {
  "SR": 0.0,
  "p_err_mm": 247.7567654444653,
  "R_err_rad": 1.328529061210894,
  "p_ee_mm": 465.06308540930877,
  "R_ee_rad": 1.5223518499578743,
  "v_err": 0.9031352792240557,
  "omega_err": 1.0546546965745873,
  "h_err_mm": 385.9342155886478,
  "q_ddot_p95": 26.406478136777878,
  "d_dtw": None,
}
GOLDEN_CI95 = {
  "SR": [0.0, 0.0],
  "p_err_mm": [218.28407052430188, 290.7986331584671],
  "R_err_rad": [1.0742408169272888, 1.7073666496334075],
  "p_ee_mm": [397.01355143437445, 566.4430033719661],
  "R_ee_rad": [1.1619214211103654, 2.0593196317102853],
  "v_err": [0.537413202256084, 1.215904418266181],
  "omega_err": [0.1895377482804987, 2.7231446859832302],
  "h_err_mm": [258.11273717194155, 555.145506064097],
  "q_ddot_p95": [20.92392649501562, 33.25309976935383],
  "d_dtw": None,
}
RELATIVE_TOLERANCE = 1e-5
"""Float round-off between machines of the same kind, far below any change a refactor makes."""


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
    episode_s=2.5,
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
  ("value", "other"), [(None, 0.0), (0.0, None), (1.0, 1.0001), ([1.0, 2.0], [1.0, 2.0001])]
)
def test_the_comparison_can_fail(value, other) -> None:
  assert _close(value, value)
  assert not _close(value, other)
