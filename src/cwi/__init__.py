"""cwi: Composite Whole-Body Imitation for humanoid loco-manipulation, on mjlab.

Importing the package imports nothing heavy: mjlab, torch and Warp are imported by the modules
that use them, when they are used (`cwi --help` starts in well under a second). A deploy machine
may run `cwi.deploy` (sim2sim, observation, teleop: numpy, mujoco, onnxruntime) without mjlab and
torch installed.
"""
