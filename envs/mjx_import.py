"""Imports mujoco.mjx quietly: mjx 3.17 prints 'Failed to import warp' on stdout when the
optional warp backend is absent, which would corrupt the CLI's --json output."""

import contextlib
import io

with contextlib.redirect_stdout(io.StringIO()):
    from mujoco import mjx  # noqa: F401

__all__ = ["mjx"]
