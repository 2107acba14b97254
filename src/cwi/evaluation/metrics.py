"""The paper's evaluation metrics (Sec. IV), as pure functions of one evaluation rollout.

Inputs are per-step arrays for E envs over T steps (numpy, or torch tensors, which are copied to
numpy); every metric returns a Python float. `alive` (T, E) bool marks the steps at which an env's
episode is running; only those steps are scored. A metric with nothing to score returns NaN, and
non-finite values of its per-step quantity are ignored (so one NaN sample does not void a run).

Summary keys (`summarize`): `cwi.metric_catalogue.CATALOGUE` (name, unit, label, direction, kind),
the one place that protocol (`cwi eval`'s table), compare (`cwi compare`'s tables and chart) and
sim2sim's summary read.

Confidence intervals (`episode_statistics`, `bootstrap_intervals`): a percentile bootstrap over
episodes. Each metric is written as a statistic of per-episode parts (sums and counts, or
samples labelled by episode), so a resample of episode ids with replacement (a weight vector of
counts) recomputes the metric exactly as `summarize` would on the resampled episodes' records.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, TypedDict

import numpy as np

from cwi import geometry

DEFAULT_SR_THRESHOLD = 0.5
"""m: an episode fails once its mean key-body distance reaches this (paper: 0.5 m)."""
DEFAULT_DTW_WINDOW = 100
"""frames: d_dtw compares 2 s windows of the 50 Hz lower-body trajectory."""
DEFAULT_DTW_PSI = 10
"""frames: the psi-DTW relaxation (0.2 s at 50 Hz) at each end of each window."""
_DTW_BATCH = 32
"""Reference windows per DP sweep in `lower_body_dtw` (bounds memory: 32 x (psi+1) x 101^2)."""


def _np(x: Any) -> np.ndarray:
  """A numpy array of `x` (torch tensors are detached and moved to the CPU first)."""
  if hasattr(x, "detach"):
    x = x.detach().cpu().numpy()
  return np.asarray(x)


def _masked_mean(values: np.ndarray, alive: np.ndarray) -> float:
  """Mean of `values` (T, E, ...) over the alive steps and all trailing entries; NaN if none."""
  picked = np.asarray(values, dtype=np.float64)[_np(alive).astype(bool)]
  picked = picked[np.isfinite(picked)]
  return float(picked.mean()) if picked.size else math.nan


def _episodes(alive: np.ndarray, episode_id: np.ndarray) -> list[tuple[int, np.ndarray]]:
  """(env, time indices in order) of every episode: the alive steps of one (env, id) pair, in
  the order of `episode_index` (by env, then by id)."""
  alive = _np(alive).astype(bool)
  episode_id = _np(episode_id)
  out: list[tuple[int, np.ndarray]] = []
  for env in range(alive.shape[1]):
    steps = np.flatnonzero(alive[:, env])
    ids = episode_id[steps, env]
    for eid in np.unique(ids):
      out.append((env, steps[ids == eid]))
  return out


def episode_index(alive: Any, episode_id: Any) -> tuple[np.ndarray, int]:
  """(T, E) int: which episode each alive step belongs to (-1 at the other steps), and the
  number of episodes. Episodes are the (env, episode_id) pairs with an alive step, numbered by
  env, then by id (the order of `_episodes`)."""
  alive = _np(alive).astype(bool)
  episode_id = _np(episode_id)
  index = np.full(alive.shape, -1, dtype=np.int64)
  t, e = np.nonzero(alive)
  if not len(t):
    return index, 0
  pairs = np.stack([e, episode_id[t, e]], axis=1)
  unique, inverse = np.unique(pairs, axis=0, return_inverse=True)
  index[t, e] = inverse.reshape(-1)
  return index, len(unique)


def episode_start_values(values: Any, alive: Any, episode_id: Any) -> np.ndarray:
  """(n,) the value of `values` (T, E) at each episode's first alive step (episode order of
  `episode_index`): e.g. the goal kind an episode was started with."""
  values = _np(values)
  index, n = episode_index(alive, episode_id)
  t, e = np.nonzero(index >= 0)  # row-major: earlier steps first
  _, first = np.unique(index[t, e], return_index=True)
  out = values[t[first], e[first]]
  assert len(out) == n
  return out


def mean_key_body_error(body_pos: Any, ref_body_pos: Any) -> np.ndarray:
  """(T, E) m: per step, the mean over the K bodies of the Euclidean distance to the reference."""
  return np.linalg.norm(_np(body_pos) - _np(ref_body_pos), axis=-1).mean(axis=-1)


def success_rate(
  episode_id: Any,
  alive: Any,
  fell: Any,
  mean_key_error: Any,
  threshold: float = DEFAULT_SR_THRESHOLD,
) -> float:
  """SR (%): 100 x the fraction of episodes that succeed.

  An episode is one (env, episode_id) pair over the steps where `alive` is True. It succeeds iff
  `fell` is False at all of its steps and `mean_key_error` (T, E) (m, see `mean_key_body_error`)
  is finite and strictly below `threshold` at all of them. Every episode with at least one alive
  step counts: episodes that ended (fall or time-out) and episodes cut by the end of the horizon,
  the latter succeeding if they satisfied the criterion up to the last recorded step. The fall
  flag of step t belongs to `episode_id[t]`; a fall flagged at a non-alive step is still charged
  to that episode if it has alive steps. NaN if there is no episode.
  """
  success = episode_success(episode_id, alive, fell, mean_key_error, threshold)
  return 100.0 * float(success.mean()) if success.size else math.nan


def episode_success(
  episode_id: Any,
  alive: Any,
  fell: Any,
  mean_key_error: Any,
  threshold: float = DEFAULT_SR_THRESHOLD,
) -> np.ndarray:
  """(n,) bool: whether each episode (order of `episode_index`) succeeds, as `success_rate`
  defines it."""
  fell = _np(fell).astype(bool)
  err = _np(mean_key_error).astype(np.float64)
  episode_id = _np(episode_id)
  episodes = _episodes(alive, episode_id)
  out = np.zeros(len(episodes), dtype=bool)
  for k, (env, steps) in enumerate(episodes):
    fell_here = fell[:, env] & (episode_id[:, env] == episode_id[steps[0], env])
    e = err[steps, env]
    out[k] = not fell_here.any() and bool(np.all(np.isfinite(e) & (e < threshold)))
  return out


def _alive_steps(alive: Any, episode_id: Any) -> np.ndarray:
  """(n,) how many alive steps each episode has (episode order of `episode_index`)."""
  index, n = episode_index(alive, episode_id)
  return np.bincount(index[index >= 0], minlength=n).astype(np.float64)


def alive_time_s(episode_id: Any, alive: Any, dt: float) -> float:
  """t_alive (s): the mean over episodes of how long each one ran (its alive steps x dt): the
  protocol's episode length for one that neither fell nor ended otherwise, less for one that
  did. Where SR is 0 (every episode falls), this still shows how long the policy stays up. NaN if
  there is no episode."""
  steps = _alive_steps(alive, episode_id)
  return dt * float(steps.mean()) if steps.size else math.nan


def position_error_mm(pos: Any, ref: Any, alive: Any) -> float:
  """p_err (mm): mean over alive steps and over the bodies of |p - p_ref| (Euclidean, x 1000).

  pos, ref (T, E, K, 3) in m. With the key bodies this is the comparison study's p_err; with the
  hands (K = 2) the ablation's p_ee.
  """
  return 1000.0 * _masked_mean(np.linalg.norm(_np(pos) - _np(ref), axis=-1), alive)


def rotation_angle(rot: Any, ref: Any) -> np.ndarray:
  """Geodesic angle (rad) between rotations (..., 3, 3) (`cwi.geometry.rotation_angle`)."""
  return geometry.rotation_angle(_np(rot), _np(ref))


def rotation_error_rad(rot: Any, ref: Any, alive: Any) -> float:
  """R_err (rad): mean over alive steps and bodies of the geodesic angle between R and R_ref.

  rot, ref (T, E, K, 3, 3); the angle is arccos(clip((tr(R_ref^T R) - 1) / 2, -1, 1)).
  """
  return _masked_mean(rotation_angle(rot, ref), alive)


def velocity_error(lin_vel_xy: Any, cmd_lin_vel_xy: Any, alive: Any) -> float:
  """v_err (m/s): mean over alive steps of |v_xy - v_xy_cmd| (planar Euclidean), (T, E, 2)."""
  return _masked_mean(np.linalg.norm(_np(lin_vel_xy) - _np(cmd_lin_vel_xy), axis=-1), alive)


def yaw_rate_error(yaw_rate: Any, cmd_yaw_rate: Any, alive: Any) -> float:
  """omega_err (rad/s): mean over alive steps of |omega_z - omega_z_cmd|, (T, E)."""
  return _masked_mean(np.abs(_np(yaw_rate) - _np(cmd_yaw_rate)), alive)


def height_error_mm(height: Any, cmd_height: Any, alive: Any) -> float:
  """h_err (mm): mean over alive steps of |h - h_cmd| x 1000, (T, E) in m."""
  return 1000.0 * _masked_mean(np.abs(_np(height) - _np(cmd_height)), alive)


def joint_acceleration_p95(
  joint_pos: Any,
  alive: Any,
  dt: float,
  episode_id: Any | None = None,
  percentile: float = 95.0,
) -> float:
  """q_ddot_p95 (rad/s^2): the `percentile` (95) of |q[t+1] - 2 q[t] + q[t-1]| / dt^2.

  Taken over all DoFs of `joint_pos` (T, E, J) and all triples (t-1, t, t+1) that lie within one
  episode: alive at all three steps and, when `episode_id` is given, the same id at all three.
  numpy's default (linear) percentile interpolation; non-finite samples are dropped.
  """
  picked, _ = _joint_acceleration_samples(joint_pos, alive, dt, episode_id)
  return float(np.percentile(picked, percentile)) if picked.size else math.nan


def _joint_acceleration_samples(
  joint_pos: Any, alive: Any, dt: float, episode_id: Any | None
) -> tuple[np.ndarray, np.ndarray]:
  """The finite |q_ddot| samples of `joint_acceleration_p95` (M,), and the index of the step
  (T, E) of the middle frame of each, flattened (M,) (for labelling samples by episode)."""
  q = _np(joint_pos).astype(np.float64)
  alive = _np(alive).astype(bool)
  valid = alive[:-2] & alive[1:-1] & alive[2:]
  if episode_id is not None:
    ids = _np(episode_id)
    valid &= (ids[:-2] == ids[1:-1]) & (ids[1:-1] == ids[2:])
  acc = np.abs(q[2:] - 2.0 * q[1:-1] + q[:-2]) / (dt * dt)
  t, e = np.nonzero(valid)
  picked = acc[t, e].reshape(len(t), -1)  # (steps, J)
  step = np.repeat(np.ravel_multi_index((t + 1, e), alive.shape), picked.shape[1])
  picked = picked.reshape(-1)
  finite = np.isfinite(picked)
  return picked[finite], step[finite]


def _psi_dtw_many(a: np.ndarray, bs: np.ndarray, psi: int) -> np.ndarray:
  """`dtw_distance(a, b, psi)` for every b in bs (B, m, D), sharing one anti-diagonal sweep.

  Diagonal k holds cells (i, k - i); cur[b, p, i + 1] is the least weighted cost of a path from a
  start cell of index sum p ((p, 0) or (0, p)) to (i, k - i). Padding slot 0 and cells off the
  grid are +inf, so every step is three shifted slices.
  """
  n, d = a.shape
  nb, m, _ = bs.shape
  psi = min(psi, max(n, m) - 1)
  starts = psi + 1
  cost = np.linalg.norm(a[None, :, None, :] - bs[:, None, :, :], axis=-1) / math.sqrt(d)
  rows = np.arange(n)
  cols = np.arange(n + m - 1)[:, None] - rows[None, :]  # (diagonal k, i) -> j
  on_grid = (cols >= 0) & (cols < m)
  diag_cost = np.where(on_grid, cost[:, rows[None, :], np.clip(cols, 0, m - 1)], np.inf)
  best = np.full(nb, np.inf)
  prev2 = np.full((nb, starts, n + 1), np.inf)
  prev1 = prev2.copy()
  for k in range(n + m - 1):
    on = on_grid[k]
    c = diag_cost[:, None, k]
    cur = np.full((nb, starts, n + 1), np.inf)
    step = np.minimum(prev2[..., :-1] + 2.0 * c, prev1[..., :-1] + c)
    cur[..., 1:] = np.minimum(step, prev1[..., 1:] + c)
    if k <= psi:
      for i in {0, k} & set(rows[on].tolist()):  # start cells (0, k) and (k, 0)
        cur[:, k, i + 1] = 2.0 * c[:, 0, i]
    skip = n + m - 2 - k  # end cells (n-1-skip, m-1) and (n-1, m-1-skip) lie on this diagonal
    if skip <= psi:
      ends = [i for i in {n - 1 - skip, n - 1} if i >= 0 and on[i]]
      # W = (i1 - i0) + (j1 - j0) + 2 = k - p + 2; paths with W < 1 cannot exist (cost +inf).
      weight = np.maximum(k - np.arange(starts) + 2.0, 1.0)[None, :, None]
      ratio = cur[:, :, [i + 1 for i in ends]] / weight
      best = np.minimum(best, ratio.reshape(nb, -1).min(axis=1))
    prev2, prev1 = prev1, cur
  return best


def dtw_distance(a: Any, b: Any, psi: int = 0) -> float:
  """Relaxed, endpoint-free psi-DTW distance (Silva et al. 2016) between a (n, D) and b (m, D).

  Local cost c(i, j) = |a_i - b_j| / sqrt(D) (Euclidean over the D joints, normalised so that an
  offset of x rad on every joint costs x). A warping path is a monotone chain of cells with
  steps (1, 1), (1, 0), (0, 1); it starts at (s, 0) or (0, s) with s <= psi and ends at
  (n-1-e, m-1) or (n-1, m-1-e) with e <= psi: up to psi frames at the start and at the end of
  either series are skipped at no cost. Its cost uses the symmetric step weights (Sakoe-Chiba
  "symmetric2"): 2 c for the first cell and for each diagonal step, c for each horizontal or
  vertical step; the weights of a path from (i0, j0) to (i1, j1) sum to
  W = (i1 - i0) + (j1 - j0) + 2, i.e. n' + m' of the matched sub-series, whatever the path.

  Distance = min over admissible (start, end) of [least weighted cost between them] / W: the
  weighted average local cost along the best path, so series of different lengths (and different
  skips) compare on one scale; a constant offset x gives x, identical series give 0. Because W
  depends only on the endpoints, the DP is exact (one batch per start index sum). NaN inputs give
  NaN. psi is clipped to each series' length minus one.
  """
  a = _np(a).astype(np.float64)
  b = _np(b).astype(np.float64)
  if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1] or not len(a) or not len(b):
    raise ValueError(f"dtw_distance needs (n, D) and (m, D) arrays, got {a.shape} and {b.shape}")
  if psi < 0:
    raise ValueError(f"psi must be >= 0, got {psi}")
  return float(_psi_dtw_many(a, b[None], psi)[0])


def _clip_windows(clips: Sequence[Any], window: int, stride: int) -> list[np.ndarray]:
  """Reference windows grouped by length: each (B, L, D). A clip of at least `window` frames
  gives its sub-windows of `window` frames starting every `stride` frames (and the last one,
  ending at the clip's end); a shorter clip is used whole."""
  by_len: dict[int, list[np.ndarray]] = {}
  for clip in clips:
    c = _np(clip).astype(np.float64)
    if c.ndim != 2 or not len(c):
      raise ValueError(f"reference clips must be (L, D) arrays, got {c.shape}")
    if len(c) <= window:
      by_len.setdefault(len(c), []).append(c)
      continue
    offsets = sorted({*range(0, len(c) - window + 1, stride), len(c) - window})
    by_len.setdefault(window, []).extend(c[o : o + window] for o in offsets)
  return [np.stack(v) for v in by_len.values()]


def lower_body_dtw(
  lower_joint_pos: Any,
  alive: Any,
  episode_id: Any,
  reference_clips: Sequence[Any],
  window: int = DEFAULT_DTW_WINDOW,
  psi: int = DEFAULT_DTW_PSI,
  clip_stride: int | None = None,
) -> float:
  """d_dtw (rad): the lower-body style distance to the curated reference clips.

  For each episode (one (env, episode_id) over its alive steps, in time order), the lower-body
  joint trajectory `lower_joint_pos` (T, E, 12) is cut into consecutive non-overlapping windows
  of `window` frames (default 100 = 2 s at 50 Hz). A trailing remainder is dropped, so episodes
  shorter than a window do not count; windows with non-finite frames are skipped. A window's
  distance is the minimum of `dtw_distance(window, r, psi)` (default psi 10 frames) over the
  reference windows r: every sub-window of `window` frames of each clip, starting every
  `clip_stride` frames (default max(psi, 1)), plus the one ending at the clip's end; a clip
  shorter than `window` is used whole. With clip_stride <= psi, a window that is an exact slice
  of a clip scores 0 (its offset to the nearest sub-window start is below psi and is skipped by
  the relaxation). The caller passes the clips of the matching kind (walk clips for walking
  goals, squat clips for height goals). Result: the mean over an episode's windows, then the
  mean over episodes; NaN when no episode has a full window.
  """
  per_episode = lower_body_dtw_per_episode(
    lower_joint_pos, alive, episode_id, reference_clips, window, psi, clip_stride
  )
  scored = per_episode[np.isfinite(per_episode)]
  return float(scored.mean()) if scored.size else math.nan


def lower_body_dtw_per_episode(
  lower_joint_pos: Any,
  alive: Any,
  episode_id: Any,
  reference_clips: Sequence[Any],
  window: int = DEFAULT_DTW_WINDOW,
  psi: int = DEFAULT_DTW_PSI,
  clip_stride: int | None = None,
) -> np.ndarray:
  """(n,) each episode's d_dtw (`lower_body_dtw`: the mean over its windows), in the order of
  `episode_index`; NaN for an episode without a full finite window."""
  if window < 1 or psi < 0:
    raise ValueError(f"need window >= 1 and psi >= 0, got {window} and {psi}")
  if not len(reference_clips):
    raise ValueError("lower_body_dtw needs at least one reference clip")
  q = _np(lower_joint_pos).astype(np.float64)
  stride = clip_stride if clip_stride is not None else max(psi, 1)
  refs = _clip_windows(reference_clips, window, stride)
  episodes = _episodes(alive, episode_id)
  per_episode = np.full(len(episodes), math.nan)
  for k, (env, steps) in enumerate(episodes):
    traj = q[steps, env]
    scores = []
    for start in range(0, len(traj) - window + 1, window):
      seg = traj[start : start + window]
      if not np.isfinite(seg).all():
        continue
      best = math.inf
      for r in refs:
        for chunk in range(0, len(r), _DTW_BATCH):
          dist = _psi_dtw_many(seg, r[chunk : chunk + _DTW_BATCH], psi)
          best = float(np.fmin(best, np.nanmin(dist, initial=math.inf)))
      if math.isfinite(best):
        scores.append(best)
    if scores:
      per_episode[k] = float(np.mean(scores))
  return per_episode


class MetricArrays(TypedDict):
  """The per-step arrays of a rollout record that `summarize` and `episode_statistics` read,
  named as their keywords (`cwi.evaluation.protocol.rollout` records them, (steps, envs, ...))."""

  alive: np.ndarray
  episode_id: np.ndarray
  fell: np.ndarray
  body_pos: np.ndarray
  ref_body_pos: np.ndarray
  body_rot: np.ndarray
  ref_body_rot: np.ndarray
  hand_pos: np.ndarray
  ref_hand_pos: np.ndarray
  hand_rot: np.ndarray
  ref_hand_rot: np.ndarray
  lin_vel_xy: np.ndarray
  cmd_lin_vel_xy: np.ndarray
  yaw_rate: np.ndarray
  cmd_yaw_rate: np.ndarray
  height: np.ndarray
  cmd_height: np.ndarray
  joint_pos: np.ndarray
  lower_joint_pos: np.ndarray


def summarize(
  *,
  alive: Any,
  episode_id: Any | None = None,
  fell: Any | None = None,
  body_pos: Any | None = None,
  ref_body_pos: Any | None = None,
  body_rot: Any | None = None,
  ref_body_rot: Any | None = None,
  hand_pos: Any | None = None,
  ref_hand_pos: Any | None = None,
  hand_rot: Any | None = None,
  ref_hand_rot: Any | None = None,
  lin_vel_xy: Any | None = None,
  cmd_lin_vel_xy: Any | None = None,
  yaw_rate: Any | None = None,
  cmd_yaw_rate: Any | None = None,
  height: Any | None = None,
  cmd_height: Any | None = None,
  joint_pos: Any | None = None,
  dt: float | None = None,
  lower_joint_pos: Any | None = None,
  reference_clips: Sequence[Any] | None = None,
  sr_threshold: float = DEFAULT_SR_THRESHOLD,
  dtw_window: int = DEFAULT_DTW_WINDOW,
  dtw_psi: int = DEFAULT_DTW_PSI,
) -> dict[str, float]:
  """Every metric whose inputs are all given (keyword arguments named as in the rollout record).

  SR: episode_id, fell, body_pos, ref_body_pos (the per-step mean key-body error); p_err_mm /
  R_err_rad: body_pos / body_rot and references; p_ee_mm / R_ee_rad: the hands; v_err, omega_err,
  h_err_mm: the base quantities and commands; q_ddot_p95: joint_pos and dt (episode_id used when
  given); alive_s: episode_id and dt; d_dtw: lower_joint_pos, episode_id and reference_clips.
  """
  out: dict[str, float] = {}
  if (
    episode_id is not None
    and fell is not None
    and body_pos is not None
    and ref_body_pos is not None
  ):
    err = mean_key_body_error(body_pos, ref_body_pos)
    out["SR"] = success_rate(episode_id, alive, fell, err, sr_threshold)
  pairs = {
    "p_err_mm": (position_error_mm, body_pos, ref_body_pos),
    "R_err_rad": (rotation_error_rad, body_rot, ref_body_rot),
    "p_ee_mm": (position_error_mm, hand_pos, ref_hand_pos),
    "R_ee_rad": (rotation_error_rad, hand_rot, ref_hand_rot),
    "v_err": (velocity_error, lin_vel_xy, cmd_lin_vel_xy),
    "omega_err": (yaw_rate_error, yaw_rate, cmd_yaw_rate),
    "h_err_mm": (height_error_mm, height, cmd_height),
  }
  for key, (fn, value, ref) in pairs.items():
    if value is not None and ref is not None:
      out[key] = fn(value, ref, alive)
  if joint_pos is not None and dt is not None:
    out["q_ddot_p95"] = joint_acceleration_p95(joint_pos, alive, dt, episode_id)
  if episode_id is not None and dt is not None:
    out["alive_s"] = alive_time_s(episode_id, alive, dt)
  if lower_joint_pos is not None and episode_id is not None and reference_clips:
    out["d_dtw"] = lower_body_dtw(
      lower_joint_pos, alive, episode_id, reference_clips, dtw_window, dtw_psi
    )
  return out


# ------------------------------------------------------------------------------ statistics

DEFAULT_BOOTSTRAP_RESAMPLES = 1000
DEFAULT_CI_LEVEL = 0.95
_PERCENTILE_BLOCKS = 512
"""Sorted samples per block count table in `PercentileOverEpisodes` (bounds its memory)."""


@dataclass(frozen=True)
class RatioOverEpisodes:
  """A metric of the form scale x sum_e w_e sums_e / sum_e w_e counts_e over the episodes e,
  for episode weights w (1 each: the metric itself; a bootstrap resample: how often each
  episode was drawn). The step means (p_err, v_err, ...) pool every alive step, so they are
  this ratio with an episode's sum and count of finite per-step values; SR is it with 0/1
  successes over counts of 1; d_dtw with each scored episode's value over 1."""

  sums: np.ndarray
  counts: np.ndarray
  scale: float = 1.0

  def evaluate(self, weights: np.ndarray) -> np.ndarray:
    """(B,) the metric under each row of episode weights (B, n)."""
    num = weights @ self.sums
    den = weights @ self.counts
    with np.errstate(invalid="ignore", divide="ignore"):
      return np.where(den > 0, self.scale * num / np.where(den > 0, den, 1.0), math.nan)


@dataclass(frozen=True)
class PercentileOverEpisodes:
  """A percentile (numpy's linear interpolation) of samples pooled over episodes, each sample
  labelled with its episode: under episode weights w it is the percentile of the samples with
  each episode's samples repeated w_e times, computed exactly without repeating them."""

  samples: np.ndarray
  episode: np.ndarray
  num_episodes: int
  percentile: float

  def evaluate(self, weights: np.ndarray) -> np.ndarray:
    weights = np.asarray(weights, dtype=np.float64)
    out = np.full(len(weights), math.nan)
    if not self.samples.size:
      return out
    order = np.argsort(self.samples, kind="stable")
    values, labels = self.samples[order], self.episode[order]
    # counts[e, k]: samples of episode e in block k of the sorted samples.
    size = -(-len(values) // _PERCENTILE_BLOCKS)
    block = np.arange(len(values)) // size
    blocks = int(block[-1]) + 1
    flat = np.bincount(labels * blocks + block, minlength=self.num_episodes * blocks)
    counts = flat.reshape(self.num_episodes, blocks).astype(np.float64)
    block_ends = np.cumsum(weights @ counts, axis=1)  # (B, blocks): repeated samples so far
    for b, w in enumerate(weights):
      total = block_ends[b, -1]
      if total <= 0:
        continue
      h = self.percentile / 100.0 * (total - 1.0)
      low = math.floor(h)
      lo_value = self._ranked(values, labels, w, block_ends[b], size, low)
      hi_value = self._ranked(values, labels, w, block_ends[b], size, min(low + 1, total - 1))
      out[b] = lo_value + (h - low) * (hi_value - lo_value)
    return out

  @staticmethod
  def _ranked(
    values: np.ndarray,
    labels: np.ndarray,
    w: np.ndarray,
    block_ends: np.ndarray,
    size: int,
    rank: float,
  ) -> float:
    """The sample at 0-based `rank` in the sorted repeated samples."""
    k = int(np.searchsorted(block_ends, rank, side="right"))
    start = k * size
    before = block_ends[k - 1] if k else 0.0
    ends = before + np.cumsum(w[labels[start : start + size]])
    return float(values[start + int(np.searchsorted(ends, rank, side="right"))])


EpisodeStatistic = RatioOverEpisodes | PercentileOverEpisodes


def _episode_sums(values: Any, index: np.ndarray, n: int) -> RatioOverEpisodes:
  """The step mean of `values` (T, E, ...) over alive steps and trailing entries, as a ratio of
  per-episode sums and counts of its finite entries (as `_masked_mean`)."""
  v = np.asarray(_np(values), dtype=np.float64)
  t, e = np.nonzero(index >= 0)
  rows = v[t, e].reshape(len(t), -1)
  finite = np.isfinite(rows)
  labels = index[t, e]
  sums = np.bincount(labels, weights=np.where(finite, rows, 0.0).sum(axis=1), minlength=n)
  counts = np.bincount(labels, weights=finite.sum(axis=1).astype(np.float64), minlength=n)
  return RatioOverEpisodes(sums, counts)


def episode_statistics(
  *,
  alive: Any,
  episode_id: Any,
  per_episode: dict[str, Any] | None = None,
  dt: float | None = None,
  sr_threshold: float = DEFAULT_SR_THRESHOLD,
  **record: Any,
) -> dict[str, EpisodeStatistic]:
  """Every metric of `summarize` whose inputs are given (the same keyword arguments, bar the
  d_dtw ones) as a statistic of episode parts, so that `stat.evaluate(ones((1, n)))` is the
  metric. `per_episode` adds metrics that are the mean over the episodes with a finite value of
  an (n,) array in `episode_index` order (d_dtw: `lower_body_dtw_per_episode`)."""
  index, n = episode_index(alive, episode_id)
  out: dict[str, EpisodeStatistic] = {}
  get = record.get
  if n == 0:
    return out
  if get("fell") is not None and get("body_pos") is not None and get("ref_body_pos") is not None:
    err = mean_key_body_error(record["body_pos"], record["ref_body_pos"])
    success = episode_success(episode_id, alive, record["fell"], err, sr_threshold)
    out["SR"] = RatioOverEpisodes(success.astype(np.float64), np.ones(n), 100.0)
  pairs = {
    "p_err_mm": ("body_pos", "ref_body_pos", 1000.0, "pos"),
    "R_err_rad": ("body_rot", "ref_body_rot", 1.0, "rot"),
    "p_ee_mm": ("hand_pos", "ref_hand_pos", 1000.0, "pos"),
    "R_ee_rad": ("hand_rot", "ref_hand_rot", 1.0, "rot"),
    "v_err": ("lin_vel_xy", "cmd_lin_vel_xy", 1.0, "pos"),
    "omega_err": ("yaw_rate", "cmd_yaw_rate", 1.0, "abs"),
    "h_err_mm": ("height", "cmd_height", 1000.0, "abs"),
  }
  for key, (name, ref_name, scale, kind) in pairs.items():
    value, ref = get(name), get(ref_name)
    if value is None or ref is None:
      continue
    if kind == "pos":
      per_step = np.linalg.norm(_np(value) - _np(ref), axis=-1)
    elif kind == "rot":
      per_step = rotation_angle(value, ref)
    else:
      per_step = np.abs(_np(value) - _np(ref))
    ratio = _episode_sums(per_step, index, n)
    out[key] = RatioOverEpisodes(ratio.sums, ratio.counts, scale)
  if get("joint_pos") is not None and dt is not None:
    samples, step = _joint_acceleration_samples(record["joint_pos"], alive, dt, episode_id)
    out["q_ddot_p95"] = PercentileOverEpisodes(samples, index.reshape(-1)[step], n, 95.0)
  if dt is not None:
    out["alive_s"] = RatioOverEpisodes(dt * _alive_steps(alive, episode_id), np.ones(n))
  for key, values in (per_episode or {}).items():
    v = np.asarray(_np(values), dtype=np.float64)
    if v.shape != (n,):
      raise ValueError(f"per_episode[{key!r}] must have one value per episode ({n}), got {v.shape}")
    finite = np.isfinite(v)
    out[key] = RatioOverEpisodes(np.where(finite, v, 0.0), finite.astype(np.float64))
  return out


def bootstrap_weights(num_episodes: int, resamples: int, rng: np.random.Generator) -> np.ndarray:
  """(resamples, n) float: how often each episode is drawn in each resample of n episode ids
  drawn uniformly with replacement."""
  draws = rng.integers(0, num_episodes, size=(resamples, num_episodes))
  offsets = num_episodes * np.arange(resamples)[:, None]
  flat = np.bincount((draws + offsets).reshape(-1), minlength=resamples * num_episodes)
  return flat.reshape(resamples, num_episodes).astype(np.float64)


MIN_CI_EPISODES = 2
"""Fewer contributing episodes than this give no interval (n/a)."""


def _contributing_episodes(stat: EpisodeStatistic) -> int:
  if isinstance(stat, RatioOverEpisodes):
    return int(np.count_nonzero(stat.counts))
  return stat.num_episodes


def bootstrap_intervals(
  statistics: dict[str, EpisodeStatistic],
  resamples: int = DEFAULT_BOOTSTRAP_RESAMPLES,
  level: float = DEFAULT_CI_LEVEL,
  seed: int = 0,
) -> dict[str, list[float] | None]:
  """Percentile-bootstrap confidence intervals [lo, hi] at `level` over episodes.

  One set of `resamples` resamples of the episode ids with replacement (numpy Generator seeded
  with `seed`) is shared by every metric; each metric is recomputed on each resample and the
  interval is the (1 - level) / 2 and (1 + level) / 2 percentiles of those values (resamples
  where a metric is undefined, e.g. no scored episode drawn, are left out). None for a metric
  whose resamples are all undefined, or that fewer than `MIN_CI_EPISODES` episodes contribute to
  (one episode resamples to itself: its zero-width interval would claim a certainty there is not).
  """
  if resamples < 1 or not 0.0 < level < 1.0:
    raise ValueError(f"need resamples >= 1 and 0 < level < 1, got {resamples} and {level}")
  sizes = {
    s.num_episodes if isinstance(s, PercentileOverEpisodes) else len(s.sums)
    for s in statistics.values()
  }
  if len(sizes) > 1:
    raise ValueError(f"the statistics disagree on the number of episodes: {sorted(sizes)}")
  if not statistics:
    return {}
  weights = bootstrap_weights(sizes.pop(), resamples, np.random.default_rng(seed))
  tails = [50.0 * (1.0 - level), 50.0 * (1.0 + level)]
  out: dict[str, list[float] | None] = {}
  for key, stat in statistics.items():
    if _contributing_episodes(stat) < MIN_CI_EPISODES:
      out[key] = None
      continue
    values = stat.evaluate(weights)
    values = values[np.isfinite(values)]
    out[key] = [float(v) for v in np.percentile(values, tails)] if values.size else None
  return out
