#!/usr/bin/env bash
# End of a session: copy the unfinished runs' states into state/ (committed), so the next
# session's resume_all.sh puts them back and the runs go on as the same runs.
# Usage: scripts/queue/save_states.sh runs/rl-r6 runs/rl-r5 [runs/...]
# A finished run (summary.json evaluated at its full budget, marked done in runs/queue/done)
# keeps only its summaries and policy under docs/; its state is not saved (it never resumes).
set -euo pipefail
cd "$(dirname "$0")/../.."
for grid in "$@"; do
  name="$(basename "$grid")"
  for run in "$grid"/*/seed_*; do
    [[ -d "$run/run_state" ]] || continue
    dest="state/$name/${run#"$grid"/}"
    rm -rf "$dest"; mkdir -p "$dest/run_state"
    # Only the newest step of the run state: a resume reads that one, and an older step kept
    # beside it (orbax keeps the one it restored from) would double what git stores.
    newest="$(ls "$run/run_state" | grep -E '^[0-9]+$' | sort -n | tail -1)"
    cp -r "$run/run_state/$newest" "$dest/run_state/"
    cp -r "$run/policy_checkpoint" "$dest/"
    cp "$run"/summary*.json "$dest/" 2>/dev/null || true
    echo "saved $run -> $dest ($(du -sh "$dest" | cut -f1))"
  done
  [[ -f "$grid/spec.json" ]] && cp "$grid/spec.json" "state/$name/"
done
