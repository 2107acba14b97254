"""CWI's rsl_rl runner (mjlab's `MjlabOnPolicyRunner`): atomic, weights-only checkpoints that also
carry the actor's model cfg and the env's command-term state, the discriminators' replay buffers
beside the last checkpoint, and gloo on the CPU under torchrun. `cwi train` (`cwi.scripts.train`)
drives it."""

from __future__ import annotations

import errno
import os
from collections.abc import Callable, Mapping
from pathlib import Path

import torch
from mjlab.rl import MjlabOnPolicyRunner

from cwi.checkpoints import CheckpointError, load_checkpoint, one_line, printable
from cwi.learning.build import TEACHER_ACTOR_CFG
from cwi.learning.discriminator import AmpStyle
from cwi.learning.distributed import configure_cpu_processes

ENV_TERM_STATE = "cwi_env_term_state"
"""Checkpoint `infos` key: the state of the env's command terms that have one (`state_dict`)."""
REPLAY_SUFFIX = ".replay.pt"


def replay_file(checkpoint: str | Path) -> Path:
  """Where the AMP replay buffers of a checkpoint `model_<it>.pt` are: `model_<it>.replay.pt`."""
  return Path(checkpoint).with_suffix(REPLAY_SUFFIX)


class CheckpointWriteError(OSError):
  """A checkpoint could not be written (disk full, ...); its temporary file is removed."""


class CwiRunner(MjlabOnPolicyRunner):
  """mjlab's runner, with atomic checkpoints that also carry the actor's model cfg (so a student
  run can rebuild its teacher from the checkpoint alone) and the state of the env's command terms
  that keep one (a baseline's curriculum), restored on load. Checkpoints are read with
  `load_checkpoint` (weights only: a crafted file cannot run code; a damaged one is one line).

  A learner that trains discriminators also gets `model_<it>.replay.pt` beside each checkpoint it
  saves (its replay buffers; the folder's older one is removed), and `load` refills the buffers
  from the one beside the checkpoint it is given. Under torchrun only rank 0 saves: a resume gives
  every rank rank 0's windows."""

  save_replay: bool = True
  """Write `model_<it>.replay.pt` beside each checkpoint (`cwi train --no-replay-file`: no)."""
  replay_note: str | None = None
  """What the last `load` did with the replay buffers, for the log."""

  def _configure_multi_gpu(self) -> None:
    # rsl_rl's insists on cuda:<LOCAL_RANK> and NCCL; on the CPU (torchrun) use gloo instead.
    if str(self.device).startswith("cuda"):
      super()._configure_multi_gpu()
    else:
      configure_cpu_processes(self)

  def save(self, path: str, infos: dict | None = None) -> None:
    infos = {**(infos or {}), TEACHER_ACTOR_CFG: self.cfg["actor"]}
    infos[ENV_TERM_STATE] = command_term_state(self.env.unwrapped)
    # What we write must be what we read: a weights-only load, checked before it counts.
    _write_atomically(
      path, "checkpoint", lambda tmp: super(CwiRunner, self).save(tmp, infos), check=load_checkpoint
    )
    amp = trained_amp(self.alg)
    if amp is None or not self.save_replay:
      return
    replay = replay_file(path)
    state = {"iteration": self.current_learning_iteration, **amp.replay_state_dict()}
    _write_atomically(str(replay), "replay buffers", lambda tmp: torch.save(state, tmp))
    # One run folder holds one replay file: the last checkpoint's (each is about 0.5 GB).
    for stale in replay.parent.glob(f"model_*{REPLAY_SUFFIX}"):
      if stale != replay:
        stale.unlink(missing_ok=True)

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
    wants_amp = load_cfg is None or load_cfg.get("amp", True)
    self.replay_note = self._load_replay(Path(path), saved) if wants_amp else None
    return infos

  def _load_replay(self, checkpoint: Path, saved: Mapping) -> str | None:
    """Refill the discriminators' replay buffers from the checkpoint's replay file; what was done,
    for the log (None without discriminators to train)."""
    amp = trained_amp(self.alg)
    if amp is None:
      return None
    source = replay_file(checkpoint)
    if not source.is_file():
      return f"no {source.name} beside the checkpoint: the replay buffers start empty"
    state = load_checkpoint(source, map_location=self.device)
    where = printable(source, limit=400)
    if state.get("iteration") != saved.get("iter"):
      raise CheckpointError(
        f"{where}: field 'iteration': {state.get('iteration')!r}, but the checkpoint is of "
        f"iteration {saved.get('iter')!r}"
      )
    try:
      amp.load_replay_state_dict(state, source=where)
    except ValueError as err:
      raise CheckpointError(str(err)) from None
    counts = ", ".join(f"{name} {len(b)}" for name, b in amp.buffers.items())
    return f"replay buffers restored from {source.name} ({counts} windows)"


def trained_amp(alg) -> AmpStyle | None:
  """The learner's AMP side when it trains discriminators (so its replay buffers matter)."""
  amp = getattr(alg, "amp", None)
  return amp if amp is not None and amp.buffers and not amp.frozen else None


def _write_atomically(
  path: str, what: str, write: Callable[[str], None], check: Callable[[str], object] | None = None
) -> None:
  """`write(tmp)` then `check(tmp)`, then rename to `path`; any failure leaves no file behind and
  a disk error is a `CheckpointWriteError` naming `path`."""
  tmp = f"{path}.tmp"
  try:
    write(tmp)
    if check is not None:
      check(tmp)
    os.replace(tmp, path)
  except OSError as err:
    Path(tmp).unlink(missing_ok=True)
    reason = err.strerror or os.strerror(err.errno or errno.EIO)
    raise CheckpointWriteError(f"could not write {what} {path}: {reason}") from None
  except RuntimeError as err:  # torch's zip writer reports a full disk this way.
    Path(tmp).unlink(missing_ok=True)
    raise CheckpointWriteError(
      f"could not write {what} {path}: {one_line(err, 160)} (disk full?)"
    ) from None
  except BaseException:
    Path(tmp).unlink(missing_ok=True)
    raise


def command_term_state(env) -> dict[str, dict]:
  """{term name: state} of the env's command terms with a `state_dict()`."""
  manager = env.command_manager
  terms = {name: manager.get_term(name) for name in manager.active_terms}
  return {name: term.state_dict() for name, term in terms.items() if hasattr(term, "state_dict")}
