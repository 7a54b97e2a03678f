"""The whole benchmark suite: writes BENCHMARKS.json and renders its section of BENCHMARKS.md.

    python scripts/bench.py --sizes 1024 4096 16384 65536 --time-budget-s 540   # one GPU
    python scripts/bench.py --quick                                            # CPU check
    python scripts/bench.py list                                               # the single benchmarks
    python scripts/bench.py NAME [ARGS ...]     # one of them, e.g. `netaif --envs 4096 --out b.json`

The one entry point of every benchmark: the single ones live in scripts/benchmarks/
(bench_NAME.py; `list` prints each one's first docstring line), the device machine's scripts
in scripts/gpu/.

Each batch size runs in its own process (so ratios are measured in one process and a
64k-env out-of-memory cannot take the rest down): bare vmapped mjx.step (the ceiling), the
env wrapper, control law + env, and the NetAIF loop (bench_netaif.py's programs), their
compile times and the device's peak memory per env. Then PPO training env steps/s (brax,
via baselines.rl.train), sweep trials/s (sweeps.runner) and the CPU deployment step latency
(bench_deploy.py). Sizes that would not fit the time budget (estimated from the last size)
are skipped and recorded as skipped. Plots: throughput and cost per env step against envs.

Where the old bench_netaif call spent its 10 minutes at 4,096 + 16,384 envs: per size, five
compiles (~20 s each on an H200) and 1 warm-up + 3 timed runs of 200 iterations per program
(~8 s a run at 16k envs for the NetAIF loop), i.e. ~2 min of repetitions per size on top
of ~1.5 min of compiles. Here: 100 iterations, no separate warm-up (the programs are
compiled ahead, so the first run only warms caches; the best of 2 runs is kept) and the
persistent compile cache on, which keeps compiles and halves the timed work.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BENCHMARKS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "benchmarks")
sys.path.insert(0, ROOT)
sys.path.insert(0, BENCHMARKS)

from bench_netaif import PROGRAMS  # noqa: E402  (the loop row's programs)
from envs.valve.config import DEFAULT_PHYSICS_PRESET, PHYSICS_PRESETS  # noqa: E402

BEGIN, END = "<!-- bench.py:begin -->", "<!-- bench.py:end -->"
PARTS = ("loop", "ppo", "sweep", "deploy")


def _size_worker(args) -> int:
    """Child process: one batch size; prints one JSON line."""
    from netaif_jax import runtime
    runtime.configure()
    import jax
    from bench_netaif import bench_size
    # Every preset of a size runs in this one process, so their ratio is measured side by side.
    for preset in args.presets:
        row = bench_size(args.size, args.iterations, args.repeats, "mixed", "A", 0.75, tuple(args.which),
                         physics_preset=preset, backend=args.backend)
        row["backend"] = args.backend
        stats = jax.devices()[0].memory_stats() or {}
        if "peak_bytes_in_use" in stats:   # the process's peak so far: an upper bound for later presets
            row["peak_bytes"] = stats["peak_bytes_in_use"]
            row["peak_bytes_per_env"] = stats["peak_bytes_in_use"] / args.size
        print("BENCH_ROW " + json.dumps(row), flush=True)
    return 0


def run_size(n_envs: int, iterations: int, repeats: int, which, presets, timeout_s: float,
             backend: str = "mjx") -> list:
    """The rows of one batch size, one per physics preset (a single skipped row if it failed)."""
    cmd = [sys.executable, os.path.abspath(__file__), "--_size", str(n_envs), "--iterations", str(iterations),
           "--repeats", str(repeats), "--which", *which, "--presets", *presets, "--backend", backend]
    start = time.perf_counter()
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=max(timeout_s, 1), cwd=ROOT)
    except subprocess.TimeoutExpired as cut:
        done = None
        stdout = cut.stdout.decode() if isinstance(cut.stdout, bytes) else (cut.stdout or "")
    else:
        stdout = done.stdout
    rows = [json.loads(line[len("BENCH_ROW "):]) for line in stdout.splitlines() if line.startswith("BENCH_ROW ")]
    for row in rows:   # presets that finished before a cut are kept
        row["process_s"] = time.perf_counter() - start
    finished = {row["physics_preset"] for row in rows}
    why = (f"killed at the time budget ({timeout_s:.0f} s)" if done is None
           else "failed: " + " | ".join(done.stderr.strip().splitlines()[-3:]))
    return rows + [{"envs": n_envs, "physics_preset": p, "skipped": why} for p in presets if p not in finished]


def bench_ppo(n_envs: int, quick: bool, backend: str = "mjx") -> dict:
    """PPO env steps/s after compile: brax's 'training/sps' of the epochs after the first."""
    import envs
    from baselines import methods, rl
    env = envs.make("valve", shape="mixed", case="A", deviation=0.75, backend=backend)
    if quick:
        overrides = dict(num_envs=n_envs, batch_size=n_envs, num_minibatches=1, unroll_length=5,
                         episode_length=20, num_timesteps=3 * n_envs * 5, num_evals=3)
    else:
        overrides = dict(num_envs=n_envs, batch_size=512, num_minibatches=8, unroll_length=10,
                         episode_length=100, num_timesteps=3 * 1_000_000, num_evals=4)
    sps = []
    _, _, _, wall_s = rl.train(methods.get("ppo"), env, 0, overrides, progress=lambda steps, m: sps.append(m.get("training/sps")))
    after_compile = [s for s in sps[1:] if s]  # the first eval's epoch includes the compile
    return {"envs": n_envs, "num_timesteps": overrides["num_timesteps"], "wall_s": wall_s,
            "env_steps_per_s": max(after_compile) if after_compile else None,
            "physics_steps_per_s": max(after_compile) * env.config.scene.n_substeps if after_compile else None}


def bench_sweep(quick: bool) -> dict:
    """Trials/s of a random sweep over the turn_gpu space (quick: 4 trials of 3 envs)."""
    from sweeps import runner, space as space_lib
    space = space_lib.load(os.path.join(ROOT, "sweeps", "spaces", "quick.yaml" if quick else "turn_gpu.yaml"))
    if quick:
        space = space.__class__(space.path, space.parameters, {**space.base, "iterations": 10, "chunk": 10},
                                1, space.objective)
    trials, batch = (4, 4) if quick else (128, 1024)
    settings = runner.SweepSettings(space_path=space.path, strategy="random", trials=trials, batch_trials=batch)
    with tempfile.TemporaryDirectory() as out:
        summary = runner.Sweep(space, settings, out, progress=False).run()
    return {k: summary[k] for k in ("trials_evaluated", "rows", "programs_compiled", "compile_s", "wall_s",
                                    "trials_per_s", "devices")}


def bench_deploy(quick: bool) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "deploy.json")
        steps, repeats = (100, 1) if quick else (1000, 3)
        subprocess.run([sys.executable, os.path.join(BENCHMARKS, "bench_deploy.py"), "--steps", str(steps),
                        "--repeats", str(repeats), "--out", out], check=True, capture_output=True, cwd=ROOT)
        with open(out) as f:
            return json.load(f)


def environment() -> dict:
    import jax
    import mujoco
    from importlib import metadata
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT).stdout.strip()
    dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                                text=True, cwd=ROOT).stdout.strip())
    versions = {"jax": jax.__version__, "mujoco": mujoco.__version__}
    for package in ("mujoco-mjx", "brax"):
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            pass
    device = jax.devices()[0]
    return {"device": device.device_kind, "platform": device.platform, "device_count": jax.device_count(),
            "date": time.strftime("%Y-%m-%d"), "versions": versions, "commit": commit + ("+dirty" if dirty else "")}


def _fmt(value, digits=0) -> str:
    if value is None:
        return "-"
    return f"{value:,.{digits}f}"


def render(report: dict) -> str:
    """The BENCHMARKS.md section (between the markers) for a BENCHMARKS.json report."""
    env = report["environment"]
    v = env["versions"]
    lines = [BEGIN, "", "## Benchmark suite (`scripts/bench.py`, rendered from BENCHMARKS.json)", "",
             f"{env['device']} ({env['platform']}, {env['device_count']} device(s)), {env['date']}, commit "
             f"{env['commit']}, jax {v.get('jax')}, mujoco {v.get('mujoco')}, mujoco-mjx {v.get('mujoco-mjx', '?')}, "
             f"brax {v.get('brax', '?')}. Command: `{report['command']}`. Scene: mixed shapes, case A at 0.75, "
             "default network. Physics steps/s (the preset's substeps per control step), the best of the timed "
             "runs after a warm-up (runs x iterations per row); every program and preset of one batch size in one "
             "process. The NetAIF control-steps column is the loop's env-iterations per second; its ratio is "
             "against the first preset of the same size, in the same process.", "",
             "| envs | physics preset | runs x iterations | NetAIF loop, control steps/s | vs first preset "
             "| bare `mjx.step` (idle arm) | bare, NetAIF's commands replayed | env | law + env | NetAIF loop "
             "| env / bare | NetAIF / bare | NetAIF / replayed | NetAIF / env "
             "| compile bare / env / law / NetAIF / replay (s) | peak memory per env |",
             "| ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- | ---: |"]
    first = {}
    for row in report["loop"]:
        preset = row.get("physics_preset", "legacy-10-iterations")  # rows from before presets: the one setting
        if "skipped" in row:
            lines.append(f"| {row['envs']:,} | {preset} | | skipped: {row['skipped']} | | | | | | | | | | | | |")
            continue
        c = row["compile_s"]
        mem = row.get("peak_bytes_per_env")
        settings = row.get("settings", report["settings"])
        control = row.get("netaif_control_steps_per_s")
        if control is None and "netaif_physics_steps_per_s" in row:
            control = row["netaif_physics_steps_per_s"] / row.get("n_substeps", 2)
        base = first.setdefault(row["envs"], control)
        lines.append(
            f"| {row['envs']:,} | {preset} | {settings['repeats']} x {row['iterations']} | {_fmt(control)} "
            f"| {_fmt(control / base if control and base else None, 2)}x "
            f"| {_fmt(row.get('bare_physics_steps_per_s'))} "
            f"| {_fmt(row.get('replay_physics_steps_per_s'))} | {_fmt(row.get('env_physics_steps_per_s'))} "
            f"| {_fmt(row.get('law_physics_steps_per_s'))} | {_fmt(row.get('netaif_physics_steps_per_s'))} "
            f"| {_fmt(row.get('env_over_bare'), 3)} | {_fmt(row.get('netaif_over_bare'), 3)} "
            f"| {_fmt(row.get('netaif_over_replay'), 3)} | {_fmt(row.get('netaif_over_env'), 3)} | "
            + " / ".join(_fmt(c.get(k), 1) for k in ("bare", "env", "law", "netaif", "replay"))
            + (f" (in parallel: {c['parallel_compile_wall']:.1f} wall)" if "parallel_compile_wall" in c else "")
            + f" | {'-' if mem is None else f'{mem / 1024:,.1f} KiB'} |")
    lines.append("")
    fixed = [r for r in report["loop"] if "replay_fixed_over_bare_fixed" in r]
    if fixed:
        lines.append("* The solver's early exit, turned off (`opt.tolerance = 0`: the solver and its line search no "
                     "longer stop on convergence, so they run to their iteration limits): " + "; ".join(
                         f"{r['envs']:,} envs: idle {_fmt(r['bare_fixed_physics_steps_per_s'])}, NetAIF's commands "
                         f"replayed {_fmt(r['replay_fixed_physics_steps_per_s'])} physics steps/s "
                         f"(replayed / idle {r['replay_fixed_over_bare_fixed']:.3f}, against "
                         f"{r['replay_over_bare']:.3f} with the exit on)" for r in fixed if "replay_over_bare" in r) + ".")
    ppo = report.get("ppo")
    if ppo:
        lines.append(f"* PPO training (brax, {ppo['envs']:,} envs, {ppo['num_timesteps']:,} steps): "
                     f"{_fmt(ppo['env_steps_per_s'])} env steps/s after compile ({ppo['wall_s']:.0f} s in all).")
    sweep = report.get("sweep")
    if sweep:
        lines.append(f"* Sweep: {sweep['trials_evaluated']} trials ({sweep['rows']} rows) in {sweep['wall_s']:.1f} s "
                     f"incl. {sweep['compile_s']:.1f} s compile ({sweep['programs_compiled']} programs): "
                     f"{sweep['trials_per_s']:.2f} trials/s on {sweep['devices']} device(s).")
    deploy = report.get("deploy")
    if deploy:
        s = deploy.get("summary", deploy)
        host = deploy.get("host")
        where = f"one core of the {host['device']} host, {host['date']}" if host else "one core of this device's host"
        lines.append(f"* CPU deployment step (NumPy, {where}): paper-size network "
                     f"{_fmt(s.get('paper_size_network_median_us'), 1)} us, whole controller "
                     f"{_fmt(s.get('paper_size_controller_median_us'), 1)} us (medians).")
    for name in report.get("plots", []):
        lines.append(f"* Plot: `{name}`")
    lines += ["", END]
    return "\n".join(lines)


def write_markdown(path: str, section: str) -> None:
    """Replaces the text between the markers (appends the section if there are none)."""
    text = open(path).read() if os.path.exists(path) else "# Benchmarks\n"
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        text = head + section + rest.split(END, 1)[1]
    else:
        text = text.rstrip("\n") + "\n\n" + section + "\n"
    with open(path, "w") as f:
        f.write(text)


PLOT_LABELS = {"bare": "bare mjx.step, idle arm", "replay": "bare mjx.step, NetAIF's commands",
               "env": "env wrapper", "law": "control law + env", "netaif": "NetAIF loop",
               "bare_fixed": "bare, idle, solver exit off", "replay_fixed": "bare, NetAIF's commands, exit off"}


def plot(report: dict, out_dir: str, stem: str) -> list:
    """Control steps/s (and us per control step) against envs, a line per program and preset."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = [r for r in report["loop"] if "skipped" not in r]
    if not rows:
        return []
    presets = sorted({r.get("physics_preset", "legacy-10-iterations") for r in rows})
    styles = dict(zip(presets, ("-", "--", ":", "-.")))
    names = []
    for kind, ylabel in (("throughput", "control steps / s"), ("cost", "us per control step")):
        fig, ax = plt.subplots(figsize=(6.5, 4.2))
        for preset in presets:
            mine = [r for r in rows if r.get("physics_preset", "legacy-10-iterations") == preset]
            for program, label in PLOT_LABELS.items():
                key = f"{program}_physics_steps_per_s"
                if not mine or not all(key in r for r in mine):
                    continue
                sps = [r[key] / r.get("n_substeps", 2) for r in mine]
                y = sps if kind == "throughput" else [1e6 / v for v in sps]
                ax.plot([r["envs"] for r in mine], y, marker="o", linestyle=styles.get(preset, "-"),
                        label=f"{label} ({preset})")
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ax.set_xlabel("envs")
        ax.set_ylabel(ylabel)
        ax.set_title(f"{report['environment']['device']}: {kind}")
        ax.legend(fontsize=6)
        name = os.path.join(out_dir, f"{stem}_{kind}.png")
        fig.savefig(name, dpi=120, bbox_inches="tight")
        plt.close(fig)
        names.append(os.path.relpath(name, ROOT))
    return names


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1024, 4096, 16384, 65536])
    parser.add_argument("--only", nargs="+", choices=PARTS, default=list(PARTS))
    parser.add_argument("--which", nargs="+", default=["bare", "env", "law", "netaif", "replay"],
                        choices=PROGRAMS,
                        help="programs of each loop row (scripts/benchmarks/bench_netaif.py's docstring says what each is)")
    parser.add_argument("--presets", nargs="+", default=list(dict.fromkeys([DEFAULT_PHYSICS_PRESET, *PHYSICS_PRESETS])),
                        choices=list(PHYSICS_PRESETS),
                        help="physics presets to time at each size, in one process (the first is the baseline "
                             "of the ratio column)")
    parser.add_argument("--backend", default="mjx",
                        help="physics of the suite: mjx (the default: the bare mjx.step ceilings need it) or "
                             "mujoco (native: the env, law and netaif rows and PPO; --which env law netaif)")
    parser.add_argument("--iterations", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--time-budget-s", type=float, default=540.0,
                        help="stop starting parts that would not finish inside this (estimated)")
    parser.add_argument("--ppo-envs", type=int, default=4096)
    parser.add_argument("--quick", action="store_true", help="CPU check: tiny sizes, every part")
    parser.add_argument("--out", default=os.path.join(ROOT, "BENCHMARKS.json"))
    parser.add_argument("--markdown", default=os.path.join(ROOT, "BENCHMARKS.md"),
                        help="file to render into ('' for none)")
    parser.add_argument("--plots", default=os.path.join(ROOT, "docs"), help="folder for the PNGs ('' for none)")
    parser.add_argument("--merge", nargs="+", default=None, metavar="JSON",
                        help="no runs: merge BENCHMARKS.json files of one device (e.g. sizes run in separate "
                             "calls), later files winning per batch size, then write --out, --markdown, --plots")
    parser.add_argument("--commit", default=None, help="with --merge: the commit the runs used (when the "
                                                       "device's copied git metadata is stale)")
    parser.add_argument("--_size", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.merge:
        report = merge([json.load(open(path)) for path in args.merge], commit=args.commit)
        return write_report(report, args.out, args.markdown, args.plots)
    if args._size is not None:
        args.size = args._size
        return _size_worker(args)
    from bench_netaif import check_which
    check_which(args.which, args.backend)   # before any compile
    if args.quick:
        args.sizes, args.iterations, args.repeats, args.ppo_envs = [4, 8], 5, 1, 8
    start = time.perf_counter()
    left = lambda: args.time_budget_s - (time.perf_counter() - start)  # noqa: E731
    from netaif_jax import runtime
    runtime.configure()
    report = {"command": "python scripts/bench.py " + " ".join(argv if argv is not None else sys.argv[1:]),
              "environment": environment(), "settings": {"iterations": args.iterations, "repeats": args.repeats,
                                                         "sizes": args.sizes, "time_budget_s": args.time_budget_s},
              "loop": []}
    # Budget shares: the later parts are cheap next to the loop rows on a GPU.
    reserve = sum({"ppo": 100, "sweep": 60, "deploy": 20}[p] for p in args.only if p != "loop") * (0.2 if args.quick else 1)
    if "loop" in args.only:
        last = None
        for n in sorted(args.sizes):
            # The next size costs about the last one's compiles (batch-independent) plus its
            # timed work scaled by the batch ratio.
            estimate = None
            if last is not None and "process_s" in last:
                compile_s = last.get("setup_wall_s") or sum(last["compile_s"].values())
                estimate = compile_s + (last["process_s"] - compile_s) * n / last["envs"]
            budget = left() - reserve
            if budget <= 0 or (estimate is not None and estimate > budget):
                report["loop"].append({"envs": n, "skipped": f"time budget (estimated {estimate or 0:.0f} s, "
                                                             f"{max(budget, 0):.0f} s left)"})
                continue
            rows = run_size(n, args.iterations, args.repeats, args.which, args.presets, budget, args.backend)
            report["loop"] += rows
            timed = [r for r in rows if "skipped" not in r]
            last = {"envs": n, "process_s": timed[0]["process_s"],
                    "setup_wall_s": sum(r.get("setup_wall_s", 0.0) for r in timed)} if timed else None
            for row in rows:
                print(json.dumps({k: row.get(k) for k in ("envs", "physics_preset", "bare_physics_steps_per_s",
                                                          "netaif_control_steps_per_s", "netaif_over_bare",
                                                          "process_s", "skipped")}), flush=True)
    for part, fn in (("ppo", lambda: bench_ppo(args.ppo_envs, args.quick, args.backend)), ("sweep", lambda: bench_sweep(args.quick)),
                     ("deploy", lambda: bench_deploy(args.quick))):
        if part not in args.only:
            continue
        if left() < {"ppo": 60, "sweep": 40, "deploy": 10}[part] * (0.2 if args.quick else 1):
            report[part] = None
            print(f"{part}: skipped (time budget)", flush=True)
            continue
        t = time.perf_counter()
        report[part] = fn()
        print(f"{part}: {time.perf_counter() - t:.0f} s", flush=True)
    report["wall_s"] = time.perf_counter() - start
    return write_report(report, args.out, args.markdown, args.plots)


def write_report(report: dict, out: str, markdown: str, plots: str) -> int:
    stem = "bench_" + report["environment"]["device"].lower().replace(" ", "_")
    report["plots"] = plot(report, plots, stem) if plots else []
    with open(out, "w") as f:
        json.dump(report, f, indent=2, default=float)
    if markdown:
        write_markdown(markdown, render(report))
    print(f"wrote {out}" + (f" ({report['wall_s']:.0f} s)" if "wall_s" in report else ""))
    return 0


def merge(reports: list, commit: str = None) -> dict:
    """One report from several runs on one kind of device: loop rows by batch size (a later
    report's row replaces an earlier one's), the other parts from the last report that has them."""
    # The deployment latency is the host CPU's, whatever the accelerator: a report holding only
    # that part may come from another machine (its host is rendered with it).
    gpu_bound = [r for r in reports if r.get("loop") or r.get("ppo") or r.get("sweep")] or reports
    devices = {r["environment"]["device"] for r in gpu_bound}
    if len(devices) != 1:
        raise SystemExit(f"--merge: the reports come from different devices {sorted(devices)}; "
                         "ratios across cards do not mix, so merge one device's reports at a time")
    merged = {"command": " ; ".join(r["command"] for r in reports), "environment": dict(gpu_bound[-1]["environment"]),
              "settings": {"merged_from": [dict(r["settings"], command=r["command"]) for r in reports]}, "loop": []}
    if commit:
        merged["environment"]["commit"] = commit
    rows = {}
    for r in reports:
        for row in r["loop"]:
            key = (row["envs"], row.get("physics_preset", "legacy-10-iterations"))  # older rows: the one setting
            if "skipped" not in row or key not in rows:
                rows[key] = dict(row, settings=r["settings"])
    # By batch size, presets in the order the runs first named them (the first is the ratio's baseline).
    order = {}
    for envs, preset in rows:
        order.setdefault(preset, len(order))
    merged["loop"] = [rows[k] for k in sorted(rows, key=lambda k: (k[0], order[k[1]]))]
    for part in ("ppo", "sweep", "deploy"):
        found = [r[part] for r in reports if r.get(part)]
        merged[part] = found[-1] if found else None
    deploy_from = [r for r in reports if r.get("deploy")]
    if deploy_from and deploy_from[-1] not in gpu_bound:
        merged["deploy"] = dict(merged["deploy"], host=deploy_from[-1]["environment"])
    return merged


def single_benchmarks() -> dict:
    """name -> path of every scripts/benchmarks/bench_NAME.py."""
    return {name[len("bench_"):-len(".py")]: os.path.join(BENCHMARKS, name)
            for name in sorted(os.listdir(BENCHMARKS)) if name.startswith("bench_") and name.endswith(".py")}


def dispatch(argv) -> int:
    """`list`, or run the single benchmark NAME with the rest of the arguments (as its own
    __main__, so it parses them itself)."""
    import runpy
    found = single_benchmarks()
    if argv[0] == "list":
        import ast
        for name, path in found.items():
            with open(path) as f:
                doc = ast.get_docstring(ast.parse(f.read())) or ""
            print(f"{name:<14} {doc.splitlines()[0] if doc else ''}")
        return 0
    sys.argv = [found[argv[0]]] + list(argv[1:])
    runpy.run_path(found[argv[0]], run_name="__main__")
    return 0


if __name__ == "__main__":
    if len(sys.argv) > 1 and (sys.argv[1] == "list" or sys.argv[1] in single_benchmarks()):
        sys.exit(dispatch(sys.argv[1:]))
    sys.exit(main())
