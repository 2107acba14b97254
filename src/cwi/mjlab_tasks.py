"""mjlab's entry point into cwi (`[project.entry-points."mjlab.tasks"]`): importing mjlab imports
this module, which registers the CWI tasks (`cwi.env.tasks`), so mjlab's own `train` / `play`
scripts list them.

cwi itself imports mjlab only where it needs it, so mjlab's first import can happen in the middle
of importing a cwi module; registering then would import that half-initialised module again and
fail. In that case this module does nothing: every cwi path that reads mjlab's task registry
imports `cwi.env.tasks` itself (which registers), once the import under way has finished.
"""

from __future__ import annotations

import sys


def _cwi_module_initialising() -> bool:
  return any(
    getattr(getattr(module, "__spec__", None), "_initializing", False)
    for name, module in list(sys.modules.items())
    if (name == "cwi" or name.startswith("cwi.")) and name != __name__
  )


if not _cwi_module_initialising():
  import cwi.env.tasks  # noqa: F401
