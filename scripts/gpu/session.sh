#!/usr/bin/env bash
# One device call that uses the whole machine (~9 minutes): the circle's Table 4 grid on the GPU
# (scripts/gpu/circle.sh, native beside it on cores 2-7) and four RL tuning runs on cores 8-15
# (scripts/gpu/rl_grid.sh, 2 cores each). Results: $OUT/circle.tgz and $OUT/rl/grid.tgz.
#   RL_JOBS="label:seed ..." [RL_SPEC=...] bash scripts/gpu/session.sh
set -u
source scripts/gpu/setup.sh
RL_SPEC=${RL_SPEC:-baselines/specs/experiment2_tuning_r3.json}
RL_JOBS=${RL_JOBS:-"sac_utd025:100 sac_utd1_lr1e-3:100 sac_envs32_utd1:100 sac_utd05_256x256:100"}
mkdir -p "$OUT/rl"
(OUT="$OUT/rl" FIRST_CORE=8 JOBS="$RL_JOBS" bash scripts/gpu/rl_grid.sh "$RL_SPEC" "${RL_LIMIT_S:-480}" > "$OUT/rl/session.log" 2>&1) &
rl=$!
NATIVE_CORES=2-7 LIMIT_S=${LIMIT_S:-240} bash scripts/gpu/circle.sh
wait "$rl"
tail -40 "$OUT/rl/session.log"
