"""Building a multi-critic learner from rsl_rl's dict cfg and the env: the models, the grouped
storage, the discriminators on the env's M_l libraries, and for distillation the frozen teacher
from its checkpoint. The algorithm classes call it from their `construct_algorithm` (what rsl_rl's
runner calls), naming themselves; this module knows no algorithm class (no import cycle)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any, Protocol, TypeVar, get_args, runtime_checkable

from rsl_rl.algorithms import PPO
from rsl_rl.env import VecEnv
from rsl_rl.models import MLPModel
from rsl_rl.utils import resolve_callable, resolve_obs_groups
from tensordict import TensorDict

from cwi.checkpoints import load_checkpoint, one_line, printable
from cwi.learning.bc import BcSchedule
from cwi.learning.config import (
  AMP_OBS,
  CWI_FIELDS,
  TEACHER_OBS_SET,
  AmpCfg,
  CwiLearnerCfg,
  active_reward_groups,
)
from cwi.learning.discriminator import AmpStyle
from cwi.learning.options import TeacherDiscriminators
from cwi.learning.reference_bc import ReferenceUpperActions
from cwi.learning.storage import GroupedRolloutStorage

# Bound by rsl_rl's PPO, not our MultiCriticPPO: mc_ppo imports this module (no cycle).
A = TypeVar("A", bound=PPO)

TEACHER_DISCRIMINATORS = get_args(TeacherDiscriminators)
TEACHER_ACTOR_CFG = "cwi_actor_cfg"
"""Checkpoint `infos` key holding the actor's model cfg, so a student can rebuild its teacher."""


@runtime_checkable
class WrapperEnv(Protocol):
  """What the build reads of rsl_rl's VecEnv beyond its own fields: the env it wraps (mjlab's
  `RslRlVecEnvWrapper.unwrapped`; a test env may be its own)."""

  @property
  def unwrapped(self) -> Any: ...


def build_multi_critic_ppo(
  obs: TensorDict,
  env: VecEnv,
  cfg: dict,
  device: str,
  algorithm_class: Callable[..., A],
  **algorithm_kwargs: Any,
) -> A:
  # rsl_rl's runner and logger read these back from the cfg (PPO resolves them to None when off).
  cfg["algorithm"]["rnd_cfg"] = None
  symmetry = cfg["algorithm"].setdefault("symmetry_cfg", None)
  # The dict parsed once: CWI's fields typed (their defaults in `CwiLearnerCfg`), the rest PPO's.
  learner = CwiLearnerCfg.from_dict(cfg["algorithm"])
  alg_cfg = {k: v for k, v in cfg["algorithm"].items() if k not in CWI_FIELDS}
  alg_cfg.pop("class_name")
  alg_cfg.pop("share_cnn_encoders", None)
  alg_cfg.pop("rnd_cfg", None)
  # rsl_rl's Symmetry extension (a method's mirror augmentation / loss) gets the env, as rsl_rl's
  # resolve_symmetry_config gives it; the cfg itself keeps only the names.
  alg_cfg["symmetry_cfg"] = {**symmetry, "env": env} if symmetry else None
  distill = learner.teacher_checkpoint is not None
  if not (math.isfinite(learner.reference_bc) and learner.reference_bc >= 0):
    raise ValueError(f"algorithm.reference_bc {learner.reference_bc}: expected a number >= 0")
  if distill and learner.reference_bc > 0:
    raise ValueError("algorithm.reference_bc is the teacher's; a student distils its teacher")
  sets = ["actor", "critic"] + ([TEACHER_OBS_SET] if distill else [])
  cfg["obs_groups"] = resolve_obs_groups(obs, cfg["obs_groups"], sets)
  groups = value_head_groups(cfg)
  heads = 1 if learner.single_critic else len(groups)
  actor = _model(obs, cfg, "actor", cfg["actor"], env.num_actions).to(device)
  critic = _model(obs, cfg, "critic", cfg["critic"], heads).to(device)
  storage = GroupedRolloutStorage(
    env.num_envs,
    cfg["num_steps_per_env"],
    obs,
    [env.num_actions],
    heads,
    with_teacher_actions=distill or learner.reference_bc > 0,
    device=device,
  )
  if not isinstance(env, WrapperEnv):
    raise TypeError(
      "the learner needs a VecEnv with the env it wraps as `unwrapped` (mjlab's "
      f"RslRlVecEnvWrapper), got {type(env).__name__}"
    )
  unwrapped = env.unwrapped
  amp = _amp(learner.amp, unwrapped, obs, device)
  teacher = None
  if learner.teacher_checkpoint is not None:
    teacher = load_teacher(learner.teacher_checkpoint, obs, cfg, env.num_actions, device)
    if learner.bc is None:
      raise ValueError("algorithm.teacher_checkpoint is set but algorithm.bc is None")
    start_from_teacher_discriminators(
      amp,
      learner.teacher_checkpoint,
      learner.amp.mode,
      learner.amp.teacher_discriminators,
      device,
    )
  # A student task's BC schedule applies only with a teacher (without one it trains with RL).
  bc = learner.bc if distill else None
  bc_action_dims = None
  if learner.reference_bc > 0:
    reference = ReferenceUpperActions(unwrapped)
    teacher, bc_action_dims = reference, reference.dims
    bc = BcSchedule("constant", start=learner.reference_bc)
  learner = replace(learner, reward_groups=groups, bc=bc)
  return algorithm_class(
    actor,
    critic,
    storage,
    learner=learner,
    step_dt=float(unwrapped.step_dt),
    amp=amp,
    teacher=teacher,
    bc_action_dims=bc_action_dims,
    reward_split=_reward_split(unwrapped, device),
    env_reward_groups=_env_reward_groups(unwrapped),
    device=device,
    multi_gpu_cfg=cfg.get("multi_gpu"),
    **alg_cfg,
    **algorithm_kwargs,
  )


def value_head_groups(cfg: dict) -> tuple[str, ...]:
  """The groups of the learner's value heads for rsl_rl's dict cfg, derived from its
  `reward_groups` and AMP mode (`active_reward_groups`) and written back into the cfg, so what
  the run records is what was built."""
  alg = cfg["algorithm"]
  learner = CwiLearnerCfg.from_dict(alg)
  groups = active_reward_groups(learner.reward_groups, learner.amp.mode)
  alg["reward_groups"] = groups
  return groups


def _is_split_by_us(env: Any) -> bool:
  from cwi.env.grouped import CwiRlEnv

  return not isinstance(env, CwiRlEnv) and hasattr(env, "reward_manager")


def _env_reward_groups(env: Any) -> tuple[str, ...] | None:
  """The names of the columns of the env's reward split: `CwiRlEnv`'s, or those `_reward_split`
  makes for a plain mjlab env; None (the columns are the cfg's groups) for other envs."""
  from cwi.env.rewards import REWARD_GROUPS

  if _is_split_by_us(env):
    return REWARD_GROUPS
  names = getattr(env, "reward_group_names", None)
  return tuple(names) if names is not None else None


def _reward_split(env: Any, device: str):
  """For envs that are not `CwiRlEnv` (mjlab's train builds a plain ManagerBasedRlEnv): split
  its reward manager's last step into the groups; None when the env reports them itself."""
  from cwi.env.grouped import group_matrix, group_rewards_of

  if not _is_split_by_us(env):
    return None
  manager = env.reward_manager
  matrix = group_matrix(manager, device)
  return lambda: group_rewards_of(manager, matrix, env.step_dt)


def teacher_amp_state(saved: dict, path: str | Path, student_mode: str) -> dict | None:
  """The teacher checkpoint's `amp_state_dict` for a student in AMP mode `student_mode`; None
  when both have no AMP. A different mode is refused: the student's style reward is the
  teacher's (its critic's style head was fitted to it)."""
  state = saved.get("amp_state_dict")
  teacher_mode = state["mode"] if state is not None else "none"
  if teacher_mode != student_mode:
    raise ValueError(
      f"teacher checkpoint {path}: trained with AMP mode '{teacher_mode}', the student's "
      f"algorithm.amp.mode is '{student_mode}'; the student is trained on the teacher's rewards, "
      "so train both stages with the same AMP mode (--amp or --method)"
    )
  return state


def start_from_teacher_discriminators(
  amp: AmpStyle | None, checkpoint: str | Path, mode: str, how: str, device: str
) -> None:
  """Load the teacher's discriminators (weights and input normalisers) into the student's `amp`,
  then freeze them (`how` = "frozen") or leave them to be fine-tuned ("fine-tune"), with the
  student's own fresh optimisers either way. Refuses a teacher of another AMP mode."""
  if how not in TEACHER_DISCRIMINATORS:
    raise ValueError(
      f"algorithm.amp.teacher_discriminators is {how!r}, expected one of {TEACHER_DISCRIMINATORS}"
    )
  path = Path(checkpoint)
  saved = load_checkpoint(path, map_location=device)
  state = teacher_amp_state(saved, path, mode)
  if amp is None or state is None:
    return
  amp.load_discriminators(state, source=str(path))
  if how == "frozen":
    amp.freeze()


def without_unset_options(model_cfg: dict) -> dict:
  """A copy of an mjlab model cfg dict without the unset optional cfgs rsl_rl's MLPModel does not
  take (what MjlabOnPolicyRunner strips before building)."""
  model_cfg = dict(model_cfg)
  for key in ("cnn_cfg", "distribution_cfg"):
    if model_cfg.get(key) is None:
      model_cfg.pop(key, None)
  if model_cfg.get("rnn_type") is None:
    for key in ("rnn_type", "rnn_hidden_dim", "rnn_num_layers"):
      model_cfg.pop(key, None)
  return model_cfg


def _model(obs: TensorDict, cfg: dict, obs_set: str, model_cfg: dict, out: int) -> MLPModel:
  model_cfg = without_unset_options(model_cfg)
  cls = resolve_callable(model_cfg.pop("class_name"))
  if isinstance(model_cfg.get("distribution_cfg"), dict):
    # rsl_rl pops class_name from it; keep the caller's cfg intact for the checkpoint infos.
    model_cfg["distribution_cfg"] = dict(model_cfg["distribution_cfg"])
  return cls(obs, cfg["obs_groups"], obs_set, out, **model_cfg)


def _amp(amp_cfg: AmpCfg, env: Any, obs: TensorDict, device: str) -> AmpStyle | None:
  if amp_cfg.mode == "none":
    return None
  if AMP_OBS not in obs:
    raise KeyError(f"AMP mode '{amp_cfg.mode}' needs the env's '{AMP_OBS}' observation group")
  from cwi.env.commands import UPPER_COMMAND
  from cwi.env.data import library_paths

  dataset = env.command_manager.get_term(UPPER_COMMAND).dataset
  return AmpStyle.from_libraries(
    amp_cfg.mode,
    library_paths(dataset),
    device=device,
    hidden_dims=amp_cfg.hidden_dims,
    buffer_capacity=amp_cfg.replay_capacity,
    lr=amp_cfg.learning_rate,
    w_gp=amp_cfg.grad_penalty_weight,
  )


def load_teacher(
  checkpoint: str | Path, obs: TensorDict, cfg: dict, num_actions: int, device: str
) -> MLPModel:
  """The teacher's actor from a teacher run's checkpoint, on the `teacher` observation set."""
  return load_actor(
    checkpoint, obs, cfg["obs_groups"]["teacher"], num_actions, device, cfg["actor"]
  )


def load_actor(
  checkpoint: str | Path,
  obs: TensorDict,
  groups: list[str] | tuple[str, ...],
  num_actions: int,
  device: str,
  fallback_cfg: dict | None = None,
) -> MLPModel:
  """The actor of an rsl_rl checkpoint as a model on observation `groups`, in eval mode. Its
  model cfg comes from the checkpoint (`cwi train` stores it), else from `fallback_cfg`. The file
  is read with `cwi.checkpoints.load_checkpoint` (weights only: it cannot run code)."""
  path = Path(checkpoint)
  saved = load_checkpoint(path, map_location=device)
  return actor_from_checkpoint(saved, path, obs, groups, num_actions, device, fallback_cfg)


def actor_from_checkpoint(
  saved: dict,
  path: str | Path,
  obs: TensorDict | Mapping[str, Any],
  groups: list[str] | tuple[str, ...],
  num_actions: int,
  device: str,
  fallback_cfg: dict | None = None,
) -> MLPModel:
  """`load_actor` on a checkpoint dict already read from `path` (named in the errors)."""
  where = printable(path, limit=400)
  if not isinstance(saved.get("actor_state_dict"), Mapping):
    raise ValueError(f"{where}: not an rsl_rl checkpoint (no 'actor_state_dict')")
  actor_cfg = (saved.get("infos") or {}).get(TEACHER_ACTOR_CFG) or fallback_cfg
  if actor_cfg is None:
    raise ValueError(f"{where}: no actor model cfg in the checkpoint and none given")
  if not isinstance(actor_cfg, Mapping) or not isinstance(actor_cfg.get("class_name"), str):
    raise ValueError(
      f"{where}: field 'infos.{TEACHER_ACTOR_CFG}': expected a model cfg with a 'class_name'"
    )
  obs_groups = {"obs_groups": {"actor": list(groups)}}
  actor = _model(obs, obs_groups, "actor", dict(actor_cfg), num_actions)
  actor = actor.to(device)
  try:
    actor.load_state_dict(saved["actor_state_dict"])
  except RuntimeError as err:
    raise ValueError(
      f"{where}: the actor does not fit the observation groups {list(groups)} of this task "
      f"({actor.obs_dim} inputs): {one_line(err)}"
    ) from err
  return actor.eval()
