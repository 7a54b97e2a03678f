#!/usr/bin/env bash
# An RL grid (baselines/grid.py) on the device machine's CPUs: one `netaif rl-grid --only LABEL`
# process per label, each pinned to its own pair of cores (as on the 2-core dev machine), on
# the native backend. It is the CPU path run in parallel, not a GPU path: the same code and
# settings as `netaif rl-grid` here. Runs train in segments, so a run cut by the time limit
# keeps its finished segments; the grid folder comes back as $OUT/grid.tgz.
#   bash scripts/gpu_rl_grid.sh SPEC.json [LIMIT_S] [RESUME_DIR]
# RESUME_DIR: a grid folder from an earlier call (committed in the tree), copied in first.
set -u
source scripts/gpu_setup.sh > /dev/null
export NETAIF_JAX_CACHE=/tmp/xla JAX_PLATFORMS=cpu
spec=$1; limit=${2:-480}; grid="$OUT/grid"
mkdir -p "$grid"
[ -n "${3:-}" ] && cp -r "$3"/. "$grid"/
labels=$(python3 -c "import json,sys; print(' '.join(json.load(open(sys.argv[1]))['methods']))" "$spec")
i=0
for label in $labels; do
  cores="$((2 * i)),$((2 * i + 1))"
  taskset -c "$cores" timeout "$limit" python3 -m netaif_jax.cli rl-grid --spec "$spec" --out "$grid" \
    --only "$label" > "$OUT/$label.log" 2>&1 &
  i=$((i + 1))
done
wait
python3 -c "
import sys; from baselines import grid
spec = grid.load_spec(sys.argv[1]); grid.write_tables(spec, sys.argv[2])
print(open(sys.argv[2] + '/summary.md').read())" "$spec" "$grid"
for label in $labels; do echo "== $label"; grep -v "it/s\|warp" "$OUT/$label.log" | tail -4 | cut -c1-160; done
tar czf "$OUT/grid.tgz" -C "$OUT" grid $(cd "$OUT" && ls *.log)
rm -rf "$grid" "$OUT"/*.log
