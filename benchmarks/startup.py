"""Start-up seconds: the imports a run pays before its first epoch, and the worker processes it starts.

    python benchmarks/startup.py [--rounds 5] [--against OTHER_CHECKOUT] [--only metrics.py ibol.py]
    python benchmarks/startup.py --rounds 2 --only run:linearizer run:ibol [--workers 2] [--against DIR]
    python benchmarks/startup.py --rounds 2 --only tests:test_ibol.py tests:test_checkpoints.py [--against DIR]

A script name (metrics.py, ibol.py, ...) times `python -c "import MODULE"` in a fresh interpreter. A run:NAME
times a tiny MuJoCo run end to end (a few epochs and trajectories, an evaluation every epoch or two), whose time
is mostly starting the `pointenv.LinearizedBatch` workers of its rollouts and of each evaluation (two batches):
pointenv's forkserver imports the script once per run, where multiprocessing's spawn imported it anew in every
worker of every batch. Each round times every item in this checkout and, with --against, in the other one in
turn, so that both meet the same machine load; the figure is the minimum over the rounds, in seconds. Use
--against with the parent commit for a before/after pair.

A tests:FILE times `python -m pytest -q -n 0 tests/FILE` in one process (tests:FILE::TEST: one test of it);
most tests run a script as a user would, and each such run used to pay the imports above in a new interpreter.
tests/conftest.py's `run` now forks each from one warm interpreter that imported torch and the rest once
(tests/warm_start.py); a checkout without it (the parent commit, or IBOL_TESTS_COLD=1) starts each script cold.
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time

REPO = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
MODULES = {"metrics.py": ("", "metrics"), "pointenv.py": ("", "pointenv"), "ibol.py": ("", "ibol"),
           "linearizer_sac.py": ("", "linearizer_sac"), "downstream.py": ("", "downstream"),
           "baselines/diayn.py": ("baselines", "diayn"), "baselines/valor.py": ("baselines", "valor"),
           "baselines/dads.py": ("baselines", "dads")}
# run:NAME: (script, its flags)
RUNS = {
    "run:linearizer": ("linearizer_sac.py", ["--env", "Ant", "--epochs", "4", "--eval-every", "2", "--trajectories",
                                             "2", "--hidden", "32", "--eval-trajectories", "6", "--norm-trajectories",
                                             "2", "--batch-size", "64", "--grad-steps", "4"]),
    "run:ibol": ("ibol.py", ["--env", "Ant", "--linearizer", "checkpoints/ant_linearizer.pt2", "--epochs", "2",
                             "--eval-every", "1", "--num-trajectories", "4", "--num-u-samples", "8",
                             "--num-z-samples", "2", "--eval-trajectories", "16", "--threads", "1"]),
}


def clean_env(**extra) -> dict:
    """This process's environment without PYTHONPATH (each item sets its own path) and without pytest-xdist's
    variables (if the benchmark itself runs under pytest), plus `extra`."""
    env = {k: v for k, v in os.environ.items()
           if k != "PYTHONPATH" and not k.startswith(("PYTEST_XDIST", "PYTEST_CURRENT"))}
    return {**env, **extra}


def timed(cmd: list, repo: str, env: dict, report: str = "stderr") -> float:
    """Wall-clock seconds of cmd run in repo; on failure one line (the last of its stdout or stderr), exit 1."""
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, cwd=repo, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if proc.returncode != 0:
        last = (getattr(proc, report).strip().splitlines() or [""])[-1]
        print(f"startup.py: error: {' '.join(cmd)} failed in {repo}: {last}", file=sys.stderr)
        sys.exit(1)
    return dt


def import_seconds(repo: str, folder: str, module: str) -> float:
    """One fresh interpreter importing the module from repo (its folder first on the path, the repo second)."""
    path = os.pathsep.join([os.path.join(repo, folder), repo])
    return timed([sys.executable, "-c", f"import {module}"], repo, clean_env(PYTHONPATH=path))


def run_seconds(repo: str, script: str, flags: list, workers: int) -> float:
    """One tiny run of script in repo (its run directory in a fresh temporary folder), in wall-clock seconds."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, os.path.join(repo, script), *flags, "--workers", str(workers),
               "--run-dir", os.path.join(tmp, "run")]
        return timed(cmd, repo, clean_env())


def tests_seconds(repo: str, test_file: str) -> float:
    """One pytest process running tests/test_file (or a node id FILE::TEST) of repo, in wall-clock seconds."""
    cmd = [sys.executable, "-m", "pytest", "-q", "-n", "0", "-p", "no:cacheprovider", os.path.join("tests", test_file)]
    return timed(cmd, repo, clean_env(), "stdout")  # pytest's summary line is its last line of stdout


def item_seconds(repo: str, item: str, workers: int) -> float:
    """The seconds of one item (an import, a run:NAME or a tests:FILE) in repo."""
    if item in MODULES:
        return import_seconds(repo, *MODULES[item])
    if item in RUNS:
        return run_seconds(repo, *RUNS[item], workers)
    return tests_seconds(repo, item.removeprefix("tests:"))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--against", default=None, metavar="DIR", help="another checkout, timed in turn with this one")
    p.add_argument("--only", nargs="+", default=list(MODULES), metavar="ITEM",
                   help=f"a subset of {' '.join([*MODULES, *RUNS])}, tests:FILE and tests:FILE::TEST "
                        "(default: the imports)")
    p.add_argument("--workers", type=int, default=2, help="the runs' LinearizedBatch workers (their default 2)")
    a = p.parse_args(argv)
    tests = sorted(f for f in os.listdir(os.path.join(REPO, "tests")) if f.startswith("test_") and f.endswith(".py"))
    unknown = [f for f in a.only if f not in MODULES and f not in RUNS
               and not (f.startswith("tests:") and f.removeprefix("tests:").split("::")[0] in tests)]
    if unknown:
        p.error(f"unknown item {', '.join(unknown)}; known: {', '.join([*MODULES, *RUNS])}, tests:FILE for a FILE "
                f"of tests/ ({', '.join(tests)}), or tests:FILE::TEST for one test")
    if a.rounds < 1 or a.workers < 1:
        p.error("--rounds and --workers must be >= 1")
    if a.against and not os.path.isfile(os.path.join(a.against, "metrics.py")):
        print(f"startup.py: error: --against {a.against}: no metrics.py there", file=sys.stderr)
        sys.exit(2)
    repos = {"this": REPO, **({"against": a.against} if a.against else {})}
    best = {(r, f): float("inf") for r in repos for f in a.only}
    for _ in range(a.rounds):
        for f in a.only:
            for r, repo in repos.items():
                best[r, f] = min(best[r, f], item_seconds(repo, f, a.workers))
    print(f"seconds (imports; runs: wall-clock at --workers {a.workers}; tests: wall-clock), the minimum of "
          f"{a.rounds} rounds"
          + (f"; against = {a.against}" if a.against else ""))
    w = max(30, *map(len, a.only))
    print(f"{'item':{w}s} {'this':>7s}" + (f" {'against':>8s} {'saved':>6s}" if a.against else ""))
    for f in a.only:
        row = f"{f:{w}s} {best['this', f]:7.2f}"
        if a.against:
            row += f" {best['against', f]:8.2f} {best['against', f] - best['this', f]:6.2f}"
        print(row)


if __name__ == "__main__":
    main()
