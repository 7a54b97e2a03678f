"""The experiment layer, the top of the house: the paper's reproduction (protocol.py,
reproduce.py), its report (report.py), videos (video.py), sim-to-sim checks of an exported
controller (sim_to_sim.py) and the `netaif` command line (cli/).

It builds on everything below it: baselines/ and sweeps/ (independent of each other), the
NetAIF core (netaif_jax/) and the env (envs/). Nothing below imports from here
(pyproject.toml's import-linter contracts, checked by tests/test_layers.py).
"""
