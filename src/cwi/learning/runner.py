"""CWI's rsl_rl runner (mjlab's `MjlabOnPolicyRunner`): atomic, weights-only checkpoints that also
carry the actor's model cfg and the env's command-term state, and gloo on the CPU under torchrun.
`cwi train` (`cwi.scripts.train`) drives it."""

from __future__ import annotations

import errno
import os
from collections.abc import Mapping
from pathlib import Path

from mjlab.rl import MjlabOnPolicyRunner

from cwi.checkpoints import CheckpointError, load_checkpoint, one_line, printable
from cwi.learning.build import TEACHER_ACTOR_CFG
from cwi.learning.distributed import configure_cpu_processes

ENV_TERM_STATE = "cwi_env_term_state"
"""Checkpoint `infos` key: the state of the env's command terms that have one (`state_dict`)."""


class CheckpointWriteError(OSError):
  """A checkpoint could not be written (disk full, ...); its temporary file is removed."""


class CwiRunner(MjlabOnPolicyRunner):
  """mjlab's runner, with atomic checkpoints that also carry the actor's model cfg (so a student
  run can rebuild its teacher from the checkpoint alone) and the state of the env's command terms
  that keep one (a baseline's curriculum), restored on load. Checkpoints are read with
  `load_checkpoint` (weights only: a crafted file cannot run code; a damaged one is one line)."""

  def _configure_multi_gpu(self) -> None:
    # rsl_rl's insists on cuda:<LOCAL_RANK> and NCCL; on the CPU (torchrun) use gloo instead.
    if str(self.device).startswith("cuda"):
      super()._configure_multi_gpu()
    else:
      configure_cpu_processes(self)

  def save(self, path: str, infos: dict | None = None) -> None:
    infos = {**(infos or {}), TEACHER_ACTOR_CFG: self.cfg["actor"]}
    infos[ENV_TERM_STATE] = command_term_state(self.env.unwrapped)
    tmp = f"{path}.tmp"
    try:
      super().save(tmp, infos)
      # What we write must be what we read: a weights-only load, checked before it counts.
      load_checkpoint(tmp)
      os.replace(tmp, path)
    except OSError as err:
      Path(tmp).unlink(missing_ok=True)
      reason = err.strerror or os.strerror(err.errno or errno.EIO)
      raise CheckpointWriteError(f"could not write checkpoint {path}: {reason}") from None
    except RuntimeError as err:  # torch's zip writer reports a full disk this way.
      Path(tmp).unlink(missing_ok=True)
      raise CheckpointWriteError(
        f"could not write checkpoint {path}: {one_line(err, 160)} (disk full?)"
      ) from None
    except BaseException:
      Path(tmp).unlink(missing_ok=True)
      raise

  def load(self, path: str, load_cfg=None, strict: bool = True, map_location=None) -> dict:
    # mjlab's and rsl_rl's load call torch.load with weights_only=False: read it safely here and
    # do what they do with the dict.
    saved = load_checkpoint(path, map_location=map_location or self.device)
    where = printable(path, limit=400)
    for key in ("actor_state_dict", "critic_state_dict"):
      if not isinstance(saved.get(key), Mapping):
        raise CheckpointError(f"{where}: not a cwi train checkpoint (no '{key}')")
    actor = saved["actor_state_dict"]
    # rsl-rl 4.x actor keys, as mjlab's load migrates them.
    if "std" in actor:
      actor["distribution.std_param"] = actor.pop("std")
    if "log_std" in actor:
      actor["distribution.log_std_param"] = actor.pop("log_std")
    try:
      load_iteration = self.alg.load(saved, load_cfg, strict)
    except (KeyError, RuntimeError, ValueError, TypeError) as err:
      raise CheckpointError(f"{where}: does not fit this run's learner: {one_line(err)}") from None
    if load_iteration:
      if not isinstance(saved.get("iter"), int):
        raise CheckpointError(f"{where}: field 'iter': expected an integer iteration")
      self.current_learning_iteration = saved["iter"]
    infos = saved.get("infos") or {}
    env_state = infos.get("env_state") or {}
    if "common_step_counter" in env_state:
      self.env.unwrapped.common_step_counter = int(env_state["common_step_counter"])
    manager = self.env.unwrapped.command_manager
    for name, state in (infos.get(ENV_TERM_STATE) or {}).items():
      if name not in manager.active_terms:
        continue
      # Only some terms keep a state (a baseline's curriculum): CommandTerm declares none.
      load_state = getattr(manager.get_term(name), "load_state_dict", None)
      if load_state is not None:
        load_state(state)
    return infos


def command_term_state(env) -> dict[str, dict]:
  """{term name: state} of the env's command terms with a `state_dict()`."""
  manager = env.command_manager
  terms = {name: manager.get_term(name) for name in manager.active_terms}
  return {name: term.state_dict() for name, term in terms.items() if hasattr(term, "state_dict")}
