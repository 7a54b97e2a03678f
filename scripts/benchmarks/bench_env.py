"""Env steps per second against a bare vmapped `mjx.step` of the same model, in one run.

    python scripts/benchmarks/bench_env.py --envs 4096 16384 --iterations 200 --out bench_env.json

The bare and env programs (and their timing) are bench_netaif.py's; this entry point runs
just those two, prints both throughputs and their ratio.
"""

import os
import sys

sys.path.insert(0, os.path.dirname(__file__))

from bench_netaif import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:] + ["--which", "bare", "env"]))
