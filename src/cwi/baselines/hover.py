"""HOVER*: a full-body imitation teacher distilled DAgger-style into a command-masked student.

The paper (Sec. IV-B): "a teacher policy with privileged full-body state tracks MoCap, distilled
into a DAgger-style student that consumes a 25-step proprioceptive history; we follow the
original per-episode Bernoulli(0.5) mode x sparsity command masking applied separately to upper
and lower body, with action-MSE as the distillation objective." Observations, reward terms and
weights, PD gains are CWI's; what HOVER* changes (`configure_env`, `configure_agent`):

Teacher (and the teacher / critic groups of the student's env, so the teacher checkpoint runs
there). The M_u clips are full-body retargeted clips, and in a clip episode the teacher tracks
all of it: its locomotion goal g_l is the clip's own base motion at the current frame
(`base_state`: v_x, v_y, yaw rate, height, clamped to the command box), the episode starts from
the clip's lower body (legs, base height and velocity, upright base: `cwi.env.resets`), its
observation gets the lower joint reference (`lower_joint_pos`, a format-2 M_u feature) and a leg
tracking reward `lower_dof_pos` of the same form and weight as the upper DoF term
(exp(-|q_l - q_l^ref|^2 / sigma_q^2), weight 2.0, in the loco group) applies.

Goal mix (ours, for a fair comparison): HOVER* is evaluated, like every method, on goals uniform
in the command box, which MoCap base motion covers only in part. So both stages train on both:
per episode, with probability `REFERENCE_SHARE` a clip episode as above, otherwise a box goal as
CWI's (start from M_l, no leg reference: the leg inputs are zeros, the leg reward is off, the
student's lower joint mode is masked; `LocomotionCommandCfg.source="mixed"`). The teacher and
critic see which kind the episode is (`reference_goal`, one bit). `REFERENCE_SHARE = 1` is the
paper's setting, where HOVER* meets the box goals only in evaluation ("base commands beyond its
training distribution").

Student. Proprioception with a 25-frame history (CWI's student: 10) and HOVER's masked command:
[hand keypoints (18), upper joint reference (17), g_l (4), lower joint reference (12)] times the
per-episode masks of `cwi.env.masks` (plus the mask bits as inputs); the neck command stays as
in every student. Distillation is pure BC with a constant lambda = 1 and no RL term: the student
acts, the teacher's actions at the student's states are the labels, i.e. DAgger with the action
MSE. The student samples from its Gaussian, whose std gets no gradient without the RL term, so
it starts (and stays) at `DAGGER_ACTION_STD` (ours: HOVER's student acts on its own outputs).

Both stages: one critic on the summed rewards and no AMP (HOVER has neither). The student's
critic gets no gradient (rl_coef 0); it is started from the teacher's as in CWI's runs.

Evaluation (`training=False`): the shared protocol's uniform goals (which the box-goal half of
its training episodes covers) and the deployable mask (both hands'
keypoints and g_l on, joint references off; the upper joint references on for the student-joint
variant), so HOVER* is scored on the inputs every other student gets.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from mjlab.managers.observation_manager import ObservationTermCfg
from mjlab.managers.scene_entity_config import SceneEntityCfg

from cwi.env import rewards as cwi_rewards
from cwi.env.commands import (
  LOCO_COMMAND,
  UPPER_COMMAND,
  LocomotionCommand,
  LocomotionCommandCfg,
  UpperReferenceCommand,
  UpperReferenceCommandCfg,
  command_cfg,
  command_tensor,
  command_term,
)
from cwi.env.grouped import GroupedRewardTermCfg
from cwi.env.masks import MASK_COMMAND, CommandMask, CommandMaskCfg
from cwi.robots import get_robot
from cwi.tasks.env_cfg import proprio_terms

if TYPE_CHECKING:
  from mjlab.envs import ManagerBasedRlEnv, ManagerBasedRlEnvCfg

HOVER_HISTORY = 25
"""Proprioceptive frames of HOVER*'s student (the paper)."""
DAGGER_ACTION_STD = 0.05
"""The student's action std in its rollouts (ours; see the module docstring)."""
LOWER_DOF_TERM = "lower_dof_pos"
LOWER_REFERENCE_TERM = "lower_joint_reference"
REFERENCE_GOAL_TERM = "reference_goal"
REFERENCE_SHARE = 0.5
"""Share of training episodes whose goal and start are the clip's (ours; the rest: box goals)."""
STUDENT_GROUPS = ("student", "student_joint")
MASKED_COMMAND_TERM = "masked_command"
MASK_TERM = "command_mask"


def _upper(env: ManagerBasedRlEnv) -> UpperReferenceCommand:
  return command_term(env, UPPER_COMMAND, UpperReferenceCommand)


def _follows(env: ManagerBasedRlEnv) -> torch.Tensor:
  """(N,) float: 1 where the episode tracks its clip's lower body, 0 for a box goal."""
  return command_term(env, LOCO_COMMAND, LocomotionCommand).follows_reference.float()


# Observation and reward terms.


def lower_joint_reference(env: ManagerBasedRlEnv) -> torch.Tensor:
  """(N, len(lower_joints)) the reference clip's leg joint angles at the current frame in a clip
  episode, zeros in a box-goal episode (the legs have no reference there)."""
  return _upper(env).ref["lower_joint_pos"] * _follows(env)[:, None]


def reference_goal(env: ManagerBasedRlEnv) -> torch.Tensor:
  """(N, 1) the episode kind: 1 clip episode, 0 box goal."""
  return _follows(env)[:, None]


def masked_command(env: ManagerBasedRlEnv) -> torch.Tensor:
  """(N, 18 + 17 + 4 + 12 on Oli) HOVER's command vector times the episode's masks."""
  upper = _upper(env)
  mask = command_term(env, MASK_COMMAND, CommandMask)
  full = torch.cat(
    [
      upper.hand_keypoints,
      upper.joint_pos,
      command_tensor(env, LOCO_COMMAND),
      upper.ref["lower_joint_pos"],
    ],
    dim=-1,
  )
  return full * mask.value_mask


def command_mask(env: ManagerBasedRlEnv) -> torch.Tensor:
  """(N, M) the mask bits themselves (which commands are real and which are zeroed)."""
  return command_tensor(env, MASK_COMMAND)


def lower_dof_pos_term(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg) -> torch.Tensor:
  """exp(-|q_l - q_l^ref|^2 / sigma_q^2): the upper DoF kernel on the legs, in clip episodes."""
  q = env.scene["robot"].data.joint_pos[:, asset_cfg.joint_ids]
  return cwi_rewards.upper_dof_pos_reward(q, _upper(env).ref["lower_joint_pos"]) * _follows(env)


# The method's hooks.


def configure_env(env_cfg: ManagerBasedRlEnvCfg, stage: str, training: bool) -> None:
  """HOVER*'s changes to a CWI task cfg, in place (see the module docstring)."""
  if stage not in ("teacher", "student"):
    raise ValueError(f"HOVER* stage must be 'teacher' or 'student', got {stage!r}")
  upper = command_cfg(env_cfg.commands, UPPER_COMMAND, UpperReferenceCommandCfg)
  spec = get_robot(upper.robot)
  upper.full_body = True
  if training:
    loco = command_cfg(env_cfg.commands, LOCO_COMMAND, LocomotionCommandCfg)
    loco.source, loco.reference_share = "mixed", REFERENCE_SHARE
  for name in ("teacher", "critic"):
    terms = env_cfg.observations[name].terms
    terms[LOWER_REFERENCE_TERM] = ObservationTermCfg(func=lower_joint_reference)
    terms[REFERENCE_GOAL_TERM] = ObservationTermCfg(func=reference_goal)
  weight = {t.name: t.weight for t in cwi_rewards.PAPER_REWARD_TERMS}["upper_dof_pos"]
  env_cfg.rewards[LOWER_DOF_TERM] = GroupedRewardTermCfg(
    func=lower_dof_pos_term,
    weight=weight,
    group="loco",
    params={
      "asset_cfg": SceneEntityCfg("robot", joint_names=spec.lower_joints, preserve_order=True)
    },
  )
  groups = [g for g in STUDENT_GROUPS if g in env_cfg.observations]
  if stage == "student" and groups:
    if len(groups) > 1:
      raise ValueError(f"a HOVER* student env has one student group, found {groups}")
    _student_interface(env_cfg, groups[0], upper.robot, training)


def _student_interface(
  env_cfg: ManagerBasedRlEnvCfg, group_name: str, robot: str, training: bool
) -> None:
  """The student group: 25-frame proprioception, the masked command and its bits, the neck."""
  group = env_cfg.observations[group_name]
  proprio = {}
  for name in proprio_terms(get_robot(robot)):
    # The existing term cfgs keep the noise and delay randomisation put on them.
    term = group.terms[name]
    term.history_length = HOVER_HISTORY
    proprio[name] = term
  rest = {k: v for k, v in group.terms.items() if k == "head_command"}
  group.terms = {
    **proprio,
    MASKED_COMMAND_TERM: ObservationTermCfg(func=masked_command),
    MASK_TERM: ObservationTermCfg(func=command_mask),
    **rest,
  }
  mask = CommandMaskCfg(robot=robot, training=training, upper_joints=group_name == "student_joint")
  # The upper reference stays last (its reset reads the other commands).
  commands = {k: v for k, v in env_cfg.commands.items() if k != UPPER_COMMAND}
  env_cfg.commands = {
    **commands,
    MASK_COMMAND: mask,
    UPPER_COMMAND: env_cfg.commands[UPPER_COMMAND],
  }


def configure_agent(runner_cfg: dict, stage: str) -> None:
  """The student's rollout action std (see `DAGGER_ACTION_STD`)."""
  if stage == "student":
    dist = runner_cfg["actor"].get("distribution_cfg")
    if dist is not None:
      runner_cfg["actor"]["distribution_cfg"] = {**dist, "init_std": DAGGER_ACTION_STD}
