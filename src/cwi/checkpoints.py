"""Reading a checkpoint file safely, and showing untrusted text (a file name, a bad field) on one
terminal line. Below every layer that opens checkpoints (`cwi.learning`'s runner and build, and
`cwi.runs`), so none of them has to import another for it.

This module imports neither torch nor mjlab at import time.
"""

from __future__ import annotations

import pickle
import re
import unicodedata
import zipfile
from pathlib import Path
from typing import Any


class CheckpointError(ValueError):
  """A checkpoint or run file that cannot be used; the message names the file and what is wrong
  (a ValueError, so the CLI prints it as one line and exits 2)."""


def printable(text: object, limit: int = 120) -> str:
  """`text` safe to print on a terminal: control characters (escape sequences included) shown as
  `\\xNN`, cut after `limit` characters; a bad file's bytes never reach the terminal raw."""
  out = []
  for ch in str(text):
    # Cc: C0/C1 controls (ESC starts a terminal sequence); Cf: bidi overrides and the like;
    # Cs: lone surrogates (undecodable bytes of a file name).
    bad = unicodedata.category(ch) in ("Cc", "Cf", "Cs")
    out.append((f"\\x{ord(ch):02x}" if ord(ch) < 0x100 else f"\\u{ord(ch):04x}") if bad else ch)
  text = "".join(out)
  return text if len(text) <= limit else text[:limit] + "..."


def one_line(text: object, limit: int = 300) -> str:
  """`printable(text)` on one line: runs of whitespace (a traceback's newlines) as one space."""
  return printable(" ".join(str(text).split()), limit)


def load_checkpoint(path: str | Path, map_location: str = "cpu") -> dict[str, Any]:
  """A checkpoint's dict, read with torch's weights-only unpickler: tensors and plain types
  only, so a crafted file cannot run code. Anything else is a `CheckpointError` naming the file
  and what is wrong (empty, truncated, not a checkpoint, needs code to load)."""
  import torch

  path = Path(path)
  if not path.is_file():
    raise FileNotFoundError(f"checkpoint {path} does not exist")
  where = printable(path, limit=400)
  try:
    with path.open("rb") as f:
      empty = not f.read(1)
  except OSError as err:
    raise CheckpointError(f"{where}: cannot read it ({err.strerror or 'I/O error'})") from None
  if empty:
    raise CheckpointError(f"{where}: empty file, not a checkpoint")
  try:
    saved = torch.load(path, map_location=map_location, weights_only=True)
  except pickle.UnpicklingError as err:
    needed = re.search(r"GLOBAL ([\w.]+)", str(err))
    if needed:
      raise CheckpointError(
        f"{where}: refused: loading it would call {printable(needed.group(1))}, which a "
        "weights-only load does not allow (a checkpoint holds only tensors and plain types)"
      ) from None
    raise CheckpointError(f"{where}: {_damaged(path)}") from None
  except Exception:  # The file is readable: whatever torch's readers raise (EOF, OSError from
    # the zip reader of a truncated file, index errors, ...) is damage.
    raise CheckpointError(f"{where}: {_damaged(path)}") from None
  if not isinstance(saved, dict):
    raise CheckpointError(
      f"{where}: holds a {type(saved).__name__}, expected a checkpoint (a dict of state dicts)"
    )
  return saved


def _damaged(path: Path) -> str:
  if zipfile.is_zipfile(path):
    return "damaged: a zip archive, but not a readable PyTorch checkpoint"
  return "not a readable PyTorch checkpoint (truncated, damaged or another kind of file)"
