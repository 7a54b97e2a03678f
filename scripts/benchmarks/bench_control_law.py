"""Same process, CPU or GPU: the NetAIF turn control law with jnp.linalg.solve vs control_laws.spd_solve.

    python scripts/benchmarks/bench_control_law.py   (64 envs; prints both timings and their ratio)
"""
import time, jax, jax.numpy as jnp, numpy as np
import envs
from netaif_jax import control_laws
from netaif_jax.config import ControlLawConfig
env = envs.make("valve", shape="mixed")
models, in_axes = env.randomize(jax.random.split(jax.random.PRNGKey(0), 64))
states = jax.jit(jax.vmap(env.reset_with, in_axes=(in_axes, 0)))(models, jax.random.split(jax.random.PRNGKey(1), 64))
law = ControlLawConfig()
orig = control_laws.spd_solve
def make(solver):
    control_laws.spd_solve = solver
    f = jax.jit(jax.vmap(lambda m, s: control_laws.turn_error(env, m, s, control_laws.init_law_state(), law)[0], in_axes=(in_axes, 0)))
    f(models, states).block_until_ready(); return f
f_lu, f_ch = make(jnp.linalg.solve), make(orig)
control_laws.spd_solve = orig
print("max |diff|", float(jnp.abs(f_lu(models, states) - f_ch(models, states)).max()))
res = {"lu": [], "cholesky": []}
for _ in range(5):
    for name, f in (("lu", f_lu), ("cholesky", f_ch)):
        t = time.perf_counter()
        for _ in range(200): f(models, states).block_until_ready()
        res[name].append((time.perf_counter() - t) / 200 * 1e6)
for k, v in res.items(): print(k, "median %.1f us per call (64 envs)" % np.median(v))
print("ratio cholesky/lu", np.median(res["cholesky"]) / np.median(res["lu"]))
