"""A trained run: the folder `cwi train` writes, and the one way to open one of its checkpoints.

A run folder holds `model_<it>.pt` checkpoints, `summary.json` (the task and the options, written
at the end), `model_<it>.replay.pt` beside the last checkpoint (the discriminators' replay buffers,
for an exact resume) and, once `cwi eval` scored a checkpoint, `model_<it>.eval.json` next to it.
Those conventions live here and nowhere else, but for the replay file's name, which lives beside
the runner that writes it (`cwi.learning.runner.replay_file`: this module sits above learning).
`TrainedRun.open(checkpoint)` reads the checkpoint once, safely (`cwi.checkpoints.load_checkpoint`:
tensors and plain types only, never code), and knows what the run fixes: task, robot, variant,
method, dataset; it builds the env cfg a checkpoint is evaluated or played in (`env_cfg`, from
`cwi.tasks`) and its actor (`actor`).

This module imports neither torch nor mjlab at import time (`cwi compare` lists runs without them).
"""

from __future__ import annotations

import hashlib
import json
import platform
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from cwi.checkpoints import CheckpointError, load_checkpoint, printable

if TYPE_CHECKING:
  from tensordict import TensorDict

  from cwi.tasks.ids import Variant

SUMMARY_FILE = "summary.json"
METRICS_SUFFIX = ".eval.json"
CHECKPOINT_NAME = re.compile(r"model_(\d+)\.pt")
EnvMode = Literal["eval", "play"]


def checkpoint_path(folder: str | Path, iteration: int) -> Path:
  """Where `cwi train` writes the checkpoint of `iteration` in a run folder."""
  return Path(folder) / f"model_{iteration}.pt"


def checkpoint_iteration(path: str | Path) -> int | None:
  """The iteration of a `model_<it>.pt` name, or None for any other name."""
  match = CHECKPOINT_NAME.fullmatch(Path(path).name)
  return int(match.group(1)) if match else None


def checkpoints_in(folder: str | Path) -> list[Path]:
  """The run folder's `model_<it>.pt` files, by iteration."""
  found = [p for p in Path(folder).glob("model_*.pt") if checkpoint_iteration(p) is not None]
  return sorted(found, key=lambda p: checkpoint_iteration(p) or 0)


def last_checkpoint(folder: str | Path) -> Path | None:
  """The run folder's last `model_<it>.pt`, or None."""
  found = checkpoints_in(folder)
  return found[-1] if found else None


def metrics_file(checkpoint: str | Path) -> Path:
  """Where `cwi eval` writes a checkpoint's metrics by default: `model_<it>.eval.json`."""
  return Path(checkpoint).with_suffix(METRICS_SUFFIX)


def read_summary(folder: str | Path) -> dict[str, Any] | None:
  """A run folder's `summary.json` (its task and options), checked field by field (those it has:
  `task` is read where it is needed); None when the folder has none (a run of mjlab's own train,
  or one still training)."""
  path = Path(folder) / SUMMARY_FILE
  if not path.is_file():
    return None
  where = printable(path, limit=400)
  try:
    summary = json.loads(path.read_bytes().decode("utf-8"))
  except UnicodeDecodeError:
    raise CheckpointError(f"{where}: not UTF-8 text, expected a JSON object") from None
  except json.JSONDecodeError as err:
    raise CheckpointError(
      f"{where}: not valid JSON (line {err.lineno} column {err.colno}: {err.msg})"
    ) from None
  if not isinstance(summary, dict):
    raise CheckpointError(f"{where}: expected a JSON object, got {type(summary).__name__}")
  if "task" in summary:
    _check_field(where, "task", summary["task"], "a CWI task id (e.g. Cwi-Teacher-Oli)")
  options = summary.get("options", {})
  if not isinstance(options, dict):
    raise CheckpointError(f"{where}: field 'options': expected an object, got {printable(options)}")
  for name in ("method", "robot", "variant", "dataset", "amp"):
    if name in options:
      _check_field(where, f"options.{name}", options[name], "a string")
  return summary


def _check_field(where: str, name: str, value: object, expected: str) -> None:
  if not isinstance(value, str):
    shown = "nothing (missing)" if value is None else printable(json.dumps(value))
    raise CheckpointError(f"{where}: field '{name}': expected {expected}, got {shown}")


def _no_task(checkpoint: Path, summary: Mapping[str, Any] | None) -> ValueError:
  where = printable(checkpoint, limit=400)
  if summary is None:
    what = f"no {SUMMARY_FILE} next to it to say which task it was trained on"
  else:
    what = f"its run's {SUMMARY_FILE} has no field 'task'"
  return ValueError(f"{where}: {what}; pass --task (e.g. Cwi-Student-Oli)")


def task_of_checkpoint(checkpoint: str | Path) -> str:
  """The task a `cwi train` checkpoint belongs to (its run's summary.json)."""
  summary = read_summary(Path(checkpoint).parent)
  if summary is None or "task" not in summary:
    raise _no_task(Path(checkpoint), summary)
  return summary["task"]


def method_of_checkpoint(checkpoint: str | Path) -> str:
  """The method (`cwi.variants`) a `cwi train` checkpoint was trained with; "cwi" when its run
  has no summary.json (a checkpoint from mjlab's own train)."""
  summary = read_summary(Path(checkpoint).parent)
  return str((summary or {}).get("options", {}).get("method", "cwi"))


@dataclass(frozen=True)
class TrainedRun:
  """One checkpoint of a trained run and what its run folder says about it."""

  checkpoint: Path
  saved: dict[str, Any] = field(repr=False)
  """The checkpoint's dict (on the CPU), read once by `load_checkpoint`."""
  summary: dict[str, Any] | None = field(repr=False)
  """The run's `summary.json`, None without one."""
  task: str | None
  """The task it was trained on: the summary's, or the one the caller named; None if neither."""

  @classmethod
  def open(cls, checkpoint: str | Path, task: str | None = None) -> TrainedRun:
    """Read `checkpoint` (safely) and its run's summary. `task` overrides the summary's (a
    checkpoint of mjlab's own train has none). Bad files are refused here, before any env."""
    path = Path(checkpoint)
    saved = load_checkpoint(path)
    summary = read_summary(path.parent)
    known = task or (summary or {}).get("task")
    if known is not None:
      from cwi.tasks.ids import parse_task_id

      try:
        parse_task_id(known)
      except ValueError as err:
        source = "--task" if task else printable(path.parent / SUMMARY_FILE, limit=400)
        raise CheckpointError(f"{source}: field 'task': {printable(err, limit=400)}") from None
    return cls(path, saved, summary, known)

  # What the run folder fixes.

  @property
  def folder(self) -> Path:
    return self.checkpoint.parent

  @property
  def options(self) -> dict[str, Any]:
    """The options the run was trained with (`summary.json`); empty without a summary."""
    return dict((self.summary or {}).get("options", {}))

  def require_task(self) -> str:
    """The run's task, or a ValueError saying to pass --task."""
    if self.task is None:
      raise _no_task(self.checkpoint, self.summary)
    return self.task

  @property
  def robot(self) -> str:
    from cwi.tasks.ids import parse_task_id

    return parse_task_id(self.require_task())[0]

  @property
  def variant(self) -> Variant:
    from cwi.tasks.ids import parse_task_id

    return parse_task_id(self.require_task())[1]

  @property
  def stage(self) -> str:
    from cwi.variants import stage_of_variant

    return stage_of_variant(self.variant)

  @property
  def actor_group(self) -> str:
    """The observation group the task's actor reads."""
    from cwi.tasks.ids import ACTOR_GROUP

    return ACTOR_GROUP[self.variant]

  @property
  def method(self) -> str:
    """The method (`cwi.variants`) it was trained with; "cwi" without a summary."""
    return str(self.options.get("method", "cwi"))

  @property
  def dataset(self) -> str:
    """The dataset it was trained on ("" = the robot's synthetic one, or unknown)."""
    return str(self.options.get("dataset", ""))

  @property
  def iteration(self) -> int | None:
    value = self.saved.get("iter")
    return value if isinstance(value, int) else None

  def checkpoints(self) -> list[Path]:
    """Every checkpoint of the run, by iteration."""
    return checkpoints_in(self.folder)

  def metrics_file(self) -> Path:
    """Where `cwi eval` writes this checkpoint's metrics by default."""
    return metrics_file(self.checkpoint)

  def provenance(self) -> dict[str, Any]:
    """What an evaluation records about the checkpoint it scored."""
    import torch

    digest = hashlib.sha256(self.checkpoint.read_bytes()).hexdigest()[:16]
    return {
      "path": str(self.checkpoint.resolve()),
      "sha256_16": digest,
      "iteration": self.saved.get("iter"),
      "python": platform.python_version(),
      "torch": torch.__version__,
    }

  # Building what runs it.

  def env_cfg(
    self,
    mode: EnvMode,
    num_envs: int | None = None,
    dataset: str | None = None,
    adjust: Callable[[Any], None] | None = None,
  ) -> Any:
    """The env cfg of the run's task for `mode`, with the run's method's env changes (a
    baseline's actions and observations) applied last:

    - "eval": the task's cfg (`make_env_cfg`) without domain randomisation, `num_envs` envs on
      `dataset` ("" = the synthetic one).
    - "play": the task's registered play cfg; `num_envs` and `dataset` replace its own when given.

    `adjust` makes the caller's own changes (a protocol's) before the method's.
    """
    from cwi.env.commands import UPPER_COMMAND, UpperReferenceCommandCfg, command_cfg
    from cwi.variants import configure_env

    if mode == "eval":
      from cwi.env.randomization import RandomizationCfg
      from cwi.tasks.env_cfg import make_env_cfg

      if num_envs is None:
        raise ValueError("env mode 'eval' needs num_envs (the number of episodes)")
      off = RandomizationCfg(enabled=False)
      cfg = make_env_cfg(self.robot, self.variant, dataset or "", num_envs, randomization=off)
    elif mode == "play":
      from cwi.tasks.registry import registered_env_cfg

      cfg = registered_env_cfg(self.require_task(), play=True)
      if dataset is not None:
        command_cfg(cfg.commands, UPPER_COMMAND, UpperReferenceCommandCfg).dataset = dataset
      if num_envs is not None:
        cfg.scene.num_envs = num_envs
    else:
      raise ValueError(f"env mode must be 'eval' or 'play', got {mode!r}")
    if adjust is not None:
      adjust(cfg)
    configure_env(self.method, cfg, self.stage, training=False)
    return cfg

  def actor(
    self,
    obs: TensorDict | Mapping[str, Any],
    num_actions: int,
    device: str,
    groups: list[str] | tuple[str, ...] | None = None,
  ):
    """The checkpoint's actor on observation `groups` (default: the task's actor group), in eval
    mode on `device`; its model cfg from the checkpoint, else the task's registered one."""
    from dataclasses import asdict

    from cwi.learning.build import actor_from_checkpoint
    from cwi.tasks.registry import registered_rl_cfg

    task = self.require_task()
    groups = groups if groups is not None else (self.actor_group,)
    fallback = asdict(registered_rl_cfg(task).actor)
    return actor_from_checkpoint(
      self.saved, self.checkpoint, obs, groups, num_actions, device, fallback
    )
