"""What several `netaif` subcommands share: flag help and the FIELD=VALUE override parser."""

from __future__ import annotations

from typing import Dict, Sequence

# Says no default: each subcommand states its own after it ("(default auto)").
BACKEND_HELP = ("physics: auto (MJX on an accelerator, native MuJoCo on a CPU), mujoco (the native C engine) "
                "or mjx; recorded resolved in config.json and summary.json")


def field_overrides(pairs: Sequence[str]) -> Dict:
    """["shaping.grip_cost_per_m=50", ...] -> {"shaping.grip_cost_per_m": 50}, values as `netaif run --set`."""
    from envs.config_util import fail, parse_value
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep:
            fail(pair, pair, "takes FIELD=VALUE, e.g. shaping.grip_cost_per_m=50")
        out[key] = parse_value(value)
    return out
