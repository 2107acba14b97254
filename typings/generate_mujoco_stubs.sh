#!/usr/bin/env bash
# Regenerates typings/mujoco/: pyright stubs for MuJoCo's pybind11 bindings (as mjlab keeps them).
# MuJoCo ships compiled modules without .pyi files, so without these pyright reports every
# mujoco.MjModel / mj_* access as unknown. Rerun after a MuJoCo upgrade:
#   bash typings/generate_mujoco_stubs.sh
set -euo pipefail
cd "$(dirname "$0")/.."

tool="$(mktemp -d)"
trap 'rm -rf "$tool"' EXIT
.venv/bin/python -m pip install -q --target "$tool" pybind11-stubgen

rm -rf typings/mujoco
# MUJOCO_GL=egl: the stubs then describe the headless backend that CI and the demo use.
for module in mujoco mujoco.viewer; do
  MUJOCO_GL=egl PYTHONPATH="$tool" .venv/bin/python -m pybind11_stubgen "$module" \
    -o typings --ignore-all-errors
done
# Absolute install paths differ per machine; keep the names and types only.
sed -i -E "s#^([A-Z_]+_DIR: str) = '.*'\$#\1#" typings/mujoco/__init__.pyi
echo "typings/mujoco regenerated for mujoco $(.venv/bin/python -c 'import mujoco; print(mujoco.__version__)')"
