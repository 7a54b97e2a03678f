"""`netaif reproduce` end to end at the test-only tiny size (one run, ~4 CPU minutes cold),
plus its config checks and the per-env randomization it relies on."""

from __future__ import annotations

import json
import os
import re

from netaif_jax import runtime

runtime.configure()

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from envs.config_util import ConfigError  # noqa: E402
from experiments import reproduce  # noqa: E402

SECTIONS = ("## Tables 1-2", "## Table 3", "## Table 4", "## Fig. 6", "### Table 5", "### Table 6",
            "## Table 7", "## Table 8")
PLACEHOLDERS = re.compile(r"\b(nan|none|null|todo|tbd|placeholder|xxx)\b", re.IGNORECASE)


@pytest.fixture(scope="module")
def tiny_report(tmp_path_factory):
    from experiments.cli.main import main
    out = str(tmp_path_factory.mktemp("reproduce"))
    # Trained networks for the trained-controller protocol's column (Experiment 3): 3 envs, one per shape.
    trained = str(tmp_path_factory.mktemp("trained"))
    assert main(["run", "--shape", "all", "--envs", "3", "--iterations", "40", "--chunk", "20", "--seed", "100000",
                 "--checkpoint-every", "40", "--quiet", "--json", "--out", trained]) == 0
    assert main(["reproduce", "--size", "tiny", "--out", out, "--trained", trained, "--trained-modes", "frozen"]) == 0
    with open(os.path.join(out, "REPORT.md")) as f:
        return out, f.read()


def _section(text: str, heading: str) -> str:
    start = text.index(heading)
    rest = text[start + len(heading):]
    ends = [m.start() for m in re.finditer(r"^#{2,3} ", rest, re.MULTILINE)]
    return rest[: ends[0]] if ends else rest


def _table_rows(section: str):
    lines = [line for line in section.splitlines() if line.startswith("|")]
    return [[c.strip() for c in line.strip("|").split("|")] for line in lines[2:]]  # skip header, rule


def test_report_has_every_table_numeric(tiny_report):
    out, text = tiny_report
    assert "tiny size" in text   # the report says what size produced it
    for heading in SECTIONS + ("### Bisection points", "## CPU per stage"):
        line = next(line for line in text.splitlines() if line.startswith(heading))
        assert "native MuJoCo physics" in line or "no physics" in line, line   # every heading names its physics
    for heading in SECTIONS + ("### Bisection points", "## CPU per stage"):
        rows = _table_rows(_section(text, heading))
        assert rows, f"{heading}: no table"
        for row in rows:
            measured = [c for c in row[1:] if c not in ("-",)]
            assert any(re.search(r"\d", c) for c in measured), (heading, row)
    # Measured cells of the accuracy tables: an error, an accuracy and a seed count each.
    for heading in ("## Table 3", "## Table 4"):
        for row in _table_rows(_section(text, heading)):
            for cell in row[2::2]:
                assert re.fullmatch(r"-?\d+\.\d+° \(-?\d+\.\d%\)( \[-?\d+\.\d, -?\d+\.\d\])? n=\d+", cell), cell
    body = text.replace("none of", "")  # 'none of N converged' is a measured statement
    hits = [m.group(0) for m in PLACEHOLDERS.finditer(body) if m.group(0).lower() != "none"]
    assert not hits, hits
    assert "## Where our measurements disagree with the paper" in text


def test_the_trained_protocol_is_a_method_of_its_own_in_the_report(tiny_report):
    """Experiment 3: `--trained` adds the trained-controller protocol (frozen) beside NetAIF
    online and PD in Tables 5-6, with its own rows in results.parquet, started from the
    recorded networks and never redrawing."""
    import pandas as pd
    out, text = tiny_report
    table = pd.read_parquet(os.path.join(out, "results.parquet"))
    mine = table[table["method"] == "NetAIF trained (frozen)"]
    assert len(mine) > 0 and set(mine["experiment"]) >= {"fig6", "table5", "table6"}
    assert set(mine["backend"]) == {"mujoco"} and (mine["resets_total"] == 0).all()
    assert (table[table["method"] == "NetAIF"]["resets_total"] > 0).any()
    header = next(line for line in _section(text, "### Table 5").splitlines() if line.startswith("| test"))
    assert "NetAIF trained (frozen)" in header and "PD" in header
    rows = _table_rows(_section(text, "### Table 5"))
    column = [c.strip() for c in header.strip("|").split("|")].index("NetAIF trained (frozen)")
    assert all(row[column] for row in rows)
    with open(os.path.join(out, "config.json")) as f:
        config = json.load(f)
    assert config["trained_modes"] == ["frozen"] and os.path.isdir(config["trained"])


def test_report_pngs_open_and_raw_results_are_complete(tiny_report):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.image as mpimg
    import pandas as pd
    out, text = tiny_report
    for name in ("fig6.png", "convergence.png", "iterations_to_convergence.png", "resets.png", "robustness.png"):
        image = mpimg.imread(os.path.join(out, name))
        assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100, name
        assert f"]({name})" in text
    table = pd.read_parquet(os.path.join(out, "results.parquet"))
    cfg = reproduce.preset("tiny")
    n_fig6 = len(reproduce.fig6_cells(cfg)) * 3 * cfg.seeds
    assert (table[table["method"] == "PD"]["experiment"] == "fig6").sum() == n_fig6
    netaif = table[table["method"] == "NetAIF"]
    assert (netaif["experiment"] == "fig6").sum() == n_fig6
    assert set(netaif["test"][netaif["experiment"] != "fig6"]) == set(reproduce.TESTS)
    # PD is bisected on the same Tables 5-6 grids through the shared harness, which reports
    # failure classes for it too; every row names the physics it ran on.
    pd_rows = table[table["method"] == "PD"]
    assert set(pd_rows["test"][pd_rows["experiment"] != "fig6"]) == set(reproduce.TESTS)
    assert pd_rows["failure_class"].notna().all()
    assert set(table["backend"]) == {"mujoco"}
    assert re.search(r"\| test \| paper \| NetAIF \| NetAIF trained \(frozen\) \| PD \| NetAIF's evaluated points", text)
    assert np.isfinite(table["final_error_deg"]).all()
    # Videos: one GIF per shape that opens with frames, or a skip that says why (no GL here).
    if "Rollout videos were skipped:" in text:
        assert re.search(r"skipped: MuJoCo could not create .* GL context", text)
    else:
        from PIL import Image
        for shape in ("square", "triangle", "circle"):
            assert f"](rollout_{shape}.gif)" in text
            with Image.open(os.path.join(out, f"rollout_{shape}.gif")) as gif:
                # frame 0 (the reset) and the tiny size's video_frames later ones
                assert gif.n_frames == cfg.video_frames + 1 and gif.size == (320, 240)
    with open(os.path.join(out, "config.json")) as f:
        resolved = json.load(f)
    assert reproduce.ReproduceConfig.from_dict(resolved["reproduce"]) == cfg
    assert resolved["netaif_batch_run"]["env"]["filter"]["kind"] == "kalman+lowpass"


def test_reproduce_config_errors_name_field_value_and_rule(capsys, tmp_path):
    from experiments.cli.main import main
    with pytest.raises(ConfigError, match="'size' = 'huge'.*'full', 'quick', 'tiny'"):
        reproduce.preset("huge")
    with pytest.raises(ConfigError, match="'deviations'.*0.75"):
        reproduce.preset("tiny", deviations=(0.0, 0.5))
    with pytest.raises(ConfigError, match="'location_noise_m'.*strictly increasing"):
        reproduce.preset("tiny", location_noise_m=(0.05, 0.01))
    with pytest.raises(ConfigError, match="'bisection_cap' = 100.*multiple of bisection_block=32"):
        reproduce.preset("tiny", bisection_block=32, bisection_cap=100)
    with pytest.raises(ConfigError, match="'bisection_alpha' = 0.6"):
        reproduce.preset("tiny", bisection_alpha=0.6)
    code = main(["reproduce", "--size", "tiny", "--baselines", "no/such/run", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == 2 and "'baselines' = 'no/such/run'" in err and "summary.json" in err
    assert not os.path.exists(tmp_path / "r")  # refused before anything ran or was written


def test_per_env_case_and_deviation_match_the_config_path():
    import envs
    from envs.valve import randomization
    from envs.valve.config import CASES
    env = envs.make("valve", shape="mixed")
    keys = jax.random.split(jax.random.PRNGKey(3), 6)
    for case, d in (("A", 0.75), ("B", 0.5), ("C", 0.9)):
        by_config, _ = randomization.randomize(env.sys, keys, env.config.replace(case=case, deviation=d))
        per_env, _ = randomization.randomize(env.sys, keys, env.config, case_ids=np.full(6, CASES.index(case)),
                                             deviations=np.full(6, d))
        a = randomization.property_values(env, by_config)
        b = randomization.property_values(env, per_env)
        for name in a:
            np.testing.assert_allclose(a[name], b[name], rtol=1e-6, err_msg=f"{case} {name}")


def test_an_interrupted_reproduction_resumes_with_the_same_numbers(tiny_report, tmp_path, capsys):
    """Copy the finished tiny run, drop its PD stage and report (as if killed after NetAIF),
    rerun with the trained networks named explicitly (--trained-networks 0 1 2: the same
    networks its default picks, but another option): NetAIF's batches and the deployment
    timing load from stages/, PD and the trained protocol recompute (the trained stages of the
    other option are never read), and every stored result equals the uninterrupted run's.
    A different config is refused."""
    import shutil
    import pandas as pd
    from experiments.cli.main import main
    out, _ = tiny_report
    copy = str(tmp_path / "resumed")
    shutil.copytree(out, copy)
    for name in os.listdir(os.path.join(copy, "stages")):
        if name.startswith("baseline_0_pd"):
            os.remove(os.path.join(copy, "stages", name))
    for name in ("REPORT.md", "results.parquet"):
        os.remove(os.path.join(copy, name))
    capsys.readouterr()
    with open(os.path.join(out, "config.json")) as f:
        trained = json.load(f)["trained"]
    assert main(["reproduce", "--size", "tiny", "--out", copy, "--trained", trained, "--trained-modes", "frozen",
                 "--trained-networks", "0", "1", "2"]) == 0
    log = capsys.readouterr().err
    assert "NetAIF batch 1: loaded" in log and "NetAIF batch 2: loaded" in log and "deployment timing: loaded" in log
    assert "videos: loaded" in log or "videos: skipped" in log
    assert "NetAIF grid programs compiled for" in log and log.count("NetAIF grid programs compiled") == 1  # trained only
    assert "NetAIF trained (frozen) batch 1 (look 1):" in log and "NetAIF trained (frozen) batch 1: loaded" not in log
    assert re.search(r"pd: \d+ envs x \d+ iterations", log)  # the missing stage was
    trained_stages = {n.rsplit("_batch_", 1)[0] for n in os.listdir(os.path.join(copy, "stages"))
                      if n.startswith("netaif_trained_frozen_") and "_batch_" in n}
    assert len(trained_stages) == 2            # the first option's stages and this one's, side by side
    key = ["method", "experiment", "test", "case", "deviation", "value", "grid_index", "filter_case", "shape", "round"]
    first = pd.read_parquet(os.path.join(out, "results.parquet")).sort_values(key, kind="stable").reset_index(drop=True)
    again = pd.read_parquet(os.path.join(copy, "results.parquet")).sort_values(key, kind="stable").reset_index(drop=True)
    pd.testing.assert_frame_equal(first, again)
    with open(os.path.join(copy, "REPORT.md")) as f:
        text = f.read()
    assert "## CPU per stage" in text and "| **total**" in text and "### Bisection points" in text
    code = main(["reproduce", "--size", "tiny", "--seeds", "2", "--out", copy, "--trained", trained,
                 "--trained-modes", "frozen"])
    assert code == 2 and "'out'" in capsys.readouterr().err


def test_a_trained_stage_s_name_does_not_depend_on_where_the_checkout_lies(tiny_report, tmp_path):
    """trained_fingerprint leaves the paths out: the same networks read from another folder (a
    queue's own worktree) name the same stages, and other networks other stages."""
    import shutil
    from netaif_jax.config import RunConfig
    out, _ = tiny_report
    with open(os.path.join(out, "config.json")) as f:
        trained = json.load(f)["trained"]
    moved = str(tmp_path / "elsewhere" / "trained")
    shutil.copytree(trained, moved)
    cfg, base = reproduce.preset("tiny"), RunConfig().replace(**{"env.backend": "mujoco"})

    def fingerprint(path, networks=()):
        grid = reproduce.NetaifGrid(cfg, reproduce.trained_base(base, path, "frozen", networks), cfg.batch_envs,
                                    lambda msg: None)
        return reproduce.trained_fingerprint(grid)
    assert fingerprint(trained) == fingerprint(moved)
    assert fingerprint(trained, (0, 1, 2)) != fingerprint(trained)


# ----- the sequential driver on synthetic draws (no env, no JAX: the batches' contents are data) ----
def _synthetic_batch(calls, kill_at=None):
    """evaluate_batch for reproduce.bisect_method: Fig. 6's rows and levels meant to pass get
    errors of ~0.01 deg, a location test's upper level ~30 deg (fails at once). kill_at: the
    batch number at which the process 'dies' (raises) before storing anything."""
    def evaluate_batch(rows, batch_no):
        if batch_no == kill_at:
            raise KeyboardInterrupt(f"killed in batch {batch_no}")
        calls.append(batch_no)
        rng = np.random.default_rng(batch_no)
        failing = np.asarray([c.experiment != "fig6" and c.test.startswith("location") and c.grid_index == 1
                              for c, _ in rows])
        errors = np.where(failing, 30.0 + rng.uniform(-1, 1, len(rows)), 0.01 * rng.uniform(0.5, 1.5, len(rows)))
        return {"final_error_deg": errors, "converged": errors < 0.5, "failed": np.zeros(len(rows), bool),
                "iterations_to_convergence": np.where(errors < 0.5, 10, -1)}, {}
    return evaluate_batch


def _drive(out, calls, kill_at=None, over_budget=lambda: False):
    # 40 envs per look and point over 10 tests: a look spans two 256-env batches; 1,200 Fig. 6
    # rows outlast the bisection, so later batches are Fig. 6's alone. A pass needs 4 looks.
    cfg = reproduce.preset("tiny", seeds=100, bisection_block=40, bisection_cap=160, batch_envs=256)
    store = reproduce.StageStore(out, "synthetic", lambda m: None)
    fig6 = reproduce.layout(reproduce.fig6_cells(cfg), lambda cell: reproduce.SHAPES, cfg.seeds)
    run = reproduce.bisect_method("M", "m", _synthetic_batch(calls, kill_at), store, cfg,
                                  reproduce.sequential_rule(cfg, 45.0), fig6, lambda m: None, over_budget)
    return cfg, store, fig6, run


def test_the_sequential_driver_stops_points_packs_batches_and_a_kill_loses_one_batch(tmp_path):
    import pandas as pd
    calls = []
    cfg, store, fig6, run = _drive(str(tmp_path / "whole"), calls)
    points = {(p.search, p.index): p for p in run.state.points}
    for test in reproduce.TESTS:   # location: index 1 fails in one look, index 0 passes; orientation: 1 passes
        if test.startswith("location"):
            assert points[(test, 1)].decision == "fail" and points[(test, 1)].looks == 1
            assert points[(test, 0)].decision == "pass" and points[(test, 0)].looks == 4
            assert run.state.brackets[test] == reproduce.bisection.Bracket(0, 1)
        else:
            assert points[(test, 1)].decision == "pass" and len(points[(test, 1)].errors_deg) == 160
    assert run.looks == 5 and run.batches == 12 and calls == list(range(1, 13))
    table = pd.concat(run.frames, ignore_index=True)
    assert (table["experiment"] == "fig6").sum() == len(fig6)   # every Fig. 6 row once, as filler
    assert all(len(f) == cfg.batch_envs for f in run.frames[:2])  # look 1: 400 envs + 112 Fig. 6 rows
    assert set(run.frames[-1]["experiment"]) == {"fig6"} and (run.frames[-1]["look"] == 0).all()
    # Every point is readable from stages/ alone: n, interval, decision, CPU seconds.
    stored = {(r["search"], r["index"]): r for r in store.load("m_points")[1]["points"]}
    assert {k: (r["n"], r["decision"]) for k, r in stored.items()} == \
        {k: (len(p.errors_deg), p.decision) for k, p in points.items()}
    assert all(r["low_pct"] is not None and r["cpu_s"] >= 0 for r in stored.values())
    assert all("cost" in store.load(f"m_batch_{k}")[1] for k in range(1, 13))

    # Killed in batch 7: batches 1-6 are stored, a rerun computes 7-12 only, same decisions.
    killed = str(tmp_path / "killed")
    with pytest.raises(KeyboardInterrupt):
        _drive(killed, [], kill_at=7)
    again = []
    _, _, _, resumed = _drive(killed, again)
    assert again == list(range(7, 13))
    assert [p.record() | {"cpu_s": 0} for p in resumed.state.points] == \
        [p.record() | {"cpu_s": 0} for p in run.state.points]
    pd.testing.assert_frame_equal(pd.concat(resumed.frames, ignore_index=True), table)

    # A time budget stops computing after look 1 (open points "stopped"); a rerun with more
    # budget goes on from there to the uninterrupted run's results.
    budget = str(tmp_path / "budget")
    _, _, _, budgeted = _drive(budget, calls := [], over_budget=lambda: len(calls) >= 2)
    assert budgeted.stopped and calls == [1, 2] and len(budgeted.frames) == 2
    assert {p.decision for p in budgeted.state.points} == {"fail", "stopped"}
    _, _, _, finished = _drive(budget, calls := [])
    assert calls == list(range(3, 13)) and not finished.stopped
    pd.testing.assert_frame_equal(pd.concat(finished.frames, ignore_index=True), table)


def test_several_seeds_of_one_rl_method_keep_their_own_names(tmp_path):
    """Three PPO runs in one report are "PPO seed 0/1/2" (each its own column, curve and
    bisection), a lone SAC run stays "SAC"."""
    import json as _json
    from experiments.reproduce import _method_name
    dirs = []
    for method, seed in (("ppo", 0), ("ppo", 1), ("ppo", 2), ("sac", 0)):
        path = tmp_path / f"{method}_{seed}"
        path.mkdir()
        (path / "summary.json").write_text(_json.dumps({"method": method, "config": {"seed": seed}}))
        dirs.append(str(path))
    assert [_method_name(d, dirs) for d in dirs] == ["PPO seed 0", "PPO seed 1", "PPO seed 2", "SAC"]
    assert _method_name(dirs[0], dirs[:1]) == "PPO"
