#!/usr/bin/env bash
# An RL grid (baselines/grid.py) on the device machine's CPUs: one `netaif rl-grid --only LABEL`
# process per label, each pinned to its own pair of cores (as on the 2-core dev machine), on
# the native backend. It is the CPU path run in parallel, not a GPU path: the same code and
# settings as `netaif rl-grid` here. Runs train in segments, so a run cut by the time limit
# keeps its finished segments. With GPU_SPEC, that grid runs at the same time on the GPU (MJX;
# JAX on the GPU) on the cores left over. Everything comes back as $OUT/grid.tgz.
#   [JOBS="label:seed ..."] bash scripts/gpu/rl_grid.sh SPEC.json [LIMIT_S] [GPU_SPEC.json]
# JOBS: the (label, training seed) pairs to run, one process each (default: every label, all seeds);
# FIRST_CORE (default 0): the first core of the first pair, to share the host with another job.
# JOBS=none runs only GPU_SPEC, e.g. PPO on MJX beside the CPU runs:
#   JOBS=none bash scripts/gpu/rl_grid.sh baselines/specs/experiment2.json 540 baselines/specs/experiment2_gpu.json
set -u
source scripts/gpu/setup.sh > /dev/null
export NETAIF_JAX_CACHE=/tmp/xla
spec=$1; limit=${2:-480}; gpu_spec=${3:-}; grid="$OUT/grid"
mkdir -p "$grid"
jobs=${JOBS:-$(python3 -c "
import json, sys; s = json.load(open(sys.argv[1]))
print(' '.join(f'{m}:{t}' for m in s['methods'] for t in s.get('training_seeds', [0, 1, 2])))" "$spec")}
i=0
for job in $jobs; do
  [ "$job" = none ] && continue
  label=${job%%:*}; seed=${job#*:}
  cores="$((${FIRST_CORE:-0} + 2 * i)),$((${FIRST_CORE:-0} + 2 * i + 1))"
  JAX_PLATFORMS=cpu taskset -c "$cores" timeout "$limit" python3 -m experiments.cli rl-grid --spec "$spec" \
    --out "$grid" --only "$label" --seeds "$seed" > "$OUT/${label}_seed$seed.log" 2>&1 &
  i=$((i + 1))
done
if [ -n "$gpu_spec" ]; then
  taskset -c "$((${FIRST_CORE:-0} + 2 * i))-$(($(nproc) - 1))" timeout "$limit" python3 -m experiments.cli rl-grid --spec "$gpu_spec" \
    --out "$OUT/grid_gpu" > "$OUT/gpu.log" 2>&1 &
fi
wait
for s in "$spec:$grid" ${gpu_spec:+"$gpu_spec:$OUT/grid_gpu"}; do
  python3 -c "
import sys; from baselines import grid
spec = grid.load_spec(sys.argv[1]); grid.write_tables(spec, sys.argv[2])
print(open(sys.argv[2] + '/summary.md').read())" "${s%%:*}" "${s#*:}"
done
for log in "$OUT"/*.log; do echo "== $log"; grep -v "it/s\|warp" "$log" | tail -3 | cut -c1-160; done
tar czf "$OUT/grid.tgz" -C "$OUT" grid $( [ -d "$OUT/grid_gpu" ] && echo grid_gpu) $(cd "$OUT" && ls *.log)
rm -rf "$grid" "$OUT/grid_gpu" "$OUT"/*.log
