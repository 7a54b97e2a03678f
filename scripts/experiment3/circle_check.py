"""Which backend gets the grasped circle right? A physical check, both backends, one process.

    python scripts/experiment3/circle_check.py [--out docs/backends/circle_check.json] [--set scene.circle_geom=capsule ...]

A grasped circular handle is turned slowly by the wrist alone (45 deg in 4.5 s, then held
for 2 s), at a range of pad/handle friction coefficients mu. Rigid-body friction says how
far the valve should follow: the two pads squeeze the handle with N = min(gripper_kp *
half-width, grip_force_n) each, so the grasp can pass a torque of at most
2 * mu * N * r about the hinge (r = the handle radius), against the valve's dry
resistance (frictionloss) plus its damping at the turning speed. Above the critical mu*
the valve should follow the wrist to within contact compliance; below it the grasp
slips and the valve stops. The backend whose slip onset sits at mu*, with little slip
above it, is the one closer to the physics. Prints a table and writes JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))

FRICTIONS = (1.0, 0.5, 0.25, 0.15, 0.1, 0.08, 0.06, 0.04)
TURN_STEPS, HOLD_STEPS = 450, 200
TURN_DEG = 45.0


def critical_friction(config) -> dict:
    s, p = config.scene, config.physics
    squeeze_n = min(s.gripper_kp * s.handle_half_width_m, s.grip_force_n)
    speed_rad_s = math.radians(TURN_DEG) / (TURN_STEPS * s.ctrl_dt_s)
    resistance_nm = p.valve_frictionloss_nm + p.valve_damping_nms * speed_rad_s
    return {"squeeze_force_n": squeeze_n, "handle_radius_m": s.handle_half_width_m,
            "resistance_nm": resistance_nm, "turn_speed_rad_s": speed_rad_s,
            "critical_friction": resistance_nm / (2.0 * squeeze_n * s.handle_half_width_m)}


def run_backend(backend: str, overrides: dict) -> dict:
    import jax
    import jax.numpy as jnp
    import envs
    from envs.valve import randomization
    from envs.valve.config import CASES, SHAPES
    env = envs.make("valve", shape="circle", backend=backend, **overrides)
    n = len(FRICTIONS)
    keys = jax.random.split(jax.random.PRNGKey(0), n)
    # Case C scales friction by (1 - deviation): per-env deviations give per-env friction.
    models, in_axes = randomization.randomize(
        env.sys, keys, env.config, jnp.full(n, SHAPES.index("circle")), jnp.full(n, CASES.index("C")),
        jnp.asarray([1.0 - mu for mu in FRICTIONS], jnp.float32))
    wrist_action = math.radians(TURN_DEG) / TURN_STEPS / env.config.action_scale_rad
    actions = np.zeros((TURN_STEPS + HOLD_STEPS, n, 7), np.float32)
    actions[:TURN_STEPS, :, 5] = wrist_action
    reset = jax.vmap(env.reset_with, in_axes=(in_axes, 0))
    step = jax.vmap(env.step_with, in_axes=(in_axes, 0, 0))

    def program(models, keys, actions):
        def body(state, action):
            state = step(models, state, action)
            return state, (state.pipeline_state.qpos, state.metrics["grip_distance_m"])
        state0 = reset(models, keys)
        return state0.pipeline_state.qpos, jax.lax.scan(body, state0, actions)[1]

    start = time.perf_counter()
    compiled = jax.jit(program).lower(models, keys, actions).compile()
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    qpos0, (qpos, grip) = jax.block_until_ready(compiled(models, keys, actions))
    wall_s = time.perf_counter() - start
    ix = env.index
    wrist_deg = np.degrees(np.asarray(qpos[:, :, ix["arm_qpos"][5]] - qpos0[None, :, ix["arm_qpos"][5]]))
    valve_deg = -np.degrees(np.asarray(qpos[:, :, ix["valve_qpos"]] - qpos0[None, :, ix["valve_qpos"]]))
    rows = []
    for i, mu in enumerate(FRICTIONS):
        rows.append({"friction": mu, "wrist_deg": float(wrist_deg[-1, i]), "valve_deg": float(valve_deg[-1, i]),
                     "slip_end_of_turn_deg": float(wrist_deg[TURN_STEPS - 1, i] - valve_deg[TURN_STEPS - 1, i]),
                     "slip_end_deg": float(wrist_deg[-1, i] - valve_deg[-1, i]),
                     "grip_distance_end_mm": float(1000 * np.asarray(grip)[-1, i])})
    return {"backend": backend, "compile_s": compile_s, "wall_s": wall_s, "rows": rows}


def contact_probe(overrides: dict) -> dict:
    """Both collision routines on one state: a circle squeezed by native MuJoCo to rest (200
    physics steps), then its pad-handle contacts from mj_forward and from mjx.forward."""
    import jax
    import mujoco
    import envs
    from envs.mjx_import import mjx
    env = envs.make("valve", shape="circle", backend="mjx", **overrides)
    m, ix = env.mj_model, env.index
    d = mujoco.MjData(m)
    d.qpos[ix["arm_qpos"]] = env.grasp_qpos
    d.qpos[ix["finger_qpos"]] = env.config.scene.handle_half_width_m
    d.ctrl[ix["arm_actuators"]] = env.grasp_qpos
    for _ in range(200):
        mujoco.mj_step(m, d)
    mujoco.mj_forward(m, d)
    native = []
    for i in range(d.ncon):
        c, force = d.contact[i], np.zeros(6)
        mujoco.mj_contactForce(m, d, i, force)
        native.append({"geoms": f"{m.geom(c.geom1).name}-{m.geom(c.geom2).name}", "dist_mm": 1000 * float(c.dist),
                       "pos_m": c.pos.round(5).tolist(), "normal": c.frame[:3].round(4).tolist(),
                       "normal_force_n": float(force[0])})
    contact = jax.jit(mjx.forward)(env.sys, mjx.put_data(m, d))._impl.contact
    dist, pos, frame, geom = (np.asarray(x) for x in (contact.dist, contact.pos, contact.frame, contact.geom))
    near = np.where(dist < 0.01)[0]
    mjx_contacts = [{"geoms": f"{m.geom(int(geom[i, 0])).name}-{m.geom(int(geom[i, 1])).name}",
                     "dist_mm": 1000 * float(dist[i]), "pos_m": pos[i].round(5).tolist(),
                     "normal": frame[i][0].round(4).tolist()} for i in near]
    return {"native": native, "mjx": mjx_contacts}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=os.path.join("docs", "backends", "circle_check.json"))
    parser.add_argument("--backends", nargs="+", default=["mujoco", "mjx"])
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="ValveConfig override, dotted (e.g. scene.circle_geom=capsule, scene.impratio=100)")
    args = parser.parse_args()
    from envs.config_util import parse_value
    overrides = {key: parse_value(value) for key, value in (pair.split("=", 1) for pair in args.set)}
    from netaif_jax import runtime
    runtime.configure()
    import jax
    import mujoco
    from envs.valve.config import ValveConfig
    theory = critical_friction(ValveConfig(shape="circle").replace(**overrides))
    results = {"theory": theory, "frictions": FRICTIONS, "turn_steps": TURN_STEPS, "hold_steps": HOLD_STEPS,
               "device": jax.devices()[0].device_kind, "jax": jax.__version__, "mujoco": mujoco.__version__,
               "overrides": overrides,
               "backends": [run_backend(b, overrides) for b in args.backends], "contacts": contact_probe(overrides)}
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(results, f, indent=1)
    print(f"critical friction mu* = {theory['critical_friction']:.4f} (resistance {theory['resistance_nm']:.4f} N m, "
          f"squeeze {theory['squeeze_force_n']:.1f} N per pad, radius {1000 * theory['handle_radius_m']:.0f} mm)")
    print("| friction | " + " | ".join(f"{b['backend']}: valve turned / slip (deg)" for b in results["backends"]) + " |")
    print("| ---: | " + " | ".join("---:" for _ in results["backends"]) + " |")
    for i, mu in enumerate(FRICTIONS):
        cells = [f"{b['rows'][i]['valve_deg']:.2f} / {b['rows'][i]['slip_end_deg']:.2f}" for b in results["backends"]]
        print(f"| {mu:g}{' (< mu*)' if mu < theory['critical_friction'] else ''} | " + " | ".join(cells) + " |")
    print("contacts of one squeezed circle at rest (native MuJoCo's equilibrium), from each collision routine:")
    for backend, contacts in results["contacts"].items():
        for c in contacts:
            print(f"  {backend:6s} {c['geoms']}: dist {c['dist_mm']:+.3f} mm at {c['pos_m']}, normal {c['normal']}"
                  + (f", normal force {c['normal_force_n']:.1f} N" if "normal_force_n" in c else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
