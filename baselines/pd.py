"""The classical floor: a joint-space proportional-derivative law on the control-law error.

action = clip(kp * error - kd * joint velocity), with the very error vector NetAIF gets
(netaif_jax.control_laws). Actions are joint-target deltas, so the proportional term acts
as an integrator on the position servo: the error is driven to zero, not to an offset.
It needs no training.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from envs.config_util import check_range
from netaif_jax import control_laws
from netaif_jax.config import ControlLawConfig


@dataclasses.dataclass(frozen=True)
class PDConfig:
    kp: float = 5.0
    kd: float = 0.0    # on arm joint velocities, rad/s; the position servos already damp

    def __post_init__(self):
        check_range("pd.kp", self.kp, 0.0, low_inclusive=False)
        check_range("pd.kd", self.kd, 0.0)


def init_state(key=None) -> control_laws.LawState:
    """PD's policy state for one env (`key` unused: PD is deterministic): the law's state."""
    del key
    return control_laws.init_law_state()


def make_policy(env, pd: PDConfig, law: ControlLawConfig):
    """Returns `policy(model, env_state, law_state) -> (action [7], law_state)` for one env.

    Its arm commands are bounded by the env's arm limit (1 by default; more under
    env.arm_speed_limit_rad_s, the robot's own speed limit), the gripper's by 1: below the
    limit the command, and so the loop gain, is the same whatever the limit."""
    limit = jnp.asarray(env.config.action_limits, jnp.float32)

    def policy(model, env_state, law_state):
        error, law_state = control_laws.error(env, model, env_state, law_state, law)
        qvel = env_state.pipeline_state.qvel[env.index["arm_qvel"]]
        damping = jnp.concatenate([qvel, jnp.zeros(1)])
        return jnp.clip(pd.kp * error - pd.kd * damping, -limit, limit), law_state
    return policy
