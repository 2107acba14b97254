"""Real data: the 16 shared CMU clips retarget to Oli and G1 within the bounds below.

Bounds, and why:
- no joint-limit violation and no sole below the ground: both are enforced exactly;
- soles within 10 mm of the ground in detected stance (the issue's target; we measure at most 4 mm;
  GMR floats 2-8 cm);
- p95 |joint acceleration| <= 60 rad/s^2 (the issue's target; GMR: 69-148 on these clips), max
  below 400 (issue 15: 510 on Oli's 02_07 before the acceleration weight was doubled; 149 now);
- mean key-body error after scaling <= 40 mm: the targets keep human bone directions on robot
  bone lengths, so what remains is joint-range mismatch: Oli's shoulder roll adducts at most
  0.087 rad (a hanging human arm points further in), its waist pitches at most 0.79 rad; the
  swordplay clip (02_07) sits at those limits (about 32 mm on Oli);
- the washing clip 02_10 within 25 mm: on Oli it came out at 33 mm when the coarse solve stopped
  at its first small step (16.5 mm with `SolverSettings.coarse_patience`; G1 18 mm either way);
- skating <= 3 mm per 20 ms step in stance (a foot 'planted' at 15 cm/s at most).
"""

import pytest

from cwi.retarget.batch import find_jobs, run_batch

from ..conftest import shared_path


@pytest.fixture(scope="module", params=["oli", "g1"])
def results(request, tmp_path_factory):
  clips = shared_path("data", "mocap", "cmu_bvh")
  out = tmp_path_factory.mktemp(f"cmu_{request.param}")
  jobs = find_jobs([clips], out)
  assert len(jobs) == 16
  return list(run_batch(jobs, request.param, workers=2, fps=50.0, progress=False))


def test_every_clip_retargets(results) -> None:
  failed = [r.error for r in results if r.status != "done"]
  assert not failed


@pytest.mark.parametrize(
  ("figure", "bound"),
  [
    ("joint_limit_violations", 0),
    ("foot_penetration_mm", 0.0),
    ("stance_sole_height_max_mm", 10.0),
    ("joint_acc_p95", 60.0),
    ("joint_acc_max", 400.0),
    ("key_error_mean_mm", 40.0),
    ("foot_skating_mm_per_step", 3.0),
  ],
)
def test_quality_within_bounds(results, figure: str, bound: float) -> None:
  worst = max(results, key=lambda r: r.quality[figure])
  assert worst.quality[figure] <= bound, (worst.source, worst.quality)


def test_the_washing_clip_is_not_stopped_early(results) -> None:
  (washing,) = [r for r in results if r.source.endswith("02_10.bvh")]
  assert washing.quality["key_error_mean_mm"] <= 25.0, washing.quality
