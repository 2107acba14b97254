"""cwi: Composite Whole-Body Imitation for humanoid loco-manipulation, on mjlab."""

import contextlib

# mjlab imports the packages registered under its `mjlab.tasks` entry point (ours: cwi.env.tasks,
# which needs cwi.robots) at the end of its own import. Importing it first, before any cwi module
# that uses mjlab, lets that happen with no cwi module half-initialised; otherwise the first
# `import cwi.robots` would make mjlab import cwi.env.tasks in the middle of it and fail.
# A deploy machine may run `cwi.deploy` (sim2sim, observation, teleop: numpy, mujoco, onnxruntime)
# without mjlab and torch installed; nothing there imports them.
with contextlib.suppress(ImportError):
  import mjlab  # noqa: F401
