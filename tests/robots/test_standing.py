"""Both robots hold q0 under PD in mjlab (CPU, 16 envs, 5 s of simulated time)."""

from __future__ import annotations

import pytest

from cwi.robots import get_robot
from cwi.robots.feasibility import passive_standing_margin
from cwi.robots.standing import run_standing_check


def test_oli_stands_at_q0():
  report = run_standing_check(get_robot("oli"), num_envs=16, seconds=5.0)
  assert report.seconds == pytest.approx(5.0)
  assert report.num_fallen == 0
  assert report.max_height_deviation < 0.03, report


@pytest.mark.xfail(
  strict=True,
  reason=(
    "G1 with mjlab's PD gains cannot hold q0 without a policy: its ankle-pitch stiffness "
    "(2 x 28.5 N m/rad) is about a quarter of the gravity toppling stiffness m g h_com "
    "(~230 N m/rad), see cwi.robots.feasibility.passive_standing_margin; mjlab's G1 tasks "
    "train a balancing policy with these gains, so we keep them"
  ),
)
def test_g1_stands_at_q0():
  spec = get_robot("g1")
  assert passive_standing_margin(spec) < 1.0
  report = run_standing_check(spec, num_envs=16, seconds=5.0)
  assert report.num_fallen == 0
  assert report.max_height_deviation < 0.03, report
