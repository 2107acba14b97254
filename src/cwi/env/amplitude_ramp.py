"""A curriculum of the CPU recipe (ours, not the paper's): M_u's arm motion brought in gradually.

Every env's upper reference is its M_u frame scaled about the nominal pose,
q_ref = q0 + a (q_M_u - q0) and dq_ref = a dq_M_u, with the robot's forward kinematics of q_ref
as the K_u link poses, keypoints and hand keypoints (`UpperTargetKinematics`). At a = 1 the
frames are the library's own, unchanged: the paper's reference. Episodes that start from the data
start with the arms at the scaled frame too.

The amplitude a starts at `initial_amplitude` and moves by `step` once every `interval_s` of env
time, on how long the episodes that ended in that interval lasted (falls and time-outs alike;
not an env's first after a start or resume, whose length rsl_rl drew at random, and none in the
first episode length after it, when only short episodes can have ended):
up when their mean is at least `up_s`, down when it is below `down_s`, capped to [0, 1]. So the
arms move more while the legs keep the robot up and less when it falls. This is the stage after
`--upper-reference nominal` (a = 0 held): docs/cpu_recipe.md.

Each process of a torchrun keeps its own amplitude, from its own envs' episodes (a collective here
could deadlock: the ranks reset at different steps); rank 0's is saved in the checkpoint and
restored to every rank by `--resume`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
from mjlab.managers.curriculum_manager import CurriculumTermCfg

from cwi.env.commands import UPPER_COMMAND, UpperReferenceCommand, UpperReferenceCommandCfg
from cwi.env.random_reference import UpperTargetKinematics

if TYPE_CHECKING:
  from mjlab.envs import ManagerBasedRlEnv, ManagerBasedRlEnvCfg

CURRICULUM_TERM = "upper_amplitude"
AMPLITUDE_STEP = 0.05
UP_S = 5.0
"""Widen when the episodes that ended lasted this long on average (the legs-first teacher's
training episodes last 6-7 s with still arms, 1.7 s with M_u's: docs/cpu_recipe.md section 13)."""
DOWN_S = 3.0
INTERVAL_S = 5.0


class AmplitudeRampCommand(UpperReferenceCommand):
  """The M_u upper reference scaled about q0 by `amplitude` (module docstring); `state_dict`
  keeps the ramp's state in every checkpoint (`cwi.learning.runner.CwiRunner`)."""

  cfg: AmplitudeRampCommandCfg

  def __init__(self, cfg: AmplitudeRampCommandCfg, env: ManagerBasedRlEnv) -> None:
    if cfg.source != "m_u":
      raise ValueError(f"the amplitude ramp scales M_u's references, not source {cfg.source!r}")
    check_amplitude(cfg.initial_amplitude, "AmplitudeRampCommandCfg.initial_amplitude")
    self.amplitude = cfg.initial_amplitude
    # Before the base class's constructor, which computes the first frames.
    self.fk = UpperTargetKinematics(cfg.robot, env.device)
    self.last_check = 0
    self.ended_episodes = 0
    self.ended_steps = 0
    super().__init__(cfg, env)
    self.episode_counted = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
    """Per env: whether its episodes count. Not an env's first since this command was built:
    training starts (and resumes) with random episode lengths (rsl_rl's init_at_random_ep_len)."""
    self.started_at: int | None = None
    """The env step of the curriculum's first call in this process or since a resume; nothing
    counts for one episode length after it, while only episodes shorter than the time since then
    can have ended."""

  def _frames(self) -> dict[str, torch.Tensor]:
    frames = super()._frames()
    if self.amplitude >= 1.0:
      return frames
    q0, a = self.fk.upper_q0, self.amplitude
    scaled = self.fk.fields(q0 + a * (frames["joint_pos"] - q0), a * frames["joint_vel"])
    return frames | scaled

  def state_dict(self) -> dict[str, float]:
    return {
      "amplitude": self.amplitude,
      "last_check": self.last_check,
      "ended_episodes": self.ended_episodes,
      "ended_steps": self.ended_steps,
    }

  def load_state_dict(self, state: dict[str, float]) -> None:
    # A resume: the runner restores the env's step counter with this state, so the wait for one
    # episode length starts again at the next call, from the restored counter.
    self.started_at = None
    self.last_check = int(state["last_check"])
    self.ended_episodes = int(state["ended_episodes"])
    self.ended_steps = int(state["ended_steps"])
    self.set_amplitude(float(state["amplitude"]), "checkpoint field 'amplitude'")

  def set_amplitude(self, value: float, where: str = "amplitude") -> None:
    """Scale the references from now on (the current frames too)."""
    self.amplitude = check_amplitude(value, where)
    self.ref = self._frames()


@dataclass(kw_only=True)
class AmplitudeRampCommandCfg(UpperReferenceCommandCfg):
  initial_amplitude: float = 0.0

  def build(self, env: ManagerBasedRlEnv) -> AmplitudeRampCommand:
    return AmplitudeRampCommand(self, env)


def check_amplitude(value: float, where: str) -> float:
  if not 0.0 <= value <= 1.0:
    raise ValueError(f"{where}: {value}, expected an amplitude in [0, 1]")
  return value


def next_amplitude(
  amplitude: float, mean_episode_s: float, up_s: float, down_s: float, step: float
) -> float:
  """+step when the episodes lasted at least `up_s`, -step below `down_s`, within [0, 1]."""
  if mean_episode_s >= up_s:
    return min(amplitude + step, 1.0)
  if mean_episode_s < down_s:
    return max(amplitude - step, 0.0)
  return amplitude


def upper_amplitude_curriculum(
  env: ManagerBasedRlEnv,
  env_ids: torch.Tensor | slice,
  up_s: float = UP_S,
  down_s: float = DOWN_S,
  step: float = AMPLITUDE_STEP,
  interval_s: float = INTERVAL_S,
) -> dict[str, float]:
  """Curriculum term (runs at every reset, before the episode counters are cleared): counts the
  episodes ending now, and once per `interval_s` moves the amplitude (`next_amplitude`) on their
  mean length. Returns what mjlab logs under Curriculum/upper_amplitude/."""
  term = env.command_manager.get_term(UPPER_COMMAND)
  if not isinstance(term, AmplitudeRampCommand):
    raise TypeError(
      f"the amplitude ramp needs commands[{UPPER_COMMAND!r}] to be an AmplitudeRampCommandCfg, "
      f"got {type(term).__name__}"
    )
  if term.started_at is None:
    term.started_at = env.common_step_counter
  ids = torch.arange(env.num_envs, device=env.device)[env_ids]
  lengths = env.episode_length_buf[ids]
  ended = lengths > 0  # The env's own first reset ends no episode.
  counted = lengths[ended & term.episode_counted[ids]]
  # Marked in the wait too: every env ends its first episode within it, so all of them count
  # after it (marked only after it, the long-lived envs would be missing from the next
  # intervals, whose mean would then be of the short episodes alone).
  term.episode_counted[ids[ended]] = True
  if env.common_step_counter - term.started_at < env.max_episode_length:
    return {"amplitude": term.amplitude}
  term.ended_episodes += int(counted.numel())
  term.ended_steps += int(counted.sum())
  interval = max(1, round(interval_s / env.step_dt))
  if env.common_step_counter - term.last_check >= interval and term.ended_episodes > 0:
    mean_s = term.ended_steps / term.ended_episodes * env.step_dt
    new = next_amplitude(term.amplitude, mean_s, up_s, down_s, step)
    term.last_check = env.common_step_counter
    term.ended_episodes = term.ended_steps = 0
    if new != term.amplitude:
      term.set_amplitude(new)
  return {"amplitude": term.amplitude}


def use_amplitude_ramp(env_cfg: ManagerBasedRlEnvCfg, initial_amplitude: float) -> None:
  """In place: the upper reference on `AmplitudeRampCommand`, starting at `initial_amplitude`,
  and the curriculum term that moves it."""
  upper = env_cfg.commands[UPPER_COMMAND]
  if type(upper) is not UpperReferenceCommandCfg or upper.source != "m_u":
    raise ValueError(
      "the amplitude ramp scales CWI's M_u reference; this env's upper command is a "
      f"{type(upper).__name__} with source {getattr(upper, 'source', None)!r}"
    )
  fields = {f.name: getattr(upper, f.name) for f in dataclasses.fields(upper) if f.init}
  env_cfg.commands[UPPER_COMMAND] = AmplitudeRampCommandCfg(
    **fields, initial_amplitude=check_amplitude(initial_amplitude, "--upper-amplitude")
  )
  env_cfg.curriculum[CURRICULUM_TERM] = CurriculumTermCfg(func=upper_amplitude_curriculum)
