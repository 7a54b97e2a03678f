"""REPORT.md and PNGs of `netaif reproduce`: the paper's numbers beside ours, as measured.

Every sentence that compares us with the paper is generated from the numbers (confidence
intervals, bisection brackets); nothing here states a result of its own. Accuracy is
netaif_jax.metrics.accuracy_pct everywhere.
"""

from __future__ import annotations

import math
import os
from typing import Dict, List, Optional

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

PHYSICS = {"mujoco": "native MuJoCo", "mjx": "MJX"}


def physics(rows) -> str:
    """The physics a table's rows ran on, as its heading names it (their `backend` column)."""
    backends = sorted({b for b in rows["backend"] if b}) if "backend" in getattr(rows, "columns", ()) else []
    return (" + ".join(PHYSICS.get(b, b) for b in backends) + " physics") if backends else "physics not recorded"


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


def _pct(value, missing: str) -> str:
    """An interval end of an accuracy; `missing` ("-inf" or "+inf") where the bound needs more envs."""
    return missing if value is None or not math.isfinite(value) else f"{value:.1f}"


def _total_cpu_s(measured: dict) -> float:
    return float(sum(c["cpu_s"] for c in measured.get("costs", [])))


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
    md += [f"Generated by `netaif reproduce` at {size_note[cfg.size]}: {cfg.iterations} iterations per run; "
           f"Fig. 6 and Tables 1-4 at {cfg.seeds:,} seed(s) (independent envs, each with its own network, physics "
           f"draw and noise) per shape and cell, Tables 5-6 sequential at {cfg.bisection_block} to "
           f"{cfg.bisection_cap} per shape and point; on {measured['device']} with "
           f"{_backend_words(measured.get('backend'))}. Wall {measured['wall_s']:.0f} s"
           + (" over {} processes ({}; the later ones resumed from `stages/`)".format(
               len(measured["processes"]), ", ".join(f"{p['wall_s']:.0f} s on {p['device']}" for p in measured["processes"]))
              if len(measured.get("processes", [])) > 1 else "")
           + f", CPU {_total_cpu_s(measured) / 3600:.2f} CPU-hours (the CPU per stage table below); NetAIF ran "
           f"{measured['netaif_env_iterations']:,} env-iterations in {measured['netaif_run_s']:.0f} s "
           f"(+{measured['netaif_compile_s']:.0f} s compile) in batches of {measured['batch_envs']} envs, every "
           f"method at that one size; {measured['compiles']} compiled rollout programs in all.", "",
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
    on = lambda rows: f", on {physics(rows)}"  # noqa: E731 (every results heading names its physics)
    fig6_rows = table[table["experiment"] == "fig6"]
    md += [f"## Tables 1-2: baselines against NetAIF (turn task, default case){on(fig6_rows)}", ""]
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
    t3_method = "PPO" if "PPO" in methods else "PD"
    md += [f"## Table 3: PPO turn accuracy (deviation 0.75){on(fig6_rows[fig6_rows['method'] == t3_method])}", ""]
    md += accuracy_table(table, t3_method, PAPER_T3, "Table 3", notes, compare="PPO" in methods) + [""]
    md += [f"## Table 4: NetAIF turn accuracy (deviation 0.75){on(fig6_rows[fig6_rows['method'] == 'NetAIF'])}", ""]
    md += accuracy_table(table, "NetAIF", PAPER_T4, "Table 4", notes) + [""]

    # Fig. 6 numbers
    md += [f"## Fig. 6: accuracy against deviation (cases A, B, C){on(fig6_rows)}", "",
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
    rule = measured["rule"]
    points_by_method = measured.get("points_by_method", {})
    robust = table[table["experiment"] != "fig6"]
    undisturbed = _fig6_errors(table, "NetAIF", "default", 0.0)
    undisturbed = undisturbed[np.isin(_select(table, method="NetAIF", experiment="fig6", test="default")["shape"],
                                      cfg.robustness_shapes)]
    base_acc = metrics.accuracy_pct(undisturbed, TARGET_DEG)
    shapes = len(cfg.robustness_shapes)
    min_pass = rule.min_pass_n()
    check = bisection.operating_check(rule)   # ~1 s: the stated rate, measured for this very rule
    fooled = [r["naive"] for r in check if r["kind"] == "failures" and r["factor"] > 1]
    md += [f"## Tables 5-6: largest disturbance at {cfg.accuracy_threshold_pct:g}% accuracy (sequential bisection)"
           f"{on(robust)}", "",
           f"Found by bisection over each sorted grid ({cfg.points_per_round} point(s) per test and round, "
           f"{measured['rounds']} round(s) for NetAIF, the open points of every test drawing in the same batches); "
           f"shapes: {', '.join(cfg.robustness_shapes)}. Each point draws {cfg.bisection_block} env(s) per shape at a "
           f"time, up to {cfg.bisection_cap} per shape. Undisturbed NetAIF accuracy on these shapes: {base_acc:.1f}% "
           f"(n={len(undisturbed)})."
           + (f" That is below {cfg.accuracy_threshold_pct:g}% already, so no disturbance level can meet the paper's "
              "criterion here; the evaluated points below show how accuracy falls." if base_acc < cfg.accuracy_threshold_pct else ""),
           "", "**Stopping rule** (`sweeps/bisection.py`, `SequentialRule`). After each look of n envs (pooled over "
           f"the shapes) a point's accuracy interval is [100 (1 − U / {TARGET_DEG:g}°), 100 (1 − L / {TARGET_DEG:g}°)]: "
           f"U the one-sided Student-t upper bound of the mean |final error| at level α/J on the n errors **plus one "
           f"virtual env at {rule.virtual_error_deg:g}°** (twice the target), L the one-sided lower bound at α/J on the "
           f"n errors alone, with J = {rule.looks} look(s) and α = {rule.alpha:g}. The point **passes** as soon as its "
           f"interval lies at or above {rule.threshold_pct:g}%, **fails** as soon as it lies below, and is "
           f"**undecided** if neither holds at the cap ({rule.cap} envs); the bisection counts undecided as not passing, "
           "so a tolerated level is one shown to hold. **Error rate:** a point decides the wrong side (pass below "
           f"{rule.threshold_pct:g}%, fail at or above) with probability at most α = {100 * rule.alpha:g}% "
           "(Bonferroni over the looks; the virtual env guards a pass against rare huge failures, which a plain t "
           f"interval misses). Checked for this rule (`bisection.operating_check`, as `tests/test_bisection.py` "
           f"does at the full size) on 400 synthetic sequences per case, gamma errors and 1-3% chances of a 45-90° "
           f"failure at means 5-20% either side of the line: at most {100 * max(r['rule'] for r in check):.2f}% "
           "wrong" + (f", where a plain 95% t interval at every look is wrong {100 * min(fooled):.0f}-"
                      f"{100 * max(fooled):.0f}% of the time on the failure mixtures above the line. "
                      if max(fooled) > rule.alpha else ". ")
           + (f"A point cannot pass with fewer than {min_pass} envs ({min_pass // shapes} per shape)."
              if min_pass else f"**At this size no point can pass**: {rule.cap} env(s) at the cap cannot outvote "
              "the virtual env, so every level reads as not shown."),
           "", "Each method's tolerated level, then NetAIF's evaluated points (accuracy [interval] n decision); "
           "every point of every method, with its CPU seconds, is in *Bisection points* below and in "
           "`bisection_points.csv`.", ""]
    if measured["stopped_early"]:
        md += ["**The time budget ended the run early: brackets marked open (points marked stopped) are "
               "unresolved, and Fig. 6's cells hold the envs they had by then (each cell shows its n).**", ""]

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

    def point_text(record) -> str:
        interval = "" if record["low_pct"] is None and record["high_pct"] is None else \
            f" [{_pct(record['low_pct'], '-inf')}, {_pct(record['high_pct'], '+inf')}]"
        accuracy = "no envs" if record["accuracy_pct"] is None else f"{record['accuracy_pct']:.1f}%"
        # Copies of one episode (points stored before the count have no "distinct"): say how few.
        copies = (f" ({record['distinct']} distinct)" if record.get("distinct") is not None
                  and record["distinct"] < record["n"] else "")
        return (f"{_fmt(record['value'], record['unit'])}: {accuracy}{interval} n={record['n']}{copies} "
                f"{record['decision']}")

    def tolerance_rows(names, paper):
        rows = []
        for name in names:
            _, unit, _, _ = TESTS[name]
            grid = getattr(cfg, TEST_GRID[name])
            b = brackets[name]
            value, text = tolerance_text(name, b)
            other_texts = [tolerance_text(name, measured["brackets_by_method"][m][name])[1] for m in others]
            mine = sorted((r for r in points_by_method.get("NetAIF", []) if r["test"] == name), key=lambda r: r["value"])
            rows.append((name, _fmt(paper[name], unit), " | ".join([text] + other_texts),
                         "; ".join(point_text(r) for r in mine)))
            if b.done and (value is None or value < paper[name]) and paper[name] <= grid[-1]:
                above = [r for r in mine if r["index"] == b.failing]
                why = (" (the level above it was undecided at the cap: not shown either way)"
                       if above and above[0]["decision"] == "undecided" else "")
                notes.append(f"{name.replace('_', ' ')}: the paper tolerates {_fmt(paper[name], unit)}; we show "
                             f"{cfg.accuracy_threshold_pct:g}% accuracy only up to {text}{why}.")
            elif b.done and value is not None and value > paper[name]:
                notes.append(f"{name.replace('_', ' ')}: we tolerate {text}, more than the paper's {_fmt(paper[name], unit)}.")
        return rows

    columns = "".join(f" {m} |" for m in others)
    rules = "".join(" ---: |" for _ in others)
    if others:
        md += [f"The same bisection for {', '.join(others)} (the shared harness, on the same grids, shapes, blocks "
               "and rule): the columns after NetAIF's.", ""]
    md += [f"### Table 5: valve motion{on(robust[robust['test'].isin(list(PAPER_T5))])}", "",
           f"| test | paper | NetAIF |{columns} NetAIF's evaluated points (accuracy) |",
           f"| --- | ---: | ---: |{rules} --- |"]
    for name, paper_text, text, points in tolerance_rows(list(PAPER_T5), PAPER_T5):
        md.append(f"| {TEST_LABEL[name]} | {paper_text} | {text} | {points} |")
    md += ["", "### Table 6: sensor noise (A: no filter, B: Kalman, C: Kalman + low-pass)"
           f"{on(robust[robust['test'].isin(list(PAPER_T6))])}", "",
           f"| test | filter case | paper | NetAIF |{columns} NetAIF's evaluated points (accuracy) |",
           f"| --- | --- | ---: | ---: |{rules} --- |"]
    for name, paper_text, text, points in tolerance_rows(list(PAPER_T6), PAPER_T6):
        md.append(f"| Valve {name.split('_')[0]} | {name[-1]} | {paper_text} | {text} | {points} |")
    md += ["", "The Kalman filter's assumed noise and the low-pass cutoff are in `config.json` "
           "(`netaif_batch_run.env.filter`); they are fixed across each grid, as a tuned filter would be.", ""]
    md += [f"### Bisection points{on(robust)}", "",
           f"Every point each method's bisection opened, in the order opened. n: envs ({shapes} shape(s) pooled), "
           "with the distinct episodes among them where fewer (a frozen network on a row that draws nothing per "
           "env, such as a circle without noise, runs one episode per shape: its accuracy is exact for those "
           "episodes, and its interval over copies says nothing beyond them); "
           "interval: the stopping rule's accuracy interval (-inf where a bound needs more envs); decision: pass, "
           "fail, undecided (at the cap), moot (the bracket moved past it first) or stopped (time budget); CPU: "
           "its share of the batches it ran in (`time.process_time`).", "",
           "| method | test | level | round | looks | n | accuracy | interval | decision | CPU (s) |",
           "| --- | --- | ---: | ---: | ---: | ---: | ---: | --- | --- | ---: |"]
    for method, records in points_by_method.items():
        for r in records:
            accuracy = "-" if r["accuracy_pct"] is None else f"{r['accuracy_pct']:.2f}%"
            n = (f"{r['n']} ({r['distinct']} distinct)" if r.get("distinct") is not None and r["distinct"] < r["n"]
                 else f"{r['n']}")
            md.append(f"| {method} | {r['test']} | {_fmt(r['value'], r['unit'])} | {r['round']} | {r['looks']} | "
                      f"{n} | {accuracy} | [{_pct(r['low_pct'], '-inf')}, {_pct(r['high_pct'], '+inf')}] | {r['decision']} | "
                      f"{r['cpu_s']:.1f} |")
    md.append("")

    # Table 7
    counts = measured["counts"]
    conv = _select(table, method="NetAIF", experiment="fig6", test="default")
    iters = conv["iterations_to_convergence"].to_numpy()
    iters = iters[conv["converged"].to_numpy()]
    median_iters = f"{np.median(iters):.0f} (median of {len(iters)} converged of {len(conv)})" if len(iters) else \
        f"none of {len(conv)} converged"
    md += [f"## Table 7: network metrics (iterations to convergence{on(conv)})", "",
           "| metric | paper | measured |", "| --- | ---: | ---: |",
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
    md += ["## Table 8: per-cycle planning time (NumPy deployment runtime, one pinned CPU core; no physics: "
           "the controller step alone)", "",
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

    md += cpu_table(measured, on(table)) + [""]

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


def cpu_table(measured: dict, physics_words: str) -> List[str]:
    """'CPU per stage': every stage this report rests on (computed now or loaded from stages/,
    in the order used), its envs, wall and CPU seconds as the process that ran it measured them."""
    costs = measured.get("costs", [])
    lines = [f"## CPU per stage{physics_words}", "",
             "CPU seconds are `time.process_time()` of the process that ran the stage (all its threads) plus its "
             "finished children (the Table 8 timing's subprocess); a stage loaded from `stages/` shows what it "
             "cost when it ran. Compiles count in the first batch of each program.", "",
             "| stage | method | envs | wall (s) | CPU (s) |", "| --- | --- | ---: | ---: | ---: |"]
    for c in costs:
        envs = f"{c['envs']:,}" if c["envs"] else "-"
        lines.append(f"| {c['stage']} | {c['method']} | {envs} | {c['wall_s']:,.1f} | {c['cpu_s']:,.1f} |")
    wall = sum(c["wall_s"] for c in costs)
    cpu = sum(c["cpu_s"] for c in costs)
    lines.append(f"| **total** ({len(costs)} stages) | | {sum(c['envs'] for c in costs):,} | {wall:,.1f} | "
                 f"{cpu:,.1f} ({cpu / 3600:.2f} CPU-hours) |")
    return lines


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
ACCURACY_FLOOR_PCT = -50.0   # accuracies below it are drawn at it, as a downward triangle
CASE_TITLE = {"A": "Case A: random physical properties", "B": "Case B: motor torque",
              "C": "Case C: decreased friction"}
SHAPE_SETS = (("all shapes", None, "-"), ("circle", "circle", "--"))   # (label, shape filter, line style)
DECISION_MARKERS = {"pass": ("o", "full"), "fail": ("X", "full"), "undecided": ("o", "none"),
                    "moot": (".", "full"), "stopped": ("s", "none"), "open": ("s", "none")}


def method_colours(methods) -> dict:
    """One colour per method, stable by the methods' order (tab10, then tab20 beyond ten)."""
    import matplotlib
    cmap = matplotlib.colormaps["tab10" if len(methods) <= 10 else "tab20"]
    return {m: cmap(i % cmap.N) for i, m in enumerate(methods)}


def _clip_accuracy(ax, x, accuracy, colour, style="-", gid="", markers=None, fillstyles=None):
    """Accuracy [n] against x [n] (nan: no envs), clipped at ACCURACY_FLOOR_PCT: clipped points
    drawn at the floor as downward triangles (gid + "|clipped"). markers/fillstyles: per point
    (default filled 'o'); one Line2D per kind of marker, so a figure stays cheap to draw."""
    x = np.asarray(x, np.float64)
    accuracy = np.asarray(accuracy, np.float64)
    clipped = accuracy < ACCURACY_FLOOR_PCT
    shown = np.where(clipped, ACCURACY_FLOOR_PCT, accuracy)
    ax.plot(x, shown, style, color=colour, lw=1.4, gid=gid)
    kinds = list(zip(markers or ["o"] * len(x), fillstyles or ["full"] * len(x)))
    for marker, fill in sorted(set(kinds)):
        mine = np.asarray([k == (marker, fill) for k in kinds]) & ~clipped
        if mine.any():
            ax.plot(x[mine], shown[mine], marker, color=colour, ms=5, fillstyle=fill, ls="none", gid=gid)
    if clipped.any():
        ax.plot(x[clipped], shown[clipped], "v", color=colour, ms=7, ls="none", gid=f"{gid}|clipped")


def _label_boxes(fig):
    """(where, text, window extent) of every tick label the renderer draws (in the view)."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    boxes = []
    for i, ax in enumerate(fig.axes):
        for name, axis in (("x", ax.xaxis), ("y", ax.yaxis)):
            low, high = sorted(axis.get_view_interval())
            slack = 1e-9 * max(abs(low), abs(high), 1e-300)
            for kind, ticks in (("major", axis.get_major_ticks()), ("minor", axis.get_minor_ticks())):
                for tick in ticks:
                    if not (low - slack <= tick.get_loc() <= high + slack):
                        continue
                    for label in (tick.label1, tick.label2):
                        if label.get_visible() and label.get_text():
                            boxes.append(((i, name, kind), label.get_text(), label.get_window_extent(renderer)))
    return boxes


def _overlap(a, b, tolerance_px: float = 0.5) -> bool:
    return (min(a.x1, b.x1) - max(a.x0, b.x0) > tolerance_px) and (min(a.y1, b.y1) - max(a.y0, b.y0) > tolerance_px)


def overlapping_tick_labels(fig) -> List[tuple]:
    """Pairs ((axes, axis, kind), text) of tick labels whose drawn extents overlap anywhere in the
    figure (the renderer's text extents; touching is not overlapping). Empty: none overprint."""
    boxes = _label_boxes(fig)
    return [((wa, ta), (wb, tb)) for k, (wa, ta, a) in enumerate(boxes) for wb, tb, b in boxes[k + 1:] if _overlap(a, b)]


def separate_tick_labels(fig, rounds: int = 12) -> None:
    """Thins the tick labels of every axis whose own labels overprint: first its minor labels
    go, then every second (third, ...) major label, until none overlap (one draw per round)."""
    from matplotlib.ticker import NullFormatter
    steps: Dict[tuple, int] = {}
    for _ in range(rounds):
        by_axis: Dict[tuple, list] = {}
        for (i, name, _kind), _text, box in _label_boxes(fig):
            by_axis.setdefault((i, name), []).append(box)
        clashing = [key for key, boxes in by_axis.items()
                    if any(_overlap(a, b) for j, a in enumerate(boxes) for b in boxes[j + 1:])]
        if not clashing:
            return
        for i, name in clashing:
            axis = fig.axes[i].xaxis if name == "x" else fig.axes[i].yaxis
            step = steps.get((i, name), 0) + 1
            steps[(i, name)] = step
            if step == 1:
                axis.set_minor_formatter(NullFormatter())
                continue
            low, high = sorted(axis.get_view_interval())
            ticks = [(t.get_loc(), t.label1.get_text()) for t in axis.get_major_ticks()
                     if low <= t.get_loc() <= high and t.label1.get_text()]
            kept = ticks[::2] if len(ticks) > 1 else ticks
            axis.set_ticks([loc for loc, _ in kept], [text for _, text in kept])


def _outside_legend(fig, handles, rect_right: float) -> None:
    """The figure's one legend, right of the panels (which tight_layout keeps left of rect_right)."""
    fig.tight_layout(rect=(0, 0, rect_right, 1))
    fig.legend(handles=handles, loc="center left", bbox_to_anchor=(rect_right + 0.005, 0.5), fontsize=8,
               frameon=False)
    separate_tick_labels(fig)


def _legend_handles(methods, colours, extra=()):
    from matplotlib.lines import Line2D
    handles = [Line2D([], [], color=colours[m], lw=2, label=m) for m in methods]
    return handles + [Line2D([], [], label=label, **style) for label, style in extra]


def _log_axis(axis) -> None:
    """Log ticks at 1, 2 and 5 per decade, printed as plain numbers; minor ticks unlabelled."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter
    axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def fig6_figure(cfg: ReproduceConfig, table, methods: List[str]):
    """Fig. 6: accuracy (top, clipped at ACCURACY_FLOOR_PCT) and mean |final error| (bottom, log)
    against deviation, one panel column per case; one colour per method, line style for the
    shape set (all shapes, circle). Returns the matplotlib Figure."""
    import matplotlib.pyplot as plt
    colours = method_colours(methods)
    fig, axes = plt.subplots(2, 3, figsize=(15, 7.5), sharex=True, dpi=90)
    x = [100 * d for d in cfg.deviations]
    for j, case in enumerate(("A", "B", "C")):
        for method in methods:
            for label, shape, style in SHAPE_SETS:
                errors = [_fig6_errors(table, method, case, d, shape) for d in cfg.deviations]
                accuracy = [metrics.accuracy_pct(e, TARGET_DEG) if len(e) else np.nan for e in errors]
                mean = [np.mean(np.abs(e)) if len(e) else np.nan for e in errors]
                _clip_accuracy(axes[0, j], x, accuracy, colours[method], style, gid=f"{method}|{label}")
                axes[1, j].plot(x, mean, style, color=colours[method], marker="o", ms=4, gid=f"{method}|{label}")
        axes[0, j].set_title(CASE_TITLE[case], fontsize=10)
        axes[0, j].set_ylim(ACCURACY_FLOOR_PCT - 8, 104)
        axes[0, j].axhline(ACCURACY_FLOOR_PCT, color="0.8", lw=0.8, zorder=0)
        axes[1, j].set_yscale("log")
        axes[1, j].set_xlabel("deviation from default (%)")
        axes[1, j].set_xticks(x)
        axes[1, j].set_xticklabels([f"{v:g}" for v in x])
    axes[0, 0].set_ylabel(f"accuracy (%)\n(below {ACCURACY_FLOOR_PCT:g}%: drawn at it, ▼)")
    axes[1, 0].set_ylabel("mean |final error| (deg)")
    extra = [(name, {"color": "0.3", "ls": style}) for name, _, style in SHAPE_SETS]
    extra.append((f"below {ACCURACY_FLOOR_PCT:g}% (clipped)", {"color": "0.3", "marker": "v", "ls": "none"}))
    _outside_legend(fig, _legend_handles(methods, colours, extra), 0.82)
    return fig


def robustness_figure(cfg: ReproduceConfig, points, methods: List[str], paper: Optional[dict] = None):
    """Tables 5-6: every method's evaluated points on each test's panel (accuracy, clipped at
    ACCURACY_FLOOR_PCT, against the disturbance on a log axis), marker by decision, the 95%
    criterion and the paper's tolerated level marked. points: records of
    reproduce.point_records (method, test, value, accuracy_pct, decision); paper: test ->
    level (default the paper's Tables 5-6). Returns the matplotlib Figure."""
    import matplotlib.pyplot as plt
    paper = {**PAPER_T5, **PAPER_T6} if paper is None else paper
    colours = method_colours(methods)
    fig, axes = plt.subplots(2, 5, figsize=(20, 8), dpi=90)
    for ax, name in zip(axes.ravel(), TESTS):
        grid = getattr(cfg, TEST_GRID[name])
        for method in methods:
            mine = sorted((p for p in points if p["method"] == method and p["test"] == name), key=lambda p: p["value"])
            if not mine:
                continue
            _clip_accuracy(ax, [p["value"] for p in mine],
                           [np.nan if p["accuracy_pct"] is None else p["accuracy_pct"] for p in mine],
                           colours[method], "-", gid=method,
                           markers=[DECISION_MARKERS[p["decision"]][0] for p in mine],
                           fillstyles=[DECISION_MARKERS[p["decision"]][1] for p in mine])
        ax.axhline(cfg.accuracy_threshold_pct, color="0.4", ls=":", lw=1)
        if name in paper:
            ax.axvline(paper[name], color="black", ls="--", lw=1, gid="paper")
        low = min(grid[0], paper.get(name, grid[0]))
        high = max(grid[-1], paper.get(name, grid[-1]))
        ax.set_xscale("log")
        ax.set_xlim(low / 1.4, high * 1.4)
        _log_axis(ax.xaxis)
        ax.set_ylim(ACCURACY_FLOOR_PCT - 8, 104)
        ax.set_title(name.replace("_", " "), fontsize=10)
        ax.set_xlabel(TESTS[name][1])
    for row in axes:
        row[0].set_ylabel(f"accuracy (%)\n(below {ACCURACY_FLOOR_PCT:g}%: drawn at it, ▼)")
    extra = [(f"decision: {d}", {"color": "0.3", "marker": m, "fillstyle": f, "ls": "none"})
             for d, (m, f) in DECISION_MARKERS.items() if d in ("pass", "fail", "undecided", "moot")]
    extra += [("paper's tolerated level", {"color": "black", "ls": "--"}),
              (f"{cfg.accuracy_threshold_pct:g}% criterion", {"color": "0.4", "ls": ":"}),
              (f"below {ACCURACY_FLOOR_PCT:g}% (clipped)", {"color": "0.3", "marker": "v", "ls": "none"})]
    _outside_legend(fig, _legend_handles(methods, colours, extra), 0.86)
    return fig


def plots(cfg: ReproduceConfig, measured: dict, out_dir: str) -> List[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    table = measured["table"]
    methods = list(measured["methods"])
    names = [_save(fig6_figure(cfg, table, methods), out_dir, "fig6.png")]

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

    points = [r for records in measured.get("points_by_method", {}).values() for r in records]
    names.append(_save(robustness_figure(cfg, points, list(measured.get("points_by_method", {})) or methods),
                       out_dir, "robustness.png"))
    return names


def _save(fig, out_dir: str, name: str) -> str:
    import matplotlib.pyplot as plt
    fig.savefig(os.path.join(out_dir, name), dpi=90, bbox_inches="tight")   # the outside legend whole
    plt.close(fig)
    return name
