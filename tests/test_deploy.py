"""Export and deployment: the controller file, the NumPy runtime against JAX, and sim-to-sim.

One small real pipeline shared by every test: 2 grasped square valves trained for 1,000
iterations on MJX (the 2-env, 50-iteration chunk program test_checkpoint also compiles),
checkpointed with orbax, exported with `netaif export`, then deployed fresh (trained
weights, zero signals) both on MJX and on native MuJoCo with the NumPy controller.
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs.config_util import ConfigError
from envs.valve import native
from envs.valve.env import FINGER_SPEED_M_PER_STEP
from experiments import sim_to_sim
from experiments.cli import main as cli
from netaif_jax import checkpoint, control_laws, deploy, export, network, rollout
from netaif_jax.config import RunConfig

TRAIN = RunConfig(envs=2, iterations=1000, chunk=50, seed=0)
DEPLOY_ITERATIONS = 1500
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory):
    """Train, checkpoint, export. Returns a dict of everything later tests look at."""
    out = tmp_path_factory.mktemp("deploy")
    experiment = rollout.Experiment(TRAIN)
    key = jax.random.PRNGKey(TRAIN.seed)
    init_fn, advance_fn, _ = experiment.compile(key)
    params, carry = init_fn(key)
    for _ in range(TRAIN.iterations // TRAIN.chunk):
        carry, _ = advance_fn(params, carry)
    mgr = checkpoint.manager(str(out / "checkpoints"))
    checkpoint.save(mgr, TRAIN.iterations, params, carry, TRAIN, experiment.topology.counts())
    artifact = str(out / "controller.netaif")
    assert cli.main(["export", str(out), "--out", artifact, "--json"]) == 0
    return {"out": out, "experiment": experiment, "init_fn": init_fn, "advance_fn": advance_fn,
            "params": params, "carry": carry, "artifact": artifact}


@pytest.fixture(scope="module")
def native_run(pipeline):
    """sim-to-sim: the exported controller on native MuJoCo, 2 fresh grasped square episodes."""
    return sim_to_sim.deploy_check(pipeline["artifact"], shape="square", episodes=2,
                                   iterations=DEPLOY_ITERATIONS, seed=0)


def test_export_picks_the_best_env_and_writes_a_small_checked_file(pipeline):
    manifest, tensors = deploy.read_artifact(pipeline["artifact"])
    final = np.abs(np.asarray(pipeline["carry"].env_state.info["angle_error_deg"]))
    assert manifest["source"]["env_index"] == int(np.argmin(final))
    assert manifest["source"]["final_error_deg"] == pytest.approx(float(final.min()))
    # The run recorded its resolved config (env.backend "auto" -> the physics that ran).
    from netaif_jax.config import resolve_backend
    assert manifest["source"]["config_sha256"] == export.config_sha256(resolve_backend(TRAIN))
    assert manifest["topology"]["connections"] == 28 == tensors["weights"].size
    # Weights as the paper counts them: 8 bytes a connection (float32 + two int16 indices).
    assert tensors["weights"].nbytes + tensors["edge_src"].nbytes + tensors["edge_dst"].nbytes == 8 * 28
    assert os.path.getsize(pipeline["artifact"]) < 16_304
    # The file is a standard safetensors file.
    from safetensors.numpy import load_file
    loaded = load_file(pipeline["artifact"])
    np.testing.assert_array_equal(loaded["weights"], tensors["weights"])
    assert os.path.getsize(pipeline["artifact"] + ".stablehlo") > 0


def test_an_exported_file_knows_its_shape_and_deploy_check_runs_it(pipeline, tmp_path, capsys):
    """source.shape is the exported network's own handle, also from a mixed-shape run, and
    `netaif deploy-check` runs that shape when --shape is not given. No new program: the export
    of a mixed batch is the pipeline's carry with other shape ids, and the mixed run's file is
    the pipeline's file with its run's shape rewritten."""
    manifest, tensors = deploy.read_artifact(pipeline["artifact"])
    assert manifest["source"]["shape"] == "square"
    mixed_carry = pipeline["carry"].replace(shape_ids=jnp.asarray([0, 1], jnp.int32))
    exported, _ = export.controller_artifact(pipeline["experiment"], pipeline["params"], mixed_carry, 1, {})
    assert exported["source"]["shape"] == "triangle"
    mixed = json.loads(json.dumps(manifest))
    mixed["source"]["config"]["env"]["shape"] = "mixed"
    mixed["source"]["shape"] = "triangle"
    path = str(tmp_path / "mixed.netaif")
    deploy.write_artifact(path, mixed, tensors)
    assert sim_to_sim.env_config(mixed).shape == "triangle"
    assert sim_to_sim.env_config(mixed, shape="circle").shape == "circle"   # --shape still wins
    capsys.readouterr()
    assert cli.main(["deploy-check", path, "--episodes", "1", "--iterations", "2", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["shape"] == "triangle"
    # A file from before source.shape existed, of a mixed run: refused by name, before any episode.
    del mixed["source"]["shape"]
    old = str(tmp_path / "old_mixed.netaif")
    deploy.write_artifact(old, mixed, tensors)
    with pytest.raises(ConfigError, match="no source.shape.*pass --shape"):
        sim_to_sim.deploy_check(old, episodes=1, iterations=1)
    assert cli.main(["deploy-check", old, "--episodes", "1", "--iterations", "1"]) == 2


def test_numpy_network_matches_jax_step_on_a_recorded_sequence(pipeline, native_run):
    """Same inputs, same random candidates: outputs agree to float32 rounding, step after step."""
    experiment = pipeline["experiment"]
    index = json.loads(json.dumps(deploy.read_artifact(pipeline["artifact"])[0]["source"]))["env_index"]
    params, state = export.one_network(experiment, pipeline["params"], pipeline["carry"], index)
    controller = deploy.Controller.load(pipeline["artifact"])
    # A recorded error sequence: the control law's errors of a native episode, scaled up so
    # that weights reset often (and an essential-variable check or two falls inside).
    controller.reset(seed=3)
    env = native.NativeValve(sim_to_sim.env_config(controller.manifest, shape="square"))
    observation = env.reset(3)
    errors = []
    for _ in range(120):
        errors.append(controller.error(observation))
        observation = env.step(controller.step(observation))
    errors = np.asarray(errors, np.float32) * np.float32(30.0)

    def body(s, e):
        candidates = network.draw_candidates(params, s, experiment.choices)
        s, command = network.apply(params, s, e, candidates, experiment.choices)
        return s, (candidates, command, s.hidden)

    final_state, (candidates, commands, hidden) = jax.jit(
        lambda s, e: jax.lax.scan(body, s, e))(state, jnp.asarray(errors))
    src, dst, blocks = export.edges(experiment.topology)
    controller.reset(from_export=True)
    assert controller.network.iteration == int(state.iteration)
    resets = 0
    for t in range(len(errors)):
        values = export.gather(blocks, *(np.asarray(c[t]) for c in candidates[:3]))
        positions = export.gather(blocks, *(np.asarray(c[t]) for c in candidates[3:]))
        command = controller.step_error(errors[t], (values, positions))
        resets += controller.network.resets_last
        np.testing.assert_allclose(command, np.asarray(commands[t]), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(controller.network.hidden, np.asarray(hidden[t]), rtol=1e-5, atol=1e-6)
    assert resets == int(final_state.resets_total - state.resets_total) and resets > 10
    np.testing.assert_array_equal(controller.network.weights, export.gather(
        blocks, final_state.w_ih, final_state.w_hh, final_state.w_ho))
    # The StableHLO artifact reloads and computes the same step as network.step.
    exported = jax.export.deserialize(open(pipeline["artifact"] + ".stablehlo", "rb").read())
    new_leaves, command = exported.call(jax.tree_util.tree_leaves(params), jax.tree_util.tree_leaves(state),
                                        jnp.asarray(errors[0]))
    reference_state, reference_command = network.step(params, state, jnp.asarray(errors[0]), experiment.choices)
    np.testing.assert_array_equal(np.asarray(command), np.asarray(reference_command))
    for a, b in zip(new_leaves, jax.tree_util.tree_leaves(reference_state)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def _replay_against_jax(experiment, params, state, choices, controller, errors):
    """Runs JAX's network step over `errors` [T, I] and the NumPy controller on the same errors
    and JAX's candidate draws (in edge order); asserts equal commands at every step. Returns
    (redraws the NumPy network made, JAX's final NetworkState)."""
    def body(s, e):
        candidates = network.draw_candidates(params, s, choices)
        s, command = network.apply(params, s, e, candidates, choices)
        return s, (candidates, command)

    final_state, (candidates, commands) = jax.jit(lambda s, e: jax.lax.scan(body, s, e))(state, jnp.asarray(errors))
    _, _, blocks = export.edges(experiment.topology)
    controller.reset(from_export=True)
    resets = 0
    for t in range(len(errors)):
        values = export.gather(blocks, *(np.asarray(c[t]) for c in candidates[:3]))
        positions = export.gather(blocks, *(np.asarray(c[t]) for c in candidates[3:]))
        command = controller.step_error(errors[t], (values, positions))
        resets += controller.network.resets_last
        np.testing.assert_allclose(command, np.asarray(commands[t]), rtol=1e-5, atol=1e-6)
    return resets, final_state


def test_numpy_network_matches_jax_with_the_essential_noise_options_on(pipeline, native_run):
    """network.essential_noise's smoothing and margin, mirrored in the NumPy runtime: the same
    redraws and commands on a noisy error sequence (the options set on both sides)."""
    experiment = pipeline["experiment"]
    index = json.loads(json.dumps(deploy.read_artifact(pipeline["artifact"])[0]["source"]))["env_index"]
    params, state = export.one_network(experiment, pipeline["params"], pipeline["carry"], index)
    params = params.replace(essential_smoothing=jnp.float32(0.8), essential_noise_margin=jnp.float32(2.0),
                            essential_noise_rate=jnp.float32(0.05))
    controller = deploy.Controller.load(pipeline["artifact"])
    net = controller.network
    net.essential_smoothing, net.essential_noise_margin, net.essential_noise_rate = (
        np.float32(0.8), np.float32(2.0), np.float32(0.05))
    rng = np.random.default_rng(5)
    errors = (0.05 * rng.standard_normal((150, net.n_inputs)) + 0.02).astype(np.float32)
    resets, final_state = _replay_against_jax(experiment, params, state, experiment.choices, controller, errors)
    assert resets == int(final_state.resets_total - state.resets_total) and resets > 0
    np.testing.assert_allclose(net.noise_variance, np.asarray(final_state.noise_variance), rtol=1e-4)
    np.testing.assert_allclose(net.smoothed, np.asarray(final_state.essential_smoothed), rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("redraws", ["off", "essential"])
def test_numpy_network_honours_the_trained_protocols_redraws(pipeline, redraws):
    """network.redraws "off" (frozen) and "essential" (adaptive) in the NumPy runtime: the same
    commands and redraw counts as JAX on a large, growing error that would redraw under "on"."""
    experiment = pipeline["experiment"]
    index = deploy.read_artifact(pipeline["artifact"])[0]["source"]["env_index"]
    params, state = export.one_network(experiment, pipeline["params"], pipeline["carry"], index)
    choices = experiment.choices._replace(redraws=redraws)
    controller = deploy.Controller.load(pipeline["artifact"])
    net = controller.network
    net.redraws = redraws
    rng = np.random.default_rng(11)
    errors = (np.linspace(0.0, 3.0, 120)[:, None] * (1 + 0.1 * rng.standard_normal((120, net.n_inputs)))
              ).astype(np.float32)
    resets, final_state = _replay_against_jax(experiment, params, state, choices, controller, errors)
    assert resets == int(final_state.resets_total - state.resets_total)
    # frozen: never; essential: only the essential test's (it fires on this growing error).
    assert (resets == 0) if redraws == "off" else resets > 0
    if redraws == "essential":   # the threshold rule alone redraws under "on", never under "essential"
        def total(choice):
            one = experiment.choices._replace(redraws=choice, essential_test="none")
            end, _ = jax.jit(lambda s, e: jax.lax.scan(lambda s, e: network.step(params, s, e, one), s, e))(
                state, jnp.asarray(errors))
            return int(end.resets_total - state.resets_total)
        assert total("on") > 0 and total("essential") == 0


def test_numpy_network_deploys_under_the_speed_limit_as_jax_does(pipeline):
    """Controller.deploy_under: a frozen network's clip widens to the robot's arm limit in the
    NumPy runtime exactly as deployed_command_limit widens it in JAX (issue 47), on an error large
    enough to saturate the old cap; a redrawing network keeps its cap; and a cap the file records
    (init.speed_limit_command_cap, round 12) bounds both alike."""
    experiment = pipeline["experiment"]
    index = deploy.read_artifact(pipeline["artifact"])[0]["source"]["env_index"]
    params, state = export.one_network(experiment, pipeline["params"], pipeline["carry"], index)
    arm_limit = 6.2   # the Lite6's 3.1 rad/s at the default action scale and control rate
    wide = params.replace(command_limit=jnp.asarray(arm_limit, jnp.float32))
    choices = experiment.choices._replace(redraws="off")
    controller = deploy.Controller.load(pipeline["artifact"])
    controller.network.redraws = "off"
    controller.network.speed_limit_command_cap = 0.0   # a file that records no cap: the arm's limit
    controller.deploy_under(arm_limit)
    errors = np.linspace(0.0, 40.0, 60)[:, None] * np.ones((1, controller.network.n_inputs), np.float32)
    _replay_against_jax(experiment, wide, state, choices, controller, errors.astype(np.float32))
    commands = [controller.step_error(e) for e in errors.astype(np.float32)]
    assert np.abs(np.asarray(commands)).max() > 1.0       # the old cap no longer binds
    online = deploy.Controller.load(pipeline["artifact"])
    online.network.redraws = "on"
    online.deploy_under(arm_limit)
    assert float(online.network.command_limit) == float(params.command_limit)
    # init.speed_limit_command_cap: a frozen start bounded by min(cap, arm limit), the same in
    # JAX's run config and in a file that records the cap.
    from netaif_jax.config import RunConfig, deployed_command_limit
    frozen = RunConfig().replace(**{"init.path": pipeline["artifact"], "network.redraws": "off",
                                    "env.arm_speed_limit_rad_s": 3.1})
    assert deployed_command_limit(frozen) == pytest.approx(3.1)          # round 12's default cap
    assert deployed_command_limit(frozen.replace(**{"init.speed_limit_command_cap": 0.0})) == pytest.approx(
        frozen.env.arm_action_limit)
    assert deploy.read_artifact(pipeline["artifact"])[0]["options"]["speed_limit_command_cap"] == pytest.approx(3.1)
    capped_run = frozen.replace(**{"init.speed_limit_command_cap": 2.5})
    assert deployed_command_limit(capped_run) == pytest.approx(2.5)
    assert deployed_command_limit(frozen.replace(**{"init.speed_limit_command_cap": 50.0})) == pytest.approx(
        frozen.env.arm_action_limit)
    capped = deploy.Controller.load(pipeline["artifact"])
    capped.network.redraws = "off"
    capped.network.speed_limit_command_cap = 2.5
    capped.deploy_under(arm_limit)
    assert float(capped.network.command_limit) == pytest.approx(2.5)
    _replay_against_jax(experiment, params.replace(command_limit=jnp.asarray(2.5, jnp.float32)), state, choices,
                        capped, errors.astype(np.float32))
    assert np.abs(np.asarray([capped.step_error(e) for e in errors.astype(np.float32)])).max() == pytest.approx(2.5)


def test_numpy_control_law_matches_jax_turn_error(pipeline):
    """deploy.TurnLaw (own forward kinematics) against control_laws.turn_error on MJX states."""
    experiment = pipeline["experiment"]
    env = experiment.env
    controller = deploy.Controller.load(pipeline["artifact"])
    carry = pipeline["carry"]
    models, in_axes = experiment.models(carry.model_keys, carry.shape_ids)
    law = jax.jit(jax.vmap(lambda m, s: control_laws.turn_error(env, m, s, control_laws.init_law_state(), TRAIN.control_law)[0], in_axes=(in_axes, 0)))
    fresh = pipeline["init_fn"](jax.random.PRNGKey(7))[1]
    for state, tolerance in ((fresh.env_state, 1e-5), (carry.env_state, 2e-3)):
        jax_error = np.asarray(law(models, state))
        for b in range(TRAIN.envs):
            finger = float(np.asarray(state.pipeline_state.ctrl)[b, env.index["finger_actuators"]].mean())
            numpy_error = controller.law.error(np.asarray(state.obs)[b], finger)
            scale = np.abs(jax_error[b]).max()
            # Fresh states: MJX kinematics are current, errors agree to float32. After steps, MJX's
            # Jacobian is one physics substep old (mj_step integrates after kinematics) while ours
            # is taken at the observed joint angles: agreement to a fraction of a percent.
            np.testing.assert_allclose(numpy_error, jax_error[b], atol=tolerance * max(scale, 1e-3))
    # Our own Jacobian equals MuJoCo's mj_jacSite at the same joint angles.
    import mujoco
    nv = native.NativeValve(sim_to_sim.env_config(controller.manifest, shape="square"))
    nv.reset(0)
    q = nv.data.qpos[nv.index["arm_qpos"]] + np.array([0.1, -0.2, 0.3, 0.2, -0.1, 0.4])
    nv.data.qpos[nv.index["arm_qpos"]] = q
    mujoco.mj_forward(nv.model, nv.data)
    jp, jr = np.zeros((3, nv.model.nv)), np.zeros((3, nv.model.nv))
    mujoco.mj_jacSite(nv.model, nv.data, jp, jr, nv.index["grip_site"])
    ours, site = controller.law.kinematics.site_jacobian(q)
    dofs = nv.index["arm_qvel"]
    np.testing.assert_allclose(ours, np.vstack([jp[:, dofs], jr[:, dofs]]), atol=1e-9)
    np.testing.assert_allclose(site, nv.data.site_xpos[nv.index["grip_site"]], atol=1e-9)


def test_numpy_control_law_matches_jax_with_grasp_trust(pipeline):
    """control_laws.held_pose (trust in the arm's own grip site and tool axis) in both runtimes:
    the same error with the trusts set on both sides, and a different one than without them."""
    experiment = pipeline["experiment"]
    env = experiment.env
    trusting = TRAIN.control_law.replace(grasp_position_trust=0.6, grasp_axis_trust=0.5)
    controller = deploy.Controller.load(pipeline["artifact"])
    controller.law.grasp_position_trust, controller.law.grasp_axis_trust = 0.6, 0.5
    carry = pipeline["carry"]
    models, in_axes = experiment.models(carry.model_keys, carry.shape_ids)
    fresh = pipeline["init_fn"](jax.random.PRNGKey(7))[1].env_state
    # A sensor that is off by a few millimetres and degrees, so that trust has something to change.
    info = dict(fresh.info)
    info["observed_handle_pos_m"] = info["observed_handle_pos_m"] + jnp.asarray([0.004, -0.003, 0.002])
    tilted = info["observed_valve_axis"] + jnp.asarray([0.05, -0.03, 0.0])
    info["observed_valve_axis"] = tilted / jnp.linalg.norm(tilted, axis=-1, keepdims=True)
    state = fresh.replace(info=info)
    obs = np.asarray(state.obs).copy()
    from envs.valve.env import observation_slice
    obs[:, observation_slice("observed_handle_pos_m")] = np.asarray(info["observed_handle_pos_m"])
    obs[:, observation_slice("observed_valve_axis")] = np.asarray(info["observed_valve_axis"])
    errors = {}
    for name, law_config in (("trusting", trusting), ("plain", TRAIN.control_law)):
        law = jax.jit(jax.vmap(lambda m, s: control_laws.turn_error(env, m, s, control_laws.init_law_state(), law_config)[0], in_axes=(in_axes, 0)))
        errors[name] = np.asarray(law(models, state))
    for b in range(TRAIN.envs):
        finger = float(np.asarray(state.pipeline_state.ctrl)[b, env.index["finger_actuators"]].mean())
        numpy_error = controller.law.error(obs[b], finger)
        scale = np.abs(errors["trusting"][b]).max()
        np.testing.assert_allclose(numpy_error, errors["trusting"][b], atol=1e-5 * max(scale, 1e-3))
    assert np.abs(errors["trusting"] - errors["plain"]).max() > 1e-3


def test_numpy_control_law_follows_jax_with_the_lead_and_the_held_offset(pipeline):
    """control_laws.led_pose (feed-forward of the observed pose's rate) and held_estimate's
    position offset with its deadband, carried over steps, in both runtimes: the same errors
    step by step while the observed handle drifts and jitters, and different ones than without."""
    assert deploy.LEAD_RATE_TIME_S == control_laws.LEAD_RATE_TIME_S
    experiment = pipeline["experiment"]
    env = experiment.env
    law_config = TRAIN.control_law.replace(lead_time_s=0.2, held_position_time_s=0.3, held_position_deadband_m=0.001)
    controller = deploy.Controller.load(pipeline["artifact"])
    for name in ("lead_time_s", "held_position_time_s", "held_position_deadband_m"):
        setattr(controller.law, name, getattr(law_config, name))
    controller.law.reset()
    carry = pipeline["carry"]
    models, in_axes = experiment.models(carry.model_keys, carry.shape_ids)
    fresh = pipeline["init_fn"](jax.random.PRNGKey(7))[1].env_state
    from envs.valve.env import observation_slice
    step = jax.jit(jax.vmap(lambda m, s, ls: control_laws.turn_error(env, m, s, ls, law_config), in_axes=(in_axes, 0, 0)))
    law_state = jax.vmap(lambda _: control_laws.init_law_state())(jnp.arange(TRAIN.envs))
    rng = np.random.default_rng(0)
    numpy_laws = [deploy.TurnLaw(controller.manifest) for _ in range(TRAIN.envs)]
    for law in numpy_laws:
        for name in ("lead_time_s", "held_position_time_s", "held_position_deadband_m"):
            setattr(law, name, getattr(law_config, name))
        law.reset()
    drift = np.zeros(3)
    for k in range(6):
        drift = drift + np.asarray([0.001, -0.0005, 0.0]) + rng.normal(0, 0.0005, 3)   # a moving, noisy handle
        info = dict(fresh.info)
        info["observed_handle_pos_m"] = info["observed_handle_pos_m"] + jnp.asarray(drift, jnp.float32)
        state = fresh.replace(info=info)
        jax_error, law_state = step(models, state, law_state)
        obs = np.asarray(state.obs).copy()
        obs[:, observation_slice("observed_handle_pos_m")] = np.asarray(info["observed_handle_pos_m"])
        for b in range(TRAIN.envs):
            finger = float(np.asarray(state.pipeline_state.ctrl)[b, env.index["finger_actuators"]].mean())
            numpy_error = numpy_laws[b].error(obs[b], finger)
            scale = np.abs(np.asarray(jax_error)[b]).max()
            np.testing.assert_allclose(numpy_error, np.asarray(jax_error)[b], atol=2e-5 * max(scale, 1e-3), err_msg=f"step {k}")
    plain = controller.law.__class__(controller.manifest).error(obs[0], finger)
    assert np.abs(plain - numpy_laws[0].error(obs[0], finger)).max() > 1e-4   # the options change the error


def _rewrite(path, manifest, tensors, out, fix_checksum=True):
    size = deploy.write_artifact(out, manifest, tensors)
    assert size > 0
    return out


def test_corrupted_artifacts_are_refused_with_clear_messages(pipeline, tmp_path):
    good = open(pipeline["artifact"], "rb").read()
    manifest, tensors = deploy.read_artifact(pipeline["artifact"])
    (header_len,) = struct.unpack("<Q", good[:8])

    def refused(data: bytes, match: str, name: str):
        path = tmp_path / name
        path.write_bytes(data)
        with pytest.raises(deploy.ArtifactError, match=match):
            deploy.Controller.load(str(path))

    # A flipped bit in the weights, the last byte of the file, and inside the manifest text.
    weights_at = 8 + header_len + json.loads(good[8:8 + header_len])["weights"]["data_offsets"][0]
    for k, position in enumerate((weights_at, len(good) - 1)):
        flipped = bytearray(good)
        flipped[position] ^= 0x01
        refused(bytes(flipped), "checksum mismatch", f"flip{k}.netaif")
    text_at = good.index(b"essential_floor")
    flipped = bytearray(good)
    flipped[text_at] = ord("E")
    refused(bytes(flipped), "checksum mismatch", "flip_manifest.netaif")
    refused(good[:-3], "outside the file|truncated", "truncated.netaif")
    refused(good[:5], "not a NetAIF controller", "tiny.netaif")
    # Well-formed files (valid checksums) that this runtime must still refuse.
    future = json.loads(json.dumps(manifest))
    future["format_version"] = 2
    deploy.write_artifact(str(tmp_path / "v2.netaif"), future, tensors)
    with pytest.raises(deploy.ArtifactError, match="format_version 2 is not supported"):
        deploy.Controller.load(str(tmp_path / "v2.netaif"))
    missing = json.loads(json.dumps(manifest))
    del missing["options"]["threshold"]
    deploy.write_artifact(str(tmp_path / "missing.netaif"), missing, tensors)
    with pytest.raises(deploy.ArtifactError, match="missing key 'options.threshold'"):
        deploy.Controller.load(str(tmp_path / "missing.netaif"))
    deploy.write_artifact(str(tmp_path / "no_weights.netaif"), manifest,
                          {k: v for k, v in tensors.items() if k != "weights"})
    with pytest.raises(deploy.ArtifactError, match="missing tensor 'weights'"):
        deploy.Controller.load(str(tmp_path / "no_weights.netaif"))
    # And the CLI reports it as an error, not a traceback.
    assert cli.main(["deploy-check", str(tmp_path / "v2.netaif"), "--episodes", "1", "--iterations", "1"]) == 2


def test_deploy_imports_and_runs_where_jax_cannot_be_imported(pipeline):
    script = f"""
import sys
sys.modules['jax'] = None          # `import jax` now raises ImportError
sys.modules['mujoco'] = None
sys.modules['envs'] = None
import numpy as np
from netaif_jax import deploy
try:
    import jax
    raise SystemExit('jax importable')
except ImportError:
    pass
c = deploy.Controller.load({pipeline['artifact']!r})
obs = np.zeros(c.law.observation_size); obs[0:6] = [0.1, 0.2, 1.5, 0.0, 1.4, 0.1]; obs[23] = 1.0
obs[17:20] = [0.0, 0.0, -1.0]; obs[26] = -0.3; obs[27] = -0.785
out = [c.step(obs) for _ in range(50)]
c.reset(seed=0)   # same stream as Controller.load(..., seed=0)
again = [c.step(obs) for _ in range(50)]
print(np.asarray(out).shape, bool(np.isfinite(out).all()), np.abs(out).max() <= 1.0, c.network.iteration,
      bool(np.array_equal(out[0], again[0])))
"""
    env = dict(os.environ, PYTHONPATH=ROOT)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, cwd=ROOT)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["(50,", "7)", "True", "True", "50", "True"]


def test_sim_to_sim_native_mujoco_reaches_the_mjx_tolerance(pipeline, native_run):
    """The exported controller, deployed fresh on grasped square valves: MJX and native MuJoCo."""
    experiment = pipeline["experiment"]
    tolerance = TRAIN.tolerance_deg
    # MJX run of the same controller: weights from the file, zero signals, new episodes.
    manifest, tensors = deploy.read_artifact(pipeline["artifact"])
    params, carry = pipeline["init_fn"](jax.random.PRNGKey(11))
    src, dst, blocks = export.edges(experiment.topology)
    dense = [np.zeros_like(np.asarray(w[0])) for w in (carry.net_state.w_ih, carry.net_state.w_hh, carry.net_state.w_ho)]
    offset = 0
    for (_, rows, cols), matrix in zip(blocks, dense):
        matrix[rows, cols] = tensors["weights"][offset:offset + len(rows)]
        offset += len(rows)
    b = TRAIN.envs
    tile = lambda m: jnp.asarray(np.broadcast_to(m, (b,) + m.shape))
    net = carry.net_state.replace(w_ih=tile(dense[0]), w_hh=tile(dense[1]), w_ho=tile(dense[2]))
    carry = carry.replace(net_state=net)
    for _ in range(DEPLOY_ITERATIONS // TRAIN.chunk):
        carry, _ = pipeline["advance_fn"](params, carry)
    mjx_final = np.abs(np.asarray(carry.env_state.info["angle_error_deg"]))
    assert (mjx_final <= tolerance).all(), mjx_final
    # Native MuJoCo, NumPy controller.
    assert native_run["converged_fraction"] == 1.0, native_run["per_episode_final_error_deg"]
    assert max(native_run["per_episode_final_error_deg"]) <= tolerance
    assert native_run["failed_fraction"] == 0.0
    lat = native_run["controller_latency_us"]
    assert lat["steps"] == 2 * DEPLOY_ITERATIONS and 0 < lat["p25"] <= lat["median"] <= lat["p75"]
    assert native_run["physics_step_us"]["steps"] == 2 * DEPLOY_ITERATIONS * 2
    print(f"\nMJX final |error| {mjx_final} deg; native {native_run['per_episode_final_error_deg']} deg; "
          f"controller {lat['median']:.0f} us median; mj_step {native_run['physics_step_us']['median']:.1f} us")


def test_native_runner_mirrors_the_env_constants():
    assert native.FINGER_SPEED_M_PER_STEP == FINGER_SPEED_M_PER_STEP


def test_sim_to_sim_runs_a_frozen_controller_under_sensor_noise_and_valve_motion(pipeline, tmp_path):
    """`netaif export --mode frozen` writes a file that never redraws; `deploy-check --env-set`
    runs it natively under Table 6's sensor noise through the Kalman filter and under a slow
    valve circle: the grasp holds, the valve turns, and the summary records what ran."""
    frozen = str(tmp_path / "frozen.netaif")
    assert cli.main(["export", str(pipeline["out"]), "--mode", "frozen", "--out", frozen, "--json"]) == 0
    assert deploy.read_artifact(frozen)[0]["options"]["redraws"] == "off"
    trusting = str(tmp_path / "trusting.netaif")
    assert cli.main(["export", str(pipeline["out"]), "--mode", "frozen", "--law-set", "grasp_axis_trust=1",
                     "--out", trusting, "--json"]) == 0
    law = deploy.read_artifact(trusting)[0]["control_law"]
    assert law["grasp_axis_trust"] == 1 and law["grasp_position_trust"] == 0
    noisy = sim_to_sim.deploy_check(frozen, shape="square", episodes=2, iterations=DEPLOY_ITERATIONS, seed=3,
                                    env_overrides={"disturbance.orientation_noise_deg": 2.0, "filter.kind": "kalman"})
    assert noisy["per_episode_resets"] == [0, 0]
    assert noisy["disturbance"]["orientation_noise_deg"] == 2.0 and noisy["filter"]["kind"] == "kalman"
    assert noisy["accuracy_pct"] > 98.0, noisy["per_episode_final_error_deg"]
    moving = sim_to_sim.deploy_check(frozen, shape="square", episodes=1, iterations=DEPLOY_ITERATIONS, seed=3,
                                     env_overrides={"disturbance.location_circle_amplitude_m": 0.01})
    still = sim_to_sim.deploy_check(frozen, shape="square", episodes=1, iterations=DEPLOY_ITERATIONS, seed=3)
    # The valve moved (the grip followed it: not a copy of the still episode) and was still turned.
    assert moving["per_episode_final_error_deg"] != still["per_episode_final_error_deg"]
    assert moving["accuracy_pct"] > 90.0, moving["per_episode_final_error_deg"]


def test_export_under_the_speed_limit_carries_the_trained_start_s_cap_lead_and_env(pipeline, tmp_path, capsys):
    """`netaif export --mode frozen --env-set arm_speed_limit_rad_s=3.1`: the file is the trained
    start `--set env.arm_speed_limit_rad_s=3.1` runs in JAX (round 12's command cap, round 9's
    lead), and its source config carries the limit, so deploy-check's native valve runs under it
    (sim-to-sim of Experiment 3's rows under the robot's speed limit). A wrong field is named."""
    path = str(tmp_path / "limited.netaif")
    assert cli.main(["export", str(pipeline["out"]), "--mode", "frozen", "--env-set", "arm_speed_limit_rad_s=3.1",
                     "--init-set", "release_distance_m=0.05", "--init-set", "release_after_s=0.5",
                     "--out", path, "--json"]) == 0
    manifest = deploy.read_artifact(path)[0]
    # init.release_distance_m (round 14): the file lets go as the JAX start would, 50 steps of 0.01 s.
    assert manifest["release"]["distance_m"] == pytest.approx(0.05) and manifest["release"]["after_steps"] == 50
    assert deploy.read_artifact(pipeline["artifact"])[0]["release"]["after_steps"] == 0   # off unless asked
    assert manifest["options"]["command_limit"] == pytest.approx(3.1)
    assert manifest["options"]["speed_limit_command_cap"] == pytest.approx(3.1)
    assert manifest["control_law"]["lead_time_s"] == pytest.approx(0.1)
    assert sim_to_sim.env_config(manifest).arm_speed_limit_rad_s == pytest.approx(3.1)
    # Under filter case C the file takes case C's whole law, as a trained start in JAX does
    # (init.law_by_filter: grasp trusts and round 11's angle gain), not only what --law-set names.
    case_c = str(tmp_path / "case_c.netaif")
    assert cli.main(["export", str(pipeline["out"]), "--mode", "frozen", "--env-set", "filter.kind=kalman+lowpass",
                     "--out", case_c, "--json"]) == 0
    from netaif_jax.config import CASE_C_LAW
    law = deploy.read_artifact(case_c)[0]["control_law"]
    assert {k: law[k] for k in CASE_C_LAW} == pytest.approx(CASE_C_LAW)
    plain = deploy.read_artifact(pipeline["artifact"])[0]
    assert plain["control_law"]["lead_time_s"] == 0.0
    assert sim_to_sim.env_config(plain).arm_speed_limit_rad_s == 0.0
    capsys.readouterr()
    assert cli.main(["export", str(pipeline["out"]), "--env-set", "arm_speed_limit_rad=3.1", "--out", path]) == 2
    assert "'env.arm_speed_limit_rad' = 3.1 is not allowed" in capsys.readouterr().err
    assert cli.main(["export", str(pipeline["out"]), "--init-set", "release_distance_m=0.05", "--out", path]) == 2
    assert "--mode frozen" in capsys.readouterr().err


def test_numpy_and_jax_let_go_at_the_same_step_of_a_recorded_episode(pipeline):
    """The release (init.release_distance_m, round 14) in both runtimes: the NumPy controller on
    a native valve that walks away (persistent walk, 0.2 m/s) lets go at the step where the JAX
    rule (control_laws.release_count, what the rollout runs) applied to the same recorded
    observations does, and commands zero from then on."""
    from envs.valve.env import observation_slice
    from envs.valve.native import NativeValve
    config = None
    for reads, trust in (("observed", 0.0), ("law", 0.5)):   # init.release_reads: the law's estimate too
        controller = deploy.Controller.load(pipeline["artifact"])
        controller.network.redraws = "off"
        controller.release_distance_m, controller.release_after_steps, controller.release_reads = 0.05, 10, reads
        controller.law.grasp_position_trust = trust
        config = config or sim_to_sim.env_config(controller.manifest, "square", None, None, {
            "disturbance.location_walk_speed_m_s": 0.2, "disturbance.walk_persistence_s": 1.0})
        env = NativeValve(config)
        observation = env.reset(5)
        controller.reset(seed=5)
        observations, commands = [], []
        for _ in range(400):
            observations.append(np.asarray(observation, np.float32).copy())
            commands.append(controller.step(observation))
            observation = env.step(commands[-1])
        assert controller.released_at > controller.release_after_steps, "the valve never walked out of reach"
        observations = jnp.asarray(np.stack(observations))
        distances = control_laws.release_distance_m({
            "observed_handle_pos_m": observations[:, observation_slice("observed_handle_pos_m")],
            "grip_pos_m": observations[:, observation_slice("grip_pos_m")]}, jnp.float32(trust), reads)

        def step(far, distance):
            far = control_laws.release_count(far, distance, jnp.asarray(True), 0.05, 10)
            return far, far
        _, far = jax.lax.scan(step, jnp.asarray(0, jnp.int32), distances)
        first = int(np.argmax(np.asarray(far) >= 10))
        assert np.asarray(far)[first] >= 10
        assert controller.released_at == first + 1     # the iteration count after that step, as the rollout's
        commands = np.asarray(commands)
        assert np.all(commands[first:] == 0) and np.abs(commands[:first]).max() > 0
