#!/usr/bin/env bash
# The queue runs committed code from its own worktree (/work/queue-tree by default), so edits in
# the main checkout never reach a job mid-run (a half-made edit once stopped every lane). Its
# outputs stay in the main checkout: runs/, docs/report-full and docs/cpu_ledger.tsv are links.
# Usage: scripts/queue/worktree.sh [DIR]   (creates it, or moves it to the main checkout's HEAD)
set -euo pipefail
main="$(cd "$(dirname "$0")/../.." && pwd)"
tree="${1:-/work/queue-tree}"
if [[ ! -d "$tree" ]]; then
  git -C "$main" worktree add --detach "$tree" HEAD >/dev/null
else
  # The links below stand where tracked files are (docs/report-full, docs/cpu_ledger.tsv):
  # take them away and force the checkout, or git refuses to move over them.
  for link in runs docs/report-full docs/cpu_ledger.tsv; do
    [[ -L "$tree/$link" ]] && rm -f "$tree/$link"
  done
  git -C "$tree" checkout -q -f --detach "$(git -C "$main" rev-parse HEAD)"
fi
mkdir -p "$main/runs" "$main/docs/report-full"
touch "$main/docs/cpu_ledger.tsv"
for link in runs docs/report-full docs/cpu_ledger.tsv; do
  rm -rf "${tree:?}/$link"
  ln -s "$main/$link" "$tree/$link"
done
echo "$tree at $(git -C "$tree" rev-parse --short HEAD)"
