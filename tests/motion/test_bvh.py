"""BVH parsing and forward kinematics against hand-computed cases and the real CMU clips."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from cwi.motion.bvh import BvhFormatError, read_bvh

TWO_JOINTS = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Arm
  {
    OFFSET 1 0 0
    CHANNELS 3 Xrotation Zrotation Yrotation
    End Site
    {
      OFFSET 0 2 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.02
1 2 3 0 0 0 0 0 0
1 2 3 90 0 0 @A @B @C
"""


def _two_joints(a: float, b: float, c: float) -> str:
  return TWO_JOINTS.replace("@A", str(a)).replace("@B", str(b)).replace("@C", str(c))


def _rx(a):
  c, s = math.cos(a), math.sin(a)
  return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
  c, s = math.cos(a), math.sin(a)
  return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
  c, s = math.cos(a), math.sin(a)
  return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _write(tmp_path, text, name="clip.bvh", newline="\n"):
  path = tmp_path / name
  path.write_bytes(text.replace("\n", newline).encode())
  return path


def test_forward_kinematics_matches_hand_computation(tmp_path):
  a, b, c = 30.0, -45.0, 60.0
  clip = read_bvh(_write(tmp_path, _two_joints(a, b, c)))
  assert clip.joint_names == ("Hips", "Arm", "Arm_end")
  assert clip.parents == (-1, 0, 1)
  assert clip.rotation_orders == ("ZYX", "XZY", "")
  assert clip.fps == pytest.approx(50.0) and clip.num_frames == 2
  pos, quat = clip.forward_kinematics()
  # Frame 0: no rotation.
  np.testing.assert_allclose(pos[0], [[1, 2, 3], [2, 2, 3], [2, 4, 3]], atol=1e-12)
  # Frame 1: root turned 90 deg about Z; the arm rotates Rx(a) Rz(b) Ry(c) in listed order.
  root = _rz(math.pi / 2)
  arm = root @ _rx(math.radians(a)) @ _rz(math.radians(b)) @ _ry(math.radians(c))
  np.testing.assert_allclose(pos[1, 1], [1, 2, 3] + root @ [1, 0, 0], atol=1e-12)
  np.testing.assert_allclose(pos[1, 2], pos[1, 1] + arm @ [0, 2, 0], atol=1e-12)
  w, z = quat[1, 0, 0], quat[1, 0, 3]
  assert (w, z) == pytest.approx((math.cos(math.pi / 4), math.sin(math.pi / 4)))
  assert np.allclose(np.linalg.norm(quat, axis=-1), 1.0)


def test_crlf_and_lf_files_read_the_same(tmp_path):
  text = _two_joints(10, 20, 30)
  lf = read_bvh(_write(tmp_path, text, "lf.bvh"))
  crlf = read_bvh(_write(tmp_path, text, "crlf.bvh", newline="\r\n"))
  np.testing.assert_array_equal(lf.forward_kinematics()[0], crlf.forward_kinematics()[0])


@pytest.mark.parametrize(
  ("edit", "message"),
  [
    (lambda t: t.replace("1 2 3 90 0 0", "1 2 3 90 0"), r"expected Frames \(2\) x channels \(9\)"),
    (
      lambda t: t.replace("Zrotation Yrotation", "Zrotation Wrotation"),
      r"line 5: expected a channel",
    ),
    (lambda t: t.replace("OFFSET 1 0 0", "OFFSET 1 zero 0"), r"line 8: expected an OFFSET value"),
    (lambda t: t.replace("Frame Time: 0.02", "Frame Time: 0"), r"Frame Time must be positive"),
    (lambda t: t.replace("1 2 3 0 0 0", "1 2 x 0 0 0"), r"line 19: expected a number, found 'x'"),
    (lambda t: t.split("MOTION")[0], r"expected 'MOTION', found 'end of file'"),
  ],
)
def test_malformed_files_name_file_line_and_expectation(tmp_path, edit, message):
  path = _write(tmp_path, edit(_two_joints(1, 2, 3)))
  with pytest.raises(BvhFormatError, match=message) as err:
    read_bvh(path)
  assert str(path) in str(err.value)


def test_missing_file_is_a_clear_error(tmp_path):
  with pytest.raises(BvhFormatError, match="cannot read the file"):
    read_bvh(tmp_path / "nope.bvh")


def _cmu_table(readme):
  rows = {}
  for line in readme.read_text().splitlines():
    m = re.match(r"\| (\d\d_\d\d)\.bvh \| (\w+) \| (\d+) \| (\d+) \|", line)
    if m:
      rows[m.group(1)] = (m.group(2), int(m.group(3)), int(m.group(4)))
  return rows


def test_real_cmu_clips_parse_with_their_documented_frames():
  from tests.conftest import shared_path

  folder = shared_path("data", "mocap", "cmu_bvh")
  table = _cmu_table(folder.parent / "README.md")
  assert len(table) == 16
  for stem, (_category, frames, fps) in table.items():
    clip = read_bvh(folder / f"{stem}.bvh")
    assert clip.num_frames == frames, stem
    assert clip.fps == pytest.approx(fps, rel=1e-3), stem
    assert clip.joint_names[0] == "Hips" and "LeftForeArm" in clip.joint_names
    pos, _ = clip.forward_kinematics()
    assert np.all(np.isfinite(pos))
    # Y is up in these files: the head stays above the feet in every frame of a walk.
    if _category == "walk":
      head, foot = clip.joint_names.index("Head"), clip.joint_names.index("LeftFoot")
      assert np.all(pos[:, head, 1] > pos[:, foot, 1]), stem


def test_euler_matrices_match_scipy_intrinsic_convention() -> None:
  from scipy.spatial.transform import Rotation

  from cwi.motion.bvh import euler_matrices

  angles = np.random.default_rng(0).uniform(-180, 180, (200, 3))
  for order in ("ZYX", "XYZ", "YXZ", "ZXY", "XZY", "YZX"):
    want = Rotation.from_euler(order, angles, degrees=True).as_matrix()
    np.testing.assert_allclose(euler_matrices(angles, order), want, atol=1e-12)


def test_a_value_moved_between_lines_is_refused_naming_the_line(tmp_path):
  # One value missing on frame 1 and one extra on frame 2: the total is right, the channels of
  # both frames would be shifted by one.
  text = TWO_JOINTS.replace("1 2 3 0 0 0 0 0 0", "1 2 3 0 0 0 0 0").replace(
    "90 0 0 @A @B @C", "90 0 0 1 2 3 4"
  )
  path = _write(tmp_path, text)
  with pytest.raises(BvhFormatError, match=r"line 19: 8 values, expected 9") as err:
    read_bvh(path)
  assert str(path) in str(err.value)


def test_a_wrong_total_names_the_first_line_with_a_wrong_count(tmp_path):
  path = _write(tmp_path, _two_joints(1, 2, 3).replace("1 2 3 90 0 0", "1 2 3 90 0"))
  with pytest.raises(BvhFormatError, match=r"expected Frames \(2\) x channels \(9\)") as err:
    read_bvh(path)
  assert "line 20: 8 values, expected 9" in str(err.value)


@pytest.mark.parametrize(
  ("frame_time", "shown"),
  [("1e-9", "1e-09"), ("0.0001", "0.0001"), ("5", "5"), ("1e300", "1e+300"), ("inf", "inf")],
)
def test_implausible_frame_times_are_refused_naming_the_value(tmp_path, frame_time, shown):
  path = _write(
    tmp_path, _two_joints(1, 2, 3).replace("Frame Time: 0.02", f"Frame Time: {frame_time}")
  )
  with pytest.raises(BvhFormatError, match="Frame Time") as err:
    read_bvh(path)
  message = str(err.value)
  assert str(path) in message and shown in message and "1 to 2000 fps" in message


@pytest.mark.parametrize("frame_time", ["0.0005", "1", "0.008333"])
def test_frame_times_in_the_plausible_range_are_read(tmp_path, frame_time):
  text = _two_joints(1, 2, 3).replace("Frame Time: 0.02", f"Frame Time: {frame_time}")
  assert read_bvh(_write(tmp_path, text)).frame_time == pytest.approx(float(frame_time))
