"""Sensor filters (envs/valve/filters.py): measured noise reduction and attenuation, config
checks, and the env applying them to the observed valve pose (one small compiled program)."""

from __future__ import annotations

import math

from netaif_jax import runtime

runtime.configure()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import envs  # noqa: E402
from envs.config_util import ConfigError  # noqa: E402
from envs.valve import filters  # noqa: E402
from envs.valve.config import FilterConfig, ValveConfig  # noqa: E402

DT_S = 0.01  # the env's control step


def _kalman_track(measurements: np.ndarray, sd: float, accel_sd: float) -> np.ndarray:
    state = filters.kalman_init(measurements[0], sd)

    def body(s, z):
        s = filters.kalman_step(s, z, DT_S, sd, accel_sd)
        return s, s.value

    _, values = jax.lax.scan(body, state, jnp.asarray(measurements[1:]))
    return np.concatenate([measurements[:1], np.asarray(values)])


def test_kalman_cuts_rms_error_of_a_noisy_constant_velocity_signal():
    # Two channels moving at constant rates for 10 s, observed with 2 cm Gaussian noise.
    t = np.arange(1000) * DT_S
    truth = np.stack([0.3 + 0.05 * t, -0.2 + 0.2 * t], -1).astype(np.float32)
    sd = 0.02
    noisy = truth + sd * np.random.default_rng(0).standard_normal(truth.shape).astype(np.float32)
    estimate = _kalman_track(noisy, sd, accel_sd=1e-3)
    raw_rms = np.sqrt(np.mean((noisy - truth) ** 2))
    filtered_rms = np.sqrt(np.mean((estimate - truth) ** 2))
    factor = raw_rms / filtered_rms
    # Measured 6.6x (transient included); the rate is learnt too.
    assert raw_rms == pytest.approx(sd, rel=0.05)
    assert factor > 5.0, factor
    rate = (estimate[-1] - estimate[-200]) / (199 * DT_S)
    np.testing.assert_allclose(rate, [0.05, 0.2], atol=0.01)


def _tone_gain(frequency_hz: float, cutoff_hz: float) -> float:
    """Measured amplitude gain of the low-pass filter on a unit sine (after a 10 s transient)."""
    t = np.arange(3000) * DT_S
    alpha = filters.lowpass_alpha(cutoff_hz, DT_S)
    x = np.sin(2 * np.pi * frequency_hz * t).astype(np.float32)
    _, y = jax.lax.scan(lambda c, v: (filters.lowpass_step(c, v, alpha),) * 2, jnp.float32(0.0), jnp.asarray(x))
    keep = t > 10.0
    basis = np.stack([np.sin(2 * np.pi * frequency_hz * t[keep]), np.cos(2 * np.pi * frequency_hz * t[keep])], -1)
    coef = np.linalg.lstsq(basis, np.asarray(y)[keep], rcond=None)[0]
    return float(np.hypot(*coef))


def test_lowpass_attenuates_a_tone_above_cutoff_as_first_order_filter_does():
    cutoff_hz = 2.0
    high = _tone_gain(20.0, cutoff_hz)   # a decade above the cutoff
    low = _tone_gain(0.2, cutoff_hz)     # a decade below
    continuous_high = 1.0 / math.sqrt(1.0 + (20.0 / cutoff_hz) ** 2)  # 0.0995, -20 dB
    # Measured 0.1064 (-19.5 dB): the discrete filter's exact gain, 7% above the continuous one.
    assert high == pytest.approx(filters.lowpass_gain(20.0, cutoff_hz, DT_S), rel=0.01)
    assert high == pytest.approx(continuous_high, rel=0.10)
    assert high < 0.12
    assert low == pytest.approx(filters.lowpass_gain(0.2, cutoff_hz, DT_S), rel=0.01)
    assert low > 0.99


def test_filter_config_is_checked_and_round_trips():
    with pytest.raises(ConfigError, match=r"'filter.kind' = 'median'.*'none', 'kalman', 'kalman\+lowpass'"):
        FilterConfig(kind="median")
    with pytest.raises(ConfigError, match="'filter.cutoff_hz' = -1"):
        FilterConfig(cutoff_hz=-1.0)
    with pytest.raises(ConfigError, match="'filter.position_measurement_sd_m' = 0"):
        FilterConfig(position_measurement_sd_m=0.0)
    with pytest.raises(ConfigError, match=r"'filter.cutoff_hz' = 60.0.*< 50"):
        ValveConfig(filter=FilterConfig(cutoff_hz=60.0))   # above the 50 Hz Nyquist rate of ctrl_dt
    with pytest.raises(ConfigError, match="'filter.kind'"):
        ValveConfig().replace(**{"filter.kind": "lowpass"})
    cfg = ValveConfig().replace(**{"filter.kind": "kalman+lowpass", "filter.cutoff_hz": 3.0})
    assert ValveConfig.from_json(cfg.to_json()) == cfg
    assert ValveConfig.from_dict(cfg.to_dict()).filter.kind == "kalman+lowpass"


def test_kind_none_adds_nothing_to_the_env_state():
    env = envs.make("valve", shape="square")
    shapes = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
    assert "filter" not in shapes.info and "raw_observed_valve_angle_rad" not in shapes.info
    filtered = envs.make("valve", shape="square", **{"filter.kind": "kalman"})
    assert "filter" in jax.eval_shape(filtered.reset, jax.random.PRNGKey(0)).info


def test_env_filtered_angle_tracks_the_true_angle_better_than_the_raw_one():
    """3 envs, one compiled reset+scan: filter stages off / Kalman / Kalman + low-pass, set per env
    through apply_experiment, with 5 deg orientation noise and a held (zero-action) grasp."""
    env = envs.make("valve", shape="square", **{"filter.kind": "kalman+lowpass",
                                                 "disturbance.orientation_noise_deg": 5.0})
    n, steps = 3, 80
    stages = jnp.asarray([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    gains = jnp.zeros((n, 6)).at[:, 5].set(1.0)   # orientation noise on, at the config's 5 deg
    models, in_axes = env.randomize(jax.random.split(jax.random.PRNGKey(0), n))

    @jax.jit
    def run(keys):
        state = jax.vmap(env.reset_with, in_axes=(in_axes, 0))(models, keys)
        state = jax.vmap(env.apply_experiment)(state, gains, stages)

        def body(s, _):
            s = jax.vmap(env.step_with, in_axes=(in_axes, 0, 0))(models, s, jnp.zeros((n, 7)))
            return s, (s.info["valve_angle_rad"], s.info["observed_valve_angle_rad"],
                       s.info["raw_observed_valve_angle_rad"])
        return jax.lax.scan(body, state, None, length=steps)[1]

    truth, observed, raw = (np.asarray(x) for x in run(jax.random.split(jax.random.PRNGKey(1), n)))
    skip = 20  # the filters start from one noisy observation
    rms = lambda a: np.degrees(np.sqrt(np.mean((a[skip:] - truth[skip:]) ** 2, axis=0)))  # noqa: E731
    raw_rms, observed_rms = rms(raw), rms(observed)
    np.testing.assert_allclose(raw_rms, 5.0, rtol=0.3)          # the sensor noise itself
    assert observed_rms[0] == pytest.approx(raw_rms[0])          # stages off: raw observation
    assert observed_rms[1] < raw_rms[1] / 2, (observed_rms, raw_rms)   # Kalman
    assert observed_rms[2] < observed_rms[1], (observed_rms, raw_rms)  # + low-pass: smoother still


@pytest.mark.parametrize("kind", ["none", "kalman", "kalman+lowpass"])
def test_native_runner_mirrors_the_filters_and_the_valve_circle(kind):
    """envs/valve/native.py's NumPy twin of perturbation.py and filters.py: the same filtered
    pose on the same measurements, and the same circle motion (no random part), as the JAX
    functions the env calls."""
    from envs.valve import native, perturbation
    config = ValveConfig(filter=FilterConfig(kind=kind)).replace(**{
        "disturbance.location_circle_amplitude_m": 0.05, "disturbance.orientation_circle_amplitude_deg": 20.0})
    twin = native.Disturbance(config)
    rng = np.random.default_rng(3)
    t = np.arange(60) * DT_S
    positions = np.stack([0.3 + 0.01 * np.sin(t), 0.02 * t, 0.12 + 0 * t], 1) + 0.005 * rng.standard_normal((60, 3))
    angles = -0.4 * t + 0.03 * rng.standard_normal(60)
    axes = np.asarray([0.0, 0.0, 1.0]) + 0.02 * rng.standard_normal((60, 3))
    state = filters.init(config.filter, jnp.asarray(positions[0], jnp.float32), jnp.float32(angles[0]),
                         jnp.asarray(axes[0] / np.linalg.norm(axes[0]), jnp.float32))
    twin.observe(positions[0], angles[0], axes[0])
    for k in range(1, 60):
        unit_axis = axes[k] / np.linalg.norm(axes[k])
        state, (pos, angle, axis) = filters.step(config.filter, state, jnp.asarray(positions[k], jnp.float32),
                                                 jnp.float32(angles[k]), jnp.asarray(unit_axis, jnp.float32), DT_S)
        if kind == "none":
            pos, angle, axis = jnp.asarray(positions[k]), angles[k], jnp.asarray(unit_axis)
        mine = twin.observe(positions[k], angles[k], axes[k])
        np.testing.assert_allclose(mine[0], np.asarray(pos), atol=2e-6)
        np.testing.assert_allclose(mine[1], float(angle), atol=2e-6)
        np.testing.assert_allclose(mine[2], np.asarray(axis), atol=2e-6)
    motion = perturbation.init_motion()
    for k in range(1, 400, 37):
        time_s = k * DT_S
        _, offset, tilt = perturbation.step_motion(motion, jax.random.PRNGKey(k), jnp.float32(time_s), DT_S,
                                                   config.disturbance)
        twin_offset, twin_tilt = twin.motion(time_s)
        np.testing.assert_allclose(twin_offset, np.asarray(offset), atol=1e-6)
        np.testing.assert_allclose(twin_tilt, np.asarray(tilt), atol=1e-6)
        np.testing.assert_allclose(native.Disturbance.tilt_quat(twin_tilt), np.asarray(perturbation.tilt_quat(tilt)),
                                   atol=1e-6)
