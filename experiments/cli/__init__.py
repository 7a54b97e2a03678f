"""The `netaif` command (main.py: `netaif = experiments.cli.main:main`) and one module per
subcommand; the top of the house. Each formats what a library call returns."""
