"""The CWI env's terms as mjlab functions, split by kind as mjlab's `mdp/` is: robot-side
quantities (`quantities`: in the frames the datasets use), `observations`, `rewards`,
`terminations` and `metrics`. Reward kernels and weights live in `cwi.env.rewards`; the cfg that
wires these up is `cwi.tasks.env_cfg`, which reads them by name from this package.
"""

from cwi.env.mdp.metrics import (
  hand_position_error,
  hand_rotation_error,
  head_error,
  height_error,
  lin_vel_error,
  upper_rotation_error,
  yaw_rate_error,
)
from cwi.env.mdp.observations import (
  amp_condition,
  base_height_obs,
  upper_reference_hands,
  upper_reference_joints,
)
from cwi.env.mdp.quantities import (
  base_height,
  hand_frames_b,
  hand_frames_from_keypoints,
  hand_keypoints_b,
  heading_frame_lin_vel_xy,
  id_list,
  kabsch_rotation,
  links_b,
  robot_of,
  rotation_angle,
  upper_keypoints_b,
  upper_reference,
)
from cwi.env.mdp.rewards import (
  action_rate_l2_slice,
  ang_vel_z_term,
  base_height_term,
  head_error_sq,
  lin_vel_xy_term,
  tri_keypoint_term,
  upper_dof_pos_term,
)
from cwi.env.mdp.terminations import (
  fall,
  upper_far,
  upper_position_error,
)

__all__ = [
  "action_rate_l2_slice",
  "amp_condition",
  "ang_vel_z_term",
  "base_height",
  "base_height_obs",
  "base_height_term",
  "fall",
  "hand_frames_b",
  "hand_frames_from_keypoints",
  "hand_keypoints_b",
  "hand_position_error",
  "hand_rotation_error",
  "head_error",
  "head_error_sq",
  "heading_frame_lin_vel_xy",
  "height_error",
  "id_list",
  "kabsch_rotation",
  "lin_vel_error",
  "lin_vel_xy_term",
  "links_b",
  "robot_of",
  "rotation_angle",
  "tri_keypoint_term",
  "upper_dof_pos_term",
  "upper_far",
  "upper_keypoints_b",
  "upper_position_error",
  "upper_reference",
  "upper_reference_hands",
  "upper_reference_joints",
  "upper_rotation_error",
  "yaw_rate_error",
]
