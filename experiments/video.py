"""GIFs of NetAIF rollouts: one env per handle shape, recorded on the JAX engine, drawn by MuJoCo.

    record(run, frames)             -> per-frame qpos, valve pose and angle error ([T, B, ...])
    write_gifs(run, out_dir, ...)   -> {shape: path to rollout_<shape>.gif}, or raises
                                       envs.valve.render.RenderUnavailable (no GL)

The recording is the real loop (rollout.Experiment.advance, `iterations / frames` NetAIF
iterations per frame, inside one compiled scan), so the GIF shows what the numbers measure.
"""

from __future__ import annotations

import os
from typing import Dict

import numpy as np

from envs.valve.config import SHAPES
from netaif_jax.config import RunConfig


def record(run: RunConfig, frames: int, seed: int = 0, experiment=None) -> Dict[str, np.ndarray]:
    """Runs `run` (its envs, shapes and iterations) and keeps `frames` evenly spaced states.
    experiment: a rollout.Experiment of `run` to reuse (default: built here).

    Returns qpos [frames + 1, B, nq], mocap_pos [frames + 1, B, nmocap, 3], mocap_quat
    [..., 4], error_deg [frames + 1, B] (frame 0 is the reset state), geom_pos [B, ngeom, 3]
    and shape_ids [B].
    """
    import jax
    import jax.numpy as jnp
    from netaif_jax import rollout

    if run.iterations % frames:
        raise ValueError(f"frames={frames} must divide iterations={run.iterations}")
    per_frame = run.iterations // frames
    experiment = experiment if experiment is not None else rollout.Experiment(run)

    def program(key):
        params, carry = experiment.init(key)

        def snapshot(c):
            data = c.env_state.pipeline_state
            return (data.qpos, data.mocap_pos, data.mocap_quat, jnp.abs(c.env_state.info["angle_error_deg"]))

        def frame(c, _):
            c = experiment.advance(params, c, per_frame)[0]
            return c, snapshot(c)

        first = snapshot(carry)
        _, later = jax.lax.scan(frame, carry, None, length=frames)
        models, _ = experiment.models(carry.model_keys, carry.shape_ids)
        stacked = jax.tree.map(lambda a, b: jnp.concatenate([a[None], b], 0), first, later)
        return stacked, models.geom_pos, carry.shape_ids

    (qpos, mocap_pos, mocap_quat, error), geom_pos, shape_ids = jax.jit(program)(jax.random.PRNGKey(seed))
    geom_pos = np.asarray(geom_pos)
    if geom_pos.ndim == 2:   # a single-shape batch without randomization keeps one model
        geom_pos = np.broadcast_to(geom_pos, (run.envs,) + geom_pos.shape)
    return {"qpos": np.asarray(qpos), "mocap_pos": np.asarray(mocap_pos), "mocap_quat": np.asarray(mocap_quat),
            "error_deg": np.asarray(error), "geom_pos": geom_pos, "shape_ids": np.asarray(shape_ids),
            "iterations_per_frame": per_frame}


def write_gifs(run: RunConfig, out_dir: str, frames: int = 40, fps: float = 8.0, width: int = 320,
               height: int = 240, seed: int = 0) -> Dict[str, str]:
    """rollout_<shape>.gif in out_dir for one env of each shape of `run` (envs set to 3, mixed)."""
    from envs.valve import render
    from netaif_jax import rollout
    run = run.replace(**{"envs": len(SHAPES), "env.shape": "mixed", "chunk": run.iterations, "trace_every": 0})
    experiment = rollout.Experiment(run)
    mj_model = experiment.env.mj_model
    render.make_renderer(mj_model, 16, 16).close()   # fail fast (before the rollout) without GL
    recorded = record(run, frames, seed, experiment)
    paths = {}
    for env_index, shape_id in enumerate(recorded["shape_ids"]):
        shape = SHAPES[int(shape_id)]
        captions = [f"{shape}  iteration {t * recorded['iterations_per_frame']}  "
                    f"error {recorded['error_deg'][t, env_index]:.2f} deg" for t in range(frames + 1)]
        images = render.render_states(mj_model, recorded["qpos"][:, env_index], recorded["mocap_pos"][:, env_index],
                                      recorded["mocap_quat"][:, env_index], recorded["geom_pos"][env_index],
                                      width, height, captions)
        paths[shape] = render.save_gif(images, os.path.join(out_dir, f"rollout_{shape}.gif"), fps)
    return paths
