"""Sensor filters for the observed valve pose (paper Table 6): pure, per-environment JAX.

A constant-velocity Kalman filter and a first-order low-pass filter, applied by the env to
what `perturbation.observe` returns (handle position [3], hinge angle [], axis [3]), so
every method sees the same filtered observation. They never touch the physics, and with
`filter.kind == "none"` the env does not call them at all.

Every function works on one environment (leading axes are channels); vmap for a batch.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp

from envs.valve.config import FilterConfig

# Initial rate uncertainty: the filter starts from one observation and knows nothing of the
# rate, so its variance is large next to any rate the valve reaches (units/s)^2.
INITIAL_RATE_VARIANCE = 1.0


class KalmanState(NamedTuple):
    """Constant-velocity Kalman state of n independent channels.

    value [n], rate [n] (value units per second), covariance [n, 2, 2] of (value, rate).
    """

    value: jax.Array
    rate: jax.Array
    covariance: jax.Array


def kalman_init(first_measurement: jax.Array, measurement_sd: jax.Array) -> KalmanState:
    """Starts at the first measurement [n] with zero rate; variance = measurement noise."""
    z = jnp.asarray(first_measurement, jnp.float32)
    r = jnp.broadcast_to(jnp.asarray(measurement_sd, jnp.float32) ** 2, z.shape)
    cov = jnp.zeros(z.shape + (2, 2), jnp.float32)
    cov = cov.at[..., 0, 0].set(r).at[..., 1, 1].set(INITIAL_RATE_VARIANCE)
    return KalmanState(value=z, rate=jnp.zeros_like(z), covariance=cov)


def kalman_step(state: KalmanState, measurement: jax.Array, dt_s: float, measurement_sd: jax.Array,
                accel_sd: jax.Array) -> KalmanState:
    """One predict + update of the constant-velocity model, per channel.

    Model: value' = rate, rate' = white acceleration of spectral density accel_sd^2, so the
    discrete process noise is accel_sd^2 * [[dt^3/3, dt^2/2], [dt^2/2, dt]]. The measurement
    is the value plus Gaussian noise of sd `measurement_sd`. Returns the posterior state;
    its `value` [n] is the filtered signal.
    """
    dt = dt_s
    q = jnp.asarray(accel_sd, jnp.float32) ** 2
    r = jnp.asarray(measurement_sd, jnp.float32) ** 2
    # Predict: x = F x, P = F P F^T + Q with F = [[1, dt], [0, 1]].
    value = state.value + dt * state.rate
    rate = state.rate
    p00, p01 = state.covariance[..., 0, 0], state.covariance[..., 0, 1]
    p11 = state.covariance[..., 1, 1]
    p00 = p00 + 2 * dt * p01 + dt * dt * p11 + q * dt ** 3 / 3
    p01 = p01 + dt * p11 + q * dt ** 2 / 2
    p11 = p11 + q * dt
    # Update with H = [1, 0]: gain K = P H^T / (H P H^T + R).
    innovation = measurement - value
    s = p00 + r
    k0, k1 = p00 / s, p01 / s
    value = value + k0 * innovation
    rate = rate + k1 * innovation
    cov = jnp.stack([jnp.stack([(1 - k0) * p00, (1 - k0) * p01], -1),
                     jnp.stack([(1 - k0) * p01, p11 - k1 * p01], -1)], -2)
    return KalmanState(value=value, rate=rate, covariance=cov)


def lowpass_alpha(cutoff_hz: float, dt_s: float) -> float:
    """Smoothing factor of y += alpha * (x - y): the first-order filter 1 / (1 + s / (2 pi fc)),
    discretized exactly for a sample-and-hold input (alpha = 1 - exp(-2 pi fc dt))."""
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt_s)


def lowpass_step(previous_output: jax.Array, signal: jax.Array, alpha: float) -> jax.Array:
    """One step of the first-order low-pass filter (any shape)."""
    return previous_output + alpha * (signal - previous_output)


def lowpass_gain(frequency_hz: float, cutoff_hz: float, dt_s: float) -> float:
    """Analytic amplitude gain |H| of `lowpass_step` for a tone at frequency_hz.

    H(z) = alpha / (1 - (1 - alpha) z^-1) at z = exp(i 2 pi f dt); below ~1/10 of the sample
    rate it equals the continuous first-order gain 1 / sqrt(1 + (f / fc)^2) to a few percent.
    """
    alpha = lowpass_alpha(cutoff_hz, dt_s)
    w = 2.0 * math.pi * frequency_hz * dt_s
    return alpha / abs(1.0 - (1.0 - alpha) * complex(math.cos(w), -math.sin(w)))


# ----- the env's observation filter ----------------------------------------------------------------
def _unit(v: jax.Array) -> jax.Array:
    return v / jnp.maximum(jnp.linalg.norm(v), 1e-9)


def _pack(pos_m, angle_rad, axis) -> jax.Array:
    """Observed pose as 7 channels: position m [3], angle rad [1], axis [3]."""
    return jnp.concatenate([pos_m, angle_rad[None], axis])


def _unpack(channels: jax.Array):
    return channels[:3], channels[3], _unit(channels[4:])


def _noise_sd(cfg: FilterConfig):
    """Per-channel measurement sd [7] and acceleration sd [7] the Kalman filter assumes."""
    deg = math.pi / 180.0
    measurement = jnp.asarray([cfg.position_measurement_sd_m] * 3 + [cfg.orientation_measurement_sd_deg * deg] * 4,
                              jnp.float32)
    accel = jnp.asarray([cfg.position_accel_sd_m_s2] * 3 + [cfg.orientation_accel_sd_deg_s2 * deg] * 4,
                        jnp.float32)
    return measurement, accel


def init(cfg: FilterConfig, pos_m, angle_rad, axis) -> dict:
    """Filter state of one env from its first observation (output = that observation)."""
    z = _pack(pos_m, angle_rad, axis)
    measurement_sd, _ = _noise_sd(cfg)
    return {"kalman": kalman_init(z, measurement_sd), "lowpass": z}


def step(cfg: FilterConfig, state: dict, pos_m, angle_rad, axis, dt_s: float,
         stages: Optional[jax.Array] = None):
    """Filters one new observation. Returns (state, (position m [3], angle rad [], unit axis [3])).

    stages: optional [2] floats (Kalman on, low-pass on) that override `cfg.kind` per env, so
    one compiled program can hold Table 6's cases A, B and C side by side; both filters keep
    running, only the output is selected.
    """
    z = _pack(pos_m, angle_rad, axis)
    measurement_sd, accel_sd = _noise_sd(cfg)
    kalman = kalman_step(state["kalman"], z, dt_s, measurement_sd, accel_sd)
    if stages is None:
        use_kalman = cfg.kind in ("kalman", "kalman+lowpass")
        use_lowpass = cfg.kind == "kalman+lowpass"
        first = kalman.value if use_kalman else z
        low = lowpass_step(state["lowpass"], first, lowpass_alpha(cfg.cutoff_hz, dt_s))
        out = low if use_lowpass else first
    else:
        first = jnp.where(stages[0] > 0, kalman.value, z)
        low = lowpass_step(state["lowpass"], first, lowpass_alpha(cfg.cutoff_hz, dt_s))
        out = jnp.where(stages[1] > 0, low, first)
    return {"kalman": kalman, "lowpass": low}, _unpack(out)
