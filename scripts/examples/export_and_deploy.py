"""Checkpoint a NetAIF run with orbax, export one network for deployment, and step the
deployed controller (NumPy only, no JAX) on native MuJoCo.

    python scripts/examples/export_and_deploy.py --tiny
"""

import argparse
import os

import numpy as np

import netaif_jax
from envs.valve.native import NativeValve

parser = argparse.ArgumentParser()
parser.add_argument("--tiny", action="store_true")
parser.add_argument("--out", default="runs/example_export")
args = parser.parse_args()

iterations = 50 if args.tiny else 1000
chunk = 50 if args.tiny else 500      # tiny: the tests' programs (2 square envs, chunks of 50)
run = netaif_jax.run(envs=2, iterations=iterations, chunk=chunk, out=args.out, checkpoint_every=iterations,
                     progress=False)
written = netaif_jax.export_controller(args.out, os.path.join(args.out, "controller.netaif"))
print(f"exported env {written['env_index']}: {written['bytes']} bytes, {written['network']['connections']} connections")

controller = netaif_jax.load_controller(written["artifact"])     # checksum and version verified
env = NativeValve(run.config.env)                                # the same scene on MuJoCo's C engine
observation = env.reset(seed=0)
controller.reset(from_export=True)                               # continue from the exported state
for _ in range(iterations):
    observation = env.step(controller.step(observation))         # observation [45] -> command [7]
print(f"after {iterations} deployed steps: |error| {abs(env.angle_error_deg):.3f} deg, "
      f"command {np.round(controller.step(observation), 3)}")
