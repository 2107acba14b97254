"""Writing files so that a reader never sees half of one: temporary file, then one rename."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any


def chmod_like_umask(path: str | Path, mode: int) -> None:
  """Give a file made by `tempfile` (private by design) the permissions a plain open() would."""
  mask = os.umask(0)
  os.umask(mask)
  os.chmod(path, mode & ~mask)


def write_file_atomic(path: str | Path, data: bytes | str) -> Path:
  """Write to a temporary file next to `path`, then rename it over `path`."""
  path = Path(path)
  path.parent.mkdir(parents=True, exist_ok=True)
  fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
  try:
    with os.fdopen(fd, "wb") as f:
      f.write(data.encode() if isinstance(data, str) else data)
    chmod_like_umask(tmp, 0o666)
    os.replace(tmp, path)
  except BaseException:
    Path(tmp).unlink(missing_ok=True)
    raise
  return path


def write_json(path: str | Path, obj: Any) -> Path:
  return write_file_atomic(path, json.dumps(obj, indent=2) + "\n")
