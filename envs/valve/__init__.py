"""The valve-turning task of the NetAIF paper (sections 3-4) on MuJoCo MJX.

scene.py builds the MJCF, config.py holds every default, randomization.py the per-env
cases, perturbation.py valve motion and sensor noise, env.py the environment itself.
"""

from envs.valve.config import CASES, SHAPES, TASKS, ValveConfig, default_config

__all__ = ["CASES", "SHAPES", "TASKS", "ValveConfig", "default_config"]
