"""RL training in segments that survive a stopped session: checkpoint each, resume from the last.

A run of N env steps trains as ceil(N / segment_steps) calls of brax's trainer. Each call
continues from the previous call's parameters through brax's own seams:
- PPO: `restore_params` (normalizer, policy and value);
- SAC: `restore_checkpoint_path` (normalizer and policy, in brax's checkpoint format; saved
  with a device axis, because brax 0.14.2 puts them into its replicated state unchanged and
  fails on unreplicated arrays: its own save-then-restore does not run as it ships).

After each segment, the parameters and a JSON record go into one orbax checkpoint
(OUT/policy_checkpoint, step = env steps trained so far). The record holds the resolved
config, the training curve so far and the wall time. A restarted run with the same config
finds the last segment and goes on from there; a different config is refused, naming the
fields that differ. Only the total budget may grow.

**Resumed equals uninterrupted**: both run the same segments, with the same per-segment
seeds, from the same parameters, so on the CPU they give the same parameters bit for bit
(tests/test_baselines.py checks this). What segmenting itself changes, because brax keeps
it inside one trainer call and hands none of it out:
- PPO restarts its Adam moments and its envs (new episodes) at every segment;
- SAC also restarts its critic, target critic, temperature and replay buffer (refilled
  with a prefill of min_replay_size env steps), because brax's SAC returns and restores
  only the policy and the normalizer.
So segment_steps is part of the experiment (recorded, and checked on resume), not only of
how it is driven. Choose it large for SAC.
"""

from __future__ import annotations

import os
import time
from typing import Callable, Dict, List, Optional, Tuple

from envs.config_util import ConfigError
from baselines.methods import Method

FORMAT = "netaif-rl-segments/1"
# The brax seed of segment k of training seed s: segment 0 is s itself, so a one-segment run
# is exactly brax's own run with seed s.
SEGMENT_SEED_STRIDE = 1_000_003


def segment_seed(seed: int, segment: int) -> int:
    return int(seed) + SEGMENT_SEED_STRIDE * int(segment)


def segment_plan(method: Method, hyper: Dict, segment_steps: int) -> Dict:
    """How the run splits: segments, brax's per-segment plan, the env steps brax trains in all.

    hyper["num_timesteps"] is the whole budget; each segment asks brax for segment_steps (its
    last one for what is left) with hyper's num_evals, so brax evaluates num_evals - 1 times
    within each segment (and once before it, which only segment 0 records). Fails before
    compiling when a segment is smaller than brax's iterations (rl.training_plan says why).
    """
    from baselines import rl
    total = int(hyper["num_timesteps"])
    if segment_steps <= 0 or segment_steps >= total:
        segment_steps = total
    segments = -(-total // segment_steps)
    plans = []
    for k in range(segments):
        asked = min(segment_steps, total - k * segment_steps)
        try:
            plans.append({**rl.training_plan(method, {**hyper, "num_timesteps": asked}), "asked_env_steps": asked})
        except ConfigError as error:
            if segments == 1:
                raise
            raise ConfigError(f"config field 'segment_steps' = {segment_steps} is not allowed: segment {k + 1} of "
                              f"{segments} asks brax for {asked:,} env steps, and {error}") from None
    return {"segments": segments, "segment_steps": segment_steps, "per_segment": plans,
            "env_steps": sum(p["env_steps"] for p in plans)}


def _fixed(record: Dict) -> Dict:
    """What a resumed run must share with the saved one (the budget may grow)."""
    hyper = {k: v for k, v in record["hyperparameters"].items() if k != "num_timesteps"}
    return {"method": record["method"], "hyperparameters": hyper, "env": record["env"],
            "seed": record["seed"], "segment_steps": record["segment_steps"]}


def train(method: Method, env, seed: int, overrides: Dict, directory: str, segment_steps: int = 0,
          progress: Optional[Callable[[int, Dict], None]] = None, log: Callable[[str], None] = print,
          ) -> Tuple[Callable, object, Dict, float, List[Dict], Dict]:
    """Trains `method` (a baselines.methods.Method) on `env` in segments, checkpointing each in
    directory/policy_checkpoint.

    overrides: brax trainer arguments as for rl.train, with num_timesteps the whole budget.
    progress(env_steps, metrics) is called after each segment with brax's evaluation
    metrics and the cumulative env-step count. Returns (make_policy, params, recorded
    hyperparameters, training wall s summed over segments, curve, plan).
    """
    import json
    from baselines import models, rl
    from netaif_jax import checkpoint
    hyper = rl.hyperparameters(method, overrides)
    plan = segment_plan(method, hyper, segment_steps)
    recorded_hyper = json.loads(json.dumps(dict(hyper, network=dict(hyper.get("network") or {})), default=str))
    record = {"format": FORMAT, "method": method.name, "hyperparameters": recorded_hyper,
              "env": env.config.to_dict(), "seed": int(seed), "segment_steps": plan["segment_steps"]}
    ckpt_dir = os.path.join(directory, "policy_checkpoint")
    template = models.params_template(method, env.observation_size, env.action_size,
                                      bool(hyper.get("normalize_observations", True)), hyper.get("network"))
    params, curve, wall_s, done_segments, env_steps = None, [], 0.0, 0, 0
    if checkpoint.latest_step(ckpt_dir) is not None:
        params, saved = checkpoint.restore_policy(ckpt_dir, template)
        if saved.get("segments_format") != FORMAT:
            raise ConfigError(f"{ckpt_dir!r} holds a policy written without segments; use another --out")
        if _fixed(saved["segments"]) != _fixed(record):
            differ = checkpoint._differences(_fixed(saved["segments"]), _fixed(record))
            raise ConfigError(f"{ckpt_dir!r} was trained with a different config (differs in "
                              f"{', '.join(differ[:5])}); resume with the same config or use another --out")
        done_segments = int(saved["segments_done"])
        curve, wall_s, env_steps = list(saved["curve"]), float(saved["wall_s"]), int(saved["step"])
        log(f"[{method.name}] resuming after segment {done_segments} of {plan['segments']} ({env_steps:,} env steps)")

    make_policy = None
    for k in range(done_segments, plan["segments"]):
        asked = plan["per_segment"][k]
        segment_overrides = {**hyper, "num_timesteps": asked["asked_env_steps"]}
        # Continue from the last segment's parameters (nothing before the first segment).
        restore = {} if params is None else method.agent.restore_arguments(params, directory, env, hyper, k)
        seen = []

        def segment_progress(step, metrics, seen=seen):
            seen.append(int(step))

        make_policy, params, _, segment_wall = rl.train(method, env, segment_seed(seed, k), segment_overrides,
                                                        _chain(segment_progress, progress, env_steps, curve),
                                                        extra=restore, env_steps_before=env_steps)
        trained = seen[-1] if seen else asked["env_steps"]
        if trained != asked["env_steps"]:
            raise RuntimeError(f"brax trained {trained:,} env steps in segment {k}, but rl.training_plan says "
                               f"{asked['env_steps']:,}: update training_plan")
        env_steps += trained
        wall_s += segment_wall
        if curve:
            curve[-1]["wall_s"] = wall_s
        checkpoint.save_policy(ckpt_dir, env_steps, params, {
            "segments_format": FORMAT, "segments": record, "segments_done": k + 1, "segments_total": plan["segments"],
            "curve": curve, "wall_s": wall_s, "method": method.name, "hyperparameters": recorded_hyper,
            "env": record["env"], "seed": int(seed)})
        log(f"[{method.name}] segment {k + 1}/{plan['segments']} done: {env_steps:,} env steps, {wall_s:.0f} s "
            f"training (checkpoint {ckpt_dir})")
    if make_policy is None:  # every segment was done before: rebuild the inference function
        make_policy = models.inference_fn(method, models.networks(
            method, env.observation_size, env.action_size, bool(hyper.get("normalize_observations", True)),
            hyper.get("network")))
    method.agent.finish(directory)
    return make_policy, params, recorded_hyper, wall_s, curve, plan


def _chain(segment_progress, progress, offset: int, curve: List[Dict]):
    """brax's progress_fn for one segment: its step count offset by the steps before it."""
    def call(step, metrics):
        segment_progress(step, metrics)
        if int(step) == 0 and offset > 0:
            return  # brax's evaluation before a continued segment repeats the last one's end
        total = offset + int(step)
        curve.append({"env_steps": total,
                      "eval_reward": float(metrics.get("eval/episode_reward", float("nan"))),
                      "eval_summed_error_deg": float(metrics.get("eval/episode_angle_error_deg", float("nan"))),
                      "training_env_steps_per_s": float(metrics.get("training/sps", float("nan"))),
                      "time": time.time(), "machine": _machine()})
        if progress is not None:
            progress(total, metrics)
    return call


def _machine() -> str:
    from netaif_jax import runtime
    return runtime.machine()
