#!/usr/bin/env bash
# Issue 17 on one GPU, in resumable stages (each writes its results as it finishes; rerunning
# skips finished ones). Run from the repository root on the device machine:
#
#   bash scripts/gpu/physics.sh pick      # solver candidates on tuning seeds (100000+): NetAIF
#                                         # converged / grasp lost per shape, default and case C
#   bash scripts/gpu/physics.sh choose    # the fastest preset within 4 points of legacy everywhere
#   bash scripts/gpu/physics.sh levers    # bare-physics cost of each lever (bench_physics.py)
#   bash scripts/gpu/physics.sh bench     # bench.py: NetAIF loop per preset at 4k / 16k / 64k envs
#   bash scripts/gpu/physics.sh table4    # the full Table 4 grid under the default preset, timed
#
# Results go to $OUT (the device call's output folder) or ./runs/gpu_physics.
set -u
source scripts/gpu/setup.sh
export NETAIF_JAX_CACHE=${NETAIF_JAX_CACHE:-/tmp/xla}
OUT=${OUT:-runs/gpu_physics}
mkdir -p "$OUT/pick" "$OUT/table4"
case "${1:-}" in
  pick)
    # label:preset:iterations:line-search iterations (custom presets name their numbers)
    for v in ${PICK:-legacy:legacy-10-iterations:0:0 newton-6:newton-6:0:0 newton-8:newton-8:0:0}; do
      IFS=: read -r label preset n l <<< "$v"
      set_args=(--set "env.scene.physics_preset=$preset")
      [ "$preset" = custom ] && set_args+=(--set "env.scene.solver_iterations=$n" --set "env.scene.ls_iterations=$l")
      timeout "${PICK_TIMEOUT_S:-120}" python3 scripts/experiment1/reliability.py --label "$label" --first-seed 100000 \
        --stage "pick=default,C:0.75:${PICK_SEEDS:-512}" "${set_args[@]}" --out "$OUT/pick" > "$OUT/pick_$label.log" 2>&1
      grep -v "it/s" "$OUT/pick_$label.log" | grep "^| $label\|wall" | cut -c1-150
    done ;;
  levers)
    python3 scripts/benchmarks/bench_physics.py --envs "${ENVS:-16384}" --steps 100 --out "$OUT/levers.json" | grep -v '^{' ;;
  choose)
    # The pre-registered rule: the fastest preset whose NetAIF converged share is within 4 points
    # of legacy's in every (case, shape) cell of the pick stage (tuning seeds); prints its name.
    python3 - "$OUT/pick" <<'PY'
import json, os, sys
rows = lambda label: {(r["case"], r["shape"]): r for r in json.load(open(os.path.join(sys.argv[1], f"{label}__pick.json")))["rows"]}
legacy = rows("legacy")
for preset in ("newton-6", "newton-8"):
    try:
        mine = rows(preset)
    except FileNotFoundError:
        continue
    gaps = {k: legacy[k]["converged_fraction"] - mine[k]["converged_fraction"] for k in legacy}
    print(f"{preset}: worst converged gap to legacy {max(gaps.values()):+.3f} at {max(gaps, key=gaps.get)}", file=sys.stderr)
    if max(gaps.values()) <= 0.04:
        print(preset)
        break
else:
    print("legacy-10-iterations")
PY
    ;;
  bench)
    python3 scripts/bench.py --sizes ${SIZES:-4096 16384 65536} --only loop --which ${WHICH:-bare netaif replay} \
      --presets ${PRESETS:-legacy-10-iterations newton-8 newton-6} --repeats ${REPEATS:-2} --iterations ${ITERATIONS:-100} \
      --time-budget-s "${BUDGET_S:-500}" --out "$OUT/bench.json" \
      --markdown "$OUT/bench.md" --plots "$OUT" | grep -v Warn | tail -8 ;;
  table4)
    python3 scripts/experiment1/reliability.py --label "${LABEL:-defaults}" --stage "table4=default,A:0.75,B:0.75,C:0.75:1024" \
      ${SET:+--set "$SET"} --out "$OUT/table4" > "$OUT/table4_${LABEL:-defaults}.log" 2>&1
    grep -v "it/s" "$OUT/table4_${LABEL:-defaults}.log" | tail -16 ;;
  *) echo "usage: bash scripts/gpu/physics.sh pick|choose|levers|bench|table4" >&2; exit 2 ;;
esac
