"""Vectorized, resumable NetAIF sweeps. From a script: `from sweeps import sweep` (sweeps/api.py)."""


def __getattr__(name):
    if name in ("sweep", "SweepResult"):
        from sweeps import api
        return getattr(api, name)
    raise AttributeError(f"module 'sweeps' has no attribute {name!r}")
