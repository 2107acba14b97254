"""The evaluation metrics on synthetic rollouts with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from cwi.evaluation import metrics
from cwi.metric_catalogue import CATALOGUE


def naive_dtw_distance(a: np.ndarray, b: np.ndarray, psi: int = 0) -> float:
  """Reference psi-DTW: brute force over the admissible starts / ends, each with the textbook
  O(nm) symmetric2 DTW on the sub-series, normalised by n' + m'; the minimum over all."""
  n, m = len(a), len(b)
  d = a.shape[1]
  starts = {(s, 0) for s in range(min(psi, n - 1) + 1)} | {
    (0, s) for s in range(min(psi, m - 1) + 1)
  }
  ends = {(n - 1 - e, m - 1) for e in range(min(psi, n - 1) + 1)}
  ends |= {(n - 1, m - 1 - e) for e in range(min(psi, m - 1) + 1)}
  best = math.inf
  for i0, j0 in starts:
    for i1, j1 in ends:
      if i1 < i0 or j1 < j0:
        continue
      x, y = a[i0 : i1 + 1], b[j0 : j1 + 1]
      acc = np.full((len(x), len(y)), np.inf)
      for i in range(len(x)):
        for j in range(len(y)):
          c = float(np.linalg.norm(x[i] - y[j])) / math.sqrt(d)
          if i == 0 and j == 0:
            acc[i, j] = 2.0 * c
            continue
          options = []
          if i > 0 and j > 0:
            options.append(acc[i - 1, j - 1] + 2.0 * c)
          if i > 0:
            options.append(acc[i - 1, j] + c)
          if j > 0:
            options.append(acc[i, j - 1] + c)
          acc[i, j] = min(options)
      best = min(best, acc[-1, -1] / (len(x) + len(y)))
  return best


def _rz(theta: float) -> np.ndarray:
  c, s = math.cos(theta), math.sin(theta)
  return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _random_rotations(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
  q, r = np.linalg.qr(rng.standard_normal((*shape, 3, 3)))
  q = q * np.sign(np.diagonal(r, axis1=-2, axis2=-1))[..., None, :]
  return q * np.sign(np.linalg.det(q))[..., None, None]


def _trajectory(frames: int, joints: int, freq: float, phase: float) -> np.ndarray:
  t = np.arange(frames)[:, None] / 50.0
  k = np.arange(joints)[None, :]
  return 0.5 * np.sin(2 * np.pi * freq * t + phase + 0.4 * k) + 0.1 * np.cos(np.pi * freq * t + k)


# ---------------------------------------------------------------------------------------- SR


def _sr_rollout() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
  """Four episodes over T = 6, E = 3: falls (id 0), drifts once to 0.6 m (id 2), fine and
  timed out (id 3), fine but cut by the horizon (id 1)."""
  t, e = 6, 3
  alive = np.zeros((t, e), bool)
  fell = np.zeros((t, e), bool)
  err = np.full((t, e), 0.1)
  ids = np.zeros((t, e), int)
  alive[0:3, 0], ids[:, 0] = True, 0  # env 0: episode 0 falls at step 2 ...
  fell[2, 0] = True
  alive[3:6, 0], ids[3:, 0] = True, 1  # ... then episode 1 runs to the horizon
  alive[0:4, 1], ids[:, 1] = True, 2  # env 1: episode 2 drifts above 0.5 m at step 1
  err[1, 1] = 0.6
  err[5, 1] = 9.0  # not alive: ignored
  alive[0:5, 2], ids[:, 2] = True, 3  # env 2: episode 3 fine, ends by time-out at step 4
  err[4, 2] = 0.49
  return ids, alive, fell, err


def test_success_rate_counts_each_episode_once():
  ids, alive, fell, err = _sr_rollout()
  assert metrics.success_rate(ids, alive, fell, err) == pytest.approx(50.0)
  assert metrics.success_rate(ids, alive, fell, err, threshold=0.7) == pytest.approx(75.0)
  err[4, 2] = 0.5  # "below" is strict
  assert metrics.success_rate(ids, alive, fell, err) == pytest.approx(25.0)
  err[4, 2] = np.nan  # a non-finite error is a failure
  assert metrics.success_rate(ids, alive, fell, err) == pytest.approx(25.0)


def test_alive_time_is_the_mean_time_each_episode_stayed_up():
  # Episodes 0-3 of `_sr_rollout` are alive 3, 3, 4 and 5 steps: a fall at step 2 of episode 0
  # still counts that step, as the protocol masks the steps after an episode ends.
  ids, alive, _, _ = _sr_rollout()
  assert metrics.alive_time_s(ids, alive, dt=0.5) == pytest.approx(0.5 * (3 + 3 + 4 + 5) / 4)
  z = np.zeros((3, 2), bool)
  assert math.isnan(metrics.alive_time_s(np.zeros((3, 2), int), z, dt=0.5))


def test_success_rate_no_episode_is_nan():
  z = np.zeros((3, 2), bool)
  assert math.isnan(metrics.success_rate(np.zeros((3, 2), int), z, z, np.zeros((3, 2))))


# ------------------------------------------------------------------------- pose / base errors


def test_position_error_constant_offset_and_mask():
  rng = np.random.default_rng(0)
  ref = rng.standard_normal((5, 4, 7, 3))
  pos = ref + np.array([0.03, 0.04, 0.0])  # 50 mm on every body
  alive = np.ones((5, 4), bool)
  alive[1, 2] = alive[4, 0] = False
  pos[1, 2] += 10.0
  pos[4, 0] = np.nan
  assert metrics.position_error_mm(pos, ref, alive) == pytest.approx(50.0)
  assert math.isnan(metrics.position_error_mm(pos, ref, np.zeros((5, 4), bool)))


def test_rotation_error_constant_angle_and_mask():
  rng = np.random.default_rng(1)
  ref = _random_rotations(rng, (4, 3, 2))
  rot = _rz(0.3) @ ref
  alive = np.ones((4, 3), bool)
  alive[0, 1] = False
  rot[0, 1] = _rz(2.0) @ ref[0, 1]
  assert metrics.rotation_error_rad(rot, ref, alive) == pytest.approx(0.3, abs=1e-9)
  assert metrics.rotation_error_rad(ref, ref, alive) == pytest.approx(0.0, abs=1e-6)
  assert metrics.rotation_error_rad(_rz(math.pi) @ ref, ref, alive) == pytest.approx(math.pi)


def test_base_tracking_errors_by_hand():
  alive = np.array([[True, True], [True, False]])
  v = np.zeros((2, 2, 2))
  cmd = np.zeros((2, 2, 2))
  v[0, 0] = [0.3, 0.4]  # 0.5
  v[0, 1] = [1.0, 0.0]  # 1.0
  v[1, 1] = [5.0, 5.0]  # masked
  assert metrics.velocity_error(v, cmd, alive) == pytest.approx(0.5)
  yaw = np.array([[0.1, -0.2], [0.4, 9.0]])
  assert metrics.yaw_rate_error(yaw, np.zeros((2, 2)), alive) == pytest.approx(0.7 / 3)
  h = np.array([[0.80, 0.50], [0.62, 0.0]])
  h_cmd = np.array([[0.78, 0.53], [0.60, 0.9]])
  assert metrics.height_error_mm(h, h_cmd, alive) == pytest.approx(70.0 / 3)


# ----------------------------------------------------------------------------- q_ddot_p95


def test_joint_acceleration_p95_sinusoid_and_boundaries():
  amp, w, dt, t_len = 0.4, 6.0, 0.02, 200
  t = np.arange(t_len) * dt
  q = np.stack([amp * np.sin(w * t), 2 * amp * np.sin(w * t + 1.0)], axis=-1)  # (T, J)
  joint_pos = np.repeat(q[:, None, :], 2, axis=1)  # (T, E=2, J)
  alive = np.ones((t_len, 2), bool)
  ids = np.zeros((t_len, 2), int)
  ids[100:, 0] = 1  # env 0: two episodes; the second one jumps by 5 rad
  ids[:, 1] = 2
  joint_pos[100:, 0] += 5.0
  # The second difference of A sin(w t) is exactly -A sin(w t) 4 sin^2(w dt / 2) / dt^2.
  w2 = 4 * math.sin(w * dt / 2) ** 2 / dt**2
  analytic = np.abs(np.stack([amp * np.sin(w * t), 2 * amp * np.sin(w * t + 1.0)], -1)) * w2
  interior = np.r_[1:99, 101:199]  # env 0 without the boundary triples, then env 1
  expected = np.percentile(np.concatenate([analytic[interior], analytic[1:-1]]).ravel(), 95)
  got = metrics.joint_acceleration_p95(joint_pos, alive, dt, episode_id=ids)
  assert got == pytest.approx(expected, rel=1e-6)
  assert got <= 2 * amp * w**2 and w2 == pytest.approx(w**2, rel=2e-3)
  # The jump shows in the maximum without ids, not with them; masking the step also removes it.
  worst = metrics.joint_acceleration_p95(joint_pos, alive, dt, ids, percentile=100.0)
  assert worst == pytest.approx(analytic[1:-1].max(), rel=1e-9)
  assert metrics.joint_acceleration_p95(joint_pos, alive, dt, percentile=100.0) > 5.0 / dt**2
  alive[100, 0] = False
  joint_pos[100, 0] = np.nan
  assert metrics.joint_acceleration_p95(joint_pos, alive, dt, episode_id=ids) == pytest.approx(
    np.percentile(np.concatenate([analytic[np.r_[1:99, 102:199]], analytic[1:-1]]).ravel(), 95),
    rel=1e-6,
  )


# ------------------------------------------------------------------------------------- DTW


def test_dtw_identical_and_constant_offset():
  a = _trajectory(60, 12, 1.0, 0.0)
  assert metrics.dtw_distance(a, a) == pytest.approx(0.0, abs=1e-12)
  # Zero-mean frames across joints: any mismatch adds to the offset, so the diagonal is optimal.
  z = a - a.mean(axis=1, keepdims=True)
  for psi in (0, 4):
    assert metrics.dtw_distance(z, z + 0.3, psi) == pytest.approx(0.3, rel=1e-9)


def test_dtw_time_warp_is_cheap():
  a = _trajectory(100, 12, 0.7, 0.0)
  repeated = a[np.floor(np.arange(150) * 100 / 150).astype(int)]  # each frame held 1-2 times
  assert metrics.dtw_distance(a, repeated) == pytest.approx(0.0, abs=1e-12)
  slow_t = np.linspace(0, 99, 150)
  slow = np.stack([np.interp(slow_t, np.arange(100), a[:, k]) for k in range(12)], axis=-1)
  lockstep = float(np.mean(np.linalg.norm(a - slow[:100], axis=-1)) / math.sqrt(12))
  warped = metrics.dtw_distance(a, slow)
  assert warped < 0.01 and warped < 0.05 * lockstep


def test_dtw_psi_skips_leading_junk():
  a = _trajectory(80, 12, 1.0, 0.5)
  junk = np.concatenate([np.full((5, 12), 3.0), a])
  assert metrics.dtw_distance(a, junk, psi=0) > 0.1
  assert metrics.dtw_distance(a, junk, psi=4) > 0.01
  assert metrics.dtw_distance(a, junk, psi=5) == pytest.approx(0.0, abs=1e-12)
  assert metrics.dtw_distance(junk, a, psi=8) == pytest.approx(0.0, abs=1e-12)
  trailing = np.concatenate([a, np.full((5, 12), -3.0)])
  assert metrics.dtw_distance(trailing, a, psi=5) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("psi", [0, 2, 3])
def test_dtw_fast_matches_naive(psi: int):
  rng = np.random.default_rng(10 + psi)
  for _ in range(12):
    n, m, d = rng.integers(1, 13), rng.integers(1, 13), rng.integers(1, 5)
    a, b = rng.standard_normal((n, d)), rng.standard_normal((m, d))
    fast = metrics.dtw_distance(a, b, psi)
    assert fast == pytest.approx(naive_dtw_distance(a, b, psi), abs=1e-9), (n, m, d)


def test_dtw_rejects_bad_shapes():
  with pytest.raises(ValueError):
    metrics.dtw_distance(np.zeros((4, 3)), np.zeros((4, 2)))
  with pytest.raises(ValueError):
    metrics.dtw_distance(np.zeros((4, 3)), np.zeros((4, 3)), psi=-1)


# ----------------------------------------------------------------------------------- d_dtw


def test_lower_body_dtw_slice_of_clip_is_zero():
  walk = _trajectory(300, 12, 1.0, 0.0)
  squat = _trajectory(260, 12, 0.3, 2.0)
  t_len = 250
  lower = np.zeros((t_len, 2, 12))
  lower[:, 0] = walk[37 : 37 + t_len]  # one 250-step episode: windows walk[37:137], [137:237]
  lower[:, 1] = walk[3 : 3 + t_len]
  alive = np.ones((t_len, 2), bool)
  ids = np.stack([np.zeros(t_len, int), np.ones(t_len, int)], axis=1)
  ids[120:, 1] = 2  # env 1: episodes of 120 and 130 frames, one window each
  same = metrics.lower_body_dtw(lower, alive, ids, [squat, walk], window=100, psi=10)
  assert same == pytest.approx(0.0, abs=1e-12)
  other = metrics.lower_body_dtw(lower, alive, ids, [squat], window=100, psi=10)
  assert other > 0.1
  short = metrics.lower_body_dtw(lower, alive, ids, [walk[:80]], window=100, psi=10)
  assert short > 0.0  # clips shorter than a window are used whole
  assert math.isnan(metrics.lower_body_dtw(lower[:50], alive[:50], ids[:50], [walk]))


def test_summarize_keys_and_torch_inputs():
  rng = np.random.default_rng(3)
  t_len, e, k = 120, 2, 5
  body = rng.standard_normal((t_len, e, k, 3))
  rot = _random_rotations(rng, (t_len, e, k))
  record = {
    "alive": torch.ones(t_len, e, dtype=torch.bool),
    "episode_id": np.broadcast_to(np.arange(e), (t_len, e)).copy(),
    "fell": np.zeros((t_len, e), bool),
    "body_pos": torch.from_numpy(body),
    "ref_body_pos": body + np.array([0.0, 0.0, 0.01]),
    "body_rot": rot,
    "ref_body_rot": rot,
    "hand_pos": body[:, :, :2],
    "ref_hand_pos": body[:, :, :2],
    "hand_rot": rot[:, :, :2],
    "ref_hand_rot": rot[:, :, :2],
    "lin_vel_xy": np.zeros((t_len, e, 2)),
    "cmd_lin_vel_xy": np.full((t_len, e, 2), 0.1),
    "yaw_rate": np.zeros((t_len, e)),
    "cmd_yaw_rate": np.full((t_len, e), 0.2),
    "height": np.full((t_len, e), 0.7),
    "cmd_height": np.full((t_len, e), 0.72),
    "joint_pos": rng.standard_normal((t_len, e, 8)),
    "lower_joint_pos": np.repeat(_trajectory(t_len, 12, 1.0, 0.0)[:, None], e, axis=1),
  }
  scores = metrics.summarize(**record, dt=0.02)
  assert set(scores) == {
    "SR",
    "p_err_mm",
    "R_err_rad",
    "p_ee_mm",
    "R_ee_rad",
    "v_err",
    "omega_err",
    "h_err_mm",
    "q_ddot_p95",
    "alive_s",
  }
  assert scores["alive_s"] == pytest.approx(120 * 0.02)
  assert scores["SR"] == 100.0 and scores["p_err_mm"] == pytest.approx(10.0)
  assert scores["v_err"] == pytest.approx(0.1 * math.sqrt(2)) and scores["h_err_mm"] == (
    pytest.approx(20.0)
  )
  clip = _trajectory(200, 12, 1.0, 0.0)
  with_dtw = metrics.summarize(**record, dt=0.02, reference_clips=[clip])
  assert with_dtw["d_dtw"] == pytest.approx(0.0, abs=1e-12)
  assert metrics.summarize(alive=record["alive"], height=record["height"]) == {}


# ----------------------------------------------------------------------------- statistics


def test_episode_index_numbers_episodes_as_the_metrics_do():
  ids, alive, _, _ = _sr_rollout()
  index, n = metrics.episode_index(alive, ids)
  assert n == 4
  expected = np.full(alive.shape, -1)
  expected[0:3, 0], expected[3:6, 0], expected[0:4, 1], expected[0:5, 2] = 0, 1, 2, 3
  np.testing.assert_array_equal(index, expected)
  kinds = np.zeros(alive.shape, bool)
  kinds[0, 0] = kinds[4:, 0] = True  # env 0: its first episode starts True, its second ends so
  np.testing.assert_array_equal(
    metrics.episode_start_values(kinds, alive, ids), [True, False, False, False]
  )


def _rollout_record(rng: np.random.Generator, t_len: int = 60, e: int = 7) -> dict:
  """One episode per env of random length, random errors with a few NaNs, one env falling."""
  alive = np.zeros((t_len, e), bool)
  for env, length in enumerate(rng.integers(5, t_len + 1, size=e)):
    alive[:length, env] = True
  body = rng.standard_normal((t_len, e, 4, 3))
  rot = _random_rotations(rng, (t_len, e, 4))
  fell = np.zeros((t_len, e), bool)
  fell[2, e - 1] = True
  record = {
    "alive": alive,
    "episode_id": np.broadcast_to(np.arange(e), (t_len, e)).copy(),
    "fell": fell,
    "body_pos": body,
    "ref_body_pos": body + 0.3 * rng.standard_normal(body.shape),
    "body_rot": rot,
    "ref_body_rot": _random_rotations(rng, (t_len, e, 4)),
    "hand_pos": body[:, :, :2],
    "ref_hand_pos": body[:, :, :2] + 0.1,
    "hand_rot": rot[:, :, :2],
    "ref_hand_rot": rot[:, :, 2:],
    "lin_vel_xy": rng.standard_normal((t_len, e, 2)),
    "cmd_lin_vel_xy": rng.standard_normal((t_len, e, 2)),
    "yaw_rate": rng.standard_normal((t_len, e)),
    "cmd_yaw_rate": np.zeros((t_len, e)),
    "height": 0.7 + 0.05 * rng.standard_normal((t_len, e)),
    "cmd_height": np.full((t_len, e), 0.72),
    "joint_pos": rng.standard_normal((t_len, e, 5)),
    "lower_joint_pos": rng.standard_normal((t_len, e, 3)),
  }
  record["height"][3, e - 1] = np.nan
  record["lin_vel_xy"][4, 0, 1] = np.nan
  return record


def test_a_resample_recomputes_every_metric_on_the_resampled_episodes(monkeypatch):
  """The statistic under a resample's weights = `summarize` on the resampled episodes' records
  (each env's column drawn as often as its episode): the bootstrap's independent reference."""
  monkeypatch.setattr(metrics, "_PERCENTILE_BLOCKS", 4)  # several blocks on this small record
  rng = np.random.default_rng(7)
  record = _rollout_record(rng)
  record["alive"][6:, 0] = False  # shorter than a DTW window
  e = record["alive"].shape[1]
  clips = [rng.standard_normal((30, 3))]
  dtw = dict(dtw_window=10, dtw_psi=2)
  per_episode = metrics.lower_body_dtw_per_episode(
    record["lower_joint_pos"], record["alive"], record["episode_id"], clips, 10, 2
  )
  assert np.isnan(per_episode).any() and np.isfinite(per_episode).any()  # short episodes unscored
  stats = metrics.episode_statistics(**record, dt=0.02, per_episode={"d_dtw": per_episode})
  full = metrics.summarize(**record, dt=0.02, reference_clips=clips, **dtw)
  assert set(stats) == set(full)
  for _ in range(4):
    drawn = rng.integers(0, e, size=e)
    weights = np.bincount(drawn, minlength=e).astype(float)[None]
    resampled = {k: v[:, drawn] for k, v in record.items()}
    resampled["episode_id"] = record["episode_id"]  # the drawn columns are distinct episodes
    expected = metrics.summarize(**resampled, dt=0.02, reference_clips=clips, **dtw)
    for key, stat in stats.items():
      got = float(stat.evaluate(weights)[0])
      assert got == pytest.approx(expected[key], rel=1e-9, nan_ok=True), key
  ones = np.ones((1, e))
  for key, stat in stats.items():
    assert float(stat.evaluate(ones)[0]) == pytest.approx(full[key], rel=1e-9), key


@pytest.mark.parametrize("percentile", [0.0, 37.0, 95.0, 100.0])
def test_percentile_statistic_is_numpys_on_the_repeated_samples(monkeypatch, percentile):
  monkeypatch.setattr(metrics, "_PERCENTILE_BLOCKS", 5)
  rng = np.random.default_rng(3)
  samples = np.round(rng.standard_normal(200), 1)  # ties across episodes
  episode = rng.integers(0, 6, size=200)
  stat = metrics.PercentileOverEpisodes(samples, episode, 6, percentile)
  weights = np.array([[1, 1, 1, 1, 1, 1], [0, 3, 0, 1, 2, 0], [0, 0, 0, 0, 0, 1], [0] * 6], float)
  got = stat.evaluate(weights)
  for w, value in zip(weights[:3], got[:3], strict=True):
    repeated = np.repeat(samples, w[episode].astype(int))
    assert value == pytest.approx(np.percentile(repeated, percentile), rel=1e-12, abs=1e-12)
  assert math.isnan(got[3])


def test_bootstrap_interval_of_a_mean_matches_scipy_and_the_normal_approximation():
  from scipy import stats

  rng = np.random.default_rng(11)
  x = rng.standard_normal(400) + 2.0
  statistic = {"m": metrics.RatioOverEpisodes(x, np.ones_like(x))}
  lo, hi = metrics.bootstrap_intervals(statistic, resamples=4000, seed=1)["m"]
  width = hi - lo
  ref = stats.bootstrap(
    (x,), np.mean, n_resamples=4000, method="percentile", rng=np.random.default_rng(2)
  ).confidence_interval
  assert lo == pytest.approx(ref.low, abs=0.05 * width)
  assert hi == pytest.approx(ref.high, abs=0.05 * width)
  half = 1.96 * x.std(ddof=1) / math.sqrt(len(x))
  assert lo == pytest.approx(x.mean() - half, abs=0.05 * width)
  assert hi == pytest.approx(x.mean() + half, abs=0.05 * width)
  again = metrics.bootstrap_intervals(statistic, resamples=4000, seed=1)["m"]
  other = metrics.bootstrap_intervals(statistic, resamples=4000, seed=2)["m"]
  assert again == [lo, hi] and other != [lo, hi]  # seeded


def test_identical_episodes_give_zero_width_intervals():
  rng = np.random.default_rng(5)
  record = _rollout_record(rng, e=1)
  copies = {k: np.repeat(v, 6, axis=1) for k, v in record.items()}
  copies["episode_id"] = np.broadcast_to(np.arange(6), copies["alive"].shape).copy()
  point = metrics.summarize(**copies, dt=0.02)
  intervals = metrics.bootstrap_intervals(metrics.episode_statistics(**copies, dt=0.02), 200)
  assert set(intervals) == set(point)
  for key, (lo, hi) in intervals.items():
    assert lo == pytest.approx(point[key], rel=1e-12) and hi == pytest.approx(lo, rel=1e-12), key


def test_bootstrap_bad_input_is_named():
  rng = np.random.default_rng(0)
  record = _rollout_record(rng)
  with pytest.raises(ValueError, match=r"per_episode\['d_dtw'\].*7"):
    metrics.episode_statistics(**record, per_episode={"d_dtw": np.zeros(3)})
  with pytest.raises(ValueError, match="level"):
    metrics.bootstrap_intervals({}, level=95.0)
  none = metrics.RatioOverEpisodes(np.zeros(3), np.zeros(3))
  assert metrics.bootstrap_intervals({"x": none}) == {"x": None}


def test_a_metric_from_one_episode_has_no_interval():
  """One scored episode (d_dtw of a short rollout) resamples to itself: a zero-width interval
  would claim a certainty the data does not have, and `cwi compare` would call it significant."""
  one = metrics.RatioOverEpisodes(np.array([0.0, 0.3, 0.0]), np.array([0.0, 1.0, 0.0]))
  two = metrics.RatioOverEpisodes(np.array([0.1, 0.3, 0.0]), np.array([1.0, 1.0, 0.0]))
  intervals = metrics.bootstrap_intervals({"one": one, "two": two}, 200)
  assert intervals["one"] is None
  lo, hi = intervals["two"]
  assert lo < hi


def test_the_catalogue_names_every_summary_metric_once() -> None:
  rng = np.random.default_rng(3)
  record = _rollout_record(rng)
  summary = metrics.summarize(**record, dt=0.02)
  assert set(summary) <= set(CATALOGUE)
  assert [n for n, m in CATALOGUE.items() if m.higher_is_better] == ["SR", "alive_s"]
  assert {n for n, m in CATALOGUE.items() if m.locomotion} == {
    "v_err",
    "omega_err",
    "h_err_mm",
  }
  assert all(info.name == name and info.unit for name, info in CATALOGUE.items())
