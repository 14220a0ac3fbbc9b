"""Reproduce the paper's grids with one command each: many runs of the repo's scripts, one figure.

  python ablation.py ibol        # appendix J, figure 8: IBOL on PointEnv, beta x lambda, plus the no-u row
  python ablation.py baselines   # appendix J, figure 9: DIAYN, DADS, VALOR x alpha {1e1, 1e-1, 1e-3}, auto
  python ablation.py compare     # appendix E, F, I.6: IBOL and the baselines at equal budgets, over seeds
  python ablation.py compare --env Ant   # the same with the '-L' baselines on the shipped linearizer, plus
                                         # appendix G's figure 5 (external returns)
  python ablation.py compare-paper   # the same on Ant at the methods' --paper settings (appendix I.3-I.4),
                                     # 300 epochs of 64 trajectories: the small grid's 3.84 M env steps
  python ablation.py xyo         # appendix I.2, figure 7: DIAYN-, VALOR-, DADS-XYO on the Ant linearizer
  python ablation.py init        # IBOL with PyTorch's or the authors' init ([code]), u shared or per pair
  python ablation.py marginal-u  # IBOL on the Ant linearizer with the marginal's u per pair or shared
  python ablation.py coverage    # appendix H, figure 6: linearizer coverage, reward x l, over seeds
  python ablation.py downstream  # appendix I.5: the meta-controller on every task with each method's skills
                                 # (those of the compare grids' runs), the goal space and random z

Each grid expands into cells, runs of the repo's scripts with the flags of the paper's figure, written to
OUT/NAME (default runs/ablation/GRID/NAME) by --workers local processes, or on a Ray cluster with --ray
(docs/cluster.md). The same command again skips finished cells and resumes interrupted ones from their
checkpoint.pt (one without a checkpoint is moved aside and rerun); Ctrl-C or SIGTERM stops the running cells
at an epoch boundary with a checkpoint. The figure is composed from the cells' outputs at the end;
--compose-only redraws it. --records DIR keeps a small record of each finished cell there, and a cell whose
record matches the arguments its script resolves today is not run again (docs/ablation.md).

The code is split by role in grids/: cells.py (the grids as data), local.py and cluster.py (the executors),
records.py (records and matching), figures.py (the composers).
"""

from __future__ import annotations

import argparse
import functools
import os
import signal
import sys
import threading
import time

import runs as shared_runs
from grids import cells as G
from grids import figures, records
from grids.local import STOP, LocalExecutor, is_finished, lock, pending

fail = functools.partial(shared_runs.fail, "ablation.py")  # fail(msg): one line on stderr, exit status 2


def parse(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("grid", choices=list(G.GRIDS), help="which figure to reproduce")
    p.add_argument("--seeds", type=int, nargs="+", default=None,
                   help="seeds (default: " + "; ".join(f"{k} {' '.join(map(str, g.seeds))}" for k, g in G.GRIDS.items()) + ")")
    p.add_argument("--epochs", type=int, default=None,
                   help="epochs of every cell (default: " + "; ".join(f"{k} {g.epochs}" for k, g in G.GRIDS.items()) + ")")
    p.add_argument("--out", default=None, help="output directory (default runs/ablation/GRID, on a linearizer "
                                               "runs/ablation/GRID_ENV)")
    p.add_argument("--env", default=None, help="the env of the grids that take one: " + "; ".join(
        f"{k} {' or '.join(g.envs)} (default {g.envs[0]})" for k, g in G.GRIDS.items() if g.envs))
    p.add_argument("--methods", nargs="+", default=None, metavar="NAME",
                   help=f"{', '.join(k for k, g in G.GRIDS.items() if g.methods)}: a subset of {' '.join(G.METHODS)}")
    p.add_argument("--tasks", nargs="+", default=None, metavar="TASK",
                   help=f"downstream: a subset of {' '.join(G.DOWNSTREAM_TASKS)}")
    p.add_argument("--skills-from", default=os.path.join("runs", "ablation"), metavar="DIR",
                   help="downstream: the folder holding the compare grids' outputs (compare_Ant, compare_HalfCheetah)")
    p.add_argument("--workers", type=int, default=2, help="cells side by side on the local cores")
    p.add_argument("--threads", type=int, default=1, help="torch threads per cell (and CPUs per cell on Ray)")
    p.add_argument("--extra", default="", help="more flags for every cell, e.g. \"--eval-trajectories 200\"")
    p.add_argument("--records", default=None, metavar="DIR",
                   help="keep each finished cell's record in DIR/NAME and count matching records as finished")
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run the cells on a Ray cluster: auto (the cluster this machine belongs to), local (a "
                        "one-machine cluster started here) or the head's HOST:PORT (docs/cluster.md)")
    p.add_argument("--ray-retries", type=int, default=3,
                   help="--ray: how often a cell whose worker or node was lost starts again from its last checkpoint")
    p.add_argument("--beside", default=None, metavar="DIR",
                   help="compare-paper: runs or records of the same cells at the small preset (records/ant_1200), "
                        "composed beside these per method: GRID_settings.png and .md")
    p.add_argument("--compose-only", action="store_true", help="only redraw the figure from finished cells")
    p.add_argument("--dry-run", action="store_true", help="print the commands and exit")
    return p, p.parse_args(argv)


def grid_cells(a):
    """The cells the arguments ask for (one line and exit 2 for what the grid does not take)."""
    grid = G.GRIDS[a.grid]
    if a.env is not None and not grid.envs:
        fail(f"--env is for the {', '.join(k for k, g in G.GRIDS.items() if g.envs)} grids")
    if a.env is not None and a.env not in grid.envs:
        fail(f"--env {a.env}: no shipped linearizer in checkpoints/ for the {a.grid} grid; known: {', '.join(grid.envs)}")
    env = a.env or (grid.envs[0] if grid.envs else "PointEnv")
    if env != "PointEnv" and not os.path.isfile(os.path.join(G.REPO, G.SHIPPED_LINEARIZERS[env])):
        fail(f"--env {env}: the shipped linearizer {G.SHIPPED_LINEARIZERS[env]} is missing")
    if a.methods and not grid.methods:
        fail(f"--methods is for the {', '.join(k for k, g in G.GRIDS.items() if g.methods)} grids")
    unknown = [m for m in a.methods or () if m not in G.METHODS]
    if unknown:
        fail(f"unknown method {', '.join(unknown)}; known: {', '.join(G.METHODS)}")
    if a.tasks and not grid.tasks:
        fail("--tasks is for the downstream grid")
    unknown = [t for t in a.tasks or () if t not in G.DOWNSTREAM_TASKS]
    if unknown:
        fail(f"unknown task {', '.join(unknown)}; known: {', '.join(G.DOWNSTREAM_TASKS)}")
    if a.beside is not None and (a.grid != "compare-paper" or not os.path.isdir(a.beside)):
        fail(f"--beside {a.beside}: " + ("no such folder" if a.grid == "compare-paper" else
                                          "is for the compare-paper grid"))
    if a.methods == ["IBOL"] and a.grid in ("xyo", "baselines"):
        fail(f"the {a.grid} grid has only the baselines: DIAYN, VALOR, DADS")
    cells = G.cells_of(a.grid, a.seeds, a.epochs, env=env, methods=a.methods,
                       skills_from=os.path.abspath(a.skills_from))
    if a.tasks:  # downstream: only these tasks' cells (the composed figure then has their panels only)
        cells = [c for c in cells if c.row in a.tasks]
    return cells, env


def main(argv=None):
    p, a = parse(argv)
    if (a.epochs is not None and a.epochs < 1) or a.workers < 1 or a.threads < 1 or a.ray_retries < 0:
        p.error("--epochs, --workers and --threads must be >= 1, --ray-retries >= 0")
    cells, env = grid_cells(a)
    extra = a.extra.split()
    out = a.out or os.path.join("runs", "ablation", a.grid if env == "PointEnv" else f"{a.grid}_{env}")
    missing = [c for c in cells if c.needs and not os.path.isfile(c.needs)]
    if missing:  # downstream: skills of a compare grid that has not run (its runs write skill_policy.pt2)
        print(f"{a.grid}: left out {len(missing)} cells whose skills are missing (run `ablation.py compare --env "
              f"ENV` first): {', '.join(c.name for c in missing)}", flush=True)
        cells = [c for c in cells if c not in missing]
    if a.dry_run:
        for c in cells:
            print(" ".join(["python", *c.command(os.path.join(out, c.name), a.threads, extra)]))
        return cells
    executor = None
    if a.ray is not None and not a.compose_only:
        from grids import cluster  # one line and exit 2 when ray is not installed

        executor = cluster.RayExecutor(a.ray, a.ray_retries, fail)
    os.makedirs(out, exist_ok=True)
    held, holder = lock(out)
    if held is None:
        fail(f"another ablation.py (pid {holder}) is running on {out}; wait for it to finish or pick another --out")

    def sync(which, quiet=False):
        try:
            return records.sync(which, out, a.records, a.threads, extra, quiet=quiet)
        except ValueError as e:  # flags that the script refuses (from --extra, say)
            fail(str(e))

    seen = sync(cells)
    if a.records:
        print(records.summary(a.records, seen, cells), flush=True)
    if not a.compose_only:
        todo = pending(cells, out)
        resumed = sum(c.resume for c in todo)
        executor = executor or LocalExecutor(a.workers)
        print(f"{a.grid}: {len(cells)} cells, {len(cells) - len(todo)} already finished, {len(todo)} to run"
              f"{f' ({resumed} from their checkpoints)' if resumed else ''} ({executor.describe()}) -> {out}",
              flush=True)
        if threading.current_thread() is threading.main_thread():
            STOP.install()

        def finished(cell, machine, inputs):  # as soon as a cell ends: its provenance, then its record
            records.write_provenance(os.path.join(out, cell.name), cell, machine, inputs)
            sync([cell], quiet=True)

        t0 = time.time()
        if todo:
            executor.run(todo, os.path.abspath(out), a.threads, extra, finished)
        print(f"{a.grid}: cells took {time.time() - t0:.0f} s", flush=True)
        if STOP.signum is not None:
            print(f"ablation.py: stopped by {signal.Signals(STOP.signum).name}; run the same command again to "
                  "resume", file=sys.stderr)
            sys.exit(128 + STOP.signum)
        failed = [c.name for c in cells if not is_finished(os.path.join(out, c.name), c.epochs)]
        if failed:
            print(f"ablation.py: {len(failed)} cells did not finish: {', '.join(failed)}", file=sys.stderr)
    path = figures.compose(a.grid, cells, out)
    print(f"composed {path}" if path else "nothing to compose yet")
    if a.beside:  # the small preset (--beside) and --paper (these cells) per method
        both = figures.compose_settings(cells, {"small preset": a.beside, "--paper": out},
                                        os.path.join(out, f"{a.grid}_settings.png"))
        print(f"composed {both}" if both else f"--beside {a.beside}: no curve of these cells to compose")
    return cells


if __name__ == "__main__":
    main()
