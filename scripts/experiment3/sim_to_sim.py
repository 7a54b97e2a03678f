"""Experiment 3 without JAX: exported controller files under each Table 5-6 row, on native MuJoCo.

    python scripts/experiment3/sim_to_sim.py --trained runs/t37/train_100000 --episodes 32 \
        --out docs/robustness/experiment3/sim_to_sim

One controller file per handle shape is exported from the trained run (`netaif export
--mode frozen`, the network that init.assignment "best_per_shape" deploys, among --networks
where given: the same networks the JAX path's rows run), then each runs `--episodes` native
episodes per shape and row (envs/valve/native.py: valve motion, sensor noise and filters in
NumPy; evaluation seeds from `--first-seed`). Each row is written to OUT/ROW.json as it finishes; a rerun skips
finished rows. OUT/summary.md pools the shapes: accuracy (the paper's formula), its 95%
interval (bootstrap over episodes), converged share with its Wilson interval.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))

PAPER_ROWS = ("location_circle=0.05,orientation_circle=20,location_walk=0.2,orientation_walk=20,"
              "location_noise_A=0.005,location_noise_B=0.01,location_noise_C=0.1,orientation_noise_A=2,"
              "orientation_noise_B=5,orientation_noise_C=20")
FILTER_KIND = {"A": "none", "B": "kalman", "C": "kalman+lowpass"}
FIELD = ("location_circle_amplitude_m", "orientation_circle_amplitude_deg", "location_walk_speed_m_s",
         "orientation_walk_speed_deg_s", "location_noise_m", "orientation_noise_deg")  # perturbation.SCALED_FIELDS


def row_overrides(test: str, value: float) -> dict:
    """A Table 5-6 row (experiments.protocol.TESTS name, value in its unit) as ValveConfig fields."""
    from experiments.protocol import TESTS
    index, _, _, filter_case = TESTS[test]
    return {f"disturbance.{FIELD[index]}": value, "filter.kind": FILTER_KIND[filter_case]}


def bootstrap_accuracy_ci(errors: np.ndarray, target_deg: float, draws: int = 2000, seed: int = 0):
    rng = np.random.default_rng(seed)
    means = np.abs(errors)[rng.integers(0, errors.size, (draws, errors.size))].mean(axis=1)
    low, high = np.percentile(100.0 * (1.0 - means / target_deg), [2.5, 97.5])
    return float(low), float(high)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trained", required=True, help="the trained run folder (netaif run --checkpoint-every)")
    parser.add_argument("--mode", default="frozen", choices=("frozen", "adaptive", "online"))
    parser.add_argument("--rows", default=PAPER_ROWS)
    parser.add_argument("--law-set", dest="law_set", action="append", default=[], metavar="FIELD=VALUE",
                        help="control_law fields of the exported files (e.g. filter case C's law)")
    parser.add_argument("--env-set", dest="env_set", action="append", default=[], metavar="FIELD=VALUE",
                        help="env fields the exported files deploy under, as the JAX rows' --set env.FIELD=VALUE "
                             "(e.g. arm_speed_limit_rad_s=3.1: the trained start's cap and lead come with it; "
                             "disturbance.circle_convention=centred); recorded in each file, so its native valve "
                             "runs under them")
    parser.add_argument("--init-set", dest="init_set", action="append", default=[], metavar="FIELD=VALUE",
                        help="init fields of the trained start the files deploy as (e.g. release_distance_m=0.05)")
    parser.add_argument("--tag", default="", help="a name for this law or env in the file names")
    parser.add_argument("--networks", default="", metavar="I,J,K",
                        help="init.networks: the stored networks to pick from (e.g. a validation's choice, "
                             "scripts/experiment3/select_networks.py); default: the folder's deployment.json, else all")
    parser.add_argument("--episodes", type=int, default=32, help="per shape and row")
    parser.add_argument("--iterations", type=int, default=2000)
    parser.add_argument("--first-seed", dest="first_seed", type=int, default=0)
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    from experiments.protocol import TESTS
    rows = []
    for cell in args.rows.split(","):
        test, _, value = cell.partition("=")
        if test not in TESTS:
            parser.error(f"--rows: {test!r} is not one of {', '.join(TESTS)}")
        rows.append((test, float(value)))
    os.makedirs(args.out, exist_ok=True)
    from envs.valve.config import SHAPES
    files = {}
    for shape_id, shape in enumerate(SHAPES):   # export once; the files are the deployment artifacts
        path = os.path.join(args.out, f"controller_{shape}_{args.mode}{args.tag}.netaif")
        if not os.path.exists(path):
            from netaif_jax import api, trained
            networks = trained.load(args.trained)
            # --networks, else the folder's validated choice (deployment.json), as a start from it takes
            allowed = tuple(int(i) for i in args.networks.split(",") if i.strip()) or trained.deployment_networks(args.trained)
            index = int(trained.assign(networks, np.asarray([shape_id]), "best_per_shape", allowed)[0])
            from envs.config_util import parse_value
            law = {k: parse_value(v) for k, _, v in (a.partition("=") for a in args.law_set)}
            env = {k: parse_value(v) for k, _, v in (a.partition("=") for a in args.env_set)}
            init = {k: parse_value(v) for k, _, v in (a.partition("=") for a in args.init_set)}
            api.export_controller(args.trained, path, env_index=index, mode=args.mode, control_law=law, env=env,
                                  init=init)
        files[shape] = path
    from experiments import sim_to_sim
    from netaif_jax import metrics
    from tqdm import tqdm
    for test, value in rows:
        out = os.path.join(args.out, f"{test}={value:g}{args.tag}.json")
        if os.path.exists(out):
            print(f"{out}: done already, skipped", flush=True)
            continue
        start = time.perf_counter()
        per_shape = {}
        for shape in tqdm(SHAPES, desc=f"{test}={value:g}", leave=False, file=sys.stderr):
            summary = sim_to_sim.deploy_check(files[shape], shape=shape, episodes=args.episodes,
                                              iterations=args.iterations, seed=args.first_seed,
                                              env_overrides=row_overrides(test, value))
            per_shape[shape] = {"final_error_deg": summary["per_episode_final_error_deg"],
                                "resets": summary["per_episode_resets"], "accuracy_pct": summary["accuracy_pct"],
                                "released_at": summary["per_episode_released_at"],
                                "converged_fraction": summary["converged_fraction"]}
        errors = np.concatenate([np.asarray(r["final_error_deg"]) for r in per_shape.values()])
        target = 45.0
        converged = int(np.sum(errors <= 0.5))
        record = {"test": test, "value": value, "mode": args.mode, "law_set": args.law_set, "env_set": args.env_set,
                  "init_set": args.init_set,
                  "episodes_per_shape": args.episodes,
                  "first_seed": args.first_seed, "iterations": args.iterations, "per_shape": per_shape,
                  "accuracy_pct": metrics.accuracy_pct(errors, target),
                  "accuracy_ci95": bootstrap_accuracy_ci(errors, target),
                  "converged_fraction": converged / errors.size,
                  "converged_ci95": list(metrics.converged_interval(converged, errors.size)),
                  "files": files, "simulator": "native MuJoCo (mj_step), NumPy controller, no JAX",
                  "wall_s": time.perf_counter() - start, "command": " ".join(sys.argv)}
        with open(out + ".tmp", "w") as f:
            json.dump(record, f, indent=1)
        os.replace(out + ".tmp", out)
        print(f"{test}={value:g}: accuracy {record['accuracy_pct']:.1f}% [{record['accuracy_ci95'][0]:.1f}, "
              f"{record['accuracy_ci95'][1]:.1f}], converged {100 * record['converged_fraction']:.1f}% "
              f"({errors.size} episodes, {record['wall_s']:.0f} s)", flush=True)
    lines = ["| row | episodes | distinct episodes | accuracy [95% CI] | converged [95% Wilson] | redraws |",
             "| --- | ---: | ---: | ---: | ---: | ---: |"]
    for test, value in rows:
        path = os.path.join(args.out, f"{test}={value:g}{args.tag}.json")
        if not os.path.exists(path):
            continue
        with open(path) as f:
            r = json.load(f)
        n = sum(len(s["final_error_deg"]) for s in r["per_shape"].values())
        resets = sum(sum(s["resets"]) for s in r["per_shape"].values())
        # episodes that ended alike count once (a deterministic row: a circle without noise)
        distinct = sum(len(set(s["final_error_deg"])) for s in r["per_shape"].values())
        if distinct == len(r["per_shape"]):   # copies of one episode per shape: no interval to give
            accuracy = f"{r['accuracy_pct']:.1f}% [one episode per shape]"
            converged = f"{100 * r['converged_fraction']:.1f}% [one episode per shape]"
        else:
            accuracy = f"{r['accuracy_pct']:.1f}% [{r['accuracy_ci95'][0]:.1f}, {r['accuracy_ci95'][1]:.1f}]"
            converged = (f"{100 * r['converged_fraction']:.1f}% [{100 * r['converged_ci95'][0]:.1f}, "
                         f"{100 * r['converged_ci95'][1]:.1f}]")
        lines.append(f"| {test} {value:g} | {n} | {distinct} | {accuracy} | {converged} | {resets} |")
    with open(os.path.join(args.out, f"summary{args.tag}.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
