"""HOVER*'s command masks: which parts of the full-body command a student sees in an episode.

HOVER trains one student for every command interface by hiding parts of its command per episode:
a mode mask picks command modes, a sparsity mask hides elements within a mode, both Bernoulli(0.5),
drawn separately for the upper and the lower body. Here the command elements, in order:

  upper  keypoints  2 hands (the hand keypoint triple of each hand, 9 values each)
         joints     one per upper joint (17 on Oli)
  lower  root       v_x, v_y, yaw rate, base height of g_l (4, one element each)
         joints     one per lower joint (12 on Oli)

`command` (N, M) is one bit per element (M = 35 on Oli): mode bit x sparsity bit, drawn at every
reset and constant within the episode. A body half whose two mode bits both come out 0 has them
redrawn until one is on (so its mode pattern is uniform over the three with a mode on), so every
episode commands both halves; the mode bits' marginal is then 2/3, the sparsity bits'
1/2. A mode that is on may still have all its elements hidden by sparsity (the two hands: 1/4):
as in HOVER, the student then gets no command for that mode. Choices of ours where HOVER is not
specific: the root command's elements are its four components, and the redraw rule above. In an
episode whose goal is not its clip's (HOVER*'s box-goal episodes, `LocomotionCommand.
follows_reference` False) the legs have no reference: its lower joint mode is off and its root
mode on (its sparsity bits as drawn).

With `training=False` the masks are the deployable interface, the same for every env and episode:
both hands' keypoints and the whole root command on, every joint reference off (`upper_joints`
also turns the upper joint references on: the student-joint comparison interface).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
from mjlab.managers.command_manager import CommandTerm, CommandTermCfg

from cwi.env.commands import LOCO_COMMAND, LocomotionCommand, command_term
from cwi.robots import get_robot

if TYPE_CHECKING:
  from mjlab.envs import ManagerBasedRlEnv

MASK_COMMAND = "hover_mask"
HAND_VALUES = 9
"""Values per hand element (its keypoint triple)."""
ROOT_ELEMENTS = 4
"""g_l = [v_x, v_y, yaw rate, base height], one element each."""
BODY_MODES = {"upper": ("keypoints", "joints"), "lower": ("root", "joints")}


@dataclass(frozen=True)
class MaskLayout:
  """Where each mode's element bits lie in the mask vector, and how many command values each
  element covers (`values`)."""

  sizes: tuple[tuple[str, str, int, int], ...]
  """(half, mode, elements, values per element), in mask order."""

  @staticmethod
  def for_robot(robot: str) -> MaskLayout:
    spec = get_robot(robot)
    return MaskLayout(
      (
        ("upper", "keypoints", 2, HAND_VALUES),
        ("upper", "joints", len(spec.upper_joints), 1),
        ("lower", "root", ROOT_ELEMENTS, 1),
        ("lower", "joints", len(spec.lower_joints), 1),
      )
    )

  @property
  def num_bits(self) -> int:
    return sum(n for _, _, n, _ in self.sizes)

  def slices(self) -> dict[tuple[str, str], slice]:
    """(half, mode) -> its bits in the mask vector."""
    out, start = {}, 0
    for half, mode, n, _ in self.sizes:
      out[half, mode] = slice(start, start + n)
      start += n
    return out

  def repeats(self) -> torch.Tensor:
    """(M,) command values per mask bit, to expand bits to the command vector."""
    return torch.tensor([v for _, _, n, v in self.sizes for _ in range(n)], dtype=torch.long)


def draw_masks(
  num: int,
  layout: MaskLayout,
  mode_prob: float = 0.5,
  element_prob: float = 0.5,
  generator: torch.Generator | None = None,
  lower_joints: torch.Tensor | None = None,
) -> torch.Tensor:
  """(num, M) float 0/1 masks: per body half, mode bits ~ Bernoulli(mode_prob) conditioned on at
  least one on, times per-element sparsity bits ~ Bernoulli(element_prob). `lower_joints` (num,)
  bool: where False, the lower joint mode is off and the root mode on."""
  for name, p in (("mode_prob", mode_prob), ("element_prob", element_prob)):
    if not 0.0 < p <= 1.0:
      raise ValueError(f"CommandMaskCfg.{name} must be in (0, 1], got {p}")
  mask = (torch.rand(num, layout.num_bits, generator=generator) < element_prob).float()
  where = layout.slices()
  for half, modes in BODY_MODES.items():
    # Rejection sampling: redraw only the rows still all-off (4/3 draws per row at p = 0.5).
    on = torch.rand(num, len(modes), generator=generator) < mode_prob
    while (empty := ~on.any(dim=-1)).any():
      on[empty] = torch.rand(int(empty.sum()), len(modes), generator=generator) < mode_prob
    if half == "lower" and lower_joints is not None:
      no_legs = ~lower_joints.cpu()
      on[no_legs, modes.index("joints")] = False
      on[no_legs, modes.index("root")] = True
    for k, mode in enumerate(modes):
      mask[:, where[half, mode]] *= on[:, k : k + 1].float()
  return mask


def deploy_masks(num: int, layout: MaskLayout, upper_joints: bool = False) -> torch.Tensor:
  """(num, M) the fixed evaluation / deployment masks (see the module docstring)."""
  mask = torch.zeros(num, layout.num_bits)
  where = layout.slices()
  mask[:, where["upper", "keypoints"]] = 1.0
  mask[:, where["lower", "root"]] = 1.0
  if upper_joints:
    mask[:, where["upper", "joints"]] = 1.0
  return mask


class CommandMask(CommandTerm):
  """The mask bits (N, M) of every env, drawn at reset (training) or fixed (evaluation)."""

  cfg: CommandMaskCfg

  def __init__(self, cfg: CommandMaskCfg, env: ManagerBasedRlEnv) -> None:
    super().__init__(cfg, env)
    self.layout = MaskLayout.for_robot(cfg.robot)
    self.mask = deploy_masks(self.num_envs, self.layout, cfg.upper_joints).to(self.device)
    self.repeats = self.layout.repeats().to(self.device)

  @property
  def command(self) -> torch.Tensor:
    return self.mask

  @property
  def value_mask(self) -> torch.Tensor:
    """(N, sum of values) the bits expanded to the masked command vector's entries."""
    return torch.repeat_interleave(self.mask, self.repeats, dim=1)

  def _update_metrics(self) -> None:
    pass

  def _resample_command(self, env_ids: torch.Tensor) -> None:
    if not self.cfg.training:
      return  # Fixed interface: set once in __init__.
    loco = command_term(self._env, LOCO_COMMAND, LocomotionCommand)
    drawn = draw_masks(
      len(env_ids),
      self.layout,
      self.cfg.mode_prob,
      self.cfg.element_prob,
      lower_joints=loco.follows_reference[env_ids],
    )
    self.mask[env_ids] = drawn.to(self.device)

  def _update_command(self, env_ids: torch.Tensor | None) -> None:
    del env_ids  # Constant within the episode.


@dataclass(kw_only=True)
class CommandMaskCfg(CommandTermCfg):
  robot: str
  training: bool = True
  """True: random masks per episode; False: the fixed deployable interface."""
  mode_prob: float = 0.5
  element_prob: float = 0.5
  upper_joints: bool = False
  """Evaluation only: also show the upper joint references (the student-joint interface)."""
  # Drawn at episode start only (per-episode masks).
  resampling_time_range: tuple[float, float] = (1.0e9, 1.0e9)

  def build(self, env: ManagerBasedRlEnv) -> CommandMask:
    return CommandMask(self, env)
