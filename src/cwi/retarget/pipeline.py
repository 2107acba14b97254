"""Human clip -> `RobotClip`: trim capture glitches, resample, build targets, solve, measure."""

from __future__ import annotations

from dataclasses import asdict, replace

import numpy as np

from cwi.motion.human import HumanMotion, MotionFormatError
from cwi.retarget.clip import RobotClip
from cwi.retarget.robot_points import KEY_POINT_ROLES, RobotPoints
from cwi.retarget.solver import Retargeter, RetargetWeights, SolverSettings
from cwi.retarget.targets import Targets, build_targets, longest_continuous_span
from cwi.robots import get_robot

OUTPUT_FPS = 50.0
MIN_OUTPUT_FRAMES = 10


class RetargetPipeline:
  """Everything needed to retarget clips to one robot; build once, reuse for many clips."""

  def __init__(
    self,
    robot: str,
    fps: float = OUTPUT_FPS,
    weights: RetargetWeights | None = None,
    settings: SolverSettings | None = None,
  ) -> None:
    self.robot_name = robot
    self.fps = fps
    self.points = RobotPoints(get_robot(robot))
    self.solver = Retargeter(self.points, weights, settings)

  def retarget(self, motion: HumanMotion) -> RobotClip:
    where = motion.source.get("path", motion.name)
    start, stop = longest_continuous_span(motion)
    if stop - start < 2:
      raise MotionFormatError(f"{where}: positions: no two consecutive frames without a glitch")
    kept = replace(
      motion, positions=motion.positions[start:stop], rotations=motion.rotations[start:stop]
    )
    resampled = kept.resample(self.fps)
    if resampled.num_frames < MIN_OUTPUT_FRAMES:
      raise MotionFormatError(
        f"{where}: too short: {resampled.num_frames} frames at {self.fps:g} Hz after trimming, "
        f"expected at least {MIN_OUTPUT_FRAMES}"
      )
    targets = build_targets(resampled, self.points)
    solution = self.solver.solve(targets)
    body_pos, body_rot = self.points.forward(
      solution.root_pos, solution.root_rot, solution.joint_pos
    )
    solved = {"joint_pos": solution.joint_pos, "body_pos_w": body_pos, "body_rot_w": body_rot}
    for label, array in solved.items():
      if not np.all(np.isfinite(array)):
        raise MotionFormatError(
          f"{where}: retargeting gave NaN or infinite {label}; expected finite values (are the "
          f"input's positions sound?)"
        )
    quality = self.quality(targets, solution.root_pos, solution.root_rot, solution.joint_pos)
    quality.update(
      source_frames=int(motion.num_frames),
      dropped_source_frames=int(motion.num_frames - (stop - start)),
      solver_iterations=int(solution.iterations),
    )
    kin = self.points.kinematics
    meta = {
      "source": {k: v for k, v in motion.source.items()},
      "robot": self.robot_name,
      "fps": self.fps,
      "kept_source_frames": [start, stop],
      "scales": targets.scales,
      "pelvis_tilt_correction_deg": float(np.degrees(targets.pelvis_tilt_correction_rad)),
      "weights": asdict(self.solver.weights),
    }
    return RobotClip(
      fps=self.fps,
      joint_names=kin.joint_names,
      body_names=kin.body_names,
      joint_pos=solution.joint_pos,
      body_pos_w=body_pos,
      body_rot_w=body_rot,
      contact=targets.contact,
      key_point_names=KEY_POINT_ROLES,
      target_points=targets.points,
      meta=meta,
      quality=quality,
    )

  def quality(self, targets: Targets, root_pos, root_rot, joint_pos) -> dict[str, float]:
    """The figures every clip reports (see docs/retargeting.md)."""
    s = self.solver
    _, _, points, _, _ = s._evaluate(root_pos, root_rot, joint_pos)
    error = np.linalg.norm(points[:, : s.num_key] - targets.points, axis=-1) * 1000.0
    kin = self.points.kinematics
    lower, upper = kin.joint_lower, kin.joint_upper
    violations = int(np.sum((joint_pos < lower) | (joint_pos > upper)))
    acc = np.abs(np.diff(joint_pos, n=2, axis=0)) * self.fps**2
    corners_z = points[:, s.corner_index, 2]
    lowest = corners_z.min(axis=-1)
    contact = targets.contact
    centre = points[:, s.corner_index].mean(axis=2)[..., :2]
    both = contact[1:] & contact[:-1]
    slide = np.linalg.norm(np.diff(centre, axis=0), axis=-1)[both] * 1000.0
    stance = np.abs(lowest[contact]) * 1000.0
    return {
      "frames": len(joint_pos),
      "duration_s": float((len(joint_pos) - 1) / self.fps),
      "key_error_mean_mm": float(error.mean()),
      "key_error_max_mm": float(error.max()),
      "joint_limit_violations": violations,
      "joint_acc_p95": float(np.percentile(acc, 95)),
      "joint_acc_max": float(acc.max()),
      # The true lowest point of the feet's collision geometry, not the sole rectangle.
      "foot_penetration_mm": float(max(0.0, -points[:, s.lowest_index, 2].min()) * 1000.0),
      "stance_sole_height_mean_mm": float(stance.mean()) if stance.size else 0.0,
      "stance_sole_height_max_mm": float(stance.max()) if stance.size else 0.0,
      "foot_skating_mm_per_step": float(slide.mean()) if slide.size else 0.0,
      "contact_fraction": float(contact.mean()),
    }
