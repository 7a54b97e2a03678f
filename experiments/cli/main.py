"""The `netaif` command line: thin argparse front ends over the library's functions.

Every subcommand validates its config before importing or compiling anything heavy, and
prints JSON with --json (stdout stays clean of library chatter). Each subcommand lives in
its own module here and only formats what a library call returns.
"""

from __future__ import annotations

import argparse
import sys


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="netaif", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    from experiments.cli import baseline, deploy, env, reproduce, run, sweep
    for module in (env, run, deploy, baseline, sweep, reproduce):
        module.add_commands(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from envs.config_util import ConfigError
    from netaif_jax.deploy import ArtifactError
    try:
        return args.func(args)
    except (ConfigError, ArtifactError) as error:
        print(f"netaif: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
