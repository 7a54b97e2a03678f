"""Per-iteration traces of a NetAIF batch, to see *how* a run fails: channel errors, commands,
grip distance and redraws of every env at every iteration, and a line per lost grasp.

    python scripts/experiment1/trace_netaif.py --shape triangle --envs 256 --seed 100000 --out runs/trace.npz \
        [--set network.essential_growth=0.3 ...]

Writes OUT (npz): error_deg [T, B], channel_error [T, B, 7] (the control law's error, the
network's input), command [T, B, 7], grip_distance_m [T, B], resets [T, B], property_* [B] (each env's
physics, randomization.property_values), phase [T, B] (the
law's sub-goal, control_laws.PHASES), opening_m [T, B] (finger opening), grasp_lost_at [B].
Prints, for the first lost grasps, when the grip passed 5 mm and 10 mm, the channel errors and
commands then, and the redraws. The same program as `netaif run` (rollout.Experiment.iterate),
with the error recomputed beside it, so it costs about twice a plain run. Use tuning seeds.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--shape", default="mixed")
    parser.add_argument("--envs", type=int, default=64)
    parser.add_argument("--iterations", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=100000)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--show", type=int, default=8, help="lost grasps to describe")
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    from envs.config_util import parse_value as _parse_value
    from netaif_jax.config import RunConfig
    changes = {"env.shape": args.shape}
    for assignment in args.set:
        key, _, value = assignment.partition("=")
        changes[key] = _parse_value(value)
    chunk = 100 if args.iterations % 100 == 0 else args.iterations
    run = RunConfig(envs=args.envs, seed=args.seed, iterations=args.iterations, chunk=chunk,
                    trace_every=0).replace(**changes)   # a wrong field fails here, before compiling
    from netaif_jax import runtime
    runtime.configure()
    import jax
    import jax.numpy as jnp
    from netaif_jax import control_laws, rollout
    experiment = rollout.Experiment(run)
    params, carry = jax.jit(experiment.init)(jax.random.PRNGKey(run.seed), experiment.template())
    if experiment.run.init.path:   # a trained start: each env its stored network, as `netaif run` gives it
        from netaif_jax import trained
        _, prepare_for = trained.loader(experiment.run)
        params, carry = prepare_for(experiment.params_in_axes)(params, carry)

    def advance(params, carry):
        models, in_axes = experiment.models(carry.model_keys, carry.shape_ids)

        def body(c, _):
            error, _ = jax.vmap(lambda m, s, p, g: control_laws.error(experiment.env, m, s, p, g),
                                in_axes=(in_axes, 0, 0, 0))(models, c.env_state, c.law_state, c.law_gains)
            c, out = experiment.iterate(params, c, models, in_axes)
            info = c.env_state.info
            return c, {"error_deg": out.error_deg, "resets": out.resets, "channel_error": error,
                       "command": info["previous_action"],
                       "grip_distance_m": jnp.linalg.norm(info["grip_pos_m"] - info["handle_pos_m"], axis=-1),
                       # The full task's sub-goal (control_laws.PHASES index) and the fingers'
                       # opening: which sub-goal a stalled run is stuck in.
                       "phase": c.law_state.phase, "opening_m": info["finger_qpos_m"].mean(-1)}
        return jax.lax.scan(body, carry, None, length=chunk)

    advance = jax.jit(advance)
    from tqdm import tqdm
    pieces = []
    for _ in tqdm(range(run.iterations // chunk), desc="chunks"):
        carry, out = advance(params, carry)
        pieces.append(jax.tree_util.tree_map(np.asarray, out))
    trace = {k: np.concatenate([p[k] for p in pieces]) for k in pieces[0]}
    lost = np.asarray(carry.outcome.grasp_lost_at)
    from envs.valve import randomization
    models, _ = experiment.models(carry.model_keys, carry.shape_ids)
    properties = {f"property_{name}": value for name, value in
                  randomization.property_values(experiment.env, models).items()}
    np.savez_compressed(args.out, **trace, **properties, grasp_lost_at=lost, shape_id=np.asarray(carry.shape_ids))
    final = trace["error_deg"][-1]
    print(f"{run.envs} envs: {np.mean(final < run.tolerance_deg):.1%} inside {run.tolerance_deg} deg at the end, "
          f"{np.mean(lost >= 0):.1%} lost the grasp; median redraws {np.median(trace['resets'].sum(0)):.0f}")
    for env in np.flatnonzero(lost >= 0)[:args.show]:
        grip = trace["grip_distance_m"][:, env]
        t5, t10 = int(np.argmax(grip > 0.005)), int(np.argmax(grip > 0.01))
        print(f"env {env}: grip > 5 mm at {t5}, > 10 mm at {t10}, lost at {lost[env]}; error then "
              f"{trace['error_deg'][t5, env]:.2f} deg; redraws in the 50 iterations before: "
              f"{trace['resets'][max(0, t5 - 50):t5, env].sum()}")
        print(f"   channel error at {t5}: {np.round(trace['channel_error'][t5, env], 4)}")
        print(f"   command at {t5}:       {np.round(trace['command'][t5, env], 2)}")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
