"""Valve motion and sensor noise (paper Tables 5-6), as pure per-environment JAX functions.

The valve base is a mocap body: its pose is set before each control step from the
disturbance state, so the whole valve (hinge, handle) moves and the grasp must follow.
Sensor noise corrupts only what a controller observes, never the physics.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from envs.valve.config import DisturbanceConfig

RAMP_S = 2.0  # circular motions fade in over this time, so that t = 0 matches the grasp pose
DEG = math.pi / 180.0  # the same double math.radians multiplies by, but usable on traced values
# Fields an experiment may scale per env (ValveEnv.apply_experiment's disturbance_gain [6]).
SCALED_FIELDS = ("location_circle_amplitude_m", "orientation_circle_amplitude_deg", "location_walk_speed_m_s",
                 "orientation_walk_speed_deg_s", "location_noise_m", "orientation_noise_deg")


class DisturbanceValues(NamedTuple):
    """A DisturbanceConfig's numbers as (possibly traced, per-env) values: what scaled() returns."""

    location_circle_amplitude_m: jax.Array
    orientation_circle_amplitude_deg: jax.Array
    location_walk_speed_m_s: jax.Array
    orientation_walk_speed_deg_s: jax.Array
    location_noise_m: jax.Array
    orientation_noise_deg: jax.Array
    circle_frequency_hz: float
    circle_convention: str = "through_start"   # static, as in DisturbanceConfig
    walk_persistence_s: float = 0.0             # static
    circle_phase: str = "zero"                  # static


def scaled(cfg: DisturbanceConfig, gain: jax.Array) -> DisturbanceValues:
    """cfg's amplitudes, speeds and noise sds times gain [6] (SCALED_FIELDS order) for one env.

    The config holds the largest value of an experiment's grid; each env's gain in [0, 1]
    picks its point, so one compiled program serves every grid point (values are data).
    """
    return DisturbanceValues(**{name: getattr(cfg, name) * gain[i] for i, name in enumerate(SCALED_FIELDS)},
                             circle_frequency_hz=cfg.circle_frequency_hz, circle_convention=cfg.circle_convention,
                             walk_persistence_s=cfg.walk_persistence_s, circle_phase=cfg.circle_phase)


def init_motion(cfg=None, rng=None) -> dict:
    """Disturbance state of one environment: random-walk offsets (location m [3], tilt rad [2]),
    with a persistent walk (cfg.walk_persistence_s > 0) the walks' unit directions [3], [2]
    (zero: the first step draws them), and with cfg.circle_phase "random" the circles' start
    phase (rad [], U(0, 2 pi), drawn from `rng`, which that option needs). cfg: a
    DisturbanceConfig, or None for the default."""
    motion = {"walk_location_m": jnp.zeros(3), "walk_tilt_rad": jnp.zeros(2)}
    if cfg is not None and cfg.walk_persistence_s > 0:  # static: today's walk carries nothing more
        motion.update(walk_location_direction=jnp.zeros(3), walk_tilt_direction=jnp.zeros(2))
    if cfg is not None and cfg.circle_phase == "random":  # static: a zero phase carries nothing
        if rng is None:
            raise ValueError("init_motion: disturbance.circle_phase 'random' draws the phase from rng; pass one")
        motion["circle_phase_rad"] = jax.random.uniform(rng, (), minval=0.0, maxval=2.0 * math.pi)
    return motion


def _turn(direction: jax.Array, key: jax.Array, dt_s: float, persistence_s: float) -> jax.Array:
    """A unit direction after one step of a random walk on directions with correlation time
    persistence_s (s); a zero direction (the first step) becomes a random one."""
    kick = jnp.sqrt(2.0 * dt_s / persistence_s) * jax.random.normal(key, direction.shape)
    fresh = jnp.all(direction == 0)
    return _unit(jnp.where(fresh, jax.random.normal(jax.random.fold_in(key, 1), direction.shape), direction + kick))


def _unit(v: jax.Array) -> jax.Array:
    return v / jnp.maximum(jnp.linalg.norm(v), 1e-9)


def step_motion(motion: dict, rng: jax.Array, time_s: jax.Array, dt_s: float, cfg):
    """Advances the valve motion by dt. Returns (new motion state, location offset m [3], tilt rad [2]).

    Circular motions run on a circle of radius = amplitude that passes through the start pose
    (circle_convention "through_start") or is centred on it ("centred"), from phase zero or
    from the episode's drawn phase (circle_phase "random"); random walks move
    `speed * dt` per step in a fresh random direction, or (walk_persistence_s > 0) in a
    direction that turns slowly. cfg: a DisturbanceConfig or DisturbanceValues.
    """
    k_loc, k_tilt = jax.random.split(rng)
    new = {}
    if cfg.walk_persistence_s > 0:   # static
        loc_dir = _turn(motion["walk_location_direction"], k_loc, dt_s, cfg.walk_persistence_s)
        tilt_dir = _turn(motion["walk_tilt_direction"], k_tilt, dt_s, cfg.walk_persistence_s)
        new.update(walk_location_direction=loc_dir, walk_tilt_direction=tilt_dir)
    else:
        loc_dir, tilt_dir = _unit(jax.random.normal(k_loc, (3,))), _unit(jax.random.normal(k_tilt, (2,)))
    walk_loc = motion["walk_location_m"] + cfg.location_walk_speed_m_s * dt_s * loc_dir
    walk_tilt = motion["walk_tilt_rad"] + cfg.orientation_walk_speed_deg_s * DEG * dt_s * tilt_dir
    omega = 2.0 * math.pi * cfg.circle_frequency_hz
    ramp = jnp.clip(time_s / RAMP_S, 0.0, 1.0)
    # "through_start": centre one radius away, so the start pose is on the circle; "centred":
    # centre at the start pose, so the offset is the radius itself (ramped in from zero).
    through = 1.0 if cfg.circle_convention == "through_start" else 0.0   # static
    if cfg.circle_phase == "random":   # static: the zero phase keeps today's program
        # Started at phase phi: the offset a (cos(wt + phi) - t cos phi, sin(wt + phi) - t sin phi)
        # (t = through) is zero at t = 0 through the start pose, and phi = 0 is the line below.
        phase = motion["circle_phase_rad"]
        new["circle_phase_rad"] = phase
        cos0, sin0 = jnp.cos(phase), jnp.sin(phase)
        cos_t, sin_t = jnp.cos(omega * time_s + phase), jnp.sin(omega * time_s + phase)
        circle = jnp.stack([cos_t - through * cos0, sin_t - through * sin0])
        cone = jnp.stack([sin_t - through * sin0, through * cos0 - cos_t])
    else:
        circle = jnp.stack([jnp.cos(omega * time_s) - through, jnp.sin(omega * time_s)])
        cone = jnp.stack([jnp.sin(omega * time_s), through - jnp.cos(omega * time_s)])
    loc = walk_loc + jnp.concatenate([cfg.location_circle_amplitude_m * ramp * circle, jnp.zeros(1)])
    tilt = walk_tilt + cfg.orientation_circle_amplitude_deg * DEG * ramp * cone
    return {"walk_location_m": walk_loc, "walk_tilt_rad": walk_tilt, **new}, loc, tilt


def tilt_quat(tilt_rad: jax.Array) -> jax.Array:
    """Unit quaternion (w, x, y, z) of a rotation by the vector (tilt_x, tilt_y, 0)."""
    rotvec = jnp.concatenate([tilt_rad, jnp.zeros(1)])
    angle = jnp.linalg.norm(rotvec)
    axis = rotvec / jnp.maximum(angle, 1e-12)
    return jnp.concatenate([jnp.cos(angle / 2)[None], jnp.sin(angle / 2) * axis])


def observe(rng: jax.Array, handle_pos_m: jax.Array, valve_angle_rad: jax.Array,
            valve_axis: jax.Array, cfg):
    """Sensor model: Gaussian noise on the observed handle position, valve angle and axis.

    Returns (observed handle position m [3], observed angle rad [], observed unit axis [3]).
    cfg: a DisturbanceConfig or DisturbanceValues.
    """
    if _static_zero(cfg.location_noise_m) and _static_zero(cfg.orientation_noise_deg):
        # No noise in this config (Python zeros, not per-env data): the same numbers as
        # adding zero times the draws, without drawing them (threefry is a visible share of
        # a CPU step at thousands of envs).
        return handle_pos_m, valve_angle_rad, _unit(valve_axis)
    k_pos, k_ang, k_axis = jax.random.split(rng, 3)
    sigma_rad = cfg.orientation_noise_deg * DEG
    pos = handle_pos_m + cfg.location_noise_m * jax.random.normal(k_pos, (3,))
    angle = valve_angle_rad + sigma_rad * jax.random.normal(k_ang)
    axis = _unit(valve_axis + sigma_rad * jax.random.normal(k_axis, (3,)))
    return pos, angle, axis


def _static_zero(value) -> bool:
    return isinstance(value, (int, float)) and value == 0
