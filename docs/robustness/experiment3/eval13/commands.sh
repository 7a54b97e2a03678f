#!/usr/bin/env bash
# Issue 47's evaluation at the trained protocol's defaults after round 16 (the release after 0.2 s
# at 5 cm of the law's handle estimate), seeds 0+: eval12's stages (they set nothing of the start
# but init.path, so they run whatever the defaults are), into runs/t47/eval13.
set -euxo pipefail
cd "$(dirname "$0")/../../../.."
bash docs/robustness/experiment3/eval12/commands.sh "${1:-runs/t47/eval13}"
