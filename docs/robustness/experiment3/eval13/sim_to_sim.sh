#!/usr/bin/env bash
# Sim-to-sim of eval13's defaults: eval12's sim-to-sim commands into runs/t47/eval13.
set -euxo pipefail
cd "$(dirname "$0")/../../../.."
bash docs/robustness/experiment3/eval12/sim_to_sim.sh "${1:-runs/t47/eval13}"
