#!/usr/bin/env bash
# First ten minutes of a session: put the committed run states back where the runs live
# (state/ -> runs/), then start the queue (scripts/queue/jobs.json) in the background at
# autogroup nice 19. Its log: runs/queue/queue.log; each job's: runs/queue/logs/LABEL.log.
set -euo pipefail
cd "$(dirname "$0")/../.."
if [[ -d state ]]; then
  mkdir -p runs
  cp -rn state/. runs/      # never over a newer run state of this session
fi
rm -f runs/queue/STOP
mkdir -p runs/queue
tree="${NETAIF_QUEUE_TREE:-/work/queue-tree}"
scripts/queue/worktree.sh "$tree"       # committed code only: edits here never reach a running job
cd "$tree"
# NETAIF_QUEUE_LANES="2": only those lanes (one restarted from newer code, from a tree of its own,
# beside a queue that still runs the others).
PYTHONPATH="$tree" nohup scripts/queue/lowprio.sh python scripts/queue/run_queue.py scripts/queue/jobs.json \
  ${NETAIF_QUEUE_LANES:+--lanes $NETAIF_QUEUE_LANES} >> runs/queue/queue.log 2>&1 &
echo "queue started from $tree (pid $!); stop it with: touch runs/queue/STOP"
