"""RL training that outlives a process: the whole run state after every epoch, resumed as the same run.

A run is the method's own loop (baselines/agents/ppo_loop.py, sac_loop.py: brax's parts over
one state pytree) driven epoch by epoch. After each epoch this module writes:
- OUT/run_state: the whole state (parameters, optimizer states, normalizer, envs, replay
  buffer, key chains, counters) and a JSON record, one atomic orbax checkpoint;
- OUT/policy_checkpoint: the policy alone (what evaluation and export read), step = env steps.

A process that finds OUT/run_state restores it and runs the next epoch, so a run trained in
several processes equals the same run trained in one, bit for bit on the CPU
(tests/test_baselines.py, tests/test_baselines_sac.py). A killed process loses at most the epoch it was in.

`stop_after_s`: after an epoch, a process that would pass this many seconds with one more
epoch stops by raising `Stopped` (the CLI exits with status 75); the same command continues.

The record's fixed part (method, hyperparameters but the budget, env, seed, env steps per
epoch) must match on resume, or the run is refused, naming the fields that differ. The
budget may grow by whole epochs (`num_timesteps` and `num_evals` together), so a run can be
trained on from where it was judged. `segment_steps` > 0 sets the epochs so that none is
longer than that many env steps (num_evals = ceil(budget / segment_steps) + 1).
"""

from __future__ import annotations

import json
import os
import time
from typing import Callable, Dict, List, Optional, Tuple

import jax

from envs.config_util import ConfigError, fail
from baselines.methods import Method

FORMAT = "netaif-rl-run/2"
STOPPED_EXIT_CODE = 75   # EX_TEMPFAIL: "try again"; the same command resumes


class Stopped(Exception):
    """Raised after an epoch when a process's `stop_after_s` would be passed by the next one."""

    def __init__(self, directory: str, env_steps: int = 0, epochs_done: int = 0, epochs: int = 0):
        where = (f"after epoch {epochs_done} of {epochs} ({env_steps:,} env steps)" if epochs else
                 "before the next run (its time was up)")
        super().__init__(f"stopped {where}; the same command resumes from {directory}")
        self.env_steps, self.epochs_done, self.epochs = env_steps, epochs_done, epochs


def prefill_env_steps(method: Method, hyper: Dict) -> int:
    """Env steps the method spends before its first epoch (SAC's replay prefill; PPO: 0)."""
    return int(method.agent.training_plan({**hyper, "num_evals": 2})["prefill_env_steps"])


def with_epochs(method: Method, hyper: Dict, segment_steps: int) -> Dict:
    """`hyper` with num_evals set from segment_steps (0: unchanged): epochs of at most
    segment_steps training env steps, after the method's replay prefill (SAC's), so that a
    budget of prefill + k x segment_steps is k epochs of exactly segment_steps."""
    if not isinstance(segment_steps, int) or segment_steps < 0:
        fail("segment_steps", segment_steps, "must be 0 (brax's num_evals sets the epochs) or a positive "
             "number of env steps per epoch")
    if segment_steps == 0:
        return dict(hyper)
    prefill = prefill_env_steps(method, hyper)
    epochs = max(-(-(int(hyper["num_timesteps"]) - prefill) // segment_steps), 1)
    return {**hyper, "num_evals": epochs + 1}


def segment_plan(method: Method, hyper: Dict, segment_steps: int) -> Dict:
    """How the run splits into epochs (each a checkpoint): fails before compiling when an
    epoch would be smaller than one of the method's iterations."""
    hyper = with_epochs(method, hyper, segment_steps)
    epochs = max(int(hyper.get("num_evals", 1)) - 1, 1)
    plan = method.agent.training_plan(hyper)
    per_iteration = plan["env_steps_per_iteration"]
    if segment_steps and segment_steps < per_iteration:
        fail("segment_steps", segment_steps, f"is less than one {method.agent.NAME.upper()} iteration "
             f"({per_iteration:,} env steps): an epoch holds whole iterations")
    return {**plan, "epochs": epochs, "segments": epochs, "segment_steps": segment_steps,
            "env_steps_per_epoch": (plan["env_steps"] - plan["prefill_env_steps"]) // epochs}


def _fixed(record: Dict) -> Dict:
    """What a resumed run must share with the saved one (the budget may grow by whole epochs).

    The env config is compared by its non-default fields, read through today's ValveConfig, so a
    field added to the env since the run started, at its default, does not refuse the run."""
    from envs.config_util import non_default
    from envs.valve.config import ValveConfig
    hyper = {k: v for k, v in record["hyperparameters"].items() if k not in ("num_timesteps", "num_evals")}
    return {"method": record["method"], "hyperparameters": hyper,
            "env": non_default(ValveConfig.from_dict(record["env"])),
            "seed": record["seed"], "env_steps_per_epoch": record["env_steps_per_epoch"]}


def train(method: Method, env, seed: int, overrides: Dict, directory: str, segment_steps: int = 0,
          progress: Optional[Callable[[int, Dict], None]] = None, log: Callable[[str], None] = print,
          stop_after_s: Optional[float] = None,
          ) -> Tuple[Callable, object, Dict, float, List[Dict], Dict]:
    """Trains `method` on `env` epoch by epoch into `directory`, resuming what is there.

    overrides: trainer arguments as brax's train takes them, with num_timesteps the whole
    budget. progress(env_steps, metrics) is called after each epoch with the evaluation's
    and the training's metrics. Returns (make_policy, params, recorded hyperparameters,
    training wall s summed over processes, curve, plan); raises Stopped when stop_after_s
    ends the process first.
    """
    from baselines import rl
    from netaif_jax import checkpoint, runtime
    hyper = with_epochs(method, rl.hyperparameters(method, overrides), segment_steps)
    plan = segment_plan(method, hyper, 0)
    recorded_hyper = json.loads(json.dumps(dict(hyper, network=dict(hyper.get("network") or {})), default=str))
    from baselines import models
    models.check_network(method, hyper.get("network") or {})   # names a wrong field before compiling
    loop = method.agent.make_loop(method, env, hyper, seed)
    record = {"format": FORMAT, "method": method.name, "hyperparameters": recorded_hyper,
              "env": env.config.to_dict(), "seed": int(seed), "env_steps_per_epoch": loop.env_steps_per_epoch}
    state_dir = os.path.join(directory, "run_state")
    policy_dir = os.path.join(directory, "policy_checkpoint")
    curve: List[Dict] = []
    processes: List[Dict] = []
    wall_s = 0.0
    saved = checkpoint.read_run_state_record(state_dir)
    # A resumed run needs only the state's shapes (SAC's init runs its whole replay prefill).
    state = loop.init() if saved is None else jax.eval_shape(loop.init)
    if saved is not None:
        if saved.get("run", {}).get("format") != FORMAT:
            raise ConfigError(f"{state_dir!r} holds another run-state format; use another --out")
        if _fixed(saved["run"]) != _fixed(record):
            differ = checkpoint._differences(_fixed(saved["run"]), _fixed(record))
            raise ConfigError(f"{directory!r} was trained with a different config (differs in "
                              f"{', '.join(differ[:5])}); resume with the same config or use another --out")
        state, saved = checkpoint.restore_run_state(state_dir, state)
        curve, wall_s, processes = list(saved["curve"]), float(saved["wall_s"]), list(saved["processes"])
        log(f"[{method.name}] resuming after epoch {loop.epochs_done(state)} of {loop.epochs} "
            f"({loop.env_steps(state):,} env steps)")
    elif os.path.isdir(policy_dir) and checkpoint.latest_step(policy_dir) is not None:
        raise ConfigError(f"{directory!r} holds a policy trained without a run state (an older format); "
                          "use another --out")
    processes.append({"machine": runtime.machine(), "started": time.strftime("%Y-%m-%d %H:%M:%S"),
                      "xla_flags": os.environ.get("XLA_FLAGS", ""), "cores": _cores(), "epochs": 0})
    started = time.perf_counter()
    last_epoch_s = 0.0
    while loop.epochs_done(state) < loop.epochs:
        if stop_after_s is not None and processes[-1]["epochs"] and \
                time.perf_counter() - started + last_epoch_s > stop_after_s:
            raise Stopped(directory, loop.env_steps(state), loop.epochs_done(state), loop.epochs)
        epoch_start = time.perf_counter()
        state, train_metrics = loop.epoch(state)
        state, eval_metrics = loop.evaluate(state)
        last_epoch_s = time.perf_counter() - epoch_start
        wall_s += last_epoch_s
        processes[-1]["epochs"] += 1
        steps = loop.env_steps(state)
        metrics = {**train_metrics, **eval_metrics}
        curve.append({"env_steps": steps, "gradient_updates": loop.gradient_updates(state),
                      "eval_reward": float(metrics.get("eval/episode_reward", float("nan"))),
                      "eval_summed_error_deg": float(metrics.get("eval/episode_angle_error_deg", float("nan"))),
                      "training_env_steps_per_s": float(metrics.get("training/sps", float("nan"))),
                      "epoch_s": last_epoch_s, "wall_s": wall_s, "time": time.time(),
                      "machine": processes[-1]["machine"]})
        run_record = {"run": record, "curve": curve, "wall_s": wall_s, "processes": processes,
                      "epochs_done": loop.epochs_done(state), "epochs_total": loop.epochs,
                      "gradient_updates": loop.gradient_updates(state)}
        checkpoint.save_run_state(state_dir, loop.epochs_done(state), state, run_record)
        checkpoint.save_policy(policy_dir, steps, loop.params(state), {
            "segments_format": FORMAT, "segments_done": loop.epochs_done(state), "segments_total": loop.epochs,
            "curve": curve, "wall_s": wall_s, "method": method.name, "hyperparameters": recorded_hyper,
            "env": record["env"], "seed": int(seed)})
        log(f"[{method.name}] epoch {loop.epochs_done(state)}/{loop.epochs} done: {steps:,} env steps, "
            f"{last_epoch_s:.0f} s (checkpoint {state_dir})")
        if progress is not None:
            progress(steps, metrics)
    plan = {**plan, "env_steps": loop.env_steps(state), "gradient_updates": loop.gradient_updates(state),
            "processes": len(processes)}
    return loop.make_policy, loop.params(state), recorded_hyper, wall_s, curve, plan


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1
