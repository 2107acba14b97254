"""mjlab's entry point into cwi (`[project.entry-points."mjlab.tasks"]`): importing mjlab imports
this module, which registers the CWI tasks (`cwi.tasks.registry`), so mjlab's own `train` / `play`
scripts list them.

cwi itself imports mjlab only where it needs it, so mjlab's first import can happen in the middle
of importing a cwi module; registering then would import that half-initialised module again and
fail. In that case this module does nothing: every cwi path that reads mjlab's task registry
imports `cwi.tasks.registry` itself (which registers), once the import under way has finished.
"""

from __future__ import annotations

import os
import sys


def _quiet_warp() -> None:
  """mjlab's MJLAB_WARP_QUIET sets `warp.config.quiet`, which this Warp no longer reads (its kernel
  load / compile lines follow `warp.config.log_level`); honour the flag there too. `cwi` sets it
  unless `--verbose`."""
  if os.environ.get("MJLAB_WARP_QUIET", "0").lower() in ("1", "true", "yes"):
    import warp

    if hasattr(warp, "LOG_WARNING"):
      warp.config.log_level = warp.LOG_WARNING


_quiet_warp()


def _cwi_module_initialising() -> bool:
  return any(
    getattr(getattr(module, "__spec__", None), "_initializing", False)
    for name, module in list(sys.modules.items())
    if (name == "cwi" or name.startswith("cwi.")) and name != __name__
  )


if not _cwi_module_initialising():
  import cwi.tasks.registry  # noqa: F401
