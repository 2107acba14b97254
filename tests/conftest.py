"""Shared test fixtures: where the reference data of ../shared lives (skip when it is absent)."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import pytest
import torch

from cwi.env.data import ensure_synthetic_dataset
from tests.helpers import small_run

# torch warns about torch.jit.script when mjlab is imported; it is not about our code.
warnings.filterwarnings("ignore", message=r".*torch\.jit\.script.*", category=FutureWarning)

# The suite runs many small tensor ops; on a small shared CPU machine a second intra-op thread
# mostly waits for the core the other processes hold (benchmarks/env_step.py measured 2x slower
# env steps with torch's default of two threads on 2 cores).
torch.set_num_threads(1)

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_DIR = Path(os.environ.get("CWI_SHARED_DIR", REPO_ROOT.parent / "shared"))


def shared_path(*parts: str) -> Path:
  """A path under ../shared, or skip the test with the reason when it is not there."""
  path = SHARED_DIR.joinpath(*parts)
  if not path.exists():
    pytest.skip(f"reference data not found at {path} (set CWI_SHARED_DIR to the shared folder)")
  return path


@pytest.fixture(scope="session")
def oli_dataset(tmp_path_factory: pytest.TempPathFactory):
  """The synthetic Oli dataset, built once for all tests (about 8 s); read-only for tests."""
  return ensure_synthetic_dataset("oli", tmp_path_factory.mktemp("synthetic") / "oli")


@pytest.fixture(scope="session")
def g1_dataset(tmp_path_factory: pytest.TempPathFactory):
  """The synthetic G1 dataset (about 30 s to build)."""
  return ensure_synthetic_dataset("g1", tmp_path_factory.mktemp("synthetic") / "g1")


@pytest.fixture(scope="session")
def oli_teacher_run(tmp_path_factory: pytest.TempPathFactory, oli_dataset):
  """One `cwi train teacher` iteration on the synthetic Oli dataset (4 envs, CPU): a real run
  folder and checkpoint for the tests that consume one."""
  from cwi.scripts.train import run_training

  options = small_run(tmp_path_factory.mktemp("teacher") / "logs", oli_dataset)
  return run_training(options, log=lambda _: None)
