"""cwi: Composite Whole-Body Imitation for humanoid loco-manipulation, on mjlab."""

# mjlab imports the packages registered under its `mjlab.tasks` entry point (ours: cwi.env.tasks,
# which needs cwi.robots) at the end of its own import. Importing it first, before any cwi module
# that uses mjlab, lets that happen with no cwi module half-initialised; otherwise the first
# `import cwi.robots` would make mjlab import cwi.env.tasks in the middle of it and fail.
import mjlab  # noqa: F401
