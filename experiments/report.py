"""REPORT.md and PNGs of `netaif reproduce`: the paper's numbers beside ours, as measured.

Every sentence that compares us with the paper is generated from the numbers (confidence
intervals, bisection brackets); nothing here states a result of its own. Accuracy is
netaif_jax.metrics.accuracy_pct everywhere.
"""

from __future__ import annotations

import math
import os
from typing import List, Optional

import numpy as np

from envs.valve.config import SHAPES
from netaif_jax import metrics
from experiments.protocol import TEST_GRID, TESTS, ReproduceConfig
from sweeps import bisection

TARGET_DEG = 45.0
# The paper's numbers (Tables 1-8), as printed; None where the paper prints N/A.
PAPER_T1 = {  # method -> shape -> error deg; plus iterations, TFLOPs, size
    "SAC": {"square": 5.83, "triangle": 1.32, "circle": 4.1},
    "SAC-HER": {"square": 1.84, "triangle": 8.94, "circle": 42.2},
    "SAC-NOISE": {"square": 35.39, "triangle": 1.38, "circle": None},
    "SAC-HER-NOISE": {"square": 0.78, "triangle": 0.293, "circle": None},
}
PAPER_T1_COMMON = {"iterations": 1.5e7, "tflops": {"SAC": 1434.9, "SAC-HER": 1433.8, "SAC-NOISE": 1441.9,
                                                    "SAC-HER-NOISE": 1433.8}, "model": "3.4 MB"}
PAPER_T2 = {"PPO": (2.7, 2.0e8, 749.8, "175 KB"), "SAC": (19.7, 5.0e7, 4783.0, "3.4 MB"),
            "SAC-HER": (14.1, 5.0e7, 4779.3, "3.4 MB"), "NetAIF": (0.131, 2000, 0.016, "16 KB")}
PAPER_T3 = {  # PPO: shape -> case -> (error deg, accuracy % as printed)
    "square": {"default": (1.49, 96.7), "A": (7.10, 84.2), "B": (10.81, 76.0), "C": (35.17, 21.8)},
    "triangle": {"default": (7.20, 84.0), "A": (19.86, 55.9), "B": (22.56, 49.9), "C": (54.78, 121.7)},
    "circle": {"default": (12.61, 72.0), "A": (29.95, 33.4), "B": (18.56, 58.8), "C": (46.80, 104.0)},
}
PAPER_T4 = {  # NetAIF
    "square": {"default": (0.103, 99.8), "A": (0.097, 99.8), "B": (0.273, 99.4), "C": (0.097, 99.8)},
    "triangle": {"default": (0.119, 99.7), "A": (0.137, 99.7), "B": (0.364, 99.2), "C": (0.137, 99.7)},
    "circle": {"default": (0.125, 99.7), "A": (0.147, 99.7), "B": (0.302, 99.3), "C": (0.1465, 99.7)},
}
PAPER_T5 = {"location_circle": 0.05, "orientation_circle": 20.0, "location_walk": 0.2, "orientation_walk": 20.0}
PAPER_T6 = {"location_noise_A": 0.005, "location_noise_B": 0.01, "location_noise_C": 0.10,
            "orientation_noise_A": 2.0, "orientation_noise_B": 5.0, "orientation_noise_C": 20.0}
PAPER_T7 = {"nodes": 332, "connections": 1872, "bytes": 16304, "iterations_to_convergence": 1413}
PAPER_T8 = {"mean": 4.53, "sd": 2.09, "median": 5.38, "p25": 2.75, "p75": 6.21}
TEST_LABEL = {"location_circle": "Valve location (circular motion, 0.1 Hz)",
              "orientation_circle": "Valve orientation (circular motion, 0.1 Hz)",
              "location_walk": "Valve location (random walk)", "orientation_walk": "Valve orientation (random walk)"}
CASE_LABEL = {"default": "Default", "A": "Case A", "B": "Case B", "C": "Case C"}


# ----- statistics ---------------------------------------------------------------------------------

def _backend_words(backend) -> str:
    """How the report names the physics backend (reports from before backends ran MJX)."""
    return {"mujoco": "native MuJoCo physics (`env.backend=mujoco`)",
            "mjx": "MJX physics (`env.backend=mjx`)"}.get(backend or "mjx", f"{backend} physics")

def mean_ci(values: np.ndarray):
    """(mean, low, high) of a 95% Student-t interval; low = high = nan below 2 samples."""
    v = np.abs(np.asarray(values, np.float64))
    m = float(v.mean())
    if v.size < 2:
        return m, math.nan, math.nan
    from scipy import stats
    h = float(stats.t.ppf(0.975, v.size - 1) * v.std(ddof=1) / math.sqrt(v.size))
    return m, m - h, m + h


def cell_text(errors: np.ndarray) -> str:
    """'mean error (accuracy) [accuracy CI] n=N' for one table cell."""
    if len(errors) == 0:
        return "not run"
    m, lo, hi = mean_ci(errors)
    acc = metrics.accuracy_pct(errors, TARGET_DEG)
    ci = "" if math.isnan(lo) else f" [{100 * (1 - hi / TARGET_DEG):.1f}, {100 * (1 - lo / TARGET_DEG):.1f}]"
    return f"{m:.3f}° ({acc:.1f}%){ci} n={len(errors)}"


def agrees(paper_accuracy: float, errors: np.ndarray) -> Optional[bool]:
    """Whether the paper's accuracy lies in our 95% CI (None: too few seeds for a CI)."""
    m, lo, hi = mean_ci(errors)
    if math.isnan(lo):
        return None
    acc_lo, acc_hi = 100 * (1 - hi / TARGET_DEG), 100 * (1 - lo / TARGET_DEG)
    return acc_lo <= paper_accuracy <= acc_hi


def _fmt(value, unit: str) -> str:
    if value is None:
        return "none"
    if unit == "m":
        return f"{100 * value:.3g} cm"
    return f"{value:.3g} {unit}"


# ----- tables ---------------------------------------------------------------------------------------
def _select(table, **where):
    keep = np.ones(len(table), bool)
    for k, v in where.items():
        keep &= (table[k] == v).to_numpy()
    return table[keep]


def _fig6_errors(table, method, case, deviation, shape=None):
    case_filter = dict(test="default") if deviation == 0 else dict(test=case, deviation=deviation)
    rows = _select(table, method=method, experiment="fig6", **case_filter)
    if shape is not None:
        rows = rows[rows["shape"] == shape]
    return rows["final_error_deg"].to_numpy()


def accuracy_table(table, method: str, paper: dict, title: str, notes: List[str], compare: bool = True) -> List[str]:
    """Paper-vs-measured rows per shape and case; `compare` False (another method in the
    paper method's place) adds no disagreement notes."""
    lines = [f"| shape | " + " | ".join(f"{CASE_LABEL[c]} paper | {CASE_LABEL[c]} measured" for c in CASE_LABEL) + " |",
             "| --- |" + " ---: | ---: |" * len(CASE_LABEL)]
    for shape in SHAPES:
        cells = []
        for case in CASE_LABEL:
            d = 0.0 if case == "default" else 0.75
            errors = _fig6_errors(table, method, case, d, shape)
            p_err, p_acc = paper[shape][case]
            cells += [f"{p_err:g}° ({p_acc:g}%)", cell_text(errors)]
            if not compare:
                continue
            verdict = agrees(p_acc, errors)
            acc = metrics.accuracy_pct(errors, TARGET_DEG) if len(errors) else math.nan
            if verdict is False:
                notes.append(f"{title}, {shape}, {CASE_LABEL[case]}: the paper's {p_acc:g}% lies outside our 95% CI "
                             f"(measured {acc:.1f}% for {method}).")
            elif verdict is None and len(errors) and abs(acc - p_acc) > 5:
                notes.append(f"{title}, {shape}, {CASE_LABEL[case]}: paper {p_acc:g}%, measured {acc:.1f}% "
                             f"for {method} (n={len(errors)}, too few seeds for a CI).")
        lines.append(f"| {shape} | " + " | ".join(cells) + " |")
    return lines


def write(cfg: ReproduceConfig, measured: dict, out_dir: str) -> str:
    """Writes REPORT.md and the PNGs; returns the short end-of-run summary."""
    table = measured["table"]
    methods = list(measured["methods"])
    notes: List[str] = []
    md: List[str] = ["# Reproduction of the NetAIF valve benchmark", ""]
    size_note = {"full": "the full size", "quick": "**the --quick CPU size: few seeds, few iterations and "
                 "coarse grids; its numbers show the pipeline works, not the paper's claims**",
                 "tiny": "**the test-only tiny size: a few iterations and one seed per cell; its numbers mean nothing**"}
    md += [f"Generated by `netaif reproduce` at {size_note[cfg.size]}: {cfg.iterations} iterations per run, "
           f"{cfg.seeds} seed(s) (independent envs, each with its own network, physics draw and noise) per shape "
           f"and grid point, on {measured['device']} with {_backend_words(measured.get('backend'))}. Wall {measured['wall_s']:.0f} s"
           + (" over {} processes ({}; the later ones resumed from `stages/`)".format(
               len(measured["processes"]), ", ".join(f"{p['wall_s']:.0f} s on {p['device']}" for p in measured["processes"]))
              if len(measured.get("processes", [])) > 1 else "")
           + "; NetAIF ran "
           f"{measured['netaif_env_iterations']:,} env-iterations in {measured['netaif_run_s']:.0f} s "
           f"(+{measured['netaif_compile_s']:.0f} s compile) in batches of {measured['batch_envs']} envs; "
           f"{measured['compiles']} compiled rollout programs in all.", "",
           f"**Accuracy** is defined once (netaif_jax/metrics.py): 100 × (1 − mean |final error| / {TARGET_DEG:g}°), "
           "on absolute errors, so it never exceeds 100% (the paper's Table 3 prints 121.7% and 104.0%, which this "
           "formula cannot give). Cells read `mean |error| (accuracy) [95% CI of the accuracy] n=seeds`; the CI is "
           "a Student-t interval on the mean error, absent where a cell has one seed.",
           "", "Methods: " + ", ".join(methods) + ". NetAIF uses "
           + (f"the options in `{measured['netaif_config']}` (--netaif-config)" if measured.get("netaif_config")
              else "the default options")
           + "; PD is the proportional law on NetAIF's own control-law error (no training); RL rows come from "
             "`netaif baseline` run folders (`--baselines`).", ""]
    if "PPO" not in methods:
        md += ["No PPO run folder was given, so Table 3's measured side shows the PD controller in PPO's place.", ""]

    # Tables 1-2
    md += ["## Tables 1-2: baselines against NetAIF (turn task, default case)", ""]
    md += ["| method | error paper | error measured (all shapes) | square | triangle | circle | training iterations "
           "paper | measured | TFLOPs paper | measured | model size paper | measured | training wall (machine) |",
           "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- | ---: | --- |"]
    flops_net = measured["flops_network_per_iteration"] or 0.0
    for method in methods:
        errors = _fig6_errors(table, method, "default", 0.0)
        per_shape = [cell_text(_fig6_errors(table, method, "default", 0.0, s)) for s in SHAPES]
        summary = measured["baselines"].get(method, {})
        if method == "NetAIF":
            iters, tflops = cfg.iterations, flops_net * cfg.iterations / 1e12
            tflops_text = f"{tflops:.2e} (network only, per env; XLA pre-fusion estimate)"
            size = f"{measured['counts']['bytes']:,} B"
        else:
            iters = summary.get("training_iterations", 0)
            tf = summary.get("training_tflops")
            tflops_text = "not measured by `netaif baseline`" if tf is None else f"{tf:.3g}"
            size = f"{summary.get('model_bytes', 0):,} B"
        wall = summary.get("training_wall_s")
        wall_text = "none" if not wall else f"{wall:,.0f} s ({summary.get('machine', summary.get('device', '?'))})"
        key = {"SAC-HER": "SAC-HER"}.get(method, method)
        paper = PAPER_T2.get(key)
        p_err, p_it, p_tf, p_size = paper if paper else ("-", "-", "-", "-")
        if method in PAPER_T1:
            p_err = "/".join("N/A" if PAPER_T1[method][s] is None else f"{PAPER_T1[method][s]:g}°" for s in SHAPES)
            p_it, p_tf, p_size = PAPER_T1_COMMON["iterations"], PAPER_T1_COMMON["tflops"][method], PAPER_T1_COMMON["model"]
        md.append(f"| {method} | {p_err if isinstance(p_err, str) else f'{p_err:g}°'} | {cell_text(errors)} | "
                  + " | ".join(per_shape) + f" | {p_it if isinstance(p_it, str) else f'{p_it:.3g}'} | {iters:,} | "
                  f"{p_tf if isinstance(p_tf, str) else f'{p_tf:g}'} | {tflops_text} | {p_size} | {size} | {wall_text} |")
        if paper and method in ("NetAIF", "PPO"):
            m, lo, hi = mean_ci(errors)
            if not math.isnan(lo) and not (lo <= paper[0] <= hi):
                notes.append(f"Table 2, {method}: the paper's mean error {paper[0]:g}° lies outside our 95% CI "
                             f"[{lo:.3g}°, {hi:.3g}°] (mean {m:.3g}°).")
    missing = [m for m in ("PPO", "SAC", "SAC-HER", "SAC-NOISE", "SAC-HER-NOISE") if m not in methods]
    md += [""] + ([f"Paper rows without a run here ({', '.join(missing)}) need `--baselines` folders. "]
                  if missing else []) + [
           "The paper's rewards are not reproduced: our reward differs from its FetchReach-based one, so "
           "rewards are not comparable. SAC rows list the paper's Table 1 errors per shape (its SAC runs of "
           "Table 2 are all shapes together: SAC 19.7°, SAC+HER 14.1°).", ""]

    # Tables 3-4
    md += ["## Table 3: PPO turn accuracy (deviation 0.75)", ""]
    md += accuracy_table(table, "PPO" if "PPO" in methods else "PD", PAPER_T3, "Table 3", notes,
                         compare="PPO" in methods) + [""]
    md += ["## Table 4: NetAIF turn accuracy (deviation 0.75)", ""]
    md += accuracy_table(table, "NetAIF", PAPER_T4, "Table 4", notes) + [""]

    # Fig. 6 numbers
    md += ["## Fig. 6: accuracy against deviation (cases A, B, C)", "",
           "The paper's Fig. 6 is a plot without printed numbers (circle only); ours is `fig6.png`. "
           "Accuracy per method, deviation and case, on the circle and on all shapes:", "",
           "| method | shapes | case | " + " | ".join(f"{100 * d:g}%" for d in cfg.deviations) + " |",
           "| --- | --- | --- |" + " ---: |" * len(cfg.deviations)]
    for method in methods:
        for shape in ("circle", None):
            for case in ("A", "B", "C"):
                cells = []
                for d in cfg.deviations:
                    e = _fig6_errors(table, method, case, d, shape)
                    cells.append(f"{metrics.accuracy_pct(e, TARGET_DEG):.1f}% (n={len(e)})")
                md.append(f"| {method} | {shape or 'all'} | {case} | " + " | ".join(cells) + " |")
    md.append("")

    # Tables 5-6
    brackets = measured["brackets"]
    robust = table[(table["method"] == "NetAIF") & (table["experiment"] != "fig6")]
    undisturbed = _fig6_errors(table, "NetAIF", "default", 0.0)
    undisturbed = undisturbed[np.isin(_select(table, method="NetAIF", experiment="fig6", test="default")["shape"],
                                      cfg.robustness_shapes)]
    base_acc = metrics.accuracy_pct(undisturbed, TARGET_DEG)
    md += [f"## Tables 5-6: largest disturbance at {cfg.accuracy_threshold_pct:g}% accuracy (NetAIF, bisection)", "",
           f"Found by bisection over each sorted grid ({cfg.points_per_round} point(s) per test and round, "
           f"{measured['rounds']} round(s), all tests of a round in one batch); shapes: {', '.join(cfg.robustness_shapes)}; "
           f"{cfg.seeds} seed(s) per shape and point. Undisturbed NetAIF accuracy on these shapes: {base_acc:.1f}% "
           f"(n={len(undisturbed)})."
           + (f" That is below {cfg.accuracy_threshold_pct:g}% already, so no disturbance level can meet the paper's "
              "criterion here; the evaluated points below show how accuracy falls." if base_acc < cfg.accuracy_threshold_pct else ""),
           ""]
    if measured["stopped_early"]:
        md += ["**The time budget ended the bisection early: brackets marked open are unresolved.**", ""]

    def tolerance_text(name, bracket):
        """(largest passing value or None, its text) of one method's bracket on one test."""
        _, unit, _, _ = TESTS[name]
        grid = getattr(cfg, TEST_GRID[name])
        value, text = bisection.result(grid, bracket)
        if not bracket.done:
            return value, f"open: between {_fmt(value, unit)} and {_fmt(grid[bracket.failing] if bracket.failing < len(grid) else None, unit)}"
        return value, ("< " + _fmt(grid[0], unit)) if value is None else (
            (">= " if bracket.passing == len(grid) - 1 else "") + _fmt(value, unit))

    others = [m for m in measured.get("brackets_by_method", {}) if m != "NetAIF"]

    def tolerance_rows(names, paper):
        rows = []
        for name in names:
            field, unit, _, filter_case = TESTS[name]
            grid = getattr(cfg, TEST_GRID[name])
            b = brackets[name]
            value, text = tolerance_text(name, b)
            other_texts = [tolerance_text(name, measured["brackets_by_method"][m][name])[1] for m in others]
            mine = robust[robust["test"] == name]
            points = []
            for index in sorted(mine["grid_index"].unique()):
                e = mine[mine["grid_index"] == index]["final_error_deg"].to_numpy()
                points.append(f"{_fmt(grid[index], unit)}: {metrics.accuracy_pct(e, TARGET_DEG):.1f}% (n={len(e)})")
            rows.append((name, _fmt(paper[name], unit), " | ".join([text] + other_texts), "; ".join(points)))
            if b.done and (value is None or value < paper[name]) and paper[name] <= grid[-1]:
                notes.append(f"{name.replace('_', ' ')}: the paper tolerates {_fmt(paper[name], unit)}; we keep "
                             f"{cfg.accuracy_threshold_pct:g}% accuracy only up to {text}.")
            elif b.done and value is not None and value > paper[name]:
                notes.append(f"{name.replace('_', ' ')}: we tolerate {text}, more than the paper's {_fmt(paper[name], unit)}.")
        return rows

    columns = "".join(f" {m} |" for m in others)
    rules = "".join(" ---: |" for _ in others)
    if others:
        md += [f"The same bisection for {', '.join(others)} (the shared harness, on the same grids, shapes and seed "
               "counts): the columns after NetAIF's.", ""]
    md += ["### Table 5: valve motion", "", f"| test | paper | NetAIF |{columns} NetAIF's evaluated points (accuracy) |",
           f"| --- | ---: | ---: |{rules} --- |"]
    for name, paper_text, text, points in tolerance_rows(list(PAPER_T5), PAPER_T5):
        md.append(f"| {TEST_LABEL[name]} | {paper_text} | {text} | {points} |")
    md += ["", "### Table 6: sensor noise (A: no filter, B: Kalman, C: Kalman + low-pass)", "",
           f"| test | filter case | paper | NetAIF |{columns} NetAIF's evaluated points (accuracy) |",
           f"| --- | --- | ---: | ---: |{rules} --- |"]
    for name, paper_text, text, points in tolerance_rows(list(PAPER_T6), PAPER_T6):
        md.append(f"| Valve {name.split('_')[0]} | {name[-1]} | {paper_text} | {text} | {points} |")
    md += ["", "The Kalman filter's assumed noise and the low-pass cutoff are in `config.json` "
           "(`netaif_batch_run.env.filter`); they are fixed across each grid, as a tuned filter would be.", ""]

    # Table 7
    counts = measured["counts"]
    conv = _select(table, method="NetAIF", experiment="fig6", test="default")
    iters = conv["iterations_to_convergence"].to_numpy()
    iters = iters[conv["converged"].to_numpy()]
    median_iters = f"{np.median(iters):.0f} (median of {len(iters)} converged of {len(conv)})" if len(iters) else \
        f"none of {len(conv)} converged"
    md += ["## Table 7: network metrics", "", "| metric | paper | measured |", "| --- | ---: | ---: |",
           f"| nodes | {PAPER_T7['nodes']} | {counts['nodes']} |",
           f"| connections | {PAPER_T7['connections']} | {counts['connections']} |",
           f"| bytes (8 per connection + 4 per node) | {PAPER_T7['bytes']} | {counts['bytes']} |",
           f"| iterations to convergence | {PAPER_T7['iterations_to_convergence']} | {median_iters} |",
           f"| network FLOPs per iteration (XLA, pre-fusion) | not given | {flops_net:,.0f} |", ""]
    if counts["connections"] != PAPER_T7["connections"]:
        notes.append(f"Table 7: our network has {counts['nodes']} nodes and {counts['connections']} connections, "
                     f"the paper's {PAPER_T7['nodes']} and {PAPER_T7['connections']} (the paper does not give its wiring).")

    # Table 8
    deploy = measured["deploy"]["networks"]
    md += ["## Table 8: per-cycle planning time (NumPy deployment runtime, one pinned CPU core)", "",
           f"`scripts/benchmarks/bench_deploy.py --steps {cfg.deploy_steps} --repeats {cfg.deploy_repeats}` "
           f"(CPU: {measured['deploy'].get('cpu', '?')}); paper: {PAPER_T8['mean']} ms mean on an i9-9880H. "
           "'controller' = control law + network per step.", "",
           "| statistic (ms) | paper | paper-size network (controller) | paper-size network (network only) | "
           "default network (controller) |", "| --- | ---: | ---: | ---: | ---: |"]
    for stat, key in (("mean", "mean"), ("standard deviation", "sd"), ("median", "median"), ("25th percentile", "p25"),
                      ("75th percentile", "p75")):
        md.append(f"| {stat} | {PAPER_T8[key]} | {deploy['paper_size']['controller'][key] / 1e3:.4f} | "
                  f"{deploy['paper_size']['network'][key] / 1e3:.4f} | {deploy['default']['controller'][key] / 1e3:.4f} |")
    ratio = PAPER_T8["median"] / (deploy["paper_size"]["controller"]["median"] / 1e3)
    md += ["", f"Our paper-size controller step is {ratio:,.0f}x faster than the paper's median cycle "
           "(the paper's cycle includes its robot I/O, which ours does not).", ""]

    # Plots
    pngs = plots(cfg, measured, out_dir)
    md += ["## Figures", ""] + [f"![{name}]({name})" for name in pngs] + [""]
    videos = measured.get("videos") or {}
    if videos.get("gifs"):
        md += [f"Rollouts of one env per shape (NetAIF, default physics, {videos['iterations']} iterations in "
               f"{videos['frames']} frames; MuJoCo's renderer, headless):", ""]
        md += [" ".join(f"![{shape}]({name})" for shape, name in videos["gifs"].items()), ""]
    else:
        md += [f"Rollout videos were skipped: {videos.get('skipped', 'not rendered')}", ""]

    md += ["## Where our measurements disagree with the paper", ""]
    md += [f"- {n}" for n in notes] if notes else ["- Nowhere that our confidence intervals can tell."]
    md += ["", "Raw per-env results: `results.parquet`; resolved configuration: `config.json`; "
           "deployment timing: `bench_deploy.json`.", ""]
    with open(os.path.join(out_dir, "REPORT.md"), "w") as f:
        f.write("\n".join(md))
    return summary_text(cfg, measured, methods, notes, out_dir)


def summary_text(cfg, measured, methods, notes, out_dir) -> str:
    table = measured["table"]
    lines = [f"reproduce ({cfg.size}) -> {os.path.join(out_dir, 'REPORT.md')}  wall {measured['wall_s']:.0f} s",
             f"{'method':<10}{'default acc':>13}{'A 0.75':>9}{'B 0.75':>9}{'C 0.75':>9}"]
    for method in methods:
        cells = [metrics.accuracy_pct(_fig6_errors(table, method, c, 0.0 if c == "default" else 0.75), TARGET_DEG)
                 for c in ("default", "A", "B", "C")]
        lines.append(f"{method:<10}{cells[0]:>12.1f}%" + "".join(f"{c:>8.1f}%" for c in cells[1:]))
    lines.append(f"{len(notes)} disagreement(s) with the paper listed in the report")
    return "\n".join(lines)


# ----- figures --------------------------------------------------------------------------------------
def plots(cfg: ReproduceConfig, measured: dict, out_dir: str) -> List[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    table = measured["table"]
    methods = list(measured["methods"])
    names = []

    fig, axes = plt.subplots(2, 3, figsize=(13, 7), sharex=True)
    for j, case in enumerate(("A", "B", "C")):
        for method in methods:
            for shape, style in (("circle", "--"), (None, "-")):
                errs = [_fig6_errors(table, method, case, d, shape) for d in cfg.deviations]
                acc = [metrics.accuracy_pct(e, TARGET_DEG) for e in errs]
                mean = [np.mean(np.abs(e)) for e in errs]
                x = [100 * d for d in cfg.deviations]
                label = f"{method} ({shape or 'all shapes'})"
                axes[0, j].plot(x, acc, style, marker="o", label=label)
                axes[1, j].plot(x, mean, style, marker="o", label=label)
        axes[0, j].set_title({"A": "Case A: random physical properties", "B": "Case B: motor torque",
                              "C": "Case C: decreased friction"}[case])
        axes[1, j].set_xlabel("deviation from default (%)")
        axes[1, j].set_yscale("log")
    axes[0, 0].set_ylabel("accuracy (%)")
    axes[1, 0].set_ylabel("mean |final error| (deg)")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    names.append(_save(fig, out_dir, "fig6.png"))

    traces = measured["traces"]
    cells = traces["cells"]
    default = np.asarray([test == "default" for test, _, _ in cells])
    shape_of = np.asarray([s for _, _, s in cells])
    trace = traces["error_trace_deg"]
    if trace.shape[0]:
        fig, ax = plt.subplots(figsize=(7, 4))
        x = (np.arange(trace.shape[0]) + 1) * cfg.trace_every
        for k, shape in enumerate(SHAPES):
            keep = default & (shape_of == k)
            if keep.any():
                sel = trace[:, keep]
                ax.plot(x, np.median(sel, axis=1), label=f"{shape} median (n={keep.sum()})")
                ax.fill_between(x, np.percentile(sel, 25, axis=1), np.percentile(sel, 75, axis=1), alpha=0.2)
        ax.set_yscale("log")
        ax.set_xlabel("iteration")
        ax.set_ylabel("|angle error| (deg)")
        ax.set_title("NetAIF convergence, default case (band: 25-75%)")
        ax.legend()
        fig.tight_layout()
        names.append(_save(fig, out_dir, "convergence.png"))

    conv = _select(table, method="NetAIF", experiment="fig6", test="default")
    fig, ax = plt.subplots(figsize=(7, 4))
    bins = np.linspace(0, cfg.iterations, 21)
    for shape in SHAPES:
        rows = conv[(conv["shape"] == shape) & conv["converged"]]
        ax.hist(rows["iterations_to_convergence"], bins=bins, alpha=0.5,
                label=f"{shape}: {len(rows)} of {int((conv['shape'] == shape).sum())} converged")
    ax.set_xlabel("iterations to convergence (within tolerance and staying)")
    ax.set_ylabel("envs")
    ax.set_title("NetAIF, default case")
    ax.legend()
    fig.tight_layout()
    names.append(_save(fig, out_dir, "iterations_to_convergence.png"))

    resets = traces["resets_per_chunk"]
    fig, ax = plt.subplots(figsize=(7, 4))
    x = (np.arange(resets.shape[0]) + 1) * min(cfg.chunk, cfg.iterations)
    for k, shape in enumerate(SHAPES):
        keep = default & (shape_of == k)
        if keep.any():
            ax.plot(x, resets[:, keep].mean(axis=1) / min(cfg.chunk, cfg.iterations), marker=".", label=shape)
    ax.set_xlabel("iteration")
    ax.set_ylabel("weights redrawn per iteration (mean per env)")
    ax.set_title("NetAIF weight resets over time (stochastic diffusion), default case")
    ax.legend()
    fig.tight_layout()
    names.append(_save(fig, out_dir, "resets.png"))

    robust = table[(table["method"] == "NetAIF") & (table["experiment"] != "fig6")]
    fig, axes = plt.subplots(2, 5, figsize=(16, 6))
    for ax, name in zip(axes.ravel(), TESTS):
        mine = robust[robust["test"] == name]
        grid = getattr(cfg, TEST_GRID[name])
        idx = sorted(mine["grid_index"].unique())
        acc = [metrics.accuracy_pct(mine[mine["grid_index"] == i]["final_error_deg"].to_numpy(), TARGET_DEG) for i in idx]
        ax.semilogx([grid[i] for i in idx], acc, "o-")
        ax.axhline(cfg.accuracy_threshold_pct, color="gray", ls=":")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel(TESTS[name][1])
    axes[0, 0].set_ylabel("accuracy (%)")
    fig.tight_layout()
    names.append(_save(fig, out_dir, "robustness.png"))
    return names


def _save(fig, out_dir: str, name: str) -> str:
    import matplotlib.pyplot as plt
    fig.savefig(os.path.join(out_dir, name), dpi=90)
    plt.close(fig)
    return name
