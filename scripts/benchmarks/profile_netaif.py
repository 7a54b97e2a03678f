"""One JAX-profiler pass over the NetAIF loop as `netaif run` drives it, summarized as JSON.

    python scripts/benchmarks/profile_netaif.py --envs 4096 --chunks 3 --out docs/profile_h100.json

Compiles the run's programs (rollout.Experiment.compile), runs one chunk to warm up, then
traces `--chunks` chunks twice under jax.profiler (Perfetto trace): once with the host copies
of each chunk's outputs (traces, reset sums, the progress bar's median) done before the next
chunk is dispatched, as rollout.run_chunks did, and once pipelined, as it does now. It reads
the traces back (Chrome-trace JSON) to answer the questions the issue asks:

  * host round trips: how much of the wall time the device is idle between chunk programs
    (the gaps), and how many separate device programs run per chunk;
  * recompilation: XLA compiles counted (jax.monitoring) while the traced chunks run; must be 0;
  * where device time goes: the top kernels / XLA ops by total time, with gathers and custom
    calls (library calls XLA cannot fuse, such as a batched LU) counted separately;
  * the compiled chunk program's HLO: gathers, custom calls and host transfers in it.
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import os
import re
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))

from netaif_jax import runtime  # noqa: E402


def _load_trace(log_dir: str) -> dict:
    paths = glob.glob(os.path.join(log_dir, "**", "*.trace.json.gz"), recursive=True)
    paths += glob.glob(os.path.join(log_dir, "**", "perfetto_trace.json.gz"), recursive=True)
    if not paths:
        raise RuntimeError(f"the profiler wrote no Chrome/Perfetto trace under {log_dir}")
    with gzip.open(sorted(paths, key=os.path.getmtime)[-1], "rt") as f:
        return json.load(f)


def summarize_trace(trace: dict, top: int = 20) -> dict:
    """Device-side totals of a Chrome-trace dict: busy time, idle gaps, top ops by time."""
    events = trace["traceEvents"] if isinstance(trace, dict) else trace
    process_names = {e["pid"]: e.get("args", {}).get("name", "") for e in events
                     if e.get("ph") == "M" and e.get("name") == "process_name"}
    thread_names = {(e["pid"], e["tid"]): e.get("args", {}).get("name", "") for e in events
                    if e.get("ph") == "M" and e.get("name") == "thread_name"}
    complete = [e for e in events if e.get("ph") == "X" and "dur" in e]
    # GPU: kernels live under a "/device:GPU:N" process. CPU: XLA's ops run on the host, in
    # threads named after the XLA CPU runtime (the "TraceMe" names are XLA op / fusion names).
    device_pids = {pid for pid, name in process_names.items() if re.search(r"/device:(GPU|TPU)", name)}
    if device_pids:
        ops = [e for e in complete if e["pid"] in device_pids]
        where = "device kernels (" + ", ".join(sorted(process_names[p] for p in device_pids)) + ")"
    else:
        ops = [e for e in complete if re.search(r"fusion|gather|scatter|custom-call|while|dot|convolution|copy",
                                                 e.get("name", ""))]
        where = "host XLA ops (CPU backend)"
    if not ops:
        return {"where": where, "events": 0}
    # Busy time: the union of op intervals, so overlapping streams are not counted twice.
    intervals = sorted((e["ts"], e["ts"] + e["dur"]) for e in ops)
    busy, gaps, cur_start, cur_end = 0.0, [], intervals[0][0], intervals[0][1]
    for start, end in intervals[1:]:
        if start > cur_end:
            busy += cur_end - cur_start
            gaps.append(start - cur_end)
            cur_start, cur_end = start, end
        else:
            cur_end = max(cur_end, end)
    busy += cur_end - cur_start
    span = intervals[-1][1] - intervals[0][0]
    by_name = collections.defaultdict(lambda: [0.0, 0])
    for e in ops:
        name = re.sub(r"\.\d+$", "", e["name"])
        by_name[name][0] += e["dur"]
        by_name[name][1] += 1
    total = sum(v[0] for v in by_name.values())
    ranked = sorted(by_name.items(), key=lambda kv: -kv[1][0])
    gaps_sorted = sorted(gaps, reverse=True)

    def share(pattern):
        return sum(v[0] for k, v in by_name.items() if re.search(pattern, k, re.I)) / total

    return {
        "where": where,
        "events": len(ops),
        "span_ms": span / 1e3,
        "busy_ms": busy / 1e3,
        "busy_fraction": busy / span if span else None,
        "idle_gaps_over_1ms": sum(1 for g in gaps if g > 1e3),
        "largest_gaps_ms": [g / 1e3 for g in gaps_sorted[:5]],
        "gather_share": share(r"gather"),
        "custom_call_share": share(r"custom|cublas|cusolver|getrf|potrf|trsm"),
        "top_ops": [{"name": k, "total_ms": v[0] / 1e3, "count": v[1], "share": v[0] / total}
                    for k, v in ranked[:top]],
        "threads": sorted({thread_names.get((e["pid"], e["tid"]), "") for e in ops})[:10],
    }


def hlo_counts(compiled) -> dict:
    """Op counts of a compiled program's optimized HLO, split into fused computations (inside
    one kernel) and the rest (each op its own kernel or library call), loop bodies included."""
    text = compiled.as_text()
    fused, unfused = collections.Counter(), collections.Counter()
    in_fused = False
    for line in text.splitlines():
        if line and not line.startswith(" ") and line.rstrip().endswith("{"):
            in_fused = "fused" in line.split("(")[0] or "fusion" in line.split("(")[0]
            continue
        match = re.search(r"\s([a-z][a-z0-9-]*)\(", line.split("=", 1)[1]) if "=" in line else None
        if match:
            (fused if in_fused else unfused)[match.group(1)] += 1
    custom_targets = collections.Counter(re.findall(r'custom_call_target="([^"]+)"', text))
    return {
        "kernels_fusion": unfused["fusion"],
        "gathers_unfused": unfused["gather"],
        "gathers_in_fusions": fused["gather"],
        "while_loops": unfused["while"],
        "custom_calls": dict(custom_targets),
        "host_transfers": sum(unfused[k] for k in ("infeed", "outfeed", "send", "recv", "custom-call")
                              if k != "custom-call") + sum(v for k, v in custom_targets.items() if "callback" in k.lower()),
    }


def network_step_program(experiment, params, carry):
    """The compiled vmapped network step of the run, alone (as Experiment counts its FLOPs)."""
    import jax
    import jax.numpy as jnp
    from netaif_jax import network
    from netaif_jax.config import n_channels
    errors = jnp.zeros((experiment.run.envs, n_channels()))
    step = jax.vmap(network.step, in_axes=(experiment.params_in_axes, 0, 0, None))
    return jax.jit(lambda p, s, e: step(p, s, e, experiment.choices)).lower(params, carry.net_state, errors).compile()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, default=4096)
    parser.add_argument("--chunk", type=int, default=50, help="iterations per chunk program")
    parser.add_argument("--chunks", type=int, default=3, help="traced chunks (after one warm-up chunk)")
    parser.add_argument("--shape", default="mixed")
    parser.add_argument("--top", type=int, default=20)
    parser.add_argument("--trace-dir", default=None, help="keep the raw trace here (default: a temp folder)")
    parser.add_argument("--out", default=None, help="JSON summary")
    args = parser.parse_args(argv)
    runtime.configure()
    import jax
    import jax.monitoring
    from netaif_jax import rollout
    from netaif_jax.config import RunConfig

    compiles = []
    jax.monitoring.register_event_duration_secs_listener(
        lambda event, duration, **kw: compiles.append(event) if event.endswith("backend_compile_duration") else None)
    iterations = args.chunk * (2 * args.chunks + 1)
    run = RunConfig().replace(**{"env.shape": args.shape, "env.case": "A", "env.deviation": 0.75, "envs": args.envs,
                                 "iterations": iterations, "chunk": args.chunk, "env.backend": "mjx"})
    experiment = rollout.Experiment(run)
    key = jax.random.PRNGKey(0)
    start = time.perf_counter()
    init_fn, advance_fn, compile_s = experiment.compile(key)
    params, carry = init_fn(key)
    carry, _ = advance_fn(params, carry)               # warm-up chunk
    jax.block_until_ready(carry)
    warm_s = time.perf_counter() - start

    from tqdm import tqdm
    import numpy as np

    def host_work(outputs, bar):
        # rollout.run_chunks' per-chunk host work: trace decimation, reset sums, progress median.
        error_deg = np.asarray(outputs.error_deg)
        error_deg[run.trace_every - 1::run.trace_every]
        np.asarray(outputs.resets).sum(axis=0)
        bar.update(args.chunk)
        bar.set_postfix(median_error_deg=f"{float(np.median(error_deg[-1])):.3f}")

    def synchronous(carry, bar):
        # The loop before the fix: each chunk's outputs are copied before the next is dispatched.
        for _ in range(args.chunks):
            carry, outputs = advance_fn(params, carry)
            host_work(outputs, bar)
        return carry

    def pipelined(carry, bar):
        # rollout.run_chunks now: the next chunk is dispatched before the last one's copies.
        pending = None
        for _ in range(args.chunks):
            carry, outputs = advance_fn(params, carry)
            if pending is not None:
                host_work(pending, bar)
            pending = outputs
        host_work(pending, bar)
        return carry

    loops = {}
    for name, loop in (("synchronous", synchronous), ("pipelined", pipelined)):
        trace_dir = os.path.join(args.trace_dir or tempfile.mkdtemp(prefix="netaif_profile_"), name)
        compiles_before = len(compiles)
        bar = tqdm(total=args.chunk * args.chunks, desc=f"traced chunks ({name})", unit="it", file=sys.stderr)
        wall = time.perf_counter()
        with jax.profiler.trace(trace_dir, create_perfetto_trace=True):
            carry = loop(carry, bar)
            jax.block_until_ready(carry)
        traced_s = time.perf_counter() - wall
        bar.close()
        loops[name] = {
            "traced_wall_s": traced_s,
            "physics_steps_per_s_traced": args.envs * args.chunk * args.chunks * run.env.scene.n_substeps / traced_s,
            "compiles_during_traced_chunks": len(compiles) - compiles_before,
            "trace": summarize_trace(_load_trace(trace_dir), args.top),
            "trace_dir": trace_dir,
        }
    summary = {
        "device": jax.devices()[0].device_kind, "platform": jax.devices()[0].platform, "jax": jax.__version__,
        "date": time.strftime("%Y-%m-%d"), "envs": args.envs, "chunk": args.chunk, "chunks_traced": args.chunks,
        "compile_s": compile_s, "compile_and_warmup_s": warm_s,
        "pipelined_over_synchronous": (loops["pipelined"]["physics_steps_per_s_traced"]
                                       / loops["synchronous"]["physics_steps_per_s_traced"]),
        "chunk_program_hlo": hlo_counts(advance_fn),
        # The network step alone (padded 0/1 masks, dense): does it add gathers or library calls?
        "network_step_hlo": hlo_counts(network_step_program(experiment, params, carry)),
        "loops": loops,
    }
    text = json.dumps(summary, indent=2)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    for name, loop in loops.items():
        t = loop["trace"]
        print(f"{summary['device']}, {args.envs} envs, {name}: {args.chunks} chunks of {args.chunk} iterations in "
              f"{loop['traced_wall_s']:.2f} s; device busy {t.get('busy_fraction') or 0:.1%} of the span, "
              f"{t.get('idle_gaps_over_1ms')} gaps > 1 ms (largest {', '.join(f'{g:.1f}' for g in t.get('largest_gaps_ms', [])[:3])} ms), "
              f"recompiles {loop['compiles_during_traced_chunks']}; gathers {t.get('gather_share', 0):.1%}, "
              f"custom calls {t.get('custom_call_share', 0):.1%} of op time")
    print(f"pipelined / synchronous throughput: {summary['pipelined_over_synchronous']:.3f}")
    for op in loops["pipelined"]["trace"].get("top_ops", [])[:12]:
        print(f"  {op['share']:6.1%} {op['total_ms']:9.1f} ms  x{op['count']:<6} {op['name'][:90]}")
    print("chunk program HLO:", json.dumps(summary["chunk_program_hlo"]))
    print("network step HLO:", json.dumps(summary["network_step_hlo"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
