"""Shared fixtures of the env tests."""

import pytest

from cwi.env.data import ensure_synthetic_dataset


@pytest.fixture(scope="session")
def oli_dataset(tmp_path_factory: pytest.TempPathFactory):
  """The synthetic Oli dataset, built once for all env tests (about 8 s); read-only for tests."""
  return ensure_synthetic_dataset("oli", tmp_path_factory.mktemp("synthetic") / "oli")
