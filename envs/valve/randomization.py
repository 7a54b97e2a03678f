"""Per-environment variation of one compiled valve model: handle shape and physical properties.

`randomize(model, rng, config)` returns `(batched_model, in_axes)` in the form brax's
`randomization_fn` and MuJoCo Playground use, so the same function serves the NetAIF
rollout, the RL baselines and the robustness experiments. It must stay a pure function of
its inputs: the batch it builds depends only on the keys, the config and the shape ids.

Cases (each factor is relative to the config's default; `d` is `config.deviation`):
  default: nothing varies but the shape.
  A: friction, valve mass, valve damping, valve resistance and motor strength each
     ~ U(1 - d, 1 + d), independently per environment.
  B: motor strength ~ U(1 - d, 1 + d).
  C: friction scaled by (1 - d), the same in every environment, floored at 1% (paper Fig. 6).
Every factor is floored at FACTOR_FLOOR so that no mass or gain reaches zero.
"""

from __future__ import annotations

from typing import Optional, Tuple

import jax
import jax.numpy as jnp
import numpy as np

from envs.valve import scene
from envs.valve.config import SHAPES, ValveConfig

FACTOR_FLOOR = 0.01
PROPERTIES = ("friction", "valve_mass", "valve_damping", "valve_frictionloss", "motor_strength")
# The model fields `randomize` writes per env (the native backend's model pytree holds these).
RANDOMIZED_FIELDS = ("geom_pos", "geom_friction", "body_mass", "body_inertia", "dof_damping",
                     "dof_frictionloss", "actuator_gainprm", "actuator_biasprm", "actuator_forcerange")
CASE_PROPERTIES = {
    "default": (),
    "A": PROPERTIES,
    "B": ("motor_strength",),
    "C": (),  # deterministic friction decrease, below
}


def shape_ids_for(config: ValveConfig, n_envs: int) -> np.ndarray:
    """Shape index per environment [B]: fixed, or cycling square, triangle, circle for 'mixed'."""
    if config.shape == "mixed":
        return np.arange(n_envs) % len(SHAPES)
    return np.full(n_envs, SHAPES.index(config.shape))


def property_factors(rng: jax.Array, config: ValveConfig) -> dict:
    """Multiplicative factors per property for one environment (each a scalar)."""
    d = config.deviation
    keys = jax.random.split(rng, len(PROPERTIES))
    factors = {}
    for key, name in zip(keys, PROPERTIES):
        if name in CASE_PROPERTIES[config.case]:
            factor = jax.random.uniform(key, (), minval=1.0 - d, maxval=1.0 + d)
        else:
            factor = jnp.ones(())
        factors[name] = factor
    if config.case == "C":
        factors["friction"] = factors["friction"] * (1.0 - d)
    return {name: jnp.maximum(f, FACTOR_FLOOR) for name, f in factors.items()}


def property_factors_per_env(rng: jax.Array, case_id: jax.Array, deviation: jax.Array) -> dict:
    """property_factors with the case (index into CASES) and deviation as data, not config.

    The same keys and draws, so one compiled program can hold a whole grid of cases and
    deviations (the values agree with property_factors to float rounding).
    """
    from envs.valve.config import CASES
    keys = jax.random.split(rng, len(PROPERTIES))
    varies = jnp.asarray([[name in CASE_PROPERTIES[case] for name in PROPERTIES] for case in CASES])
    factors = {}
    for p, (key, name) in enumerate(zip(keys, PROPERTIES)):
        draw = jax.random.uniform(key, (), minval=1.0 - deviation, maxval=1.0 + deviation)
        factors[name] = jnp.where(varies[case_id, p], draw, 1.0)
    factors["friction"] = factors["friction"] * jnp.where(case_id == CASES.index("C"), 1.0 - deviation, 1.0)
    return {name: jnp.maximum(f, FACTOR_FLOOR) for name, f in factors.items()}


def randomize(model, rng: jax.Array, config: ValveConfig,
              shape_ids: Optional[jax.Array] = None, case_ids: Optional[jax.Array] = None,
              deviations: Optional[jax.Array] = None) -> Tuple[object, object]:
    """Builds a batch of models that differ per environment.

    Args:
      model: the env's mjx.Model (unbatched).
      rng: keys of shape [B, 2] (or [B] typed keys), one per environment.
      config: supplies case, deviation and shape.
      shape_ids: optional int [B] handle shape per environment; default from `config.shape`.
      case_ids, deviations: optional int [B] (index into CASES) and float [B]: each env's own
        case and deviation instead of the config's (a robustness grid in one batch).
    Returns:
      (batched mjx.Model, in_axes): the batched fields carry a leading axis B.
    """
    n_envs = rng.shape[0]
    mj = scene.build_model(config)
    index = scene.ids(mj)
    if shape_ids is None:
        shape_ids = jnp.asarray(shape_ids_for(config, n_envs))
    handle_geoms = jnp.asarray(index["handle_geoms"])
    handle_z = jnp.asarray(mj.geom_pos[index["handle_geoms"], 2])  # unparked heights
    pad_geoms = jnp.asarray(index["pad_geoms"])
    valve_body = index["valve_body"]
    valve_dof = index["valve_dof"]
    arm_act = jnp.asarray(index["arm_actuators"])

    per_env = case_ids is not None
    if per_env:
        case_ids = jnp.asarray(case_ids, jnp.int32)
        deviations = jnp.asarray(deviations, jnp.float32)
    else:  # placeholders, unused: the config's case and deviation are static
        case_ids = deviations = jnp.zeros(n_envs)

    def one(key, shape_id, case_id, deviation):
        f = property_factors_per_env(key, case_id, deviation) if per_env else property_factors(key, config)
        # Park the inactive handles along the valve axis, far above every finger.
        inactive = jnp.arange(len(SHAPES)) != shape_id
        geom_pos = model.geom_pos.at[handle_geoms, 2].set(handle_z + inactive * scene.PARK_OFFSET_M)
        geom_friction = model.geom_friction.at[handle_geoms, 0].multiply(f["friction"])
        geom_friction = geom_friction.at[pad_geoms, 0].multiply(f["friction"])
        body_mass = model.body_mass.at[valve_body].multiply(f["valve_mass"])
        body_inertia = model.body_inertia.at[valve_body].multiply(f["valve_mass"])
        dof_damping = model.dof_damping.at[valve_dof].multiply(f["valve_damping"])
        dof_frictionloss = model.dof_frictionloss.at[valve_dof].multiply(f["valve_frictionloss"])
        s = f["motor_strength"]
        # Position actuator: force = kp*ctrl - kp*q - kv*qdot, clipped to forcerange.
        gainprm = model.actuator_gainprm.at[arm_act, 0].multiply(s)
        biasprm = model.actuator_biasprm.at[arm_act, 1].multiply(s)
        biasprm = biasprm.at[arm_act, 2].multiply(s)
        forcerange = model.actuator_forcerange.at[arm_act].multiply(s)
        return (geom_pos, geom_friction, body_mass, body_inertia, dof_damping, dof_frictionloss,
                gainprm, biasprm, forcerange)

    fields = RANDOMIZED_FIELDS
    values = jax.vmap(one)(rng, shape_ids, case_ids, deviations)
    batched = model.tree_replace(dict(zip(fields, values)))
    in_axes = jax.tree_util.tree_map(lambda _: None, model)
    in_axes = in_axes.tree_replace({name: 0 for name in fields})
    return batched, in_axes



def property_values(env, models) -> dict:
    """Per-environment physical values in a batched model: name -> float array [B] (SI units)."""
    ix = env.index
    return {
        "friction": np.asarray(models.geom_friction[:, ix["pad_geoms"][0], 0]),
        "valve_mass_kg": np.asarray(models.body_mass[:, ix["valve_body"]]),
        "valve_damping_nms": np.asarray(models.dof_damping[:, ix["valve_dof"]]),
        "valve_frictionloss_nm": np.asarray(models.dof_frictionloss[:, ix["valve_dof"]]),
        "motor_strength": np.asarray(models.actuator_forcerange[:, ix["arm_actuators"][0], 1])
        / scene.TORQUE_LIMITS_NM[0],
    }


def underpowered(env, models) -> np.ndarray:
    """[B] bool: the env's arm motors are too weak to hold the arm against its own weight (motor
    strength below scene.holding_strength, about 0.18): under cases A and B at deviation 0.9
    about 5% of envs draw such an arm, and no controller can reach the handle with it."""
    return property_values(env, models)["motor_strength"] < scene.holding_strength(env.config)


def config_underpowered(config: ValveConfig) -> bool:
    """underpowered for a config whose case does not draw motor strength per env: its physics'
    own strength against the bound."""
    return bool(config.physics.motor_strength < scene.holding_strength(config))
