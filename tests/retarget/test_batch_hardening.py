"""`cwi retarget` under bad conditions (issue 15 item 5): non-finite output, symbolic link loops
and missing paths, `--out` naming a file, a killed parent, Ctrl-C, stale temporary files, one file
reached by several paths."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cwi.cli import main
from cwi.motion.human import MotionFormatError
from cwi.retarget import batch
from cwi.retarget.batch import find_jobs
from cwi.retarget.clip import RobotClip

from ..motion.bvh_factory import human_bvh
from . import slow_job

REPO = Path(__file__).resolve().parents[2]


def _amass(path: Path, trans: np.ndarray, fps: float = 60.0) -> Path:
  from scipy.spatial.transform import Rotation

  poses = np.zeros((len(trans), 156))
  poses[:, :3] = Rotation.from_euler("x", 90, degrees=True).as_rotvec()
  np.savez(
    path, poses=poses, trans=trans, betas=np.zeros(16), gender=np.array("male"),
    mocap_framerate=np.array(fps),
  )  # fmt: skip
  return path


def test_amass_trans_1e200_is_a_failure_and_writes_nothing(tmp_path: Path, capsys) -> None:
  source = _amass(tmp_path / "far.npz", np.full((60, 3), 1e200))
  out = tmp_path / "out"
  code = main(["retarget", str(source), "--out", str(out), "--robot", "g1", "--quiet"])
  printed = capsys.readouterr().out
  assert code == 1 and "0 done" in printed and "1 failed" in printed, printed
  assert "trans: values up to 1e+200 m" in printed
  assert not (out / "far.npz").exists()


def test_a_clip_with_non_finite_values_is_not_written(tmp_path: Path) -> None:
  t = 4
  clip = RobotClip(
    fps=50.0,
    joint_names=("j",),
    body_names=("base",),
    joint_pos=np.zeros((t, 1)),
    body_pos_w=np.where(np.arange(t)[:, None, None] == 2, np.inf, 0.0) * np.ones((t, 1, 3)),
    body_rot_w=np.tile(np.eye(3), (t, 1, 1, 1)),
    contact=np.zeros((t, 2), dtype=bool),
    key_point_names=("pelvis",),
    target_points=np.zeros((t, 1, 3)),
    meta={},
    quality={},
  )
  with pytest.raises(MotionFormatError, match="body_pos_w: NaN or infinite") as err:
    clip.save(tmp_path / "clip.npz")
  assert str(tmp_path / "clip.npz") in str(err.value)
  assert list(tmp_path.iterdir()) == []


def test_symlink_loops_and_missing_paths_fail_alone(tmp_path: Path, capsys) -> None:
  root = tmp_path / "in"
  (root / "sub").mkdir(parents=True)
  human_bvh("cmu", frames=60).write(root / "sub" / "good.bvh")
  (root / "x.bvh").symlink_to(root / "y.bvh")
  (root / "y.bvh").symlink_to(root / "x.bvh")
  (root / "sub" / "up").symlink_to(root)  # a folder link back up the tree: walked once
  missing = tmp_path / "missing.bvh"
  out = tmp_path / "out"
  argv = [str(root), str(missing), str(root / "x.bvh"), "--out", str(out), "--robot", "g1"]
  code = main(["retarget", *argv, "--workers", "1", "--quiet"])
  printed = capsys.readouterr().out
  assert code == 1
  assert "1 done, 0 skipped (valid output exists), 3 failed" in printed, printed
  failed = sorted(x for x in printed.splitlines() if x.startswith("FAILED"))
  assert failed == sorted(
    [
      f"FAILED {missing}: no such file or folder",
      f"FAILED {root / 'x.bvh'}: a symbolic link loop",
      f"FAILED {root / 'y.bvh'}: a symbolic link loop",
    ]
  )
  assert (out / "sub" / "good.npz").exists()


def test_out_naming_a_file_is_refused_before_any_work(tmp_path: Path, capsys, monkeypatch) -> None:
  source = human_bvh("cmu", frames=60).write(tmp_path / "a.bvh")
  (tmp_path / "taken").write_text("a file")

  def solve(job):
    raise AssertionError(f"{job.source} solved before --out was checked")

  monkeypatch.setattr(batch, "_run_job", solve)
  for out in (tmp_path / "taken", tmp_path / "taken" / "deeper"):
    code = main(["retarget", str(source), "--out", str(out), "--workers", "1", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and f"--out {out}:" in err and "not a folder" in err, err


def test_one_file_by_several_paths_is_one_job(tmp_path: Path) -> None:
  folder = tmp_path / "in"
  folder.mkdir()
  source = human_bvh("cmu", frames=30).write(folder / "a.bvh")
  (folder / "soft.bvh").symlink_to(source)
  os.link(source, folder / "hard.bvh")
  inputs = [folder, source, folder / "." / "a.bvh", folder / "soft.bvh", folder / "hard.bvh"]
  jobs = find_jobs(inputs, tmp_path / "out")
  assert [(j.source, j.error) for j in jobs] == [(source, "")]
  assert jobs[0].output == tmp_path / "out" / "a.npz"


def test_two_sources_with_one_output_name_are_not_both_written(tmp_path: Path) -> None:
  human_bvh("cmu", frames=30).write(tmp_path / "walk.bvh")
  _amass(tmp_path / "walk.npz", np.zeros((30, 3)))
  jobs = find_jobs([tmp_path], tmp_path / "out")
  assert [j.error for j in jobs] == [
    "",
    f"{tmp_path / 'walk.npz'}: its output {tmp_path / 'out' / 'walk.npz'} is also the output of "
    f"{tmp_path / 'walk.bvh'}; rename one",
  ]


def test_stale_temporary_files_are_removed(tmp_path: Path, capsys) -> None:
  (tmp_path / "broken.bvh").write_text("HIERARCHY\n")
  out = tmp_path / "out"
  out.mkdir()
  stale = out / ".broken.npz.k3j_x9q1.tmp"  # as write_file_atomic names them
  stale.write_bytes(b"half a clip")
  other = out / ".notes.txt.tmp"  # not a temporary file of this batch's outputs
  other.write_text("keep")
  main(["retarget", str(tmp_path / "broken.bvh"), "--out", str(out), "--quiet"])
  assert "1 failed" in capsys.readouterr().out
  assert not stale.exists() and other.exists()
  assert batch.remove_stale_temp_files(find_jobs([tmp_path / "broken.bvh"], out)) == []


# --- processes: a killed parent, Ctrl-C -------------------------------------------------------


def _start(inputs: Path, out: Path, cli: bool) -> subprocess.Popen:
  """`cwi retarget` (or, lighter to start, its `run_batch`) with two workers whose jobs
  (`slow_job.run`) each take a minute."""
  args = ["retarget", str(inputs), "--out", str(out), "--workers", "2", "--quiet"]
  call = f"cli({args!r})" if cli else f"batch({str(inputs)!r}, {str(out)!r})"
  code = f"import sys; from tests.retarget.slow_job import batch, cli; sys.exit({call})"
  return subprocess.Popen(
    [sys.executable, "-c", code],
    stdout=subprocess.PIPE,
    stderr=subprocess.PIPE,
    text=True,
    cwd=REPO,
    env={
      **os.environ,
      "PYTHONPATH": os.pathsep.join([str(REPO), str(REPO / "src")]),
      # mjlab's import-time deprecation notice is not what these tests read on stderr.
      "PYTHONWARNINGS": "ignore::FutureWarning",
    },
    start_new_session=True,  # a process group of its own, like a terminal's foreground job
    # As a shell starts a job: Ctrl-C at its default. An ignored SIGINT is inherited through exec,
    # and Python then never raises KeyboardInterrupt, whatever the code under test does.
    preexec_fn=_default_sigint,
  )


def _default_sigint() -> None:
  signal.signal(signal.SIGINT, signal.SIG_DFL)


def _busy_workers(parent: subprocess.Popen, out: Path, timeout_s: float = 180.0) -> list[int]:
  """The parent's two workers, once both are inside their jobs (marker files written)."""
  psutil = pytest.importorskip("psutil")
  deadline = time.monotonic() + timeout_s
  while len(list(out.glob(f"*{slow_job.MARKER_SUFFIX}"))) < 2:
    assert parent.poll() is None, parent.communicate()
    assert time.monotonic() < deadline, "the workers did not start their jobs"
    time.sleep(0.2)
  # Forked (Linux) or spawned workers; multiprocessing's resource tracker is not one.
  workers = [
    c.pid
    for c in psutil.Process(parent.pid).children()
    if not any("resource_tracker" in part for part in c.cmdline())
  ]
  assert len(workers) == 2
  return workers


def _still_running(pids: list[int], wait_s: float) -> list[int]:
  """The pids still running (zombies count as ended) after waiting up to `wait_s`."""
  psutil = pytest.importorskip("psutil")
  deadline = time.monotonic() + wait_s
  while True:
    alive = []
    for pid in pids:
      try:
        if psutil.Process(pid).status() != psutil.STATUS_ZOMBIE:
          alive.append(pid)
      except psutil.NoSuchProcess:
        pass
    if not alive or time.monotonic() > deadline:
      return alive
    time.sleep(0.1)


@pytest.fixture
def two_inputs(tmp_path: Path) -> Path:
  root = tmp_path / "in"
  root.mkdir()
  for name in ("a", "b"):
    (root / f"{name}.bvh").write_text("not parsed: the stand-in job does not read it")
  return root


def test_workers_die_with_a_killed_parent(two_inputs: Path, tmp_path: Path) -> None:
  out = tmp_path / "out"
  parent = _start(two_inputs, out, cli=False)
  workers: list[int] = []
  try:
    workers = _busy_workers(parent, out)
    parent.kill()  # as `kill -9`: the parent has no chance to stop them itself
    parent.wait()
    assert _still_running(workers, wait_s=5.0) == [], "workers outlived their killed parent"
  finally:
    parent.kill()
    for pid in _still_running(workers, wait_s=0.0):
      os.kill(pid, signal.SIGKILL)


def test_ctrl_c_ends_with_one_line_and_status_130(two_inputs: Path, tmp_path: Path) -> None:
  out = tmp_path / "out"
  parent = _start(two_inputs, out, cli=True)
  workers: list[int] = []
  try:
    workers = _busy_workers(parent, out)
    os.killpg(parent.pid, signal.SIGINT)  # what Ctrl-C in a terminal does: the whole group
    _, err = parent.communicate(timeout=60)
    assert parent.returncode == 130, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("interrupted: 0 of 2 clips done"), err
    assert _still_running(workers, wait_s=5.0) == []
  finally:
    parent.kill()
    for pid in _still_running(workers, wait_s=0.0):
      os.kill(pid, signal.SIGKILL)


# --- an upright human gives an upright base (issue 15 item 16) ----------------------------------


def _smpl_bvh_from_approximate_skeleton(path: Path, frames: int = 60) -> Path:
  """An AMASS-derived BVH as converters write it: SMPL's short names, the built-in approximate
  SMPL skeleton in the template's axes (Y up, cm), the AMASS root orientation of a standing
  subject (Z up world) and the arms lowered."""
  from scipy.spatial.transform import Rotation

  from cwi.motion.amass import APPROX_REST_JOINTS, SMPL_BODY_PARENTS

  from ..motion.bvh_factory import POSITION_CHANNELS, BvhSkeleton, rotation_channels, write_bvh

  names = ("root", "lhip", "rhip", "spine1", "lknee", "rknee", "spine2", "lankle", "rankle")
  names += ("spine3", "lfoot", "rfoot", "neck", "lcollar", "rcollar", "head", "lshoulder")
  names += ("rshoulder", "lelbow", "relbow", "lwrist", "rwrist")
  rest = APPROX_REST_JOINTS[: len(names)] * 100.0
  offsets = rest - rest[[max(p, 0) for p in SMPL_BODY_PARENTS]]
  channels = tuple(
    (POSITION_CHANNELS if j == 0 else ()) + rotation_channels("ZYX") for j in range(len(names))
  )
  skeleton = BvhSkeleton(names, SMPL_BODY_PARENTS, offsets, channels, {15: np.array([0, 10.0, 0])})
  euler = np.zeros((frames, len(names), 3))
  euler[:, 0] = Rotation.from_euler("x", 90, degrees=True).as_euler("ZYX", degrees=True)
  for joint, angle in ((16, -70.0), (17, 70.0)):
    euler[:, joint] = Rotation.from_euler("z", angle, degrees=True).as_euler("ZYX", degrees=True)
  root = np.tile([0.0, 0.0, 93.0], (frames, 1))
  return write_bvh(path, skeleton, root, euler, 1.0 / 30.0)


def _base_tilt_deg(clip: RobotClip) -> np.ndarray:
  up = clip.body_rot_w[:, clip.body_names.index(clip.body_names[0]), :, 2]
  return np.degrees(np.arccos(np.clip(up[:, 2], -1.0, 1.0)))


@pytest.mark.parametrize("robot", ["oli", "g1"])
def test_an_upright_smpl_human_gives_an_upright_base(tmp_path: Path, robot: str) -> None:
  from cwi.motion.load import load_human_motion
  from cwi.retarget.pipeline import RetargetPipeline

  trans = np.tile([0.0, 0.0, 0.93], (60, 1))
  sources = [
    _amass(tmp_path / "stand.npz", trans, fps=30.0),
    _smpl_bvh_from_approximate_skeleton(tmp_path / "stand.bvh"),
  ]
  pipeline = RetargetPipeline(robot)
  for source in sources:
    motion = load_human_motion(source)
    head = motion.position("head")
    feet = 0.5 * (motion.position("left_ankle") + motion.position("right_ankle"))
    assert np.all(np.abs(head[:, :2] - feet[:, :2]).max(axis=-1) < 0.1)  # the human is upright
    clip = pipeline.retarget(motion)
    assert _base_tilt_deg(clip).max() < 2.0, (source.name, _base_tilt_deg(clip).max())


def _amass_with_pelvic_tilt(path: Path, tilt_deg: float, frames: int = 60) -> Path:
  """An upright AMASS subject whose fitted pelvis is tilted back by `tilt_deg` (posterior pelvic
  tilt), compensated at the hips and spine1 so thighs and trunk stay vertical: the body's
  geometry is that of an upright stance, only the pelvis bone's own rotation is tilted."""
  from scipy.spatial.transform import Rotation

  poses = np.zeros((frames, 156))
  # Template axes (X left, Y up, Z forward): a rotation about X by -tilt moves up towards back.
  poses[:, :3] = Rotation.from_euler("x", 90 - tilt_deg, degrees=True).as_rotvec()
  undo = Rotation.from_euler("x", tilt_deg, degrees=True).as_rotvec()
  for joint in (1, 2, 3):  # left hip, right hip, spine1: their children hang from the pelvis
    poses[:, 3 * joint : 3 * joint + 3] = undo
  trans = np.tile([0.0, 0.0, 0.93], (frames, 1))
  np.savez(path, poses=poses, trans=trans, betas=np.zeros(16), gender=np.array("male"),
           mocap_framerate=np.array(30.0))  # fmt: skip
  return path


@pytest.mark.parametrize("robot", ["oli", "g1"])
def test_a_tilted_smpl_pelvis_of_an_upright_human_gives_an_upright_base(
  tmp_path: Path, robot: str
) -> None:
  """Issue 15 item 16: the base took the SMPL pelvis joint's own rotation, which carries the
  subject's pelvic tilt (the issue saw about 10 degrees on a standing AMASS clip), so an upright
  human gave a base tilted back (8.2 degrees on Oli). Calibrated on the clip's upright-stance
  frames, it is upright."""
  from cwi.motion.load import load_human_motion
  from cwi.retarget.pipeline import RetargetPipeline

  motion = load_human_motion(_amass_with_pelvic_tilt(tmp_path / "tilted.npz", 10.0))
  head = motion.position("head")
  feet = 0.5 * (motion.position("left_ankle") + motion.position("right_ankle"))
  assert np.all(np.abs(head[:, :2] - feet[:, :2]).max(axis=-1) < 0.1)  # the human is upright
  clip = RetargetPipeline(robot).retarget(motion)
  assert _base_tilt_deg(clip).max() < 2.0, _base_tilt_deg(clip).max()
  assert clip.meta["pelvis_tilt_correction_deg"] == pytest.approx(10.0, abs=1.0)


def test_without_upright_stance_the_pelvis_is_left_as_it_is(tmp_path: Path) -> None:
  """Calibration needs upright frames: legs bent (ankles raised 0.3 m) leave none, so nothing
  is removed, and with them the same clip's tilt is found."""
  from dataclasses import replace

  from scipy.spatial.transform import Rotation

  from cwi.motion.load import load_human_motion
  from cwi.retarget.targets import calibrate_pelvis, upright_stance

  motion = load_human_motion(_amass_with_pelvic_tilt(tmp_path / "tilted.npz", 10.0))
  pelvis = Rotation.from_quat(motion.rotations[:, motion.index("pelvis")][:, [1, 2, 3, 0]])
  frames = pelvis.as_matrix()
  assert upright_stance(motion).all()
  assert np.degrees(calibrate_pelvis(motion, frames)[1]) == pytest.approx(10.0, abs=0.5)
  positions = motion.positions.copy()
  for side in ("left", "right"):
    positions[:, motion.index(f"{side}_ankle"), 2] += 0.3
  bent = replace(motion, positions=positions)
  assert not upright_stance(bent).any()
  unchanged, angle = calibrate_pelvis(bent, frames)
  assert angle == 0.0 and np.array_equal(unchanged, frames)
