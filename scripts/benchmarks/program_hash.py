"""The sha256 of the online NetAIF chunk program's lowered StableHLO (source locations stripped).

    python scripts/benchmarks/program_hash.py                       # this tree
    (cd OLD_CHECKOUT && PYTHONPATH=. python /path/to/scripts/benchmarks/program_hash.py)

Two trees that print the same hash compile the same program for the default run: the same
numbers and the same speed, without a timing run (what a refactor of the core must keep).
"""

from __future__ import annotations

import hashlib
import re

from netaif_jax import runtime

runtime.configure()

import jax  # noqa: E402

from netaif_jax import rollout  # noqa: E402
from netaif_jax.config import RunConfig  # noqa: E402

if __name__ == "__main__":
    experiment = rollout.Experiment(RunConfig(envs=96, iterations=200, chunk=100))
    params, carry = jax.eval_shape(experiment.init, jax.random.PRNGKey(0))
    text = jax.jit(lambda p, c: experiment.advance(p, c, 100)).lower(params, carry).as_text()
    text = re.sub(r"#loc\d* = .*\n", "", re.sub(r"loc\(.*?\)", "", text))
    print(hashlib.sha256(text.encode()).hexdigest(), len(text))
