"""Headless rendering (envs/valve/render.py) and the GL default that must never break imports."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from netaif_jax import runtime

runtime.configure()

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_without_libegl_mujoco_gl_stays_unset_and_mujoco_imports():
    """On a machine without libEGL (a bare GPU image), MUJOCO_GL=egl makes `import mujoco`
    itself fail; configure() must then leave the backend to MuJoCo."""
    code = ("import ctypes.util; ctypes.util.find_library = lambda name: None\n"
            "import os\nfrom netaif_jax import runtime\nruntime.configure()\n"
            "import mujoco\nprint('MUJOCO_GL=' + str(os.environ.get('MUJOCO_GL')))\n")
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT,
                          timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "MUJOCO_GL=None" in done.stdout


def test_render_states_draws_the_valve_and_the_arm_moving():
    import envs
    from envs.valve import render
    env = envs.make("valve", shape="square")
    model = env.mj_model
    try:
        render.make_renderer(model, 16, 16).close()
    except render.RenderUnavailable as error:
        # No GL here: what must hold then is the clear error, naming the backend and the fix.
        # (Only one try: after a failed GLFW start, a second context attempt aborts the process.)
        assert "GL context" in str(error) and "MUJOCO_GL=egl" in str(error)
        return
    qpos = np.tile(model.qpos0, (2, 1))
    qpos[1, env.index["arm_qpos"][0]] += 0.6            # swing the base joint
    frames = render.render_states(model, qpos, width=96, height=72, captions=["a", "b"])
    assert len(frames) == 2 and frames[0].shape == (72, 96, 3) and frames[0].dtype == np.uint8
    assert frames[0].std() > 5                           # a scene, not a blank frame
    assert np.abs(frames[0].astype(int) - frames[1].astype(int)).mean() > 0.5   # the arm moved
