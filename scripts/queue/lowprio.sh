#!/usr/bin/env bash
# Runs a command in its own session (so its own autogroup) at autogroup nice 19.
# `nice` alone does nothing between autogroups (proc(5), "autogroup"): the scheduler
# first shares the CPU between autogroups, so an interactive shell and a nice-19 job
# in another group would still get half each. Writing 19 to the group's file fixes that.
# Usage: scripts/queue/lowprio.sh COMMAND [ARGS...]
set -euo pipefail
if [[ "${NETAIF_LOWPRIO_INNER:-}" != 1 ]]; then
  NETAIF_LOWPRIO_INNER=1 exec setsid "$0" "$@"
fi
echo 19 > "/proc/$$/autogroup" 2>/dev/null || echo "lowprio: could not set autogroup nice" >&2
exec nice -n 19 "$@"
