"""What each physics lever costs: bare vmapped `mjx.step` of the valve scene, one process.

    python scripts/benchmarks/bench_physics.py --envs 16384 --steps 100 --out docs/physics/levers.json
    python scripts/benchmarks/bench_physics.py --envs 8 --steps 4 --out /tmp/levers.json      # CPU check

Every variant is a set of `ValveConfig` overrides (dotted keys, e.g. "scene.solver_iterations")
on the square handle, starting grasped. Each runs two command streams through one compiled
program: `idle` (the arm holds the grasp pose) and `turning` (the wrist sweeps +-0.3 rad at
0.5 Hz, a phase per env), because MJX's solver exits when the slowest env of the batch has
converged, and a moving grasp converges later than a still one. `tolerance` re-runs the same
program with another `opt.tolerance` (it is data, so no recompile). `single_handle` removes the
two parked handles from the MJCF: what the contact count alone costs (6 pad-handle pairs, 12
contacts -> 2 pairs, 4 contacts). Physics steps/s are the best of `--repeats` timed runs after a
warm-up; control steps/s divide by the variant's substeps. Results are written after each
variant, and a variant already in `--out` is skipped, so an interrupted call resumes.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, ROOT)

from netaif_jax import runtime  # noqa: E402

# name -> {"overrides": {...}, "single_handle": bool, "tolerance": float or None}
DEFAULT_VARIANTS = {
    "preset legacy-10-iterations": {"overrides": {"scene.physics_preset": "legacy-10-iterations"}},
    "newton 6/6": {"overrides": {"scene.physics_preset": "custom", "scene.solver_iterations": 6,
                                 "scene.ls_iterations": 6}},
    "newton 4/8": {"overrides": {"scene.physics_preset": "custom", "scene.solver_iterations": 4,
                                 "scene.ls_iterations": 8}},
    "newton 4/4": {"overrides": {"scene.physics_preset": "custom", "scene.solver_iterations": 4,
                                 "scene.ls_iterations": 4}},
    "newton 4/4, tolerance 1e-6": {"overrides": {"scene.physics_preset": "custom", "scene.solver_iterations": 4,
                                                 "scene.ls_iterations": 4}, "tolerance": 1e-6},
    "newton 3/3": {"overrides": {"scene.physics_preset": "custom", "scene.solver_iterations": 3,
                                 "scene.ls_iterations": 3}},
    "newton 2/4": {"overrides": {"scene.physics_preset": "custom", "scene.solver_iterations": 2,
                                 "scene.ls_iterations": 4}},
    "legacy, single handle": {"overrides": {"scene.physics_preset": "legacy-10-iterations"}, "single_handle": True},
    "newton 4/4, single handle": {"overrides": {"scene.physics_preset": "custom", "scene.solver_iterations": 4,
                                                "scene.ls_iterations": 4}, "single_handle": True},
    "newton 4/4, one 10 ms substep": {"overrides": {"scene.physics_preset": "custom", "scene.solver_iterations": 4,
                                                    "scene.ls_iterations": 4, "scene.sim_dt_s": 0.01}},
    "newton 4/4, pyramidal": {"overrides": {"scene.physics_preset": "custom", "scene.solver_iterations": 4,
                                            "scene.ls_iterations": 4, "scene.cone": "pyramidal"}},
    "preset newton-8": {"overrides": {"scene.physics_preset": "newton-8"}},
    "preset newton-6": {"overrides": {"scene.physics_preset": "newton-6"}},
}


def _model_and_start(overrides: dict, single_handle: bool):
    """(native MjModel, MjData at the grasp, ValveEnv) of the square scene under `overrides`."""
    import mujoco
    import envs
    from envs.valve import scene
    env = envs.make("valve", shape="square", **overrides)
    mjcf = scene.build_mjcf(env.config)
    if single_handle:   # drop the triangle and circle handle geoms (and nothing else)
        mjcf = "\n".join(line for line in mjcf.splitlines()
                         if not ('class="handle" type="mesh"' in line or 'class="handle" type="cylinder"' in line))
    model = mujoco.MjModel.from_xml_string(mjcf)
    data = mujoco.MjData(model)
    data.qpos[env.index["arm_qpos"]] = env.grasp_qpos
    data.ctrl[env.index["arm_actuators"]] = env.grasp_qpos
    mujoco.mj_forward(model, data)
    return model, data, env


def bench_variant(name: str, spec: dict, n_envs: int, steps: int, repeats: int) -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np
    from envs.mjx_import import mjx

    model, data, env = _model_and_start(spec.get("overrides", {}), spec.get("single_handle", False))
    n_sub = env.config.scene.n_substeps
    mx = mjx.put_model(model)
    if spec.get("tolerance") is not None:
        mx = mx.replace(opt=mx.opt.replace(tolerance=jnp.full_like(mx.opt.tolerance, spec["tolerance"])))
    data0 = jax.vmap(lambda _: mjx.put_data(model, data))(jnp.arange(n_envs))
    wrist = int(env.index["arm_actuators"][5])
    ctrl0 = jnp.asarray(data.ctrl)
    phase = jnp.linspace(0.0, 2.0 * np.pi, n_envs, endpoint=False)
    dt = env.config.scene.ctrl_dt_s

    def run(mx, data, amplitude_rad):
        step = jax.vmap(mjx.step, in_axes=(None, 0))

        def one(d, t):
            wrist_target = ctrl0[wrist] + amplitude_rad * jnp.sin(2 * jnp.pi * 0.5 * t * dt + phase)
            d = d.replace(ctrl=jnp.broadcast_to(ctrl0, d.ctrl.shape).at[:, wrist].set(wrist_target))
            return jax.lax.fori_loop(0, n_sub, lambda _, x: step(mx, x), d), None
        return jax.lax.scan(one, data, jnp.arange(steps, dtype=jnp.float32))[0]

    start = time.perf_counter()
    compiled = jax.jit(run).lower(mx, data0, jnp.float32(0.0)).compile()
    compile_s = time.perf_counter() - start
    shapes = mjx.make_data(mx)
    row = {"variant": name, "envs": n_envs, "steps": steps, "n_substeps": n_sub, "compile_s": compile_s,
           "contacts": int(shapes._impl.contact.dist.shape[0]), "constraint_rows": int(shapes._impl.efc_J.shape[0]),
           "scene": {k: v for k, v in env.config.to_dict()["scene"].items() if k in (
               "physics_preset", "solver_iterations", "ls_iterations", "cone", "impratio", "sim_dt_s",
               "solver_tolerance")},
           "single_handle": bool(spec.get("single_handle", False)), "tolerance": float(mx.opt.tolerance)}
    for motion, amplitude in (("idle", 0.0), ("turning", 0.3)):
        args = (mx, data0, jnp.float32(amplitude))
        final = jax.block_until_ready(compiled(*args))          # warm-up
        best = float("inf")
        for _ in range(repeats):
            start = time.perf_counter()
            final = jax.block_until_ready(compiled(*args))
            best = min(best, time.perf_counter() - start)
        row[f"{motion}_physics_steps_per_s"] = n_envs * steps * n_sub / best
        row[f"{motion}_control_steps_per_s"] = n_envs * steps / best
        row[f"{motion}_finite"] = bool(np.isfinite(np.asarray(final.qpos)).all())
    return row


def render(rows: list) -> str:
    lines = ["| variant | contacts / rows | substeps | idle physics steps/s | turning physics steps/s | "
             "turning control steps/s | vs first row (turning control) | compile s |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    base = rows[0]["turning_control_steps_per_s"] if rows else 1.0
    for r in rows:
        lines.append(f"| {r['variant']} | {r['contacts']} / {r['constraint_rows']} | {r['n_substeps']} | "
                     f"{r['idle_physics_steps_per_s']:,.0f} | {r['turning_physics_steps_per_s']:,.0f} | "
                     f"{r['turning_control_steps_per_s']:,.0f} | {r['turning_control_steps_per_s'] / base:.2f}x | "
                     f"{r['compile_s']:.1f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, default=16384)
    parser.add_argument("--steps", type=int, default=100, help="control steps per timed run")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--variants", default=None, help="JSON file of name -> spec (default: the built-in list)")
    parser.add_argument("--only", nargs="+", default=None, help="names of variants to run")
    parser.add_argument("--out", required=True, help="JSON results, rewritten after each variant")
    args = parser.parse_args(argv)
    variants = DEFAULT_VARIANTS
    if args.variants:
        with open(args.variants) as f:
            variants = json.load(f)
    names = args.only or list(variants)
    unknown = [n for n in names if n not in variants]
    if unknown:
        parser.error(f"unknown variant {unknown[0]!r}; known: {', '.join(variants)}")
    runtime.configure()
    import jax
    report = {"device": str(jax.devices()[0].device_kind), "jax": jax.__version__, "rows": []}
    if os.path.exists(args.out):
        with open(args.out) as f:
            report = json.load(f)
    done = {(r["variant"], r["envs"], r["steps"]) for r in report["rows"]}
    for name in names:
        if (name, args.envs, args.steps) in done:
            print(f"skip {name}: already in {args.out}", flush=True)
            continue
        row = bench_variant(name, variants[name], args.envs, args.steps, args.repeats)
        report["rows"].append(row)
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:
            json.dump(report, f, indent=2)
        print(json.dumps(row), flush=True)
    print(render([r for r in report["rows"] if r["envs"] == args.envs and r["steps"] == args.steps]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
