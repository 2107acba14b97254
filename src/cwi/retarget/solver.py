"""Whole-clip retargeting: Gauss-Newton on all frames at once, with an exact banded solve.

Unknowns per frame: base position, base orientation (world-frame rotation increments) and the
joint angles. Residuals per frame: key-point positions, hand orientations, sole-corner heights in
stance, the height of the true lowest point of each foot's collision geometry where it is below
the ground, the foot's heading, the base orientation (towards the human pelvis), a weak pull to
q0. Residuals across frames: velocity and acceleration of every
unknown (explicit temporal smoothness) and the sole's horizontal motion between two stance frames
(skating). The Gauss-Newton matrix is block
pentadiagonal; it is solved exactly by a banded Cholesky factorisation (scipy/LAPACK), so one step
costs O(T n^3) for T frames and n unknowns per frame (see `_BandedLayout`). Joint limits hold
exactly: every step is projected onto the box. Levenberg-Marquardt damping rejects steps that
increase the cost.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import scipy.linalg
from scipy.ndimage import maximum_filter1d, uniform_filter1d
from scipy.spatial.transform import Rotation, Slerp

from cwi.geometry import matrix_to_rotvec
from cwi.motion.human import SIDES
from cwi.retarget.robot_points import KEY_POINT_ROLES, RobotPoints
from cwi.retarget.targets import Targets

LIMIT_MARGIN_RAD = 1e-6
"""Joint angles are kept this far inside the model's range (float round-off on save)."""
LIFT_HALF_WIDTH_FRAMES = 5
"""Half width of the smooth envelope that lifts the base out of any remaining penetration."""
FINE_PENETRATION_GAIN = 10.0
"""The ground penalty is this much stiffer at full rate than on the coarse level."""
FINE_INITIAL_DAMPING = 0.1
"""The full-rate stage starts near its solution with a stiffer ground: short first steps."""
FINE_MAX_REJECTED_STEPS = 4
"""At full rate what is left of the cost is mostly in non-smooth terms (contacts switching), where
more damping buys little: four failed steps (x10 damping each) end the stage. Two ended CMU 02_10
on Oli with both soles still 17-24 mm above the ground in stance (cost 67.6; four: 60.6, 1.2 mm)."""
COARSE_STRIDES = (2,)
COARSE_MIN_FRAMES = 20
"""A coarse level is used only if it keeps at least this many frames."""


@dataclass(frozen=True)
class RetargetWeights:
  """Residual weights. Positions are in metres, angles in radians, derivatives per output frame."""

  key_points: dict[str, float] = field(
    default_factory=lambda: {
      "pelvis": 3.0,
      **{f"{s}_{p}": w for s in SIDES for p, w in (("hip", 1.0), ("knee", 1.0), ("ankle", 2.0))},
      **{
        f"{s}_{p}": w
        for s in SIDES
        for p, w in (("shoulder", 1.0), ("elbow", 1.0), ("wrist", 1.5), ("hand", 1.5))
      },
      "head": 0.5,
    }
  )
  hand_orientation: float = 0.15
  """Per radian: a hand keypoint 0.1 m from the hand frame moves 0.1 m per radian."""
  hand_orientation_scale: float = 0.5
  """Radians; hand errors well beyond it are down-weighted (robust loss)."""
  base_orientation: float = 0.3
  """Per radian, towards the human pelvis orientation: the base frame is the frame every
  upper-body feature is expressed in, so it must follow the pelvis, not just fit the hips."""
  sole_contact: float = 20.0
  ground_penetration: float = 30.0
  skating: float = 5.0
  foot_heading: float = 0.5
  joint_prior: float = 0.02
  velocity: float = 0.05
  acceleration: float = 3.0
  """1.5 let the arms swing through near-singular poses (Oli's shoulder roll at its limit: shoulder
  pitch 0.5 -> 2.1 -> 0.5 rad in 0.2 s while the human arm was still; max |qdd| 510 rad/s^2 on CMU
  02_07). At 3.0 the 16 CMU clips on Oli and G1 stay below 150 rad/s^2, p95 is lower on every clip,
  the mean key error over the clips is unchanged (17.1 -> 17.0 mm on Oli) and the batch solves in
  about 3/4 of the time."""


@dataclass(frozen=True)
class SolverSettings:
  max_iterations: int = 12
  tolerance: float = 2e-2
  """Stop when an accepted step lowers the cost by less than this fraction (at full rate; on the
  coarse level only after `coarse_patience` such steps in a row)."""
  coarse_patience: int = 2
  """A small step on the coarse level often follows rejected ones (high damping) and is no
  plateau: stopping at the first ended CMU 02_10's coarse solve at cost 36 (the next steps reach
  5), and the full-rate stage from there gave 33 mm mean key-point error instead of 16."""
  initial_damping: float = 1e-3


@dataclass
class Solution:
  root_pos: np.ndarray
  root_rot: np.ndarray
  joint_pos: np.ndarray
  iterations: int
  cost_history: list[float]


class Retargeter:
  """Solves one clip for one robot (`RobotPoints`)."""

  def __init__(
    self,
    robot: RobotPoints,
    weights: RetargetWeights | None = None,
    settings: SolverSettings | None = None,
  ) -> None:
    self.robot = robot
    self.weights = weights or RetargetWeights()
    self.settings = settings or SolverSettings()
    kin = robot.kinematics
    self.nq = kin.num_joints
    self.n = 6 + self.nq
    self.lower = kin.joint_lower + LIMIT_MARGIN_RAD
    self.upper = kin.joint_upper - LIMIT_MARGIN_RAD
    nominal = robot.spec.nominal_pose()
    self.q0 = np.clip([nominal.get(j, 0.0) for j in kin.joint_names], self.lower, self.upper)
    self.mask = kin.ancestor_mask
    self.joint_body = kin.joint_body
    self.joint_axis = kin.joint_axis
    self.joint_anchor = kin.joint_anchor
    # Points: key points, then 4 sole corners per foot, then the toe-front midpoint per foot,
    # then the lowest point of each foot's collision geometry (not fixed on the foot: `_evaluate`
    # places it at every pose).
    bodies = [p.body for p in robot.key_points]
    offsets = [p.offset for p in robot.key_points]
    for side in range(2):
      bodies += [robot.foot_bodies[side]] * 5
      corners = robot.sole_corners[side]
      offsets += [*corners, corners[2:].mean(axis=0)]
    bodies += list(robot.foot_bodies)
    offsets += [np.zeros(3)] * 2
    self.point_body = np.array(bodies)
    self.point_offset = np.array(offsets)
    self.pair_point, self.pair_joint = np.nonzero(self.mask[self.point_body])
    self.num_key = len(robot.key_points)
    self.corner_index = np.array([[self.num_key + 5 * s + c for c in range(4)] for s in range(2)])
    self.toe_index = np.array([self.num_key + 5 * s + 4 for s in range(2)])
    self.lowest_index = np.array([self.num_key + 10, self.num_key + 11])
    ankles = [KEY_POINT_ROLES.index(f"{s}_ankle") for s in SIDES]
    self.ankle_index = np.array(ankles)
    rest = robot.rest_points
    self.toe_reach = np.array(
      [
        np.linalg.norm(
          (robot.sole_corners[s][2:].mean(axis=0) + rest[f"{side}_ankle"])[:2]
          - rest[f"{side}_ankle"][:2]
        )
        for s, side in enumerate(SIDES)
      ]
    )
    self.key_weights = np.array([self.weights.key_points[r] for r in KEY_POINT_ROLES])
    self.diag_weight = np.concatenate(
      [
        np.zeros(3),
        np.full(3, self.weights.base_orientation),
        np.full(self.nq, self.weights.joint_prior),
      ]
    )

  # Model evaluation.

  def _evaluate(self, root_pos, root_rot, q):
    body_pos, body_rot = self.robot.forward(root_pos, root_rot, q)
    points = body_pos[:, self.point_body] + np.einsum(
      "tpij,pj->tpi", body_rot[:, self.point_body], self.point_offset
    )
    # The lowest point moves over the geometry as the foot turns, but the height of the lowest
    # point changes with the pose exactly as that of the material point now lowest (envelope
    # theorem): the point Jacobian of the foot body at this point is the right one.
    points[:, self.lowest_index] = self.robot.lowest_foot_points(body_pos, body_rot)
    axes = np.einsum("tjab,jb->tja", body_rot[:, self.joint_body], self.joint_axis)
    anchors = body_pos[:, self.joint_body] + np.einsum(
      "tjab,jb->tja", body_rot[:, self.joint_body], self.joint_anchor
    )
    return body_pos, body_rot, points, axes, anchors

  def _point_jacobian(self, points, root_pos, axes, anchors) -> np.ndarray:
    """(T, P, 3, n) d point / d unknowns: base translation, base rotation, ancestor hinges only."""
    t, p = points.shape[:2]
    n = self.n
    jac = np.zeros((t, p * 3 * n))
    # Flat column index of entry (point, row, unknown) is (point * 3 + row) * n + unknown: every
    # block below is one integer-indexed write (mixed slicing/fancy indexing is several times
    # slower on these shapes).
    rows = np.arange(p)[:, None] * 3 + np.arange(3)[None]
    jac[:, (rows * n + np.arange(3)[None]).ravel()] = 1.0
    lever = points - root_pos[:, None]
    x, y, z = lever[..., 0], lever[..., 1], lever[..., 2]
    # -[lever]x: row 0 (0, z, -y), row 1 (-z, 0, x), row 2 (y, -x, 0).
    for row, col, value in ((0, 4, z), (0, 5, -y), (1, 3, -z), (1, 5, x), (2, 3, y), (2, 4, -x)):
      jac[:, (np.arange(p) * 3 + row) * n + col] = value
    # axis x (point - anchor) for the (point, joint) pairs where the joint moves the point; a
    # humanoid point has 6-10 ancestor joints of 31, so this is a quarter of the dense product.
    pi, ji = self.pair_point, self.pair_joint
    a = axes[:, ji]
    d = points[:, pi] - anchors[:, ji]
    for row, value in enumerate(
      (
        a[..., 1] * d[..., 2] - a[..., 2] * d[..., 1],
        a[..., 2] * d[..., 0] - a[..., 0] * d[..., 2],
        a[..., 0] * d[..., 1] - a[..., 1] * d[..., 0],
      )
    ):
      jac[:, (pi * 3 + row) * n + 6 + ji] = value
    return jac.reshape(t, p, 3, n)

  def _hand_frames(self, body_rot):
    hands = np.array(self.robot.hand_bodies)
    return body_rot[:, hands] @ np.stack(self.robot.hand_alignment)

  # Residuals.

  def _frame_terms(self, targets: Targets, state, penetration: float | None = None):
    """Per-frame residuals r (T, m) and Jacobians of the modelled quantity (T, rows, n); the
    last n entries of r are the diagonal terms (`diag_weight`), which have no Jacobian rows."""
    penetration = self.weights.ground_penetration if penetration is None else penetration
    root_pos, root_rot, q = state
    w = self.weights
    _, body_rot, points, axes, anchors = self._evaluate(root_pos, root_rot, q)
    jac = self._point_jacobian(points, root_pos, axes, anchors)
    t, n, k = len(q), self.n, self.num_key
    # Rows: key points (3 k), hand orientations (6), sole corners (8), foot heading (4), lowest
    # points of the feet (2).
    rows = 3 * k + 6 + 8 + 4 + 2
    r = np.empty((t, rows + n))
    jr = np.empty((t, rows, n))
    # Key points.
    kw = self.key_weights[None, :, None]
    r[:, : 3 * k] = (kw * (targets.points - points[:, :k])).reshape(t, -1)
    # One pass straight into the output (a temporary of this size costs as much again).
    np.multiply(jac[:, :k], kw[..., None], out=jr[:, : 3 * k].reshape(t, k, 3, n))
    # Hand orientations: rotation vector e of target * current^T, with a robust (Geman-McClure)
    # weight 1 / sqrt(1 + |e|^2 / c^2): a twist the arm's joint ranges cannot give (or a glitch in
    # the capture's hand rotation) then stops pulling the elbows and wrists off their targets.
    frames = self._hand_frames(body_rot)
    err = matrix_to_rotvec(targets.hand_frames @ np.swapaxes(frames, -1, -2))
    robust = 1.0 / np.sqrt(1.0 + np.sum(err**2, axis=-1) / w.hand_orientation_scale**2)
    hand_w = w.hand_orientation * robust[..., None]
    hand_jac = jr[:, 3 * k : 3 * k + 6].reshape(t, 2, 3, n)
    hand_jac[..., :3] = 0.0
    hand_jac[..., 3:6] = np.eye(3)
    hands = np.array(self.robot.hand_bodies)
    hand_jac[..., 6:] = (axes[:, None] * self.mask[hands][None, :, :, None]).transpose(0, 1, 3, 2)
    hand_jac *= hand_w[..., None]
    r[:, 3 * k : 3 * k + 6] = (hand_w * err).reshape(t, -1)
    # Sole corners: on the ground in stance (the sole flat). Below the ground they take the stiff
    # weight too (for a flat foot they are the lowest points of its geometry).
    c0 = 3 * k + 6
    corner_z = points[:, self.corner_index, 2]
    contact = targets.contact[:, :, None]
    cw = np.where(corner_z < 0.0, penetration, np.where(contact, w.sole_contact, 0.0))
    r[:, c0 : c0 + 8] = (cw * -corner_z).reshape(t, -1)
    np.multiply(
      jac[:, self.corner_index, 2], cw[..., None], out=jr[:, c0 : c0 + 8].reshape(t, 2, 4, n)
    )
    # Foot heading: the toe-front point ahead of the ankle along the human foot direction.
    ankle_xy = points[:, self.ankle_index, :2]
    toe_target = ankle_xy + self.toe_reach[None, :, None] * targets.toe_directions
    known = (np.abs(targets.toe_directions).sum(-1, keepdims=True) > 0) * w.foot_heading
    toe_xy = points[:, self.toe_index, :2]
    r[:, c0 + 8 : c0 + 12] = (known * (toe_target - toe_xy)).reshape(t, -1)
    toe_jac = jac[:, self.toe_index, :2] - jac[:, self.ankle_index, :2]
    jr[:, c0 + 8 : c0 + 12] = (known[..., None] * toe_jac).reshape(t, -1, n)
    # Ground: the true lowest point of each foot's geometry (a tilted capsule or box edge reaches
    # below the sole rectangle) never below z = 0.
    # Only where it is below the sole rectangle: elsewhere (a box foot not tipped over) it is a
    # sole corner already weighted above, and the duplicate row, switching corner from one step to
    # the next on a flat foot, threw Oli's 05_02 solve off (83 mm key-point error, 22 without).
    lowest_z = points[:, self.lowest_index, 2]
    below = (lowest_z < 0.0) & (lowest_z < corner_z.min(axis=-1) - 1e-4)
    gw = np.where(below, penetration, 0.0)
    r[:, c0 + 12 : rows] = gw * -lowest_z
    jr[:, c0 + 12 : rows] = gw[..., None] * jac[:, self.lowest_index, 2]
    # Terms whose Jacobian is a weighted identity go straight onto the diagonal (`diag_weight`):
    # the base orientation towards the human pelvis, and a weak prior towards q0 (joints the
    # targets leave free, e.g. the head, stay neutral).
    diag = r[:, rows:]
    diag[:, :3] = 0.0
    diag[:, 3:6] = matrix_to_rotvec(targets.pelvis_frames @ np.swapaxes(root_rot, -1, -2))
    diag[:, 6:] = self.q0 - q
    diag *= self.diag_weight
    centre = points[:, self.corner_index].mean(axis=2)
    centre_jac = jac[:, self.corner_index].mean(axis=2)
    return r, jr, centre, centre_jac

  def _velocities(self, state) -> np.ndarray:
    """(T-1, n) per-frame differences of the unknowns (orientation: relative rotation vector)."""
    root_pos, root_rot, q = state
    rot = matrix_to_rotvec(root_rot[1:] @ np.swapaxes(root_rot[:-1], -1, -2))
    return np.concatenate([np.diff(root_pos, axis=0), rot, np.diff(q, axis=0)], axis=1)

  def cost(self, targets: Targets, state) -> float:
    r, _, centre, _ = self._frame_terms(targets, state)
    return self._total_cost(targets, state, r, centre)

  def _total_cost(self, targets, state, r, centre) -> float:
    w = self.weights
    v = self._velocities(state)
    a = np.diff(v, axis=0)
    slide = self._slide_weight(targets)[..., None] * np.diff(centre[..., :2], axis=0)
    return float(
      0.5 * np.sum(r**2)
      + 0.5 * w.velocity**2 * np.sum(v**2)
      + 0.5 * w.acceleration**2 * np.sum(a**2)
      + 0.5 * np.sum(slide**2)
    )

  def _slide_weight(self, targets: Targets) -> np.ndarray:
    both = targets.contact[1:] & targets.contact[:-1]
    return both * self.weights.skating

  # Solve.

  def initial_state(self, targets: Targets):
    t = len(targets.points)
    root_pos = targets.points[:, KEY_POINT_ROLES.index("pelvis")].copy()
    return root_pos, targets.pelvis_frames.copy(), np.tile(self.q0, (t, 1))

  def solve(self, targets: Targets) -> Solution:
    state = self.initial_state(targets)
    if len(state[2]) < 3:
      raise ValueError(f"a clip needs at least 3 frames at the output rate, got {len(state[2])}")
    settings = self.settings
    iterations = 0
    # Coarse to fine in time: the first, large steps from the q0 guess are taken on every
    # `stride`-th frame of each level in COARSE_STRIDES, each level interpolated to the next. A
    # stride of 4 lost fast arm motions (13_26: +5 mm error, +16 rad/s^2 p95 acceleration).
    frames = len(state[2])
    previous = 0
    for stride in COARSE_STRIDES:
      if frames < stride * COARSE_MIN_FRAMES:
        continue
      sub = slice(0, None, stride)
      level_frames = len(range(frames)[sub])
      if previous:
        level_state = _upsample_state(
          state, previous // stride, level_frames, self.lower, self.upper
        )
      else:
        level_state = tuple(x[sub] for x in state)
      state, history = self._coarse(stride)._iterate(
        _subsample_targets(targets, sub),
        level_state,
        settings.max_iterations,
        settings.tolerance,
        patience=settings.coarse_patience,
      )
      iterations += len(history) - 1
      previous = stride
    if previous:
      state = _upsample_state(state, previous, frames, self.lower, self.upper)
    # At full rate, from a good start, the ground is a stiff penalty: a swing foot the human's
    # foot dips with (heel strike, capture drift) is lifted, not the whole body later on.
    stiff = self.weights.ground_penetration * FINE_PENETRATION_GAIN
    state, history = self._iterate(
      targets,
      state,
      settings.max_iterations,
      settings.tolerance,
      stiff,
      FINE_MAX_REJECTED_STEPS,
      FINE_INITIAL_DAMPING,
    )
    iterations += len(history) - 1
    root_pos = self._lift_out_of_ground(state)
    return Solution(root_pos, state[1], state[2], iterations, history)

  def _coarse(self, stride: int) -> Retargeter:
    """The same problem on every `stride`-th frame: rate-dependent weights rescaled."""
    w = self.weights
    weights = replace(
      w,
      velocity=w.velocity / stride,
      acceleration=w.acceleration / stride**2,
      skating=w.skating / stride,
    )
    return Retargeter(self.robot, weights, self.settings)

  def _iterate(
    self,
    targets: Targets,
    state,
    max_iterations: int,
    tolerance: float,
    penetration: float | None = None,
    max_rejected: int = 24,
    damping: float | None = None,
    patience: int = 1,
  ):
    """Levenberg-Marquardt steps from `state`; returns the final state and the cost history.

    An iteration whose step is rejected `max_rejected` times in a row (x10 damping each) ends it,
    and so do `patience` accepted steps in a row that lower the cost by less than `tolerance`."""
    t, n = len(state[2]), self.n
    w = self.weights
    d1 = _difference_gram(t, order=1)
    d2 = _difference_gram(t, order=2)
    layout = _BandedLayout(t, n)
    damping = self.settings.initial_damping if damping is None else damping
    r, jac, centre, centre_jac = self._frame_terms(targets, state, penetration)
    cost = self._total_cost(targets, state, r, centre)
    history = [cost]
    small_steps = 0
    for _ in range(max_iterations):
      # Normal equations: blocks H[t, t] and H[t+1, t] (n x n), and the diagonal of H[t+2, t]
      # (only the acceleration terms reach two frames apart).
      rows = jac.shape[1]
      jac32 = jac.astype(np.float32)
      diag = np.arange(n)
      blocks = [
        (np.swapaxes(jac32, 1, 2) @ jac32).astype(np.float64),
        np.zeros((t - 1, n, n)),
        np.zeros((t - 2, n)),
      ]
      smooth = [w.velocity**2 * d1[k] + w.acceleration**2 * d2[k] for k in range(3)]
      blocks[0][:, diag, diag] += self.diag_weight**2 + smooth[0][:, None]
      blocks[1][:, diag, diag] += smooth[1][:, None]
      blocks[2] += smooth[2][:, None]
      rhs = (np.swapaxes(jac, 1, 2) @ r[:, :rows, None])[..., 0] + self.diag_weight * r[:, rows:]
      v = self._velocities(state)
      rhs -= w.velocity**2 * _difference_transpose(v, 1)
      rhs -= w.acceleration**2 * _difference_transpose(np.diff(v, axis=0), 2)
      # Skating residual s = w (c[t+1] - c[t]) per foot couples frames t and t+1.
      slide_w = self._slide_weight(targets)
      cj = centre_jac[..., :2, :]
      slide = (slide_w[..., None] * np.diff(centre[..., :2], axis=0)).reshape(t - 1, 4, 1)
      a_t = (slide_w[..., None, None] * cj[:-1]).reshape(t - 1, 4, n)
      a_n = (slide_w[..., None, None] * cj[1:]).reshape(t - 1, 4, n)
      a_t_T, a_n_T = np.swapaxes(a_t, 1, 2), np.swapaxes(a_n, 1, 2)
      blocks[0][:-1] += a_t_T @ a_t
      blocks[0][1:] += a_n_T @ a_n
      blocks[1] -= a_n_T @ a_t
      rhs[:-1] += (a_t_T @ slide)[..., 0]
      rhs[1:] -= (a_n_T @ slide)[..., 0]
      _freeze_at_limits(blocks, rhs, state[2], self.lower, self.upper)
      accepted = False
      for _ in range(max_rejected + 1):
        step = layout.solve(blocks, rhs, damping)
        trial = self._apply(state, step)
        r_new, jac_new, centre_new, cj_new = self._frame_terms(targets, trial, penetration)
        new_cost = self._total_cost(targets, trial, r_new, centre_new)
        if new_cost < cost:
          accepted = True
          break
        damping *= 10.0
      if not accepted:
        break
      improvement = (cost - new_cost) / max(cost, 1e-12)
      state, cost = trial, new_cost
      r, jac, centre, centre_jac = r_new, jac_new, centre_new, cj_new
      history.append(cost)
      damping = max(damping / 3.0, 1e-9)
      small_steps = small_steps + 1 if improvement < tolerance else 0
      if small_steps >= patience:
        break
    return state, history

  def _lift_out_of_ground(self, state) -> np.ndarray:
    """Raise the base by a smooth envelope of what the soles still sink below the ground.

    The penetration penalty leaves millimetres where key points pull a foot down; this makes
    "no foot geometry below z = 0" exact without a kink: a max-filter then a box filter of the
    same width never drops below the per-frame depth.
    """
    root_pos, root_rot, q = state
    _, _, points, _, _ = self._evaluate(root_pos, root_rot, q)
    depth = np.maximum(0.0, -points[:, self.lowest_index, 2].min(axis=1))
    if not depth.any():
      return root_pos
    width = 2 * LIFT_HALF_WIDTH_FRAMES + 1
    envelope = uniform_filter1d(
      maximum_filter1d(depth, width, mode="nearest"), width, mode="nearest"
    )
    lifted = root_pos.copy()
    lifted[:, 2] += np.maximum(envelope, depth) + 1e-6
    return lifted

  def _apply(self, state, step: np.ndarray):
    root_pos, root_rot, q = state
    turn = Rotation.from_rotvec(step[:, 3:6]).as_matrix()
    return (
      root_pos + step[:, :3],
      turn @ root_rot,
      np.clip(q + step[:, 6:], self.lower, self.upper),
    )


def _subsample_targets(targets: Targets, frames: slice) -> Targets:
  per_frame = (
    "points",
    "hand_frames",
    "toe_directions",
    "contact",
    "pelvis_frames",
    "ground_shift_m",
  )
  return replace(targets, **{name: getattr(targets, name)[frames] for name in per_frame})


def _upsample_state(state, stride: int, frames: int, lower: np.ndarray, upper: np.ndarray):
  """Interpolate a state known on every `stride`-th frame to all `frames` frames."""
  root_pos, root_rot, q = state
  known = np.arange(len(q)) * stride
  wanted = np.arange(frames)
  last = known[-1]
  # Past the last coarse frame the pose is held (at most stride - 1 frames).
  times = np.minimum(wanted, last)

  def lerp(values: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(times, known, values[:, i]) for i in range(values.shape[1])], 1)

  rot = Slerp(known, Rotation.from_matrix(root_rot))(times).as_matrix()
  return lerp(root_pos), rot, np.clip(lerp(q), lower, upper)


def _difference_gram(t: int, order: int) -> list[np.ndarray]:
  """Diagonals k = 0, 1, 2 of D^T D for the order-1 or order-2 difference operator D on t frames."""
  coeffs = np.array([-1.0, 1.0]) if order == 1 else np.array([1.0, -2.0, 1.0])
  rows = t - order
  diags = [np.zeros(t - k) for k in range(3)]
  for i, ci in enumerate(coeffs):
    for j, cj in enumerate(coeffs):
      k = j - i
      if k >= 0:
        diags[k][i : i + rows] += ci * cj
  return diags


def _difference_transpose(values: np.ndarray, order: int) -> np.ndarray:
  """D^T applied to (t - order, n) differences, giving (t, n)."""
  coeffs = np.array([-1.0, 1.0]) if order == 1 else np.array([1.0, -2.0, 1.0])
  rows, n = values.shape
  out = np.zeros((rows + order, n))
  for i, c in enumerate(coeffs):
    out[i : i + rows] += c * values
  return out


def _freeze_at_limits(blocks, rhs, q, lower, upper) -> None:
  """Active set: a joint at a bound whose descent direction points out of the range sits out the
  step (its rows and columns become identity), so the other unknowns do not count on it moving."""
  n_root = 6
  rq = rhs[:, n_root:]
  frozen_q = ((q <= lower + 1e-9) & (rq < 0)) | ((q >= upper - 1e-9) & (rq > 0))
  if not frozen_q.any():
    return
  frozen = np.zeros(rhs.shape, dtype=bool)
  frozen[:, n_root:] = frozen_q
  rhs[frozen] = 0.0
  keep = ~frozen
  blocks[0] *= keep[:, :, None] & keep[:, None, :]
  t_idx, d_idx = np.nonzero(frozen)
  blocks[0][t_idx, d_idx, d_idx] = 1.0
  blocks[1] *= keep[1:, :, None] & keep[:-1, None, :]
  blocks[2] *= keep[2:] & keep[:-2]


class _BandedLayout:
  """Where the lower blocks H[t+k, t] (k = 0, 1, 2) of a (t*n)^2 matrix go in LAPACK band storage.

  Blocks H[t+2, t] hold only the (diagonal) acceleration terms, so the lower bandwidth is 2n
  rather than 3n - 1; that halves the factorisation cost.
  """

  def __init__(self, t: int, n: int) -> None:
    self.t, self.n = t, n
    self.bandwidth = 2 * n
    size = t * n
    a, b = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    self.keep = [a >= b, np.ones((n, n), dtype=bool), a == b]
    self.kept = [np.flatnonzero(keep) for keep in self.keep]
    """Flat indices of the stored entries of each n x n block (integer gathers beat masks)."""
    self.flat = []
    for k, keep in enumerate(self.keep):
      frames = np.arange(t - k)[:, None]
      rows = (k * n + a - b)[keep][None]
      cols = frames * n + b[keep][None]
      self.flat.append((rows * size + cols).ravel())
    self.diagonal = (np.arange(size)).astype(np.int64)

  def solve(self, blocks: list[np.ndarray], rhs: np.ndarray, damping: float) -> np.ndarray:
    """Solve (H + damping * diag(H)) x = rhs."""
    size = self.t * self.n
    # Single precision: the factorisation is the largest cost, and an LM step needs no more (the
    # cost that accepts or rejects it is evaluated in double precision).
    ab = np.zeros((self.bandwidth + 1) * size, dtype=np.float32)
    for k, block in enumerate(blocks):
      # blocks[2] comes as its diagonal only (t - 2, n).
      values = block if block.ndim == 2 else block.reshape(len(block), -1)[:, self.kept[k]]
      ab[self.flat[k]] = values.ravel()
    ab[self.diagonal] *= 1.0 + damping
    ab[self.diagonal] += damping * 1e-6
    ab = ab.reshape(self.bandwidth + 1, size)
    step = scipy.linalg.solveh_banded(
      ab, rhs.reshape(-1).astype(np.float32), lower=True, check_finite=False
    )
    return step.astype(np.float64).reshape(self.t, self.n)
