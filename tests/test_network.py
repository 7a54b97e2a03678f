"""NetAIF network and topology: hand-computed examples, counts, batching, determinism, errors.

Pure JAX (no physics), so every test here compiles in well under a second.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs.config_util import ConfigError
from netaif_jax import network, topology
from netaif_jax.config import NetworkConfig, RunConfig, validate_devices


def _three_node(**overrides):
    """1 input -> 1 hidden -> 1 output, no feedback: weights w_ih, w_ho set by hand."""
    config = NetworkConfig(**{"hidden_widths": (1,), "strides": (1, 1), "feedback": False, "essential_test": "none",
                              "hidden_clip": 0.0, "output_mapping": "none", "output_gain": 1.0, **overrides})
    topo = topology.build(config, 1, 1)
    choices = network.Choices.of(config)
    params = network.make_params(config, topo, jax.random.PRNGKey(0))
    state = network.init_state(params, jax.random.PRNGKey(1), choices)
    state = state.replace(w_ih=jnp.array([[0.8]]), w_hh=jnp.zeros((1, 1)), w_ho=jnp.array([[0.5]]))
    return params, state, choices


def test_three_node_resets_exactly_where_the_carried_signal_exceeds_threshold():
    params, state, choices = _three_node(threshold=0.5)
    # Input 0.5: carried |0.5 * 0.8| = 0.4 <= 0.5, hidden_prev = 0: no reset anywhere.
    state, out = network.step(params, state, jnp.array([0.5]), choices)
    assert int(state.resets_last) == 0
    np.testing.assert_allclose(state.w_ih, [[0.8]])
    np.testing.assert_allclose(state.hidden, [0.4], rtol=1e-6)   # 0.5 * 0.8
    np.testing.assert_allclose(out, [0.2], rtol=1e-6)            # 0.4 * 0.5
    # Input 1.0: carried |1.0 * 0.8| = 0.8 > 0.5 -> w_ih redrawn; w_ho carries |0.4 * 0.5| = 0.2: kept.
    state, out = network.step(params, state, jnp.array([1.0]), choices)
    assert int(state.resets_last) == 1
    assert float(state.w_ih[0, 0]) != pytest.approx(0.8)
    np.testing.assert_allclose(state.w_ho, [[0.5]])
    np.testing.assert_allclose(state.hidden, [1.0 * float(state.w_ih[0, 0])], rtol=1e-6)
    assert int(state.resets_total) == 1


def test_presynaptic_and_postsynaptic_rules_look_at_node_signals():
    params, state, choices = _three_node(threshold=0.5, signal_rule="presynaptic")
    # |input| = 0.6 > 0.5 resets w_ih even though the carried signal 0.48 would not.
    state, _ = network.step(params, state, jnp.array([0.6]), choices)
    assert int(state.resets_last) == 1
    params, state, choices = _three_node(threshold=0.5, signal_rule="postsynaptic")
    # hidden_prev = 0 and output_prev = 0: nothing resets, whatever the input.
    state, _ = network.step(params, state, jnp.array([5.0]), choices)
    assert int(state.resets_last) == 0


def test_test_interval_blocks_a_second_reset():
    params, state, choices = _three_node(threshold=0.1, test_interval=3)
    resets = []
    for _ in range(5):
        state, _ = network.step(params, state, jnp.array([10.0]), choices)
        resets.append(int((state.resets_last)))
    # w_ih carries far above threshold every step but may only be redrawn every 4th step;
    # w_ho too once hidden signals are large.
    assert resets[0] >= 1
    w_ih_resets = []
    params, state, choices = _three_node(threshold=0.1, test_interval=3)
    previous = float(state.w_ih[0, 0])
    for _ in range(8):
        state, _ = network.step(params, state, jnp.array([10.0]), choices)
        w_ih_resets.append(float(state.w_ih[0, 0]) != previous)
        previous = float(state.w_ih[0, 0])
    assert w_ih_resets == [True, False, False, False, True, False, False, False]


@pytest.mark.parametrize("patience, expected", [
    (1, [True, True, False, True]),     # Ashby's immediate step: every failed test redraws
    (2, [False, True, False, False]),   # two failures in a row; the passing 3rd test clears the count
])
def test_essential_patience_counts_failed_tests_in_a_row(patience, expected):
    """Channel test every 2 iterations on a one-channel net; the error never shrinks but at
    the third test. Redraws show as changed weights right after each test."""
    params, state, choices = _three_node(threshold=1e6, essential_test="channel", essential_interval=2,
                                         essential_shrink=0.1, essential_floor=0.01,
                                         essential_patience=patience)
    errors = [1.0, 1.0, 1.0, 1.0, 1.0, 0.5, 0.5, 0.5, 0.5]   # tests at iterations 2, 4, 6, 8
    redrawn, previous = [], (float(state.w_ih[0, 0]), float(state.w_ho[0, 0]))
    for t, e in enumerate(errors):
        state, _ = network.step(params, state, jnp.array([e]), choices)
        now = (float(state.w_ih[0, 0]), float(state.w_ho[0, 0]))
        if t in (2, 4, 6, 8):  # the step that ran the test at iteration t
            redrawn.append(now != previous)
        previous = now
    # test 1 (t=2): |1| vs reference 1 -> failed; test 2 (t=4): failed; test 3 (t=6): 0.5 < 0.9 -> passed;
    # test 4 (t=8): 0.5 vs 0.5 -> failed.
    assert redrawn == expected
    assert int(state.essential_strikes[0]) == (0 if patience == 1 else 1)


def test_essential_growth_redraws_a_channel_the_moment_its_error_grows_past_the_bound():
    """Every-iteration bound: |error| above 1.5 x its best since the last redraw -> redraw now."""
    params, state, choices = _three_node(threshold=1e6, essential_test="channel", essential_interval=1000,
                                         essential_floor=0.01, essential_growth=0.5)
    redrawn, previous = [], float(state.w_ih[0, 0])
    for e in (1.0, 0.8, 0.9, 1.3, 1.3, 0.005, 0.05):
        state, _ = network.step(params, state, jnp.array([e]), choices)
        redrawn.append(float(state.w_ih[0, 0]) != previous)
        previous = float(state.w_ih[0, 0])
    # best 1.0, 0.8, 0.8; 1.3 > 1.2 redraws and restarts the best at 1.3; 0.005 sets it lower, and
    # 0.05 > 1.5 x 0.005 is above the floor (0.01): a redraw too.
    assert redrawn == [False, False, False, True, False, False, True]
    assert float(state.essential_best[0]) == pytest.approx(0.05)


@pytest.mark.parametrize("mapping, expected", [("clip", 0.3), ("tanh", 0.3 * np.tanh(2.0))])
def test_command_limit_bounds_the_motor_command(mapping, expected):
    """command_limit bounds the command (clip: +-limit, tanh: limit * tanh); 1 is the old range."""
    params, state, choices = _three_node(threshold=1e6, output_mapping=mapping, output_gain=5.0, command_limit=0.3)
    _, out = network.step(params, state, jnp.array([1.0]), choices)        # 5 * 0.8 * 0.5 = 2.0
    np.testing.assert_allclose(out, [expected], rtol=1e-6)
    params, state, choices = _three_node(threshold=1e6, output_mapping=mapping, output_gain=5.0)
    _, out = network.step(params, state, jnp.array([-1.0]), choices)
    np.testing.assert_allclose(out, [-1.0 if mapping == "clip" else -np.tanh(2.0)], rtol=1e-6)
    with pytest.raises(ConfigError, match="network.command_limit"):
        NetworkConfig(command_limit=1.5)


def test_governed_angle_error_clips_only_when_asked():
    from netaif_jax import control_laws
    from netaif_jax.config import ControlLawConfig
    info = {"target_angle_rad": jnp.float32(-1.5708), "observed_valve_angle_rad": jnp.float32(0.1)}
    off = control_laws.governed_angle_error(info, ControlLawConfig())
    on = control_laws.governed_angle_error(info, ControlLawConfig(max_angle_error_rad=0.5))
    assert float(off) == pytest.approx(-1.6708) and float(on) == pytest.approx(-0.5)
    near = {"target_angle_rad": jnp.float32(0.2), "observed_valve_angle_rad": jnp.float32(0.1)}
    assert float(control_laws.governed_angle_error(near, ControlLawConfig(max_angle_error_rad=0.5))) == pytest.approx(0.1)


def test_uniselector_steps_through_its_table():
    params, state, choices = _three_node(threshold=0.1, weight_distribution="uniselector",
                                         uniselector_positions=5)
    start = int(state.position_ih[0, 0])
    state, _ = network.step(params, state, jnp.array([10.0]), choices)
    assert int(state.position_ih[0, 0]) == (start + 1) % 5
    assert float(state.w_ih[0, 0]) == pytest.approx(float(params.uniselector_table[(start + 1) % 5]))


@pytest.mark.parametrize("widths, strides, feedback, nodes, connections", [
    ((4,), (1, 1), False, 7, 4 * 2 + 4 * 1),            # 2 in, 4 hidden, 1 out, full
    ((6, 6), (3, 3, 3), False, 7 + 12 + 7, 7 * 2 + 12 + 6 * 7 // 3 + 1),
    ((28, 28), (7, 7, 7), True, 7 + 56 + 7, 28 + 2 * 112 + 2 * 112 + 28),
])
def test_topology_counts(widths, strides, feedback, nodes, connections):
    n_in = 2 if widths == (4,) else 7
    n_out = 1 if widths == (4,) else 7
    topo = topology.build(NetworkConfig(hidden_widths=widths, strides=strides, feedback=feedback), n_in, n_out)
    if widths == (6, 6):
        # Hand count: input(7)->h1(6) stride 3: pairs with (a - b) % 3 == 0 -> 7*6 / 3 rounded = 14;
        # h1->h2 stride 3: 12; h2(6)->out(7): 14.
        connections = 14 + 12 + 14
    assert topo.nodes == nodes
    assert topo.connections == connections
    assert topo.bytes == 8 * connections + 4 * nodes


def test_padding_adds_no_connections_and_keeps_results():
    config = NetworkConfig(hidden_widths=(14,), strides=(7, 7), feedback=True, essential_test="none")
    padded = config.replace(padded_hidden=40)
    exact, pad = topology.build(config, 7, 7), topology.build(padded, 7, 7)
    assert pad.n_hidden_padded == 40 and exact.counts() == pad.counts()
    choices = network.Choices.of(config)
    # Jitted: op by op, init_state and step compile dozens of one-op programs (~10 s on 2 cores).
    init_state = jax.jit(network.init_state, static_argnums=2)
    step = jax.jit(network.step, static_argnums=3)
    outs = []
    for topo in (exact, pad):
        params = network.make_params(config, topo, jax.random.PRNGKey(0))
        state = init_state(params, jax.random.PRNGKey(1), choices)
        # Same real weights in both (the padded rows/columns are masked to zero).
        n = exact.n_hidden_padded
        if topo is pad:
            ref = init_state(network.make_params(config, exact, jax.random.PRNGKey(0)),
                             jax.random.PRNGKey(1), choices)
            state = state.replace(w_ih=state.w_ih.at[:, :n].set(ref.w_ih),
                                  w_hh=jnp.zeros((40, 40)).at[:n, :n].set(ref.w_hh),
                                  w_ho=jnp.zeros((40, 7)).at[:n].set(ref.w_ho))
        _, out = step(params, state, jnp.linspace(-0.3, 0.3, 7), choices)
        outs.append(out)
    np.testing.assert_allclose(outs[0], outs[1], rtol=1e-6, atol=1e-7)


def test_vmapped_and_unbatched_steps_agree_and_keys_decide_resets():
    config = NetworkConfig()
    topo = topology.build(config, 7, 7)
    choices = network.Choices.of(config)
    params = network.make_params(config, topo, jax.random.PRNGKey(0))
    keys = jax.random.split(jax.random.PRNGKey(3), 4)
    # Every path jitted (op by op, the vmapped init_state alone compiled ~70 one-op programs).
    states = jax.jit(jax.vmap(network.init_state, in_axes=(None, 0, None)), static_argnums=2)(params, keys, choices)
    errors = jnp.tile(jnp.linspace(-1.0, 1.0, 7), (4, 1))
    step = jax.jit(jax.vmap(network.step, in_axes=(None, 0, 0, None)), static_argnums=3)
    batched_states, batched_out = step(params, states, errors, choices)
    single_init = jax.jit(network.init_state, static_argnums=2)
    single_step = jax.jit(network.step, static_argnums=3)
    for i in range(4):
        single = single_init(params, keys[i], choices)
        single, out = single_step(params, single, errors[i], choices)
        np.testing.assert_allclose(out, batched_out[i], rtol=1e-5, atol=1e-6)
        np.testing.assert_array_equal(single.w_ih, batched_states.w_ih[i])
    again, _ = step(params, states, errors, choices)
    np.testing.assert_array_equal(again.w_ih, batched_states.w_ih)          # same key, same result
    assert not np.array_equal(batched_states.w_ih[0], batched_states.w_ih[1])  # other key, other draws


@pytest.mark.parametrize("changes, field", [
    (dict(hidden_widths=()), "network.hidden_widths"),
    (dict(threshold=-0.1), "network.threshold"),
    (dict(signal_rule="magic"), "network.signal_rule"),
    (dict(weight_distribution="cauchy"), "network.weight_distribution"),
    (dict(strides=(1, 1, 1)), "network.strides"),
])
def test_bad_network_config_names_the_field(changes, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.").replace("[", r"\[")):
        NetworkConfig(**changes)


def test_stride_larger_than_a_layer_is_refused():
    with pytest.raises(ConfigError, match=r"network\.strides\[1\].*<= 4"):
        topology.build(NetworkConfig(hidden_widths=(8, 4), strides=(1, 9, 1)), 7, 7)


def test_envs_not_divisible_by_devices_is_refused():
    with pytest.raises(ConfigError, match="envs.*divisible by the device count 4"):
        validate_devices(RunConfig(envs=6), 4)


def test_run_config_json_round_trip():
    run = RunConfig(envs=8, iterations=300).replace(**{"network.threshold": 0.3, "env.shape": "mixed",
                                                       "network.hidden_widths": [14], "network.strides": [7, 7]})
    assert RunConfig.from_json(run.to_json()) == run


def test_control_law_spd_solve_matches_a_float64_solve():
    """The control law's unrolled Cholesky (fusable on GPU) solves damped Gram systems."""
    from netaif_jax.control_laws import spd_solve
    rng = np.random.default_rng(0)
    solve = jax.jit(jax.vmap(spd_solve))
    jacobians = rng.normal(size=(64, 6, 6)).astype(np.float32)
    jacobians[:8, :, 5] = 0.0  # singular Jacobians: only the damping keeps the Gram matrix definite
    grams = jacobians @ jacobians.transpose(0, 2, 1) + 0.05 ** 2 * np.eye(6, dtype=np.float32)
    rhs = rng.normal(size=(64, 6)).astype(np.float32)
    exact = np.linalg.solve(grams.astype(np.float64), rhs.astype(np.float64)[..., None])[..., 0]
    got = np.asarray(solve(jnp.asarray(grams), jnp.asarray(rhs)))
    relative = np.abs(got - exact).max(axis=1) / np.abs(exact).max(axis=1)
    assert relative.max() < 2e-3, relative.max()          # singular + damped: cond ~ 1e4
    assert np.median(relative) < 1e-5, np.median(relative)


def _noisy_channel(seed=0, n=400, level=0.3, noise_sd=0.02):
    """A converged channel's error: a constant plus white noise (what sensor noise makes of it)."""
    return level + noise_sd * np.random.default_rng(seed).standard_normal(n).astype(np.float32)


@pytest.mark.parametrize("smoothing, margin, most", [(0.0, 0.0, None), (0.9, 3.0, 2)])
def test_essential_noise_options_stop_the_growth_test_chasing_noise(smoothing, margin, most):
    """With both options off, white noise on a settled error trips the 2% growth bound again and
    again; a smoothed test with a 3-sd noise margin redraws at most at the start, while its
    noise estimate settles."""
    params, state, choices = _three_node(threshold=1e6, essential_test="channel", essential_interval=1000,
                                         essential_floor=0.003, essential_growth=0.02,
                                         essential_smoothing=smoothing, essential_noise_margin=margin,
                                         essential_noise_window=50)
    step = jax.jit(lambda s, e: network.step(params, s, e, choices))
    redraws = []
    for e in _noisy_channel():
        before = state.resets_total
        state, _ = step(state, jnp.array([e]))
        redraws.append(int(state.resets_total - before) > 0)
    if most is None:
        assert sum(redraws) > 50          # the noise redraws a working network, over and over
    else:
        assert sum(redraws[100:]) <= most  # once the estimate has settled, the noise passes
        # The estimate is the channel's noise: sd 0.02 (second differences of white noise).
        assert float(jnp.sqrt(state.noise_variance[0])) == pytest.approx(0.02, rel=0.35)


def test_essential_noise_margin_still_redraws_a_real_growth():
    """The margin is k noise sds, not a blindfold: an error that grows well past it is redrawn."""
    params, state, choices = _three_node(threshold=1e6, essential_test="channel", essential_interval=1000,
                                         essential_floor=0.003, essential_growth=0.02,
                                         essential_smoothing=0.5, essential_noise_margin=3.0)
    step = jax.jit(lambda s, e: network.step(params, s, e, choices))
    for e in _noisy_channel(n=200):
        state, _ = step(state, jnp.array([e]))
    before = int(state.resets_total)
    for e in np.linspace(0.3, 0.6, 30, dtype=np.float32):   # drifts away by 15 noise sds
        state, _ = step(state, jnp.array([e]))
    assert int(state.resets_total) > before


def test_essential_noise_options_off_change_nothing():
    """Off (the defaults), the step gives the same floats as a network without the state at all
    would: the tests read the raw error, with no margin."""
    params, state, choices = _three_node(threshold=1e6, essential_test="channel", essential_interval=3,
                                         essential_floor=0.003, essential_growth=0.02)
    noise = network.essential_noise(params, state.replace(iteration=jnp.asarray(5, jnp.int32)), jnp.array([0.7]))
    assert float(noise.tested[0]) == np.float32(0.7) and float(noise.margin[0]) == 0.0


@pytest.mark.parametrize("changes, field", [({"essential_smoothing": 1.0}, "network.essential_smoothing"),
                                            ({"essential_noise_margin": -1.0}, "network.essential_noise_margin"),
                                            ({"essential_noise_window": 0}, "network.essential_noise_window")])
def test_bad_essential_noise_options_name_the_field(changes, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        NetworkConfig(**changes)
