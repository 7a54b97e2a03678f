#!/usr/bin/env bash
# Issue 33's circle on one GPU machine, in one device call (~8 minutes on an H100/H200):
#   1. with CIRCLE_CHECK=1, scripts/experiment3/circle_check.py with the capsule circle on MJX on the GPU;
#   2. the Table 4 grid (default, A, B, C at 0.75; SEEDS per shape and case; evaluation seeds
#      0+; library defaults plus the variant's overrides) on MJX on the GPU, for each variant;
#   3. the same grid on native MuJoCo on the host's other CPU cores, at the same time.
# A variant is LABEL=OVERRIDE[;OVERRIDE...] (RunConfig fields, as reliability.py --set takes).
# Everything lands in $OUT/circle.tgz (and the small text results beside it), also when a stage
# is cut by its time limit. From the repository root on the device machine, .whl carried:
#
#   bash scripts/gpu/circle.sh                  # the two VARIANTS below, SEEDS=1024
#   VARIANTS="capsule=env.scene.circle_geom=capsule" SEEDS=256 LIMIT_S=240 bash scripts/gpu/circle.sh
set -u
source scripts/gpu/setup.sh
export NETAIF_JAX_CACHE=${NETAIF_JAX_CACHE:-/tmp/xla}
OUT=${OUT:-runs/gpu_circle}
mkdir -p "$OUT/table4"
SEEDS=${SEEDS:-1024}
LIMIT_S=${LIMIT_S:-400}
CAPSULE_IR30="env.scene.circle_geom=capsule;env.scene.physics_preset=custom;env.scene.impratio=30"
# The cylinder's grid on MJX at 1,024 seeds is docs/backends/gpu/mjx__table4.json (H200); add
# "cylinder=env.scene.circle_geom=cylinder" to rerun it.
VARIANTS=${VARIANTS:-"capsule=env.scene.circle_geom=capsule capsule_ir30=$CAPSULE_IR30"}
GRID="table4=default,A:0.75,B:0.75,C:0.75:$SEEDS"
# NATIVE_CORES (default 2 to the last core): where the native grid runs.
NATIVE_CORES=${NATIVE_CORES:-2-$(($(nproc) - 1))}

sets_of() {   # LABEL=A;B -> --set A --set B
  local IFS=';'; for s in ${1#*=}; do printf -- '--set %s ' "$s"; done
}

# Native on NATIVE_CORES (the GPU job keeps 0-1 for its host work), one variant after another.
(
  for v in $VARIANTS; do
    JAX_PLATFORMS=cpu taskset -c "$NATIVE_CORES" timeout "$LIMIT_S" python3 scripts/experiment1/reliability.py \
      --label "native_${v%%=*}" --backend mujoco $(sets_of "$v") --stage "$GRID" \
      --out "$OUT/table4" > "$OUT/native_${v%%=*}.log" 2>&1
  done
) &
native=$!

if [ -n "${CIRCLE_CHECK:-}" ]; then   # the held-circle check on the GPU too (~2 min; the CPU's is the same code)
  timeout 150 python3 scripts/experiment3/circle_check.py --backends mjx --set scene.circle_geom=capsule \
    --out "$OUT/circle_capsule.json" > "$OUT/circle_capsule.txt" 2>&1
fi
for v in $VARIANTS; do
  taskset -c 0-1 timeout "$LIMIT_S" python3 scripts/experiment1/reliability.py --label "mjx_${v%%=*}" --backend mjx \
    $(sets_of "$v") --stage "$GRID" --out "$OUT/table4" > "$OUT/mjx_${v%%=*}.log" 2>&1
done
wait "$native"
grep -v "it/s" "$OUT/circle_capsule.txt" 2>/dev/null | tail -12
cat "$OUT/table4/summary.md" 2>/dev/null
tar czf "$OUT/circle.tgz" -C "$OUT" table4 $(cd "$OUT" && ls *.log *.json *.txt 2>/dev/null)
