#!/usr/bin/env bash
# Sourced at the start of a device-machine command: installs the wheels the GPU image lacks
# (mujoco, mujoco-mjx, brax and their few extra needs) from ./.whl and puts the project on
# PYTHONPATH. Build ./.whl here first (git-ignored), for Python 3.12 manylinux x86_64:
#   python3 -m pip download --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
#     --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
#     --platform manylinux2014_x86_64 -d .whl mujoco==4.1.0 mujoco-core==4.1.0 mujoco-studio==4.1.0 \
#     mujoco-studio-wasm==4.1.0 mujoco-mjx==4.1.0 brax==0.14.2 jaxopt ml-collections tensorboardx trimesh \
#     glfw pyopengl websockets flask flask-cors optuna alembic colorlog sqlalchemy mako
# and pass carry=[".whl"] to the device call. Usage there:  source scripts/gpu/setup.sh && python3 ...
[ -d /tmp/site/mujoco ] || python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site \
  .whl/mujoco*.whl .whl/glfw*.whl .whl/pyopengl*.whl .whl/websockets*.whl .whl/brax*.whl \
  .whl/jaxopt*.whl .whl/ml_collections*.whl .whl/tensorboardx*.whl .whl/trimesh*.whl .whl/optuna*.whl \
  .whl/alembic*.whl .whl/colorlog*.whl .whl/sqlalchemy*.whl .whl/mako*.whl .whl/flask*.whl 2>/dev/null
export PYTHONPATH="/tmp/site:$PWD" PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
