#!/usr/bin/env bash
# Issue 33's circle on one GPU machine, in one device call (~7 minutes on an H100):
#   1. scripts/circle_check.py with the capsule circle (MJX on the GPU, native on the CPU);
#   2. the Table 4 grid (default, A, B, C at 0.75; SEEDS per shape and case; evaluation seeds
#      0+; library defaults) on MJX on the GPU, for each circle geom in GEOMS;
#   3. the same grid on native MuJoCo on the host's other CPU cores, at the same time.
# Everything lands in $OUT/circle.tgz (and the small text results beside it), also when a stage
# is cut by its time limit. From the repository root on the device machine, .whl carried:
#
#   bash scripts/gpu_circle.sh                         # GEOMS="capsule cylinder" SEEDS=1024
#   GEOMS=capsule SEEDS=256 LIMIT_S=240 bash scripts/gpu_circle.sh
set -u
source scripts/gpu_setup.sh
export NETAIF_JAX_CACHE=${NETAIF_JAX_CACHE:-/tmp/xla}
OUT=${OUT:-runs/gpu_circle}
mkdir -p "$OUT/table4"
SEEDS=${SEEDS:-1024}
LIMIT_S=${LIMIT_S:-420}
GRID="table4=default,A:0.75,B:0.75,C:0.75:$SEEDS"
last=$(($(nproc) - 1))

# Native on CPU cores 2..last (the GPU job keeps 0-1 for its host work), one geom after another.
(
  for geom in ${GEOMS:-capsule cylinder}; do
    JAX_PLATFORMS=cpu taskset -c "2-$last" timeout "$LIMIT_S" python3 scripts/reliability.py \
      --label "native_$geom" --backend mujoco --set "env.scene.circle_geom=$geom" --stage "$GRID" \
      --out "$OUT/table4" > "$OUT/native_$geom.log" 2>&1
  done
) &
native=$!

timeout 180 python3 scripts/circle_check.py --set scene.circle_geom=capsule --out "$OUT/circle_capsule.json" \
  > "$OUT/circle_capsule.txt" 2>&1
for geom in ${GEOMS:-capsule cylinder}; do
  taskset -c 0-1 timeout "$LIMIT_S" python3 scripts/reliability.py --label "mjx_$geom" --backend mjx \
    --set "env.scene.circle_geom=$geom" --stage "$GRID" --out "$OUT/table4" > "$OUT/mjx_$geom.log" 2>&1
done
wait "$native"
cat "$OUT/circle_capsule.txt" 2>/dev/null | grep -v "it/s"
cat "$OUT/table4/summary.md" 2>/dev/null
tar czf "$OUT/circle.tgz" -C "$OUT" table4 $(cd "$OUT" && ls *.log *.json *.txt 2>/dev/null)
