"""Does --bf16 change what the small linearizer learns? The first epochs with and without it, beside the
seed-to-seed spread of float32 (the learning check of --bf16).

    python benchmarks/bf16_learning.py [--env HalfCheetah] [--epochs 100] [--seeds 1 2] [--parallel 2]

Runs `linearizer_sac.py --env ENV --epochs N` (the small default otherwise) for every seed in float32 and
with --bf16, then prints, per run, the coverage against random actions (appendix H, on --eval-trajectories
trajectories), the distance the goals moved the body, and the SAC losses, averaged over the last logged
points. The verdict compares the float32-bf16 difference on the same seed with the float32 difference
between seeds: bf16 changes nothing beyond noise if the first is not larger than the second. Every run has
its own directory under --out (refused if it exists), so a run never overwrites another.
"""

import argparse
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

REPO = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
KEYS = ("charts/distance_moved", "losses/q", "losses/policy", "losses/alpha")


def scalars(run_dir: str, last: int) -> dict:
    """The mean of the last `last` logged points of each key in KEYS (TensorBoard events of the run)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    ea = EventAccumulator(run_dir)
    ea.Reload()
    return {k: sum(e.value for e in ea.Scalars(k)[-last:]) / len(ea.Scalars(k)[-last:]) for k in KEYS}


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", default="HalfCheetah", help="HalfCheetah (the fastest MuJoCo env) or Ant, Hopper")
    p.add_argument("--epochs", type=int, default=100)
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    p.add_argument("--eval-trajectories", type=int, default=500)
    p.add_argument("--parallel", type=int, default=2, help="runs side by side, one torch thread each")
    p.add_argument("--last", type=int, default=3, help="logged points (every 10 epochs) averaged per key")
    p.add_argument("--out", default=os.path.join("runs", "bf16_learning"))
    a = p.parse_args()
    if a.epochs < 10 or a.parallel < 1 or a.eval_trajectories < 1 or len(a.seeds) < 2:
        p.error("--epochs must be >= 10 (the losses are logged every 10), --parallel and --eval-trajectories "
                ">= 1, and two seeds or more give the spread")
    if os.path.exists(a.out):
        print(f"bf16_learning.py: error: {a.out} exists; a run never overwrites another (pick --out)",
              file=sys.stderr)
        sys.exit(2)
    os.makedirs(a.out)
    runs = [(seed, bf16) for seed in a.seeds for bf16 in (False, True)]

    def one(run):
        seed, bf16 = run
        run_dir = os.path.join(a.out, f"s{seed}_{'bf16' if bf16 else 'fp32'}")
        cmd = [sys.executable, os.path.join(REPO, "linearizer_sac.py"), "--env", a.env, "--epochs", str(a.epochs),
               "--seed", str(seed), "--eval-trajectories", str(a.eval_trajectories), "--threads", "1",
               "--workers", "1", "--run-dir", run_dir, *(["--bf16"] if bf16 else [])]
        t0 = time.time()
        proc = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
        if proc.returncode != 0:
            sys.exit(f"bf16_learning.py: {' '.join(cmd)} failed: {proc.stderr.strip().splitlines()[-1:]}")
        with open(os.path.join(run_dir, "metrics.json")) as f:
            m = json.load(f)
        return run, {"seconds": time.time() - t0, "coverage": m["coverage"], "random": m["coverage_random"],
                     "ratio": m["coverage_ratio"], **scalars(run_dir, a.last)}

    print(f"linearizer_sac.py --env {a.env} --epochs {a.epochs}, seeds {a.seeds}, float32 and --bf16, "
          f"{a.parallel} side by side (coverage on {a.eval_trajectories} trajectories; the rest: the mean of "
          f"the last {a.last} logged points)", flush=True)
    with ThreadPoolExecutor(a.parallel) as pool:
        res = dict(pool.map(one, runs))
    print(f"{'seed':>4} {'':5} {'seconds':>8} {'coverage':>9} {'random':>7} {'ratio':>6} {'moved':>7} {'q loss':>8} "
          f"{'pi loss':>8} {'alpha':>7}")
    for (seed, bf16), r in res.items():
        print(f"{seed:>4} {'bf16' if bf16 else 'fp32':5} {r['seconds']:8.0f} {r['coverage']:9d} {r['random']:7d} "
              f"{r['ratio']:6.2f} {r['charts/distance_moved']:7.3f} {r['losses/q']:8.4f} {r['losses/policy']:8.4f} "
              f"{r['losses/alpha']:7.4f}")
    for key, name in (("ratio", "coverage ratio"), ("charts/distance_moved", "distance moved")):
        by_bf16 = [abs(res[(s, True)][key] - res[(s, False)][key]) for s in a.seeds]
        fp32 = [res[(s, False)][key] for s in a.seeds]
        spread = max(fp32) - min(fp32)
        print(f"{name}: |bf16 - fp32| on the same seed {', '.join(f'{d:.3f}' for d in by_bf16)}; float32 spread "
              f"over the seeds {spread:.3f} -> {'within' if max(by_bf16) <= spread else 'beyond'} the seed noise")


if __name__ == "__main__":
    main()
