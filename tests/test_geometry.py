"""cwi.geometry against scipy's rotations (an independent implementation) and hand cases."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cwi import geometry as g

RNG = np.random.default_rng(0)
ROTATIONS = Rotation.random(50, random_state=1)


def test_quaternion_matrix_round_trip_matches_scipy() -> None:
  wxyz = g.xyzw_to_wxyz(ROTATIONS.as_quat())
  np.testing.assert_allclose(g.wxyz_to_matrix(wxyz), ROTATIONS.as_matrix(), atol=1e-12)
  np.testing.assert_allclose(g.wxyz_to_matrix(3.0 * wxyz), ROTATIONS.as_matrix(), atol=1e-12)
  back = g.matrix_to_wxyz(ROTATIONS.as_matrix().reshape(5, 10, 3, 3))
  assert back.shape == (5, 10, 4) and np.all(back[..., 0] >= 0)
  np.testing.assert_allclose(np.abs(np.sum(back.reshape(50, 4) * wxyz, axis=-1)), 1.0, atol=1e-12)
  np.testing.assert_allclose(g.wxyz_to_xyzw(wxyz), ROTATIONS.as_quat())


@pytest.mark.parametrize("axis, fn", [("x", g.rot_x), ("y", g.rot_y), ("z", g.rot_z)])
def test_elementary_rotations_match_scipy(axis, fn) -> None:
  angles = RNG.uniform(-np.pi, np.pi, size=(4, 3))
  expected = Rotation.from_euler(axis, angles.reshape(-1, 1)).as_matrix().reshape(4, 3, 3, 3)
  np.testing.assert_allclose(fn(angles), expected, atol=1e-12)
  np.testing.assert_allclose(fn(0.5), Rotation.from_euler(axis, 0.5).as_matrix(), atol=1e-12)


def test_axis_angle_matches_scipy_rotvec() -> None:
  axis = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
  angles = np.linspace(-3.0, 3.0, 7)
  expected = Rotation.from_rotvec(angles[:, None] * axis).as_matrix()
  np.testing.assert_allclose(g.axis_angle_matrix(axis, angles), expected, atol=1e-12)


def test_rotation_angle_is_the_relative_rotation_s_magnitude() -> None:
  other = Rotation.random(50, random_state=2)
  expected = (ROTATIONS.inv() * other).magnitude()
  got = g.rotation_angle(other.as_matrix(), ROTATIONS.as_matrix())
  np.testing.assert_allclose(got, expected, atol=1e-6)


def test_yaw_rot6d_and_frames() -> None:
  yaw = RNG.uniform(-np.pi, np.pi, size=20)
  tilt = Rotation.from_euler("x", RNG.uniform(-0.3, 0.3, size=(20, 1))).as_matrix()
  np.testing.assert_allclose(g.yaw_of(g.rot_z(yaw) @ tilt), yaw, atol=1e-12)
  mats = ROTATIONS.as_matrix()
  six = g.rot6d(mats)
  np.testing.assert_array_equal(six[:, :3], mats[:, :, 0])
  np.testing.assert_allclose(g.rot6d_to_matrix(six), mats, atol=1e-12)
  origin = RNG.normal(size=(50, 3))
  points = RNG.normal(size=(50, 4, 3))
  local = g.in_frame(mats, origin, points)
  expected = np.stack([(points[t] - origin[t]) @ mats[t] for t in range(50)])
  np.testing.assert_allclose(local, expected, atol=1e-12)


def test_rotvec_matches_scipy() -> None:
  got = g.matrix_to_rotvec(ROTATIONS.as_matrix().reshape(5, 10, 3, 3))
  np.testing.assert_allclose(got.reshape(50, 3), ROTATIONS.as_rotvec(), atol=1e-12)
