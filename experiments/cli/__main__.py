"""`python -m experiments.cli ...` is the `netaif` command."""

import sys

from experiments.cli.main import main

sys.exit(main())
