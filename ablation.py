"""Reproduce the paper's grids with one command each: many runs of the repo's scripts, one figure.

  python ablation.py ibol        # appendix J, figure 8: IBOL on PointEnv, beta x lambda, plus the no-u row
  python ablation.py baselines   # appendix J, figure 9: DIAYN, DADS, VALOR x alpha {1e1, 1e-1, 1e-3}, auto
  python ablation.py compare     # appendix E, F, I.6: IBOL and the baselines at equal budgets, over seeds
  python ablation.py compare --env Ant   # the same with the '-L' baselines on the shipped linearizer, plus
                                         # appendix G's figure 5 (external returns)
  python ablation.py xyo         # appendix I.2, figure 7: DIAYN-, VALOR-, DADS-XYO on the Ant linearizer
  python ablation.py init        # IBOL with PyTorch's or the authors' init ([code]), u shared or per pair
  python ablation.py marginal-u  # IBOL on the Ant linearizer with the marginal's u per pair or shared
  python ablation.py coverage    # appendix H, figure 6: linearizer coverage, reward x l, over seeds
  python ablation.py downstream  # appendix I.5: the meta-controller on every task with each method's skills
                                 # (those of the compare grids' runs), the goal space and random z

Each grid expands into runs of the repo's scripts with the flags of the paper's figure, written to
OUT/NAME (default runs/ablation/GRID/NAME) by --workers local processes. The same command again skips
finished runs and resumes interrupted ones from their checkpoint.pt (one without a checkpoint is moved
aside and rerun); Ctrl-C or SIGTERM stops the running runs at an epoch boundary with a checkpoint. The
figure is composed from the runs' outputs at the end; --compose-only redraws it. --records DIR keeps a small
record of each finished run there, and a recorded run is not run again (docs/ablation.md).
"""

from __future__ import annotations

import argparse
import fcntl
import functools
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Optional

import numpy as np

import metrics
import runs as shared_runs  # `runs` names a grid's list of runs in this file

REPO = os.path.dirname(os.path.abspath(__file__))
fail = functools.partial(shared_runs.fail, "ablation.py")  # fail(msg): one line on stderr, exit status 2


@dataclass
class Run:
    name: str  # the run directory's name inside the grid's output directory
    script: str  # relative to the repo
    args: list[str]
    epochs: int  # passed explicitly, so that a finished run can be recognized
    row: str = ""  # where the run sits in the composed figure
    col: str = ""
    group: str = ""  # compare: the method; coverage: the reward and l
    resume: bool = False  # continue from run_dir/checkpoint.pt (with the args saved in it)
    cost: float = 1.0  # relative seconds per epoch: the local runner starts the costliest runs first
    needs: Optional[str] = None  # a file the run reads that another grid makes (downstream: the skills)

    def command(self, run_dir: str, threads: int, extra=()) -> list[str]:
        if self.resume:
            return [self.script, "--resume", os.path.join(run_dir, "checkpoint.pt"), "--epochs", str(self.epochs)]
        return [self.script, *self.args, *extra, "--epochs", str(self.epochs), "--threads", str(threads),
                "--run-dir", run_dir]


# ----------------------------------------------------------------------------------------------------
# grids
def fmt(x: float) -> str:
    return "0" if x == 0 else f"{x:g}"


def ibol_grid(seeds, epochs=None):
    """Figure 8: rows lambda in {1.5, 0.45, 0.15} and the no-u row, columns beta in {2.25e-1, 2.25e-3, 0};
    ibol.py's default 800 epochs (12 runs; appendix J trains 5e3)."""
    epochs = epochs or 800
    runs = []
    for seed in seeds:
        for beta in (2.25e-1, 2.25e-3, 0.0):
            for lam in (1.5, 0.45, 0.15):
                runs.append(Run(f"ibol_beta{fmt(beta)}_lam{fmt(lam)}_s{seed}", "ibol.py",
                                ["--env", "PointEnv", "--beta", str(beta), "--lam", str(lam), "--seed", str(seed)],
                                epochs, row=f"lambda = {fmt(lam)}", col=f"beta = {fmt(beta)}"))
            runs.append(Run(f"ibol_beta{fmt(beta)}_no-u_s{seed}", "ibol.py",
                            ["--env", "PointEnv", "--beta", str(beta), "--no-u", "--seed", str(seed)],
                            epochs, row="no u (LSTM pi_s)", col=f"beta = {fmt(beta)}"))
    return runs


BASELINE_EPOCHS = {"diayn": 500, "dads": 500, "valor": 2000}  # the scripts' PointEnv defaults


def baselines_grid(seeds, epochs=None):
    """Figure 9: rows DIAYN, DADS, VALOR; columns alpha in {1e1, 1e-1, 1e-3} (fixed) and automatic."""
    runs = []
    for seed in seeds:
        for algo in ("diayn", "dads", "valor"):
            n = epochs or BASELINE_EPOCHS[algo]
            for alpha in (10.0, 0.1, 0.001):
                fixed = ["--no-autotune"] if algo != "valor" else []  # DIAYN and DADS tune alpha by default
                runs.append(Run(f"{algo}_alpha{fmt(alpha)}_s{seed}", f"baselines/{algo}.py",
                                ["--env", "PointEnv", "--alpha", str(alpha), *fixed, "--seed", str(seed)],
                                n, row=algo.upper(), col=f"alpha = {fmt(alpha)}"))
            if algo != "valor":  # VALOR is trained by VPG: no automatic entropy (appendix J)
                runs.append(Run(f"{algo}_alpha-auto_s{seed}", f"baselines/{algo}.py",
                                ["--env", "PointEnv", "--autotune", "--alpha", "0.1", "--seed", str(seed)],
                                n, row=algo.upper(), col="alpha auto (init 0.1)"))
    return runs


COMPARE_EPOCHS = 500  # 1.6 M env steps (docs/ablation.md: the wall-clock of every run)
CURVE_POINTS = 10  # evaluations per run in the compare grid: the learning curves
METHODS = {"IBOL": "ibol.py", "DIAYN": "baselines/diayn.py", "VALOR": "baselines/valor.py", "DADS": "baselines/dads.py"}
SHIPPED_LINEARIZERS = {"Ant": "checkpoints/ant_linearizer.pt2", "HalfCheetah": "checkpoints/halfcheetah_linearizer.pt2",
                       "Hopper": "checkpoints/hopper_linearizer.pt2"}
# The MuJoCo grid's budget is what two cores give in 90 minutes: 300 epochs x 16 trajectories x 200 env steps
# = 0.96 M env steps per run; an evaluation (2049 rollouts, 0.41 M env steps) costs as much as 130 epochs of
# VALOR's training, so a run is evaluated every 150 epochs (0.48 M env steps): 2 points at 300 epochs, 8 at
# the 1200 of issue 33 (docs/ablation.md).
MUJOCO_COMPARE_EPOCHS = 300
MUJOCO_EVAL_EVERY = 150
# relative seconds per epoch on the Ant linearizer (charts/SPS, docs/ablation.md): the longest runs start first
MUJOCO_COST = {"IBOL": 1.2, "DIAYN": 2.9, "VALOR": 1.6, "DADS": 3.45}


def compare_grid(seeds, epochs=None, env="PointEnv", methods=None):
    """IBOL and the three baselines at the same epochs and hence the same env steps, each evaluated several
    times for the learning curves. PointEnv: the PointEnv defaults (64 trajectories x 50 steps per epoch),
    COMPARE_EPOCHS. Ant, HalfCheetah: IBOL and the '-L' baselines on the shipped linearizer, each at its
    small MuJoCo preset (16 trajectories x 20 macro steps of 10 per epoch), MUJOCO_COMPARE_EPOCHS, one
    LinearizedBatch worker per run."""
    mujoco = env != "PointEnv"
    epochs = epochs or (MUJOCO_COMPARE_EPOCHS if mujoco else COMPARE_EPOCHS)
    every = str(min(MUJOCO_EVAL_EVERY, epochs) if mujoco else max(epochs // CURVE_POINTS, 1))
    extra = ["--linearizer", SHIPPED_LINEARIZERS[env], "--workers", "1"] if mujoco else []  # runs start in REPO
    prefix = f"{env.lower()}_" if mujoco else ""
    return [Run(f"{prefix}{m.lower()}_s{seed}", METHODS[m], ["--env", env, *extra, "--seed", str(seed),
                                                             "--eval-every", every],
                epochs, group=m, row=f"seed {seed}", col=m if m == "IBOL" else f"{m}-L" if mujoco else m,
                cost=MUJOCO_COST[m] if mujoco else 1.0)
            for seed in seeds for m in (methods or METHODS)]


def xyo_grid(seeds, epochs=None, env="Ant", methods=None):
    """Appendix I.2, figure 7: DIAYN-XYO, VALOR-XYO and DADS-XYO on the shipped linearizer (--xyo: the x-y
    prior; the location dims hidden from the policy and given alone to the discriminator, decoder or skill
    dynamics), at the compare grid's epochs and evaluations."""
    runs = compare_grid(seeds, epochs, env=env, methods=[m for m in (methods or METHODS) if m != "IBOL"])
    for r in runs:
        r.name, r.col = r.name.replace("_s", "_xyo_s", 1), f"{r.group}-XYO"
        r.args = [*r.args, "--xyo"]
    return runs


INIT_VARIANTS = {"torch init, shared u": ["--init", "torch", "--marginal-u", "shared"],  # this repo before
                 "authors' init, shared u": ["--init", "authors", "--marginal-u", "shared"],
                 "authors' init, u per pair": ["--init", "authors", "--marginal-u", "pair"]}  # the code's


# issue 31 on the shipped linearizer, at the small MuJoCo preset: where the x10 goes, and the authors' normalizer
MUJOCO_INIT_VARIANTS = {"x10 on the output Linear, batch EMA": ["--encoder-scale-layer", "output"],
                        "x10 on the last hidden Linear": ["--encoder-scale-layer", "hidden"],
                        "x10 hidden, per-worker EMA": ["--encoder-scale-layer", "hidden", "--obs-norm", "ema-step"]}


def init_grid(seeds, epochs=None, env="PointEnv", methods=None):
    """IBOL on PointEnv with PyTorch's and the authors' initialization, and the marginal's u shared or drawn
    per (s, g) pair as the authors' code does: learning curves over seeds (600 epochs, evaluated every 100).
    --env Ant or HalfCheetah: MUJOCO_INIT_VARIANTS at the small preset (1000 epochs, evaluated every 250)."""
    mujoco = env != "PointEnv"
    epochs = epochs or (1000 if mujoco else 600)
    every = str(max(epochs // (4 if mujoco else 6), 1))
    # issue 31 ran before the small MuJoCo preset shared u (issue 33): its runs keep u per pair
    extra = ["--linearizer", SHIPPED_LINEARIZERS[env], "--workers", "1", "--marginal-u", "pair"] if mujoco else []
    return [Run(f"{env.lower() + '_' if mujoco else ''}ibol_{'_'.join(flags[1::2])}_s{seed}", "ibol.py",
                ["--env", env, *extra, "--seed", str(seed), "--eval-every", every, *flags], epochs, group=name)
            for seed in seeds for name, flags in (MUJOCO_INIT_VARIANTS if mujoco else INIT_VARIANTS).items()]


# issue 33: the marginal's u drawn per (s, g) pair (the authors' code) or shared by the batch (the small
# MuJoCo preset's default since this grid), on the shipped linearizer at the small MuJoCo preset
MARGINAL_U_EPOCHS = 1200  # 3.84 M env steps, evaluated every MUJOCO_EVAL_EVERY


def marginal_u_grid(seeds, epochs=None, env="Ant", methods=None):
    """IBOL alone with u per pair and u shared, at the compare grid's MuJoCo settings, MARGINAL_U_EPOCHS. The
    u-shared runs (the preset's default) are the compare grid's IBOL runs (same names and flags), so a compare
    grid with the same --out or --records and --epochs takes them as finished."""
    pair = compare_grid(seeds, epochs or MARGINAL_U_EPOCHS, env=env, methods=["IBOL"])
    shared = compare_grid(seeds, epochs or MARGINAL_U_EPOCHS, env=env, methods=["IBOL"])
    for r in pair:
        r.name, r.args = r.name.replace("ibol_", "ibol_u-pair_", 1), [*r.args, "--marginal-u", "pair"]
        r.group = r.col = "u per pair"
    for r in shared:
        r.group = r.col = "u shared (the default)"
    return [r for two in zip(pair, shared) for r in two]


def coverage_grid(seeds, epochs=None, env="Ant"):
    """Figure 6: linearizer coverage for the inner-product and Euclidean rewards and l in {1, 10, 100}."""
    runs = []
    for seed in seeds:
        for reward in ("inner", "euclidean"):
            for l in (1, 10, 100):
                runs.append(Run(f"lin_{reward}_l{l}_s{seed}", "linearizer_sac.py",
                                ["--env", env, "--reward", reward, "--macro-step", str(l), "--seed", str(seed)],
                                epochs or 800, group=f"{reward}\nl = {l}"))
    return runs


DOWNSTREAM_TASKS = {"AntGoal": "Ant", "AntMultiGoals": "Ant", "CheetahGoal": "HalfCheetah"}  # downstream.TASKS


def downstream_grid(seeds, epochs=None, skills_from="runs/ablation"):
    """Appendix I.5: every task x {IBOL, DIAYN-L, VALOR-L, DADS-L, goal space, random z} x seeds, at
    downstream.py's default budget, one worker each. Seed s runs on the skills of the compare grid's seed-s
    run of the task's env (SKILLS_FROM/compare_ENV/ENV_METHOD_sS/skill_policy.pt2); `random` draws z for
    IBOL's skills. Runs whose skills do not exist yet are left out (the caller says which)."""
    runs = []
    for seed in seeds:
        for task, env in DOWNSTREAM_TASKS.items():
            for m in (*METHODS, "goal", "random"):
                method = "IBOL" if m == "random" else m
                skills = os.path.join(skills_from, f"compare_{env}", f"{env.lower()}_{method.lower()}_s{seed}",
                                      "skill_policy.pt2")
                args = ["--task", task, "--linearizer", SHIPPED_LINEARIZERS[env], "--workers", "1",
                        "--seed", str(seed), *([] if m == "goal" else ["--skills", skills]),
                        *(["--controller", m] if m in ("goal", "random") else [])]
                col = {"goal": "goal space", "random": "random z (IBOL's skills)", "IBOL": "IBOL"}.get(m, f"{m}-L")
                runs.append(Run(f"{task.lower()}_{m.lower()}_s{seed}", "downstream.py", args,
                                epochs or DOWNSTREAM_EPOCHS, group=col, row=task, col=col,
                                needs=None if m == "goal" else skills))
    return runs


DOWNSTREAM_EPOCHS = 500  # downstream.py's small default


GRIDS = {"ibol": (ibol_grid, (1,)), "baselines": (baselines_grid, (1,)), "compare": (compare_grid, (1, 2, 3)),
         "xyo": (xyo_grid, (1,)),
         "init": (init_grid, (1, 2, 3)), "marginal-u": (marginal_u_grid, (1, 2, 3)),
         "coverage": (coverage_grid, (1, 2, 3, 4)),
         "downstream": (downstream_grid, (1, 2))}


# ----------------------------------------------------------------------------------------------------
# running
def is_finished(run_dir: str, epochs: int) -> bool:
    """A run is finished when its metrics.json is that of the last epoch."""
    return metrics.metrics_epoch(run_dir) == epochs


def checkpoint_epoch(run_dir: str):
    """The epoch of the run's checkpoint.pt, or None (no checkpoint, or one that cannot be read)."""
    try:
        import torch

        # mmap: only the pages holding "epoch" are read, not a linearizer's 280 MB replay buffer
        return int(torch.load(os.path.join(run_dir, "checkpoint.pt"), map_location="cpu", weights_only=True,
                              mmap=True)["epoch"])
    except Exception:
        return None


def pending(runs, out: str):
    """The runs still to do. An interrupted run whose checkpoint is before its last epoch resumes from it;
    other unfinished directories are moved aside (never deleted, never overwritten)."""
    todo = []
    for r in runs:
        d = os.path.join(out, r.name)
        if is_finished(d, r.epochs):
            continue
        epoch = checkpoint_epoch(d) if os.path.isdir(d) else None
        r.resume = epoch is not None and epoch < r.epochs
        if os.path.exists(d) and not r.resume:
            os.replace(d, f"{d}.interrupted-{int(time.time())}")
        todo.append(r)
    return todo


def sync_records(runs, out: str, records: str, extra=()):
    """--records DIR: a finished run leaves its record in DIR/NAME (metrics.write_record, and command.json: the
    grid's flags it ran with), and a run whose record there has the same flags counts as finished: the record
    is copied into OUT/NAME (an unfinished directory moved aside), so the grid runs only what no record holds
    and composes from runs and records alike. A run directory carries command.json too, and one whose flags are
    no longer the grid's (a copy of a record since changed, say) is moved aside rather than composed."""
    for r in runs:
        d, rec = os.path.join(out, r.name), os.path.join(records, r.name)
        command = {"script": r.script, "args": r.args, "epochs": r.epochs, "extra": list(extra)}
        if metrics.load_json(os.path.join(d, "command.json")) not in (None, command):
            os.replace(d, f"{d}.stale-{int(time.time())}")
        recorded = metrics.load_json(os.path.join(rec, "command.json")) == command and is_finished(rec, r.epochs)
        if is_finished(d, r.epochs) and not recorded:
            metrics.write_record(d, rec)
            for where in (rec, d):
                with open(os.path.join(where, "command.json"), "w") as f:
                    json.dump(command, f, indent=1)
        elif recorded and not is_finished(d, r.epochs):
            if os.path.exists(d):
                os.replace(d, f"{d}.interrupted-{int(time.time())}")
            shutil.copytree(rec, d)


class Stop:
    """Ctrl-C / SIGTERM: no new run starts, and the signal is passed on once to every running run, which
    then stops at its next epoch boundary with a checkpoint. The runs sit in their own sessions, so a
    terminal's Ctrl-C reaches them only this way (once, not twice: a second signal stops a run at once)."""

    def __init__(self):
        self.signum, self.procs, self.lock = None, set(), threading.Lock()

    def install(self):
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, self.on_signal)

    def on_signal(self, signum, frame):
        if self.signum is not None:
            return
        self.signum = signum
        os.write(2, f"\nablation.py: {signal.Signals(signum).name}: the running runs stop at their next epoch "
                    "boundary with a checkpoint; the same command resumes them\n".encode())
        with self.lock:
            for p in self.procs:
                p.send_signal(signum)


STOP = Stop()


def run_one_local(run: Run, out: str, threads: int, extra) -> tuple[str, int, float]:
    t0 = time.time()
    if STOP.signum is not None:
        return run.name, None, 0.0
    cmd = run.command(os.path.join(out, run.name), threads, extra)
    with open(os.path.join(out, f"{run.name}.log"), "a" if run.resume else "w") as log:
        with STOP.lock:
            proc = subprocess.Popen([sys.executable, os.path.join(REPO, cmd[0]), *cmd[1:]], stdout=log, stderr=log,
                                    cwd=REPO, start_new_session=True)
            STOP.procs.add(proc)
            if STOP.signum is not None:  # the signal came while this run was starting
                proc.send_signal(STOP.signum)
        proc.wait()
        with STOP.lock:
            STOP.procs.discard(proc)
    if proc.returncode == 0:
        write_machine(os.path.join(out, run.name))
    return run.name, proc.returncode, time.time() - t0


def write_machine(run_dir: str):
    """machine.json: the CPU kind of the machine that finished the run. Seeds reproduce bit for bit only within
    one kind (AVX2 and AVX512 give different float32 round-off), so a record that outlives its machine says
    which kind made it; a run resumes from a checkpoint only on the machine that wrote it."""
    import torch

    with open(os.path.join(run_dir, "machine.json"), "w") as f:
        json.dump({"cpu_capability": torch.backends.cpu.get_cpu_capability(), "torch": torch.__version__,
                   "finished": time.strftime("%Y-%m-%d")}, f, indent=1)


def status(name: str, rc) -> str:
    if rc == 0:
        return "done"
    if rc is None:
        return "not started (stopping)"
    if rc in (130, 143):
        return f"stopped with a checkpoint (exit {rc}); the same command resumes it"
    return f"FAILED (exit {rc}, see {name}.log)"


def run_local(runs, out: str, workers: int, threads: int, extra=(), records=None):
    """Run the runs, `workers` at a time. With --records, a run's record is written as soon as it finishes,
    before its worker starts the next run: a grid that loses its machine keeps every run it finished."""
    runs = sorted(runs, key=lambda r: -r.cost * r.epochs)  # longest first: the grid ends sooner on few cores

    def one(r):
        name, rc, secs = run_one_local(r, out, threads, extra)
        if records and rc == 0:
            sync_records([r], out, records, extra)
        return r, rc, secs

    with ThreadPoolExecutor(workers) as pool:  # each thread waits on one subprocess
        for f in as_completed([pool.submit(one, r) for r in runs]):  # reported as they end, not in order
            r, rc, secs = f.result()
            print(f"  {r.name}: {status(r.name, rc)}{'' if rc is None else f' in {secs:.0f} s'}"
                  f"{' (resumed)' if r.resume else ''}", flush=True)


# ----------------------------------------------------------------------------------------------------
# composing the figures
def subplots(*grid, figsize, **kwargs):
    """(figure, axes) as pyplot.subplots gives them, on a Figure outside pyplot: no display, nothing to close;
    matplotlib is imported only to compose a figure."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    return fig, fig.subplots(*grid, **kwargs)


def save(fig, path: str, dpi: int = 100):
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)


def compose_traces(runs, out: str, title: str, path: str):
    """A grid of x-y traces laid out like the paper's figure: one panel per (row, column)."""
    rows, cols = list(dict.fromkeys(r.row for r in runs)), list(dict.fromkeys(r.col for r in runs))
    fig, axes = subplots(len(rows), len(cols), squeeze=False, figsize=(3 * len(cols), 3 * len(rows)))
    for ax in axes.flat:
        ax.set_axis_off()
    for r in runs:
        ax = axes[rows.index(r.row), cols.index(r.col)]
        ax.set_axis_on()
        loaded = metrics.load_run(os.path.join(out, r.name))
        if loaded is None or "traces" not in loaded[0]:
            ax.text(0.5, 0.5, "not run", ha="center", va="center", transform=ax.transAxes)
            ax.set(xticks=[], yticks=[])
            continue
        samples, m = loaded
        two_d = metrics.draw_traces(ax, samples["traces"], samples["z_fixed"], lw=0.9, ms=2)
        if m.get("low_bias_ranges") == "fixed":  # PointEnv: the reachable square, the same in every panel
            lim = samples["s_low_range"]
            ax.set(xlim=tuple(lim[0]), ylim=tuple(lim[1]), xticks=[], yticks=[], aspect="equal")
        elif two_d:
            ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"low-bias I {m['low_bias']['mi']:.2f}", fontsize=8)
    for i, row in enumerate(rows):
        axes[i, 0].set_ylabel(row, fontsize=9)
    for j, col in enumerate(cols):
        axes[0, j].set_title(f"{col}\n{axes[0, j].get_title()}", fontsize=9)
    fig.suptitle(title, fontsize=10)
    save(fig, path, dpi=90)
    return path


def compose_table(runs, out: str, path: str):
    """The table beside a traces grid, one line per run: the low-bias I(Z;S_T), SEPIN@1 and WSEPIN (B = 8,
    N = 20000 on PointEnv, each with its chance level: z permuted), the std of the 2000 prior skills' S_T per
    location dim, the low-bias I at every evaluation of the run's curve, its training seconds and the CPU kind
    of its machine.json."""
    lines = ["| row | column | low-bias I (chance) | low-bias SEPIN@1 (chance) | low-bias WSEPIN (chance) | "
             "std of S_T | low-bias I at each evaluation (epoch: I) | training s | CPU |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in runs:
        d = os.path.join(out, r.name)
        loaded = metrics.load_run(d)
        if loaded is None:
            lines.append(f"| {r.row} | {r.col} | not run | | | | | | |")
            continue
        samples, m = loaded
        lb = m["low_bias"]
        std = ", ".join(f"{v:.2f}" for v in np.asarray(samples["s"]).std(0))
        points = metrics.load_curve(d)
        curve = ", ".join(f"{p['epoch']}: {p['low_bias_mi']:.3f}" for p in points)
        seconds = f"{points[-1]['train_seconds']:.0f}" if points and "train_seconds" in points[-1] else ""
        cpu = (metrics.load_json(os.path.join(d, "machine.json")) or {}).get("cpu_capability", "not recorded")
        show = lambda k: (f"{lb[k]:.3f} ({lb['chance'][k]:.3f})" if np.isfinite(lb[k])
                          else "undefined (I = 0)")  # WSEPIN weighs by I(z_i; S), which a collapsed run lacks
        lines.append(f"| {r.row} | {r.col} | {show('mi')} | {show('sepin@1')} | {show('wsepin')} | ({std}) | {curve} | {seconds} | {cpu} |")
    with open(path, "w") as f:
        f.write("Per run: the low-bias figures (B = 8; PointEnv: N = 20000 over fixed ranges, MuJoCo: the 2000 "
                "prior skills over the min-max of S_T) with their chance levels (z permuted), the std of S_T "
                "over the 2000 prior skills, the learning curve, the training seconds (evaluations excluded, summed "
                "over restarts) and the CPU kind of the machine that finished the run.\n\n" + "\n".join(lines) + "\n")
    return path


def n_seeds(n: int) -> str:
    return f"{n} seed" + ("s" if n != 1 else "")  # a legend's count: '1 seed', '2 seeds'


def compose_curves(runs, out: str, path: str):
    """Learning curves: the low-bias I(Z;S_T) of every method against env steps and against training
    wall-clock (evaluations excluded), mean over seeds with the seeds' range shaded, chance dotted; where the
    curves carry them (MuJoCo, issue 33), the 1 m x 1 m cells the prior skills visit and their mean external
    return against env steps as well. The same numbers, mean ± std over seeds, go into a table beside it."""
    label = {r.group: r.col or r.group for r in runs}  # the column names: DIAYN-L on a linearizer
    data = {}  # method -> per-seed arrays of each quantity at the evaluations all its seeds have
    for method in dict.fromkeys(r.group for r in runs):
        curves = [c for c in (metrics.load_curve(os.path.join(out, r.name)) for r in runs if r.group == method) if c]
        n = min((len(c) for c in curves), default=0)
        if n == 0:
            continue

        def get(key, scale=1.0):  # (seeds, n); NaN where a point lacks the key (curves from before it)
            return np.array([[np.nan if p.get(key) is None else p[key] / scale for p in c[:n]] for c in curves])
        data[method] = dict(points=[(p["epoch"], p["env_steps"]) for p in curves[0][:n]], seeds=len(curves),
                            mi=get("low_bias_mi"), chance=get("low_bias_chance").mean(0),
                            steps=get("env_steps", 1e6).mean(0),
                            minutes=np.nan_to_num(get("train_seconds", 60.0)).mean(0),
                            cells=get("visited_cells_1m"), ret=get("external_return"))
    if not data:
        return None
    has = lambda key: any(np.isfinite(d[key]).any() and np.nanmax(np.abs(d[key])) > 0 for d in data.values())
    extra = [(k, name) for k, name in (("cells", "1 m x 1 m cells visited (2000 prior skills)"),
                                       ("ret", "external return of the prior skills (mean)")) if has(k)]
    rows = 2 if extra else 1  # the MuJoCo quantities on a second row
    fig, axes = subplots(rows, 2, squeeze=False, figsize=(11, 4 * rows))
    axes = axes.flatten()
    if len(extra) == 1:
        axes[3].set_axis_off()
    for i, (method, d) in enumerate(data.items()):
        color, legend = f"C{i % 10}", f"{label[method]} ({n_seeds(d['seeds'])})"
        for ax, x, key in ((axes[0], d["steps"], "mi"), (axes[1], d["minutes"], "mi"),
                           *((axes[2 + j], d["steps"], k) for j, (k, _) in enumerate(extra))):
            y = d[key]
            ok = np.isfinite(y).all(0)
            if not ok.any():
                continue
            ax.plot(x[ok], y[:, ok].mean(0), "o-", color=color, ms=3, label=legend)
            ax.fill_between(x[ok], y[:, ok].min(0), y[:, ok].max(0), color=color, alpha=0.2)
            if key == "mi":
                ax.plot(x, d["chance"], ":", color=color)
    axes[0].set(xlabel="env steps (millions)", ylabel="low-bias I(Z; S_T), nats")
    axes[1].set(xlabel="training wall-clock, minutes (evaluations excluded)")
    for j, (_, name) in enumerate(extra):
        axes[2 + j].set(xlabel="env steps (millions)", ylabel=name)
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("learning curves: low-bias I (B = 8; PointEnv: fixed ranges, MuJoCo: min-max of S_T), mean over "
                 "seeds, shaded min-max; dotted: chance (z permuted)", fontsize=9)
    save(fig, path)

    def table(title, cell):
        points = sorted({p for d in data.values() for p in d["points"]})
        lines = [title, "", "| epoch | env steps | " + " | ".join(label[m] for m in data) + " |",
                 "|---|---|" + "---|" * len(data)]
        for p in points:
            row = [cell(d, d["points"].index(p)) if p in d["points"] else "" for d in data.values()]
            lines.append(f"| {p[0]} | {p[1]} | " + " | ".join(row) + " |")
        return "\n".join(lines) + "\n"

    def pm(y, j, digits):
        return "" if not np.isfinite(y[:, j]).all() else f"{y[:, j].mean():.{digits}f} ± {y[:, j].std():.{digits}f}"
    text = table("Learning curves: low-bias I(Z;S_T) (B = 8; PointEnv: fixed ranges, MuJoCo: min-max of S_T), "
                 "mean ± std over seeds, chance (z permuted) in brackets, then the mean training wall-clock in "
                 "minutes (evaluations excluded).",
                 lambda d, j: f"{pm(d['mi'], j, 3)} ({d['chance'][j]:.3f}), {d['minutes'][j]:.1f}")
    for key, name in extra:
        text += "\n" + table(f"{name[0].upper()}{name[1:]}, mean ± std over seeds.",
                             lambda d, j, key=key: pm(d[key], j, 0 if key == "cells" else 1))
    with open(path.replace(".png", ".md"), "w") as f:
        f.write(text)
    return path


def compose_compare(runs, out: str, path_prefix: str):
    """Appendix I.6: metrics with ranges pooled over all runs, the appendix F bin sweep, and a table of
    mean and standard deviation over seeds per method (chance levels included)."""
    own = {r.name: m for r in runs if (m := metrics.load_run(os.path.join(out, r.name)))}  # each run's own metrics.json
    done = [r for r in runs if r.name in own]
    if not done:
        return None
    results = metrics.main([*(os.path.join(out, r.name) for r in done), "--out", f"{path_prefix}_vs_bins.png",
                            "--json", f"{path_prefix}_pooled.json"])

    def pooled(*key):  # a figure of the pooled-range results of run `name`
        return lambda name: functools.reduce(lambda v, k: v[k], key, results[name])

    columns = [("I(Z;S_T)", pooled("paper", "mi")), ("chance", pooled("paper", "chance", "mi")),
               ("SEPIN@1", pooled("paper", "sepin@1")), ("chance", pooled("paper", "chance", "sepin@1")),
               ("WSEPIN", pooled("paper", "wsepin")), ("chance", pooled("paper", "chance", "wsepin")),
               ("low-bias I", pooled("low_bias", "mi")), ("chance", pooled("low_bias", "chance", "mi")),
               ("1 m cells", lambda name: own[name][1].get("visited_cells_1m")),
               ("external return", lambda name: own[name][1].get("external_return", {}).get("mean"))]
    digits = [3] * 8 + [0, 1]  # nats to 3 decimals, cells whole, returns to 1 decimal
    lines = ["| method | seeds | " + " | ".join(c[0] for c in columns) + " |", "|---|---|" + "---|" * len(columns)]
    for method in dict.fromkeys(r.col for r in done):  # the column name: DIAYN-L on a linearizer
        names = [r.name for r in done if r.col == method]
        values = [np.array([f(n) for n in names], dtype=float) for _, f in columns]
        cells = [("n/a" if np.isnan(v).any() else f"{v.mean():.{d}f} ± {v.std():.{d}f}" if len(v) > 1
                  else f"{v[0]:.{d}f}") for v, d in zip(values, digits)]
        lines.append(f"| {method} | {len(names)} | " + " | ".join(cells) + " |")
    table = "\n".join(lines)
    with open(f"{path_prefix}_table.md", "w") as f:
        f.write(f"Ranges pooled over the {len(done)} runs (appendix I.6); paper protocol B = {metrics.PAPER_BINS}, "
                f"low-bias B = {metrics.LOW_BIAS_BINS}; nats; mean ± std over seeds; chance = z permuted.\n\n"
                f"{table}\n")
    print(table)
    return f"{path_prefix}_table.md"


def compose_returns(runs, out: str, path: str):
    """Appendix G, figure 5: for each method (its first seed's run), the external returns of its 2000 prior
    skills as a histogram stacked by the angle of z (8 sectors, coloured as in the traces)."""
    from matplotlib.colors import hsv_to_rgb

    first = {}
    for r in runs:
        loaded = metrics.load_run(os.path.join(out, r.name))
        if r.col not in first and loaded is not None and "external_return" in loaded[0]:
            first[r.col] = (r.name, loaded[0])
    if not first:
        return None
    pooled = np.concatenate([smp["external_return"] for _, smp in first.values()])
    edges = np.linspace(pooled.min(), pooled.max() + 1e-9, 41)
    fig, axes = subplots(1, len(first), sharey=True, squeeze=False, figsize=(2.6 * len(first) + 1, 4.2))
    sectors = 8
    for ax, (method, (name, smp)) in zip(axes[0], first.items()):
        angle = (np.arctan2(smp["z"][:, 1], smp["z"][:, 0]) / (2 * np.pi)) % 1.0
        sector = np.minimum((angle * sectors).astype(int), sectors - 1)
        ret = smp["external_return"]
        ax.hist([ret[sector == k] for k in range(sectors)], bins=edges, stacked=True, orientation="horizontal",
                color=[hsv_to_rgb([(k + 0.5) / sectors, 0.9, 0.85]) for k in range(sectors)])
        ax.set_title(f"{method}\n{name}: {ret.mean():.0f} ± {ret.std():.0f}", fontsize=8)
        ax.set_xlabel("skills")
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("external return (the env's reward over the episode)")
    fig.suptitle(f"appendix G, figure 5: external returns of {len(pooled) // len(first)} skills z ~ N(0, I) per "
                 "method, stacked by the angle of z", fontsize=9)
    save(fig, path)
    return path


def compose_coverage(runs, out: str, path: str):
    groups = list(dict.fromkeys(r.group for r in runs))
    data = {g: [] for g in groups}
    random = []
    for r in runs:
        m = metrics.load_metrics(os.path.join(out, r.name))
        if m is not None:
            data[r.group].append(m["coverage"])
            random.append(m["coverage_random"])
    if not any(data.values()):
        return None
    fig, ax = subplots(figsize=(1.4 * len(groups) + 2, 4))
    ax.boxplot([data[g] for g in groups] + [random], tick_labels=groups + ["random\nactions"])
    ax.set(ylabel="occupied cells of 32 x 32", title="linearizer state coverage (appendix H, figure 6)")
    ax.grid(alpha=0.3)
    save(fig, path)
    return path


def compose_downstream(runs, out: str, path: str):
    """Appendix I.5: the return of each controller against env steps, one panel per task (mean over seeds,
    shaded min-max), and a table of the smoothed return and final distance (mean ± std over seeds)."""
    tasks = list(dict.fromkeys(r.row for r in runs))
    fig, axes = subplots(1, len(tasks), squeeze=False, figsize=(5 * len(tasks), 4))
    rows, drawn = [], False
    for ax, task in zip(axes[0], tasks):
        for i, col in enumerate(dict.fromkeys(r.col for r in runs if r.row == task)):
            mine = [r for r in runs if r.row == task and r.col == col]
            curves = [c for c in (metrics.load_curve(os.path.join(out, r.name)) for r in mine) if c]
            n = min((len(c) for c in curves), default=0)
            if n:
                drawn = True
                x = np.array([p["env_steps"] for p in curves[0][:n]]) / 1e6
                y = np.array([[p["return"] for p in c[:n]] for c in curves])
                ax.plot(x, y.mean(0), "-", color=f"C{i % 10}", label=f"{col} ({n_seeds(len(curves))})")
                ax.fill_between(x, y.min(0), y.max(0), color=f"C{i % 10}", alpha=0.2)
            done = [m for m in (metrics.load_metrics(os.path.join(out, r.name)) for r in mine) if m is not None]
            if done:
                ret = np.array([d["smoothed_return"] for d in done])
                dist = np.array([d["smoothed_final_distance"] for d in done])
                rows.append(f"| {task} | {col} | {ret.mean():.2f} ± {ret.std():.2f} | "
                            f"{dist.mean():.2f} ± {dist.std():.2f} | {len(done)} | {done[0]['smooth_epochs']} |")
        ax.set(title=task, xlabel="env steps (millions)", ylabel="mean return per epoch")
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    if not drawn:
        return None
    fig.suptitle("appendix I.5: meta-controller returns (mean over seeds, shaded min-max)", fontsize=9)
    save(fig, path)
    with open(path.replace(".png", ".md"), "w") as f:
        f.write("| task | controller | smoothed return | final distance | seeds | epochs averaged |\n"
                "|---|---|---|---|---|---|\n" + "\n".join(rows) + "\n")
    return path


TRACES_TITLES = {"ibol": "IBOL on PointEnv (appendix J, figure 8)",
                 "baselines": "baselines on PointEnv (appendix J, figure 9)",
                 "xyo": "appendix I.2, figure 7: the baselines with the x-y prior (-XYO)"}


def compose(grid: str, runs, out: str):
    prefix = os.path.join(out, grid)
    if grid in TRACES_TITLES:
        print(f"composed {compose_table(runs, out, f'{prefix}_table.md')}")
        return compose_traces(runs, out, TRACES_TITLES[grid], f"{prefix}_traces.png")
    if grid in ("downstream", "init"):
        return (compose_downstream if grid == "downstream" else compose_curves)(runs, out, f"{prefix}_curves.png")
    if grid == "marginal-u":
        traces = compose_traces(runs, out, "IBOL: u per pair against u shared, the 49 fixed skills per seed",
                                f"{prefix}_traces.png")
        if traces:
            print(f"composed {traces}")
        return compose_curves(runs, out, f"{prefix}_curves.png")
    if grid == "compare":
        title = "the same 49 fixed skills for every method (main paper, figure 1 layout)"
        for extra in (compose_curves(runs, out, f"{prefix}_curves.png"),
                      compose_returns(runs, out, f"{prefix}_returns.png"),
                      compose_traces(runs, out, title, f"{prefix}_traces.png")):
            if extra:
                print(f"composed {extra}")
        return compose_compare(runs, out, prefix)
    return compose_coverage(runs, out, f"{prefix}_coverage.png")


def lock(out: str):
    """An exclusive lock on OUT/.ablation.lock for the life of this process (released if it dies), or None
    with the pid of the runner that holds it."""
    f = open(os.path.join(out, ".ablation.lock"), "a+")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.seek(0)
        holder = f.read().strip() or "?"
        f.close()
        return None, holder
    f.seek(0)
    f.truncate()
    f.write(str(os.getpid()))
    f.flush()
    return f, None


# ----------------------------------------------------------------------------------------------------
def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("grid", choices=list(GRIDS), help="which figure to reproduce")
    p.add_argument("--seeds", type=int, nargs="+", default=None,
                   help="seeds (default: 1; compare, init and marginal-u 1 2 3; coverage 1-4)")
    p.add_argument("--epochs", type=int, default=None,
                   help="epochs of every run (default: ibol 800, baselines the scripts' defaults, compare "
                        f"{COMPARE_EPOCHS} ({MUJOCO_COMPARE_EPOCHS} on MuJoCo), init 600 (1000 on MuJoCo), marginal-u "
                        f"{MARGINAL_U_EPOCHS}, coverage 800)")
    p.add_argument("--out", default=None, help="output directory (default runs/ablation/GRID, compare on MuJoCo "
                                               "runs/ablation/compare_ENV)")
    p.add_argument("--env", default="PointEnv",
                   help=f"compare, xyo, init, marginal-u: PointEnv (compare's and init's default), or "
                        f"{' or '.join(SHIPPED_LINEARIZERS)} on its shipped linearizer (the default of xyo and "
                        "marginal-u: Ant)")
    p.add_argument("--methods", nargs="+", default=None, metavar="NAME",
                   help=f"compare and xyo: a subset of {' '.join(METHODS)}")
    p.add_argument("--tasks", nargs="+", default=None, metavar="TASK",
                   help=f"downstream: a subset of {' '.join(DOWNSTREAM_TASKS)}")
    p.add_argument("--skills-from", default=os.path.join("runs", "ablation"), metavar="DIR",
                   help="downstream: the folder holding the compare grids' outputs (compare_Ant, compare_HalfCheetah)")
    p.add_argument("--workers", type=int, default=2, help="runs side by side on the local cores")
    p.add_argument("--threads", type=int, default=1, help="torch threads per run")
    p.add_argument("--extra", default="", help="more flags for every run, e.g. \"--eval-trajectories 200\"")
    p.add_argument("--records", default=None, metavar="DIR",
                   help="keep each finished run's record in DIR/NAME and count recorded runs as finished")
    p.add_argument("--compose-only", action="store_true", help="only redraw the figure from finished runs")
    p.add_argument("--dry-run", action="store_true", help="print the commands and exit")
    a = p.parse_args(argv)
    if (a.epochs is not None and a.epochs < 1) or a.workers < 1 or a.threads < 1:
        p.error("--epochs, --workers and --threads must be >= 1")
    if a.env != "PointEnv" and a.env not in SHIPPED_LINEARIZERS:
        fail(f"--env {a.env}: no shipped linearizer in checkpoints/; known: PointEnv, "
               f"{', '.join(SHIPPED_LINEARIZERS)}")
    if a.env != "PointEnv" and not os.path.isfile(os.path.join(REPO, SHIPPED_LINEARIZERS[a.env])):
        fail(f"--env {a.env}: the shipped linearizer {SHIPPED_LINEARIZERS[a.env]} is missing")
    unknown = [m for m in a.methods or () if m not in METHODS]
    if unknown:
        fail(f"unknown method {', '.join(unknown)}; known: {', '.join(METHODS)}")
    unknown = [t for t in a.tasks or () if t not in DOWNSTREAM_TASKS]
    if unknown:
        fail(f"unknown task {', '.join(unknown)}; known: {', '.join(DOWNSTREAM_TASKS)}")
    if a.tasks and a.grid != "downstream":
        fail("--tasks is for the downstream grid")
    # the x-y prior needs a MuJoCo env; PointEnv's u per pair against shared is the init grid
    env = "Ant" if a.grid in ("xyo", "marginal-u") and a.env == "PointEnv" else a.env
    if (env != "PointEnv" and a.grid not in ("compare", "xyo", "init", "marginal-u")) or \
            (a.methods and a.grid not in ("compare", "xyo")):
        fail("--env is for the compare, xyo and init grids, --methods for compare and xyo")
    if a.methods == ["IBOL"] and a.grid == "xyo":
        fail("the xyo grid has only the baselines: DIAYN, VALOR, DADS")
    make, default_seeds = GRIDS[a.grid]
    runs = (make(a.seeds or default_seeds, a.epochs, env=env, methods=a.methods)
            if a.grid in ("compare", "xyo", "init", "marginal-u")
            else make(a.seeds or default_seeds, a.epochs, skills_from=os.path.abspath(a.skills_from))
            if a.grid == "downstream" else make(a.seeds or default_seeds, a.epochs))
    if a.tasks:  # downstream: only these tasks' runs (the composed figure then has their panels only)
        runs = [r for r in runs if r.row in a.tasks]
    out = a.out or os.path.join("runs", "ablation", a.grid if env == "PointEnv" else f"{a.grid}_{env}")
    missing = [r for r in runs if r.needs and not os.path.isfile(r.needs)]
    if missing:  # downstream: skills of a compare grid that has not run (its runs write skill_policy.pt2)
        print(f"{a.grid}: left out {len(missing)} runs whose skills are missing (run `ablation.py compare --env "
              f"ENV` first): {', '.join(r.name for r in missing)}", flush=True)
        runs = [r for r in runs if r not in missing]
    if a.dry_run:
        for r in runs:
            print(" ".join(["python", *r.command(os.path.join(out, r.name), a.threads, a.extra.split())]))
        return runs
    os.makedirs(out, exist_ok=True)
    held, holder = lock(out)
    if held is None:
        fail(f"another ablation.py (pid {holder}) is running on {out}; wait for it to finish or pick another --out")
    if a.records:
        sync_records(runs, out, a.records, a.extra.split())
    if not a.compose_only:
        todo = pending(runs, out)
        resumed = sum(r.resume for r in todo)
        print(f"{a.grid}: {len(runs)} runs, {len(runs) - len(todo)} already finished, {len(todo)} to run"
              f"{f' ({resumed} from their checkpoints)' if resumed else ''} "
              f"({a.workers} local workers) -> {out}", flush=True)
        if threading.current_thread() is threading.main_thread():
            STOP.install()
        t0 = time.time()
        if todo:
            run_local(todo, os.path.abspath(out), a.workers, a.threads, a.extra.split(), a.records)
        print(f"{a.grid}: runs took {time.time() - t0:.0f} s", flush=True)
        if STOP.signum is not None:
            print(f"ablation.py: stopped by {signal.Signals(STOP.signum).name}; run the same command again to "
                  "resume", file=sys.stderr)
            sys.exit(128 + STOP.signum)
        if a.records:
            sync_records(runs, out, a.records, a.extra.split())
        failed = [r.name for r in runs if not is_finished(os.path.join(out, r.name), r.epochs)]
        if failed:
            print(f"ablation.py: {len(failed)} runs did not finish: {', '.join(failed)}", file=sys.stderr)
    path = compose(a.grid, runs, out)
    print(f"composed {path}" if path else "nothing to compose yet")
    return runs


if __name__ == "__main__":
    main()
