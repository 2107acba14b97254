"""Small helpers shared by the tests (not fixtures)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cwi.learning.options import TrainOptions


def small_run(log_dir: Path, dataset: Path | str, **options: Any) -> TrainOptions:
  """`cwi train` options of a CPU test run: 4 envs, one iteration of 4 steps, a checkpoint at
  every iteration, logs under `log_dir`; `options` override any of them."""
  sizes: dict[str, Any] = dict(num_envs=4, max_iterations=1, num_steps_per_env=4, save_interval=1)
  return TrainOptions(dataset=str(dataset), log_root=str(log_dir), **{**sizes, **options})
