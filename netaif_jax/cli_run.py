"""Subcommands of `netaif` beyond the env checks (run, and later baseline, sweep, export)."""


def add_commands(sub) -> None:
    return None
