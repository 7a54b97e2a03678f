"""`netaif env info` (sizes, timesteps, actuators, contacts) and `netaif env check` (a
random-action rollout: finiteness, shapes, property spreads, speed)."""

from __future__ import annotations

import json
import time


# Each flag and the ValveConfig field it sets (`env info` has no --case or --deviation: the
# config's own defaults). tests/test_cli_help.py checks every flag's default against the field's.
FLAG_FIELDS = {"shape": "shape", "task": "task", "case": "case", "deviation": "deviation"}


def _env_config(args):
    from envs.valve.config import ValveConfig
    return ValveConfig(**{field: getattr(args, flag) for flag, field in FLAG_FIELDS.items() if hasattr(args, flag)})


def _print(result: dict, as_json: bool, title: str) -> None:
    if as_json:
        print(json.dumps(result, indent=2, sort_keys=True))
        return
    print(title)
    width = max(len(k) for k in result)
    for key, value in result.items():
        print(f"  {key:<{width}}  {value}")


def cmd_env_info(args) -> int:
    config = _env_config(args)
    from netaif_jax import runtime
    runtime.configure()
    import envs
    env = envs.make("valve", config)
    import mujoco
    if env.backend == "mjx":
        from envs.mjx_import import mjx
        n_contacts = int(mjx.make_data(env.sys)._impl.contact.dist.shape[0])  # candidates MJX computes each step
    else:  # native MuJoCo keeps only the contacts its collision finds: count them at the reset pose
        data = mujoco.MjData(env.mj_model)
        data.qpos[env.index["arm_qpos"]] = env.grasp_qpos if config.task == "turn" else env.home_qpos
        mujoco.mj_forward(env.mj_model, data)
        n_contacts = int(data.ncon)
    actuators = [mujoco.mj_id2name(env.mj_model, mujoco.mjtObj.mjOBJ_ACTUATOR, i)
                 for i in range(env.mj_model.nu)]
    result = {
        "task": config.task, "shape": config.shape,
        "observation_size": env.observation_size, "action_size": env.action_size,
        "ctrl_dt_s": config.scene.ctrl_dt_s, "sim_dt_s": config.scene.sim_dt_s,
        "n_substeps": config.scene.n_substeps, "actuators": actuators,
        "backend": env.backend,
        "n_contacts": n_contacts,
        "n_dofs": int(env.mj_model.nv), "n_geoms": int(env.mj_model.ngeom),
        "target_angle_rad": config.target_angle_rad,
    }
    _print(result, args.json, "valve environment")
    return 0


def cmd_env_check(args) -> int:
    config = _env_config(args)
    from envs.config_util import check_positive_int
    check_positive_int("envs", args.envs)
    check_positive_int("steps", args.steps)
    from netaif_jax import runtime
    runtime.configure()
    import jax
    import numpy as np
    import envs
    from envs.valve import randomization
    from envs.valve.config import SHAPES
    from envs.valve.env import batched
    env = envs.make("valve", config)
    key = jax.random.PRNGKey(args.seed)
    model_key, reset_key, action_key = jax.random.split(key, 3)
    models, in_axes = env.randomize(jax.random.split(model_key, args.envs))
    reset, step = batched(env, models, in_axes)

    def rollout(reset_keys, actions):
        def body(state, action):
            state = step(state, action)
            return state, None
        state, _ = jax.lax.scan(body, reset(reset_keys), actions)
        return state

    actions = jax.random.uniform(action_key, (args.steps, args.envs, env.action_size), minval=-1, maxval=1)
    compiled = jax.jit(rollout).lower(jax.random.split(reset_key, args.envs), actions).compile()
    start = time.perf_counter()
    state = compiled(jax.random.split(reset_key, args.envs), actions)
    jax.block_until_ready(state)
    wall = time.perf_counter() - start
    finite = bool(all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree_util.tree_leaves(
        (state.obs, state.reward, state.pipeline_state.qpos, state.pipeline_state.qvel))))
    shape_ids = np.asarray(state.info["shape_id"])
    values = randomization.property_values(env, models)
    result = {
        "envs": args.envs, "steps": args.steps, "case": config.case, "deviation": config.deviation,
        "all_finite": finite,
        "failed_envs": int(np.sum(np.asarray(state.info["failed"]) > 0)),
        "shapes_present": {SHAPES[i]: int(np.sum(shape_ids == i)) for i in np.unique(shape_ids)},
        "property_spread": {name: {"min": float(v.min()), "max": float(v.max()), "std": float(v.std())}
                            for name, v in values.items()},
        "env_steps_per_s": args.envs * args.steps / wall,
        "physics_steps_per_s": args.envs * args.steps * config.scene.n_substeps / wall,
    }
    _print(result, args.json, "random-action rollout")
    return 0


def add_commands(sub) -> None:
    env = sub.add_parser("env", help="inspect and check the valve environment")
    env_sub = env.add_subparsers(dest="env_command", required=True)

    def env_common(p):
        p.add_argument("--shape", default="square", help="square, triangle, circle or mixed (default square)")
        p.add_argument("--task", default="turn", help="turn or full (default turn)")
        p.add_argument("--json", action="store_true", help="print JSON")

    info = env_sub.add_parser("info", help="sizes, timesteps, actuators and contacts")
    env_common(info)
    info.set_defaults(func=cmd_env_info)
    check = env_sub.add_parser("check", help="random-action rollout: finiteness, shapes, spreads, speed")
    env_common(check)
    check.add_argument("--envs", type=int, default=6, help="envs in the batch (default 6)")
    check.add_argument("--steps", type=int, default=20, help="control steps of random actions (default 20)")
    check.add_argument("--case", default="default", help="default, A, B or C (default: default)")
    check.add_argument("--deviation", type=float, default=0.0, help="the case's deviation (default 0.0)")
    check.add_argument("--seed", type=int, default=0, help="PRNG seed of the draws and actions (default 0)")
    check.set_defaults(func=cmd_env_check)
