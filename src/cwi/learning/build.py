"""Building `MultiCriticPPO` from rsl_rl's dict cfg and the env (what rsl_rl's runner calls as
`construct_algorithm`): the models, the grouped storage, the discriminators on the env's M_l
libraries, and for distillation the frozen teacher from its checkpoint."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from rsl_rl.env import VecEnv
from rsl_rl.models import MLPModel
from rsl_rl.utils import resolve_callable, resolve_obs_groups
from tensordict import TensorDict

from cwi.learning.bc import BcSchedule
from cwi.learning.discriminator import AmpStyle
from cwi.learning.mc_ppo import AMP_OBS, TEACHER_OBS_SET, MultiCriticPPO
from cwi.learning.storage import GroupedRolloutStorage

CWI_FIELDS = (
  "reward_groups",
  "advantage_weights",
  "single_critic",
  "style_weight",
  "amp",
  "teacher_checkpoint",
  "bc",
  "rl_coef",
)
TEACHER_ACTOR_CFG = "cwi_actor_cfg"
"""Checkpoint `infos` key holding the actor's model cfg, so a student can rebuild its teacher."""


def build_multi_critic_ppo(obs: TensorDict, env: VecEnv, cfg: dict, device: str) -> MultiCriticPPO:
  # rsl_rl's runner and logger read these back from the cfg (PPO resolves them to None when off).
  cfg["algorithm"]["rnd_cfg"] = None
  cfg["algorithm"]["symmetry_cfg"] = None
  alg_cfg = dict(cfg["algorithm"])
  alg_cfg.pop("class_name")
  cwi = {k: alg_cfg.pop(k) for k in CWI_FIELDS if k in alg_cfg}
  alg_cfg.pop("share_cnn_encoders", None)
  alg_cfg.pop("rnd_cfg", None)
  alg_cfg.pop("symmetry_cfg", None)
  distill = cwi.get("teacher_checkpoint") is not None
  sets = ["actor", "critic"] + ([TEACHER_OBS_SET] if distill else [])
  cfg["obs_groups"] = resolve_obs_groups(obs, cfg["obs_groups"], sets)
  groups = tuple(cwi.get("reward_groups") or ())
  heads = 1 if cwi.get("single_critic") else len(groups)
  actor = _model(obs, cfg, "actor", cfg["actor"], env.num_actions).to(device)
  critic = _model(obs, cfg, "critic", cfg["critic"], heads).to(device)
  storage = GroupedRolloutStorage(
    env.num_envs,
    cfg["num_steps_per_env"],
    obs,
    [env.num_actions],
    heads,
    with_teacher_actions=distill,
    device=device,
  )
  unwrapped = env.unwrapped
  amp = _amp(cwi.get("amp") or {}, unwrapped, obs, device)
  teacher, bc = None, None
  if distill:
    teacher = load_teacher(cwi["teacher_checkpoint"], obs, cfg, env.num_actions, device)
    if cwi.get("bc") is None:
      raise ValueError("algorithm.teacher_checkpoint is set but algorithm.bc is None")
    bc = BcSchedule(**cwi["bc"])
  amp_cfg = cwi.get("amp") or {}
  return MultiCriticPPO(
    actor,
    critic,
    storage,
    reward_groups=groups,
    advantage_weights=cwi.get("advantage_weights"),
    single_critic=bool(cwi.get("single_critic")),
    style_weight=float(cwi.get("style_weight", 2.0)),
    step_dt=float(unwrapped.step_dt),
    amp=amp,
    amp_update_steps=int(amp_cfg.get("update_steps", 2)),
    amp_batch_size=int(amp_cfg.get("batch_size", 4096)),
    teacher=teacher,
    bc=bc,
    rl_coef=float(cwi.get("rl_coef", 1.0)),
    device=device,
    multi_gpu_cfg=cfg.get("multi_gpu"),
    **alg_cfg,
  )


def _model(obs: TensorDict, cfg: dict, obs_set: str, model_cfg: dict, out: int) -> MLPModel:
  model_cfg = dict(model_cfg)
  cls = resolve_callable(model_cfg.pop("class_name"))
  if isinstance(model_cfg.get("distribution_cfg"), dict):
    # rsl_rl pops class_name from it; keep the caller's cfg intact for the checkpoint infos.
    model_cfg["distribution_cfg"] = dict(model_cfg["distribution_cfg"])
  return cls(obs, cfg["obs_groups"], obs_set, out, **model_cfg)


def _amp(amp_cfg: dict[str, Any], env: Any, obs: TensorDict, device: str) -> AmpStyle | None:
  mode = amp_cfg.get("mode", "dual")
  if mode == "none":
    return None
  if AMP_OBS not in obs:
    raise KeyError(f"AMP mode '{mode}' needs the env's '{AMP_OBS}' observation group")
  from cwi.env.commands import UPPER_COMMAND
  from cwi.env.data import library_paths

  dataset = env.command_manager.get_term(UPPER_COMMAND).dataset
  return AmpStyle.from_libraries(
    mode,
    library_paths(dataset),
    device=device,
    hidden_dims=tuple(amp_cfg.get("hidden_dims", (1024, 512))),
    buffer_capacity=int(amp_cfg.get("replay_capacity", 200_000)),
    lr=float(amp_cfg.get("learning_rate", 1e-4)),
    w_gp=float(amp_cfg.get("grad_penalty_weight", 10.0)),
  )


def load_teacher(
  checkpoint: str | Path, obs: TensorDict, cfg: dict, num_actions: int, device: str
) -> MLPModel:
  """The teacher's actor from a teacher run's checkpoint, on the `teacher` observation set."""
  path = Path(checkpoint)
  if not path.is_file():
    raise FileNotFoundError(f"teacher checkpoint {path} does not exist")
  saved = torch.load(path, map_location=device, weights_only=False)
  if "actor_state_dict" not in saved:
    raise ValueError(f"{path}: not an rsl_rl checkpoint (no 'actor_state_dict')")
  actor_cfg = (saved.get("infos") or {}).get(TEACHER_ACTOR_CFG) or cfg["actor"]
  teacher_cfg = {**cfg, "obs_groups": {**cfg["obs_groups"], "actor": cfg["obs_groups"]["teacher"]}}
  teacher = _model(obs, teacher_cfg, "actor", actor_cfg, num_actions).to(device)
  try:
    teacher.load_state_dict(saved["actor_state_dict"])
  except RuntimeError as err:
    raise ValueError(
      f"{path}: the teacher's actor does not fit the 'teacher' observations of this task "
      f"({teacher.obs_dim} inputs): {err}"
    ) from err
  return teacher.eval()
