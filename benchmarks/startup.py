"""Start-up seconds of every script: the imports a run pays before its first epoch, and once more for its
worker processes (pointenv's forkserver imports the script once; where there is no forkserver, multiprocessing's
spawn imports it anew in every worker: benchmarks/worker_start.py).

    python benchmarks/startup.py [--rounds 5] [--against OTHER_CHECKOUT] [--only metrics.py ibol.py]

Each round runs `python -c "import MODULE"` for every script (and for metrics.py and pointenv.py alone) in a
fresh interpreter, this checkout and, with --against, the other one in turn, so that both meet the same
machine load; the figure is the minimum over the rounds, in seconds.
"""

import argparse
import os
import subprocess
import sys
import time

REPO = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
MODULES = {"metrics.py": ("", "metrics"), "pointenv.py": ("", "pointenv"), "ibol.py": ("", "ibol"),
           "linearizer_sac.py": ("", "linearizer_sac"), "downstream.py": ("", "downstream"),
           "baselines/diayn.py": ("baselines", "diayn"), "baselines/valor.py": ("baselines", "valor"),
           "baselines/dads.py": ("baselines", "dads")}


def seconds(repo: str, folder: str, module: str) -> float:
    """One fresh interpreter importing the module from repo (its folder first on the path, the repo second)."""
    path = os.pathsep.join([os.path.join(repo, folder), repo])
    env = {**{k: v for k, v in os.environ.items() if k != "PYTHONPATH"}, "PYTHONPATH": path}
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", f"import {module}"], env=env, check=True, cwd=repo)
    return time.perf_counter() - t0


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--against", default=None, metavar="DIR", help="another checkout, timed in turn with this one")
    p.add_argument("--only", nargs="+", default=list(MODULES), metavar="FILE", help=f"a subset of {' '.join(MODULES)}")
    a = p.parse_args(argv)
    unknown = [f for f in a.only if f not in MODULES]
    if unknown:
        p.error(f"unknown script {', '.join(unknown)}; known: {', '.join(MODULES)}")
    if a.rounds < 1:
        p.error("--rounds must be >= 1")
    if a.against and not os.path.isfile(os.path.join(a.against, "metrics.py")):
        print(f"startup.py: error: --against {a.against}: no metrics.py there", file=sys.stderr)
        sys.exit(2)
    repos = {"this": REPO, **({"against": a.against} if a.against else {})}
    best = {(r, f): float("inf") for r in repos for f in a.only}
    for _ in range(a.rounds):
        for f in a.only:
            folder, module = MODULES[f]
            for r, repo in repos.items():
                best[r, f] = min(best[r, f], seconds(repo, folder, module))
    print(f"import seconds, the minimum of {a.rounds} rounds" + (f"; against = {a.against}" if a.against else ""))
    print(f"{'script':22s} {'this':>7s}" + (f" {'against':>8s} {'saved':>6s}" if a.against else ""))
    for f in a.only:
        row = f"{f:22s} {best['this', f]:7.2f}"
        if a.against:
            row += f" {best['against', f]:8.2f} {best['against', f] - best['this', f]:6.2f}"
        print(row)


if __name__ == "__main__":
    main()
