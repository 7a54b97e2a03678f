"""The valve-motion readings the paper's words allow (envs/valve/perturbation.py, issue 47):
circles through or about the start pose, and a walk whose direction is fresh each step or
persists. Pure functions of the disturbance state; the NumPy twin (envs/valve/native.py)
follows the JAX formulas."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs.config_util import ConfigError
from envs.valve import native, perturbation
from envs.valve.config import DisturbanceConfig, ValveConfig

DT_S = 0.01


def _path(cfg: DisturbanceConfig, seconds: float, key: int = 0):
    """Offsets [T, 3] and tilts [T, 2] of one env's valve over `seconds` of control steps."""
    steps = int(round(seconds / DT_S))

    def body(motion, inputs):
        k, t = inputs
        motion, offset, tilt = perturbation.step_motion(motion, k, t, DT_S, cfg)
        return motion, (offset, tilt)
    keys = jax.random.split(jax.random.PRNGKey(key), steps)
    times = DT_S * jnp.arange(1, steps + 1, dtype=jnp.float32)
    start = perturbation.init_motion(cfg, jax.random.PRNGKey(10_000 + key))
    _, (offsets, tilts) = jax.lax.scan(body, start, (keys, times))
    return np.asarray(offsets), np.asarray(tilts)


@pytest.mark.parametrize("convention, widest", [("through_start", 2.0), ("centred", 1.0)])
def test_a_circle_s_largest_deviation_is_twice_or_once_its_amplitude(convention, widest):
    cfg = DisturbanceConfig(location_circle_amplitude_m=0.05, orientation_circle_amplitude_deg=20.0,
                            circle_convention=convention)
    offsets, tilts = _path(cfg, 10.0)     # one period at 0.1 Hz
    np.testing.assert_allclose(np.linalg.norm(offsets, axis=1).max(), widest * 0.05, rtol=0.01)
    np.testing.assert_allclose(np.degrees(np.linalg.norm(tilts, axis=1)).max(), widest * 20.0, rtol=0.01)
    assert np.linalg.norm(offsets[0]) < 1e-3 and np.degrees(np.linalg.norm(tilts[0])) < 0.5   # ramps in from the start


def test_a_persistent_walk_drifts_at_its_speed_where_a_fresh_one_jitters():
    fresh = DisturbanceConfig(location_walk_speed_m_s=0.2, orientation_walk_speed_deg_s=20.0)
    lasting = DisturbanceConfig(location_walk_speed_m_s=0.2, orientation_walk_speed_deg_s=20.0, walk_persistence_s=1.0)
    drift = {}
    for name, cfg in (("fresh", fresh), ("lasting", lasting)):
        offsets, tilts = _path(cfg, 5.0)
        steps = np.linalg.norm(np.diff(offsets, axis=0), axis=1)
        np.testing.assert_allclose(steps, 0.2 * DT_S, rtol=1e-3)      # the same speed either way
        drift[name] = np.linalg.norm(offsets[-1])
    # 500 steps of 2 mm: a fresh direction each step nets ~sqrt(500) x 2 mm = 4.5 cm; a
    # direction held for ~1 s nets metres' worth of its 1 m path.
    assert drift["fresh"] < 0.15 and drift["lasting"] > 0.3, drift


def test_the_numpy_twin_follows_the_centred_circle():
    cfg = ValveConfig(disturbance=DisturbanceConfig(location_circle_amplitude_m=0.05,
                                                     orientation_circle_amplitude_deg=20.0, circle_convention="centred"))
    twin = native.Disturbance(cfg)
    for k in range(1, 400, 37):
        time_s = k * DT_S
        _, offset, tilt = perturbation.step_motion(perturbation.init_motion(cfg.disturbance), jax.random.PRNGKey(k),
                                                   jnp.float32(time_s), DT_S, cfg.disturbance)
        twin_offset, twin_tilt = twin.motion(time_s)
        np.testing.assert_allclose(twin_offset, np.asarray(offset), atol=1e-6)
        np.testing.assert_allclose(twin_tilt, np.asarray(tilt), atol=1e-6)


def _paths(cfg: DisturbanceConfig, seconds: float, keys):
    """_path for several episode keys in one compiled program: offsets [K, T, 3], tilts [K, T, 2]."""
    steps = int(round(seconds / DT_S))
    times = DT_S * jnp.arange(1, steps + 1, dtype=jnp.float32)

    def one(key):
        def body(motion, inputs):
            k, t = inputs
            motion, offset, tilt = perturbation.step_motion(motion, k, t, DT_S, cfg)
            return motion, (offset, tilt)
        start = perturbation.init_motion(cfg, jax.random.fold_in(key, 1))
        return jax.lax.scan(body, start, (jax.random.split(key, steps), times))[1]
    offsets, tilts = jax.jit(jax.vmap(one))(jnp.stack([jax.random.PRNGKey(k) for k in keys]))
    return np.asarray(offsets), np.asarray(tilts)


def test_a_random_phase_gives_each_episode_its_own_start_on_the_same_circle():
    """disturbance.circle_phase "random": each episode starts its circles at a drawn phase, so a
    circle row's envs are distinct episodes; the circle keeps its radius, its widest deviation and
    its start at the grasp pose, and the NumPy twin follows the JAX formula at the same phase."""
    for convention, widest in (("through_start", 2.0), ("centred", 1.0)):
        cfg = DisturbanceConfig(location_circle_amplitude_m=0.05, orientation_circle_amplitude_deg=20.0,
                                circle_convention=convention, circle_phase="random")
        offsets, tilts = _paths(cfg, 10.0, keys=range(3))
        np.testing.assert_allclose(np.linalg.norm(offsets, axis=2).max(axis=1), widest * 0.05, rtol=0.01)
        np.testing.assert_allclose(np.degrees(np.linalg.norm(tilts, axis=2)).max(axis=1), widest * 20.0, rtol=0.01)
        assert np.linalg.norm(offsets[:, 0], axis=1).max() < 1e-3
        assert np.degrees(np.linalg.norm(tilts[:, 0], axis=1)).max() < 0.5
        # Three draws, three paths (the zero phase gives one path for every key: below).
        assert min(np.abs(offsets[a] - offsets[b]).max() for a, b in ((0, 1), (1, 2), (0, 2))) > 1e-3
    zero, _ = _paths(DisturbanceConfig(location_circle_amplitude_m=0.05), 3.0, keys=(0, 1))
    np.testing.assert_array_equal(zero[0], zero[1])
    # The NumPy twin at the JAX draw's phase, which step_motion carries on unchanged.
    cfg = ValveConfig(disturbance=DisturbanceConfig(location_circle_amplitude_m=0.05, orientation_circle_amplitude_deg=20.0,
                                                     circle_phase="random"))
    motion = perturbation.init_motion(cfg.disturbance, jax.random.PRNGKey(3))
    twin = native.Disturbance(cfg)
    twin.reset(np.random.default_rng(0))
    assert 0.0 <= twin.circle_phase_rad < 2 * np.pi
    twin.circle_phase_rad = float(motion["circle_phase_rad"])
    step = jax.jit(lambda m, k, t: perturbation.step_motion(m, k, t, DT_S, cfg.disturbance))
    for k in range(1, 400, 37):
        time_s = k * DT_S
        after, offset, tilt = step(motion, jax.random.PRNGKey(k), jnp.float32(time_s))
        assert float(after["circle_phase_rad"]) == float(motion["circle_phase_rad"])
        twin_offset, twin_tilt = twin.motion(time_s)
        np.testing.assert_allclose(twin_offset, np.asarray(offset), atol=1e-6)
        np.testing.assert_allclose(twin_tilt, np.asarray(tilt), atol=1e-6)
    # The env draws it at reset, one phase per episode key.
    import envs
    env = envs.make("valve", ValveConfig(shape="square", backend="mujoco", disturbance=cfg.disturbance))
    states = jax.jit(jax.vmap(env.reset))(jnp.stack([jax.random.PRNGKey(0), jax.random.PRNGKey(1)]))
    phases = np.asarray(states.info["motion"]["circle_phase_rad"])
    assert phases[0] != phases[1] and np.all((0.0 <= phases) & (phases < 2 * np.pi))


def test_a_wrong_convention_is_named_before_anything_runs():
    with pytest.raises(ConfigError, match="disturbance.circle_convention"):
        DisturbanceConfig(circle_convention="spiral")
    with pytest.raises(ConfigError, match="disturbance.circle_phase.*'zero', 'random'"):
        DisturbanceConfig(circle_phase="sometimes")
    with pytest.raises(ConfigError, match="disturbance.walk_persistence_s"):
        DisturbanceConfig(walk_persistence_s=-1.0)
    # The default state carries nothing for the persistent walk: today's program is unchanged.
    assert set(perturbation.init_motion(DisturbanceConfig())) == {"walk_location_m", "walk_tilt_rad"}


def test_the_arm_speed_limit_raises_the_cap_without_changing_the_gain():
    """env.arm_speed_limit_rad_s: a command below 1 moves the joint target exactly as by default
    (the loop gain); a larger one moves it faster, up to the limit (NumPy runtime and JAX env)."""
    from envs.valve.native import NativeValve
    moved = {}
    for limit in (0.0, 3.1):
        config = ValveConfig(shape="square", arm_speed_limit_rad_s=limit)
        for command in (0.5, 3.0, 10.0):
            valve = NativeValve(config)
            valve.reset(0)
            before = valve.data.ctrl.copy()
            valve.step(np.asarray([command, 0, 0, 0, 0, 0, 0.0]))
            moved[limit, command] = float(valve.data.ctrl[valve.index["arm_actuators"][0]] - before[valve.index["arm_actuators"][0]])
    scale = ValveConfig().action_scale_rad
    assert moved[0.0, 0.5] == pytest.approx(0.5 * scale) == pytest.approx(moved[3.1, 0.5])   # same gain
    assert moved[0.0, 3.0] == pytest.approx(scale) and moved[0.0, 10.0] == pytest.approx(scale)   # 0.5 rad/s
    assert moved[3.1, 3.0] == pytest.approx(3.0 * scale)
    assert moved[3.1, 10.0] == pytest.approx(3.1 * ValveConfig().scene.ctrl_dt_s)   # 3.1 rad/s at 100 Hz
    # The JAX env clips the same way (it is the one step both backends share).
    import envs
    env = envs.make("valve", ValveConfig(shape="square", backend="mujoco", arm_speed_limit_rad_s=3.1))
    state = env.reset(jax.random.PRNGKey(0))
    after = env.step(state, jnp.asarray([10.0, 0, 0, 0, 0, 0, 0]))
    arm0 = env.index["arm_actuators"][0]
    assert float(after.pipeline_state.ctrl[arm0] - state.pipeline_state.ctrl[arm0]) == pytest.approx(0.031, rel=1e-5)


def test_pd_deploys_under_the_arm_speed_limit_with_the_same_unsaturated_commands():
    """PD bounds its arm commands by the env's arm limit (issue 47: PD deploys under the robot's
    speed limit): by default at 1, under arm_speed_limit_rad_s=3.1 at 6.2; a command below 1 is
    the same either way (the loop gain does not change), and the gripper stays bounded by 1."""
    import envs
    from baselines import pd
    from netaif_jax.config import ControlLawConfig
    actions = {}
    for limit in (0.0, 3.1):
        env = envs.make("valve", ValveConfig(shape="square", backend="mujoco", arm_speed_limit_rad_s=limit))
        state = env.reset(jax.random.PRNGKey(0))
        for kp in (1e-3, 1e4):                      # unsaturated, and far past any limit
            policy = pd.make_policy(env, pd.PDConfig(kp=kp), ControlLawConfig())
            action, _ = policy(env.sys, state, pd.init_state())
            actions[limit, kp] = np.asarray(action)
    np.testing.assert_array_equal(actions[0.0, 1e-3], actions[3.1, 1e-3])
    assert np.abs(actions[0.0, 1e-3]).max() < 1.0
    assert np.abs(actions[0.0, 1e4][:6]).max() == pytest.approx(1.0)
    limit = ValveConfig(arm_speed_limit_rad_s=3.1).arm_action_limit
    assert limit == pytest.approx(6.2)
    assert np.abs(actions[3.1, 1e4][:6]).max() == pytest.approx(limit)
    assert np.abs(actions[3.1, 1e4][6]) <= 1.0


def test_a_frozen_trained_start_deploys_under_the_speed_limit_and_the_online_learner_keeps_its_cap():
    """The trained protocol deploys under the robot's speed limit (issue 47): a frozen start with
    the clip mapping bounds its commands by init.speed_limit_command_cap (3.1, round 12) or, with
    the cap at 0, by the env's arm limit (6.2 at 3.1 rad/s), where the network's own cap stays for
    the online learner, adaptive starts (they redraw) and tanh (whose limit scales every command,
    so widening it would change the loop gain). The run's template, which the compiled program
    reads, carries the number."""
    from netaif_jax import rollout
    from netaif_jax.config import RunConfig, deployed_command_limit, resolve_init
    arm_limit = ValveConfig(arm_speed_limit_rad_s=3.1).arm_action_limit

    def limit(speed, path="", mode="frozen", mapping="clip", cap=None):
        run = RunConfig(envs=3).replace(**{"env.arm_speed_limit_rad_s": speed, "init.path": path,
                                           "init.mode": mode, "network.output_mapping": mapping})
        if cap is not None:
            run = run.replace(**{"init.speed_limit_command_cap": cap})
        return deployed_command_limit(resolve_init(run))
    assert limit(3.1, "trained_run") == pytest.approx(3.1)               # round 12's cap
    assert limit(3.1, "trained_run", cap=0.0) == pytest.approx(arm_limit)  # no cap: the arm's limit
    assert limit(0.0, "trained_run") == 1.0           # no speed limit: the trained cap
    assert limit(3.1) == 1.0                           # the online learner keeps its cap
    assert limit(3.1, "trained_run", mode="adaptive") == 1.0
    assert limit(3.1, "trained_run", mode="online") == 1.0
    assert limit(3.1, "trained_run", mapping="tanh") == 1.0
    run = resolve_init(RunConfig(envs=3).replace(**{"env.backend": "mujoco", "env.arm_speed_limit_rad_s": 3.1,
                                                    "init.path": "trained_run"}))
    template = rollout.Experiment(run).template()
    assert float(template.network.command_limit) == pytest.approx(3.1)


def test_a_frozen_start_under_the_speed_limit_takes_round_9_s_lead_unless_told_otherwise():
    """init.speed_limit_lead_time_s (0.1 s, round 9's choice): a frozen trained start under the
    speed limit leads the observed pose by it where the law sets no lead; a lead set by hand, no
    speed limit, the online learner, adaptive starts and 0 keep the law as it is. Idempotent."""
    from netaif_jax.config import RunConfig, resolve_init

    def lead(speed, path="trained_run", **fields):
        run = RunConfig().replace(**{"env.arm_speed_limit_rad_s": speed, "init.path": path, **fields})
        return resolve_init(run).control_law.lead_time_s
    assert lead(3.1) == pytest.approx(0.1)
    assert lead(0.0) == 0.0
    assert lead(3.1, path="") == 0.0
    assert lead(3.1, **{"init.mode": "adaptive"}) == 0.0
    assert lead(3.1, **{"control_law.lead_time_s": 0.3}) == pytest.approx(0.3)
    assert lead(3.1, **{"init.speed_limit_lead_time_s": 0.0}) == 0.0
    once = resolve_init(RunConfig().replace(**{"env.arm_speed_limit_rad_s": 3.1, "init.path": "trained_run"}))
    assert resolve_init(once) == once
    with pytest.raises(ConfigError, match="init.speed_limit_lead_time_s"):
        RunConfig().replace(**{"init.speed_limit_lead_time_s": -1.0})
