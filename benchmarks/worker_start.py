"""Wall-clock seconds of short MuJoCo runs whose time is mostly starting worker processes: every
`pointenv.LinearizedBatch` (a run's rollouts, each evaluation's linearizer and random-action batches) starts
`--workers` processes, and each of them pays its imports before its first env step.

    python benchmarks/worker_start.py [--rounds 3] [--against OTHER_CHECKOUT] [--only linearizer ibol]

Each round runs every command below in a fresh interpreter, in this checkout and, with --against, in the other
one in turn, so that both meet the same machine load; the figure is the minimum over the rounds. The runs are
tiny (a few epochs, a few trajectories, an evaluation every epoch or two), so that what they time is the
processes' start. Use --against with a checkout of another start method (the parent commit, say) for a
before/after pair.
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time

REPO = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
# name: (script, its flags)
RUNS = {
    "linearizer": ("linearizer_sac.py", ["--env", "Ant", "--epochs", "4", "--eval-every", "2", "--trajectories", "2",
                                         "--hidden", "32", "--eval-trajectories", "6", "--norm-trajectories", "2",
                                         "--batch-size", "64", "--grad-steps", "4"]),
    "ibol": ("ibol.py", ["--env", "Ant", "--linearizer", "checkpoints/ant_linearizer.pt2", "--epochs", "2",
                         "--eval-every", "1", "--num-trajectories", "4", "--num-u-samples", "8",
                         "--num-z-samples", "2", "--eval-trajectories", "16", "--threads", "1"]),
}


def seconds(repo: str, script: str, flags: list, workers: int) -> float:
    """One run of script in repo (its own run directory in a fresh temporary folder), in wall-clock seconds."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, os.path.join(repo, script), *flags, "--workers", str(workers),
               "--run-dir", os.path.join(tmp, "run")]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, env=env, cwd=repo, capture_output=True, text=True)
        dt = time.perf_counter() - t0
    if proc.returncode != 0:
        print(f"worker_start.py: error: {' '.join(cmd)} failed in {repo}: {proc.stderr.strip().splitlines()[-1:]}",
              file=sys.stderr)
        sys.exit(1)
    return dt


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--workers", type=int, default=2, help="worker processes per LinearizedBatch (the default 2)")
    p.add_argument("--against", default=None, metavar="DIR", help="another checkout, timed in turn with this one")
    p.add_argument("--only", nargs="+", default=list(RUNS), metavar="RUN", help=f"a subset of {' '.join(RUNS)}")
    a = p.parse_args(argv)
    unknown = [r for r in a.only if r not in RUNS]
    if unknown:
        p.error(f"unknown run {', '.join(unknown)}; known: {', '.join(RUNS)}")
    if a.rounds < 1 or a.workers < 1:
        p.error("--rounds and --workers must be >= 1")
    if a.against and not os.path.isfile(os.path.join(a.against, "pointenv.py")):
        print(f"worker_start.py: error: --against {a.against}: no pointenv.py there", file=sys.stderr)
        sys.exit(2)
    repos = {"this": REPO, **({"against": a.against} if a.against else {})}
    best = {(r, n): float("inf") for r in repos for n in a.only}
    for _ in range(a.rounds):
        for n in a.only:
            script, flags = RUNS[n]
            for r, repo in repos.items():
                best[r, n] = min(best[r, n], seconds(repo, script, flags, a.workers))
    print(f"wall-clock seconds, the minimum of {a.rounds} rounds, --workers {a.workers}"
          + (f"; against = {a.against}" if a.against else ""))
    print(f"{'run':12s} {'this':>7s}" + (f" {'against':>8s} {'saved':>6s}" if a.against else ""))
    for n in a.only:
        row = f"{n:12s} {best['this', n]:7.2f}"
        if a.against:
            row += f" {best['against', n]:8.2f} {best['against', n] - best['this', n]:6.2f}"
        print(row)


if __name__ == "__main__":
    main()
