"""`baselines.train(...)`: train (where the method trains) and evaluate a baseline from a script.

`netaif baseline` calls the same function. The evaluation is the shared harness
(baselines/evaluate.py) on the same env config, with the same metrics and summary keys as
`netaif run`, plus training_iterations, training_tflops and model_bytes.

    from baselines import train
    summary = train("pd", shape="all", eval_envs=3, eval_iterations=300, out="runs/pd")
"""

from __future__ import annotations

import json
import os
import sys
from typing import Dict, Optional, Sequence

from baselines import methods


def train(method: str | methods.Method, *, shape: str = "mixed", task: str = "turn", case: str = "default",
          deviation: float = 0.0,
          timesteps: int = 2_000_000, envs: int = 256, episode_length: int = 0, eval_envs: int = 12,
          eval_iterations: int = 1000, eval_cases: Sequence[str] = (), eval_deviation: Optional[float] = None,
          tolerance_deg: float = 0.5, seed: int = 0, overrides: Optional[Dict] = None, out: str = "runs/baseline",
          progress_log: bool = True, reward: str = "dense", backend: str = "auto", segment_steps: int = 0,
          eval_seed: Optional[int] = None, env_overrides: Optional[Dict] = None,
          train_env_overrides: Optional[Dict] = None, stop_after_s: Optional[float] = None) -> dict:
    """Trains `method` (ppo, sac, sac-noise, sac-her, sac-her-noise; pd needs no training) on the
    valve env, checkpoints the policy, evaluates it, writes OUT/summary.json and returns it.

    overrides: brax trainer arguments (e.g. {"learning_rate": 3e-4}); eval_cases: also evaluate
    under these randomization cases at eval_deviation (default: the training deviation);
    episode_length: RL training episodes in control steps (0: eval_iterations, the judged horizon);
    reward: the env's training reward, "dense", "shaped" or "sparse" (envs/valve/config.py).
    backend: the physics, "mujoco", "mjx" or "auto" (recorded resolved in the summary's env config).
    segment_steps: epochs of at most this many env steps (0: brax's num_evals sets them); after
    every epoch the whole run state goes to OUT/run_state, and the same call resumes it as the
    same run (baselines/resumable.py). stop_after_s: end this process after the epoch that
    would pass this many seconds with one more (raises resumable.Stopped; the CLI exits 75). eval_seed: the evaluation envs' PRNG seed
    (default seed + 1); keep the seeds a search tuned on apart from those a report uses.
    env_overrides: ValveConfig fields, dotted as `netaif run --set` takes them (e.g.
    {"shaping.grip_cost_per_m": 50}), for the training and the evaluation alike.
    train_env_overrides: the same, for training only (e.g. {"target_spread_deg": 30}: goal
    randomization); the evaluation keeps the judged env.
    The evaluation does not read the reward: every method is judged on the final angle error.
    """
    eval_cases = list(eval_cases)
    from envs.config_util import check_choice, check_positive_int
    from envs.valve.config import ValveConfig
    method = methods.get(method)   # the one place the name is resolved; a wrong one fails here
    check_positive_int("envs", envs)
    check_positive_int("timesteps", timesteps)
    check_positive_int("eval_iterations", eval_iterations)
    from envs.valve.config import CASES
    for eval_case in eval_cases:
        check_choice("eval_cases", eval_case, CASES)
    env_config = ValveConfig(task=task, shape="mixed" if shape == "all" else shape,
                             case=case, deviation=deviation, reward=reward, backend=backend)
    env_config = env_config.replace(**(env_overrides or {}))  # a bad field fails here, named
    from netaif_jax import runtime
    runtime.configure()
    import jax
    import envs as env_registry  # not `envs`: that is the training env count here
    from baselines import evaluate
    from netaif_jax.config import ControlLawConfig
    from envs.valve.physics import resolve_backend
    env_config = env_config.replace(backend=resolve_backend(env_config.backend))

    plan = None
    if method.trains:
        from baselines import rl
        # The fair protocol: RL trains on episodes as long as the horizon it is judged at
        # (eval_iterations control steps), unless told otherwise. A policy trained on 500-step
        # episodes and judged at 2,000 has never seen steps 500-2,000.
        rl_overrides = dict(num_timesteps=timesteps, num_envs=envs, episode_length=episode_length or eval_iterations)
        rl_overrides.update(overrides or {})
        from baselines import resumable
        # too small a budget or epoch fails here, before compiling
        plan = resumable.segment_plan(method, rl.hyperparameters(method, rl_overrides), segment_steps)
    train_env_config = env_config.replace(**(train_env_overrides or {}))  # checked before any model is built
    env = env_registry.make("valve", env_config)
    train_env = env_registry.make("valve", train_env_config) if train_env_overrides else env
    os.makedirs(out, exist_ok=True)
    law = ControlLawConfig()
    hyper, training_iterations, wall_train, model_bytes = {}, 0, 0.0, 0
    curve = []  # per brax evaluation: env steps, eval reward, summed |error|, training steps/s
    if not method.trains:   # PD: nothing to train
        from baselines import pd
        pd_config = pd.PDConfig()
        policy = pd.make_policy(env, pd_config, law)
        init_state = pd.init_state
        hyper = {"kp": pd_config.kp, "kd": pd_config.kd, "control_law": law.to_dict()}
        model_bytes = 8  # two float32 gains
    else:


        def progress(step, metrics):
            if progress_log:
                error = float(metrics.get("eval/episode_angle_error_deg", float("nan")))
                eval_reward = float(metrics.get("eval/episode_reward", float("nan")))
                sps = float(metrics.get("training/sps", float("nan")))
                print(f"[{method.name}] steps {step:>10,}  reward {eval_reward:9.2f}  summed |error| {error:9.1f} deg  "
                      f"{sps:9.0f} steps/s", file=sys.stderr, flush=True)

        from baselines import resumable
        make_policy, params, hyper, wall_train, curve, segments = resumable.train(
            method, train_env, seed, rl_overrides, out, segment_steps, progress,
            log=lambda text: print(text, file=sys.stderr, flush=True) if progress_log else None,
            stop_after_s=stop_after_s)
        # What the loop trained, by its own count, not what was asked for: it trains whole
        # iterations per epoch, as brax does (num_timesteps is rounded up).
        training_iterations = segments["env_steps"]
        if training_iterations != plan["env_steps"]:
            raise RuntimeError(f"the loop trained {training_iterations:,} env steps, but its arithmetic "
                               f"(resumable.segment_plan) says {plan['env_steps']:,}: update training_plan")
        plan = {**plan, "gradient_updates": segments["gradient_updates"], "processes": segments["processes"]}
        if training_iterations > timesteps:
            print(f"[{method.name}] brax trains whole iterations of {plan['env_steps_per_iteration']:,} env steps: "
                  f"{training_iterations:,} trained for --timesteps {timesteps:,}", file=sys.stderr, flush=True)
        from baselines import models
        model_bytes = models.param_bytes(params)
        policy = models.policy_for_evaluation(make_policy, params)
        init_state = lambda key: key

    eval_deviation = deviation if eval_deviation is None else eval_deviation
    eval_seed = seed + 1 if eval_seed is None else int(eval_seed)
    flops = None
    if method.trains:
        flops = models.training_flops(method, {**hyper, "num_timesteps": training_iterations},
                                      env.observation_size, env.action_size)
    summary = {"method": method.name, "config": {"env": env_config.to_dict(), "hyperparameters": hyper,
                                            "train_env": train_env_config.to_dict(),
                                                  "seed": seed, "eval_seed": eval_seed, "eval_envs": eval_envs,
                                                  "segment_steps": segment_steps,
                                                  "eval_iterations": eval_iterations,
                                                  "eval_cases": eval_cases, "eval_deviation": eval_deviation,
                                                  "tolerance_deg": tolerance_deg},
               "training_iterations": training_iterations,   # env steps brax trained (its own count)
               "requested_timesteps": timesteps if method.trains else None,
               "training_plan": plan,
               "training_curve": curve,
               # brax times each epoch after it ran; the first epoch includes compilation.
               "training_env_steps_per_s": curve[-1]["training_env_steps_per_s"] if len(curve) > 1 else None,
               "training_tflops": None if flops is None else flops["tflops"],
               "training_flops_estimate": flops,
               "model_bytes": model_bytes,
               "training_wall_s": wall_train,
               "gradient_updates": plan.get("gradient_updates") if plan else None,
               "processes": plan.get("processes") if plan else None,
               "device": jax.devices()[0].device_kind,
               # Where it trained: a resumed run may have trained its segments on several machines.
               # (a curve point without one predates the field: "unrecorded").
               "machine": "; ".join(dict.fromkeys([p.get("machine", "unrecorded") for p in curve if p["env_steps"] > 0]
                                                  or [runtime.machine()])),
               "backend": env_config.backend,
               "evaluated": False}
    write_summary(out, summary)  # the trained policy is usable even if evaluation is cut short

    result = evaluate.evaluate(env_config, policy, init_state, eval_envs, eval_iterations,
                               jax.random.PRNGKey(eval_seed), tolerance_deg, env=env)
    summary.update(evaluate.summary(result, env_config.target_deg))
    summary.update(wall_s=result["wall_s"], compile_s=result["compile_s"])
    # The same policy under other randomization cases (paper Table 3): same envs count, key
    # and budget; each case's models are values of the same compiled program's inputs.
    summary["per_case"] = {}
    for case in eval_cases:
        case_config = env_config.replace(case=case, deviation=eval_deviation)
        case_result = evaluate.evaluate(case_config, policy, init_state, eval_envs, eval_iterations,
                                        jax.random.PRNGKey(eval_seed), tolerance_deg,
                                        env=env_registry.make("valve", case_config))
        summary["per_case"][case] = evaluate.summary(case_result, case_config.target_deg)
    summary["evaluated"] = True
    write_summary(out, summary)
    return summary


def write_summary(out: str, summary: dict, name: str = "summary.json") -> None:
    """OUT/summary.json (or OUT/name), replaced atomically (a reader never sees half a file)."""
    path = os.path.join(out, name)
    with open(path + ".tmp", "w") as f:
        json.dump(summary, f, indent=2, sort_keys=True, default=str)
    os.replace(path + ".tmp", path)
