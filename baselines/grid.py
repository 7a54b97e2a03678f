"""An RL experiment grid: labelled method configs x training seeds, one env, one evaluation.

Used twice with the same code: a small hyperparameter search (tuning training seeds, tuning
evaluation seeds) and the reported runs (other training seeds, other evaluation seeds).

    netaif rl-grid --spec baselines/specs/experiment2.json --out docs/baselines/experiment2

Each (label, training seed) trains and evaluates through `baselines.api.train` into
OUT/<label>/seed_<s>/ (summary.json, policy_checkpoint/). Training runs in segments, so a
stopped grid resumes inside the run it was in; a run whose summary says it was evaluated
is skipped. After every run the grid rewrites:
- OUT/spec.json: the resolved spec (what ran);
- OUT/runs.csv: one row per run (env steps as brax trained them, wall s, machine, TFLOPs,
  mean / median / p95 final error, accuracy, converged, per shape);
- OUT/summary.md: per label, the mean over training seeds, with the spread;
- OUT/curves.png: brax's evaluation during training, per label and seed.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from typing import Dict, List, Optional, Tuple

from envs.config_util import ConfigError, check_choice, check_positive_int, fail
from baselines import methods


@dataclasses.dataclass(frozen=True)
class MethodSpec:
    """One labelled method config: brax trainer overrides (`set`) on top of the run's budget."""
    method: str
    timesteps: int
    envs: int = 256
    segment_steps: int = 0
    episode_length: int = 0          # 0: the evaluation's iterations (the judged horizon)
    reward: str = "dense"
    set: Dict = dataclasses.field(default_factory=dict)
    env: Dict = dataclasses.field(default_factory=dict)   # ValveConfig fields, dotted: {"shaping.grip_cost_per_m": 50}
    train_env: Dict = dataclasses.field(default_factory=dict)   # the same, training only (goal spread)
    # Smaller budgets (env steps) to judge the run at on its way to `timesteps`: the run trains
    # on from each (the same run, resumed), and OUT/<label>/seed_<s>/summary_at_<N>.json keeps
    # each evaluation. Each must be a whole number of epochs (segment_steps).
    judge_at: Tuple[int, ...] = ()


@dataclasses.dataclass(frozen=True)
class GridSpec:
    name: str
    methods: Dict[str, MethodSpec]
    training_seeds: Tuple[int, ...] = (0, 1, 2)
    shape: str = "mixed"
    task: str = "turn"
    case: str = "A"
    deviation: float = 0.75
    backend: str = "mujoco"
    eval_envs: int = 384
    eval_iterations: int = 2000
    eval_seed: int = 0
    tolerance_deg: float = 0.5

    def to_dict(self) -> dict:
        # JSON's own types (tuples as lists), so a spec compares equal to the one it saved
        return json.loads(json.dumps(dataclasses.asdict(self)))

    @classmethod
    def from_dict(cls, data: dict) -> "GridSpec":
        """A checked spec; a wrong field fails here (before anything compiles), naming it."""
        from envs.valve.config import CASES, REWARDS
        data = dict(data)
        known = {f.name for f in dataclasses.fields(cls)}
        for key in data:
            if key not in known:
                fail(key, data[key], f"is not a grid field; known: {', '.join(sorted(known))}")
        if "name" not in data or "methods" not in data:
            fail("methods" if "name" in data else "name", None, "is required")
        method_specs = {}
        method_fields = {f.name for f in dataclasses.fields(MethodSpec)}
        if not isinstance(data["methods"], dict) or not data["methods"]:
            fail("methods", data["methods"], "must map labels to method configs")
        for label, entry in data["methods"].items():
            for key in entry:
                if key not in method_fields:
                    fail(f"methods.{label}.{key}", entry[key], f"is not a method field; known: "
                         f"{', '.join(sorted(method_fields))}")
            if "method" not in entry or "timesteps" not in entry:
                fail(f"methods.{label}", entry, "needs 'method' and 'timesteps'")
            spec = MethodSpec(**{**entry, "set": dict(entry.get("set", {})), "env": dict(entry.get("env", {})),
                                 "train_env": dict(entry.get("train_env", {})),
                                 "judge_at": tuple(int(b) for b in entry.get("judge_at", ()))})
            method = methods.get(spec.method, f"methods.{label}.method", trained=True)
            prefill = 0
            if spec.judge_at:
                from baselines import resumable, rl
                hyper = rl.hyperparameters(method, _overrides(spec, int(data.get("eval_iterations", 2000))))
                prefill = resumable.prefill_env_steps(method, hyper)
            for budget in spec.judge_at:
                if budget <= prefill or budget >= spec.timesteps or not spec.segment_steps or \
                        (budget - prefill) % spec.segment_steps:
                    fail(f"methods.{label}.judge_at", budget, f"must be below timesteps ({spec.timesteps:,}) and "
                         f"the replay prefill ({prefill:,}) plus a multiple of segment_steps "
                         f"({spec.segment_steps:,}, which must be set), so the run judged there trains on as "
                         "the same run")
            for part in ("env", "train_env"):
                from envs.valve.config import ValveConfig
                try:
                    ValveConfig().replace(**getattr(spec, part))
                except ConfigError as error:
                    raise ConfigError(f"methods.{label}.{part}: {error}") from None
            method = methods.get(spec.method, f"methods.{label}.method", trained=True)
            check_choice(f"methods.{label}.reward", spec.reward, REWARDS)
            check_positive_int(f"methods.{label}.timesteps", spec.timesteps)
            check_positive_int(f"methods.{label}.envs", spec.envs)
            if spec.segment_steps < 0:
                fail(f"methods.{label}.segment_steps", spec.segment_steps, "must be 0 (brax's num_evals sets "
                     "the epochs) or a positive number of env steps per epoch")
            from baselines import rl, resumable
            hyper = rl.hyperparameters(method, _overrides(spec, int(data.get("eval_iterations", 2000))))
            try:
                resumable.segment_plan(method, hyper, spec.segment_steps)
            except ConfigError as error:
                raise ConfigError(f"methods.{label}: {error}") from None
            method_specs[label] = spec
        data["methods"] = method_specs
        data["training_seeds"] = tuple(int(s) for s in data.get("training_seeds", (0, 1, 2)))
        spec = cls(**data)
        check_choice("case", spec.case, CASES)
        check_positive_int("eval_envs", spec.eval_envs)
        check_positive_int("eval_iterations", spec.eval_iterations)
        if not spec.training_seeds:
            fail("training_seeds", list(spec.training_seeds), "must hold at least one seed")
        return spec


def _overrides(spec: MethodSpec, eval_iterations: int) -> Dict:
    return {"num_timesteps": spec.timesteps, "num_envs": spec.envs,
            "episode_length": spec.episode_length or eval_iterations, **spec.set}


def load_spec(path: str) -> GridSpec:
    with open(path) as f:
        text = f.read()
    if path.endswith((".yaml", ".yml")):
        import yaml
        data = yaml.safe_load(text)
    else:
        data = json.loads(text)
    return GridSpec.from_dict(data)


def run_dir(out: str, label: str, seed: int) -> str:
    return os.path.join(out, label, f"seed_{seed}")


def _evaluated(path: str) -> Optional[dict]:
    try:
        with open(os.path.join(path, "summary.json")) as f:
            summary = json.load(f)
    except (OSError, json.JSONDecodeError):
        return None
    return summary if summary.get("evaluated") else None


def run(spec: GridSpec, out: str, only: Optional[List[str]] = None, log=None,
        seeds: Optional[List[int]] = None, stop_after_s: Optional[float] = None,
        until_env_steps: Optional[int] = None) -> "object":
    """Trains and evaluates every (label, seed) not yet evaluated; returns the runs table.

    only / seeds: restrict to these labels / training seeds (parallel processes on one folder).
    stop_after_s: this process ends (resumable.Stopped) after the epoch that would pass this
    many seconds, counted from the grid's start; the same call goes on where it stopped.
    until_env_steps: train and judge only the budgets (judge_at, timesteps) up to this many env
    steps; a later call without it trains on from there as the same run (a screening round
    stops every label at its first judgement, and only the chosen ones go on)."""
    from tqdm import tqdm
    from baselines.api import train
    log = log or (lambda text: print(text, file=sys.stderr, flush=True))
    os.makedirs(out, exist_ok=True)
    _check_same_spec(spec, out)
    # Atomic (several `--only` processes may share one grid folder): a reader never sees half a file.
    path = os.path.join(out, "spec.json")
    with open(f"{path}.{os.getpid()}.tmp", "w") as f:
        json.dump(spec.to_dict(), f, indent=2, sort_keys=True)
    os.replace(f"{path}.{os.getpid()}.tmp", path)
    labels = [label for label in spec.methods if not only or label in only]
    for seed in seeds or []:
        if seed not in spec.training_seeds:
            fail("seeds", seed, f"is not one of the spec's training_seeds {list(spec.training_seeds)}")
    for label in only or []:
        if label not in spec.methods:
            fail("only", label, f"is not a label of the spec; labels: {', '.join(spec.methods)}")
    if until_env_steps is not None:
        check_positive_int("until_env_steps", until_env_steps)
        for label in labels:
            first = min(spec.methods[label].judge_at + (spec.methods[label].timesteps,))
            if until_env_steps < first:
                fail("until_env_steps", until_env_steps, f"must be at least label '{label}'s first budget ({first:,} "
                     "env steps: its smallest judge_at, else its timesteps)")
    jobs = [(label, seed) for label in labels for seed in spec.training_seeds if not seeds or seed in seeds]
    bar = tqdm(jobs, desc=f"{spec.name} runs", unit="run", file=sys.stderr)
    grid_start = time.perf_counter()
    for label, seed in bar:
        path = run_dir(out, label, seed)
        bar.set_postfix_str(f"{label} seed {seed}")
        m = spec.methods[label]
        for budget in sorted(m.judge_at) + [m.timesteps]:
            if until_env_steps is not None and budget > until_env_steps:
                break
            done = _evaluated(path)
            if done and int(done.get("requested_timesteps") or 0) >= budget:
                continue   # evaluated; a raised `timesteps` resumes it from its last epoch instead
            start = time.perf_counter()
            left = None if stop_after_s is None else stop_after_s - (start - grid_start)
            if left is not None and left <= 0:
                from baselines.resumable import Stopped
                raise Stopped(path)
            summary = train(m.method, shape=spec.shape, task=spec.task, case=spec.case, deviation=spec.deviation,
                            timesteps=budget, envs=m.envs, episode_length=m.episode_length,
                            eval_envs=spec.eval_envs, eval_iterations=spec.eval_iterations,
                            tolerance_deg=spec.tolerance_deg, seed=seed, overrides=dict(m.set), out=path,
                            reward=m.reward, backend=spec.backend, segment_steps=m.segment_steps,
                            eval_seed=spec.eval_seed, env_overrides=dict(m.env),
                            train_env_overrides=dict(m.train_env), stop_after_s=left)
            if budget != m.timesteps:   # the final one is summary.json itself
                from baselines.api import write_summary
                write_summary(path, summary, name=f"summary_at_{budget}.json")
            log(f"[{spec.name}] {label} seed {seed} at {budget:,}: {time.perf_counter() - start:.0f} s")
            write_tables(spec, out)
    return write_tables(spec, out)


def _check_same_spec(spec: GridSpec, out: str) -> None:
    """A grid folder holds one spec; labels may be added, a label's config may not change
    (but its timesteps may grow: its runs then resume from their last segment)."""
    path = os.path.join(out, "spec.json")
    if not os.path.exists(path):
        return
    with open(path) as f:
        saved = json.load(f)
    now = spec.to_dict()
    for key in now:
        if key in ("methods", "training_seeds"):
            continue
        if saved.get(key) != now[key]:
            raise ConfigError(f"{out!r} holds grid {saved.get('name')!r} run with {key} = {saved.get(key)!r}; "
                              f"this spec says {now[key]!r}. Use another --out")
    # A method field added since the folder was written reads as its default.
    defaults = json.loads(json.dumps(dataclasses.asdict(MethodSpec(method="", timesteps=0))))
    for label, method in saved.get("methods", {}).items():
        method = {**{k: v for k, v in defaults.items() if k not in ("method", "timesteps")}, **method}
        grown = label in now["methods"] and now["methods"][label]["timesteps"] >= method["timesteps"]
        if label in now["methods"] and grown:
            method = dict(method, timesteps=now["methods"][label]["timesteps"])
        if label in now["methods"] and now["methods"][label] != method:
            raise ConfigError(f"{out!r}: method '{label}' ran with another config; give the new one a new label")


def rows(spec: GridSpec, out: str) -> List[Dict]:
    """One row per evaluated run."""
    table = []
    for label, m in spec.methods.items():
        for seed in spec.training_seeds:
            summary = _evaluated(run_dir(out, label, seed))
            if summary is None:
                continue
            error = summary["final_error_deg"]
            row = {"label": label, "method": m.method, "reward": m.reward, "seed": seed,
                   "env_steps": summary["training_iterations"], "training_wall_s": summary["training_wall_s"],
                   "device": summary["device"], "machine": summary.get("machine", summary["device"]),
                   "backend": summary["backend"],
                   "training_tflops": summary["training_tflops"],
                   # The budget in both units: brax's gradient updates (the learner FLOP model's
                   # count) beside the env steps, and their ratio.
                   "gradient_updates": summary.get("gradient_updates") or
                   (summary.get("training_flops_estimate") or {}).get("updates"),
                   "segments": (summary.get("training_plan") or {}).get("segments", 1),
                   # processes the run was trained in (a run resumed across sessions has several)
                   "processes": summary.get("processes") or 1,
                   "mean_error_deg": error["mean"], "median_error_deg": error["median"],
                   "p95_error_deg": error["p95"], "accuracy_pct": summary["accuracy_pct"],
                   "converged_pct": 100.0 * summary["converged_fraction"],
                   "eval_envs": spec.eval_envs, "eval_seed": spec.eval_seed}
            for shape, block in summary.get("per_shape", {}).items():
                row[f"{shape}_mean_error_deg"] = block["final_error_deg"]["mean"]
            updates = row["gradient_updates"]
            row["updates_per_env_step"] = updates / row["env_steps"] if updates and row["env_steps"] else None
            table.append(row)
    return table


def _updates(group) -> str:
    """Mean gradient updates per run and the update-to-data ratio, or '-' where not recorded."""
    updates = group.gradient_updates.dropna()
    if not len(updates):
        return "-"
    return f"{updates.mean():,.0f} ({updates.mean() / group.env_steps.mean():.2g} per env step)"


def write_tables(spec: GridSpec, out: str):
    """runs.csv, summary.md and curves.png from the evaluated runs; returns the runs frame."""
    import pandas as pd
    frame = pd.DataFrame(rows(spec, out))
    tmp = f".{os.getpid()}.tmp"
    frame.to_csv(os.path.join(out, "runs.csv" + tmp), index=False)
    os.replace(os.path.join(out, "runs.csv" + tmp), os.path.join(out, "runs.csv"))
    lines = [f"# {spec.name}", "",
             f"{spec.task} task, {spec.shape} shapes, case {spec.case} at {spec.deviation:g}, backend "
             f"{spec.backend}; judged at {spec.eval_iterations:,} iterations on {spec.eval_envs} envs "
             f"(evaluation seed {spec.eval_seed}), tolerance {spec.tolerance_deg:g} deg. Mean final error is "
             "the mean over envs, then over training seeds (min-max across seeds in brackets).", "",
             "| label | method | reward | seeds | env steps per run | gradient updates per run | training wall s per run | "
             "machine | TFLOPs per run | mean final error (deg) | median (deg) | accuracy | converged |",
             "| --- | --- | --- | ---: | ---: | ---: | ---: | --- | ---: | --- | ---: | ---: | ---: |"]
    if len(frame):
        for label, group in frame.groupby("label", sort=False):
            lines.append(
                f"| {label} | {group.method.iloc[0]} | {group.reward.iloc[0]} | {len(group)} | "
                f"{group.env_steps.mean():,.0f} | {_updates(group)} | {group.training_wall_s.mean():,.0f} | {group.machine.iloc[0]} "
                f"({group.backend.iloc[0]}) | {group.training_tflops.mean():.3g} | "
                f"{group.mean_error_deg.mean():.2f} [{group.mean_error_deg.min():.2f}-{group.mean_error_deg.max():.2f}] | "
                f"{group.median_error_deg.mean():.2f} | {group.accuracy_pct.mean():.1f}% | "
                f"{group.converged_pct.mean():.1f}% |")
    with open(os.path.join(out, "summary.md" + tmp), "w") as f:
        f.write("\n".join(lines) + "\n")
    os.replace(os.path.join(out, "summary.md" + tmp), os.path.join(out, "summary.md"))
    plot_curves(spec, out)
    return frame


def plot_curves(spec: GridSpec, out: str) -> Optional[str]:
    """curves.png: brax's evaluation episodes during training (mean |error| per step), per label."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    curves = {}
    for label in spec.methods:
        for seed in spec.training_seeds:
            summary = _read_any(run_dir(out, label, seed))
            if summary and summary.get("training_curve"):
                curves.setdefault(label, []).append((seed, summary))
    if not curves:
        return None
    fig, axes = plt.subplots(1, len(curves), figsize=(4.2 * len(curves), 3.4), squeeze=False, sharey=True)
    for ax, (label, runs) in zip(axes[0], curves.items()):
        for seed, summary in runs:
            length = summary["config"]["hyperparameters"].get("episode_length", spec.eval_iterations)
            points = [p for p in summary["training_curve"] if p["eval_summed_error_deg"] == p["eval_summed_error_deg"]]
            ax.plot([p["env_steps"] / 1e6 for p in points], [p["eval_summed_error_deg"] / length for p in points],
                    marker=".", label=f"seed {seed}")
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("env steps trained (M)")
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    # brax evaluates on the training env: with goal randomization, on the training goals.
    axes[0][0].set_ylabel("brax eval (training env): mean |error| per step (deg)", fontsize=8)
    fig.suptitle(f"{spec.name}: training curves ({spec.backend})", fontsize=10)
    fig.tight_layout()
    path = os.path.join(out, "curves.png")
    fig.savefig(f"{path}.{os.getpid()}.png", dpi=110)
    os.replace(f"{path}.{os.getpid()}.png", path)
    plt.close(fig)
    return path


def _read_any(path: str) -> Optional[dict]:
    try:
        with open(os.path.join(path, "summary.json")) as f:
            return json.load(f)
    except (OSError, json.JSONDecodeError):
        return None
