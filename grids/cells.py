"""The grids as data: each grid's cells (runs of the repo's scripts with the flags of a paper figure), its
default seeds and epochs, the options it takes and the figure it composes. A grid is added here, in one
place: its builder and one entry in GRIDS; the CLI, the executors, the records and the composers read it.

A cell is one run: `Cell.command` is the script's command line. Every cell passes --epochs explicitly, so
that a finished run can be recognized by its metrics.json.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Callable, Optional

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@dataclass
class Cell:
    name: str  # the run directory's name inside the grid's output directory
    script: str  # relative to the repo
    args: list[str]
    epochs: int  # passed explicitly, so that a finished run can be recognized
    row: str = ""  # where the run sits in the composed figure
    col: str = ""
    group: str = ""  # compare: the method; coverage: the reward and l
    resume: bool = False  # continue from run_dir/checkpoint.pt (with the args saved in it)
    cost: float = 1.0  # relative seconds per epoch: the executors start the costliest cells first
    needs: Optional[str] = None  # a file the run reads that another grid makes (downstream: the skills)

    def command(self, run_dir: str, threads: int, extra=()) -> list[str]:
        if self.resume:
            return [self.script, "--resume", os.path.join(run_dir, "checkpoint.pt"), "--epochs", str(self.epochs)]
        return [self.script, *self.flags(threads, extra), "--run-dir", run_dir]

    def flags(self, threads: int, extra=()) -> list[str]:
        """The flags of a fresh run, without --run-dir: what the records resolve to compare a cell with them."""
        return [*self.args, *extra, "--epochs", str(self.epochs), "--threads", str(threads)]


def fmt(x: float) -> str:
    return "0" if x == 0 else f"{x:g}"


def ibol_grid(seeds, epochs=None):
    """Figure 8: rows lambda in {1.5, 0.45, 0.15} and the no-u row, columns beta in {2.25e-1, 2.25e-3, 0};
    ibol.py's default 800 epochs (12 runs; appendix J trains 5e3)."""
    epochs = epochs or 800
    cells = []
    for seed in seeds:
        for beta in (2.25e-1, 2.25e-3, 0.0):
            for lam in (1.5, 0.45, 0.15):
                cells.append(Cell(f"ibol_beta{fmt(beta)}_lam{fmt(lam)}_s{seed}", "ibol.py",
                                  ["--env", "PointEnv", "--beta", str(beta), "--lam", str(lam), "--seed", str(seed)],
                                  epochs, row=f"lambda = {fmt(lam)}", col=f"beta = {fmt(beta)}"))
            cells.append(Cell(f"ibol_beta{fmt(beta)}_no-u_s{seed}", "ibol.py",
                              ["--env", "PointEnv", "--beta", str(beta), "--no-u", "--seed", str(seed)],
                              epochs, row="no u (LSTM pi_s)", col=f"beta = {fmt(beta)}"))
    return cells


BASELINE_EPOCHS = {"diayn": 500, "dads": 500, "valor": 2000}  # the scripts' PointEnv defaults


def baselines_grid(seeds, epochs=None, methods=None):
    """Figure 9: rows DIAYN, DADS, VALOR (or those of `methods`); columns alpha in {1e1, 1e-1, 1e-3} (fixed)
    and automatic."""
    cells = []
    for seed in seeds:
        for algo in [a for a in ("diayn", "dads", "valor") if not methods or a.upper() in methods]:
            n = epochs or BASELINE_EPOCHS[algo]
            for alpha in (10.0, 0.1, 0.001):
                fixed = ["--no-autotune"] if algo != "valor" else []  # DIAYN and DADS tune alpha by default
                cells.append(Cell(f"{algo}_alpha{fmt(alpha)}_s{seed}", f"baselines/{algo}.py",
                                  ["--env", "PointEnv", "--alpha", str(alpha), *fixed, "--seed", str(seed)],
                                  n, row=algo.upper(), col=f"alpha = {fmt(alpha)}"))
            if algo != "valor":  # VALOR is trained by VPG: no automatic entropy (appendix J)
                cells.append(Cell(f"{algo}_alpha-auto_s{seed}", f"baselines/{algo}.py",
                                  ["--env", "PointEnv", "--autotune", "--alpha", "0.1", "--seed", str(seed)],
                                  n, row=algo.upper(), col="alpha auto (init 0.1)"))
    return cells


COMPARE_EPOCHS = 500  # 1.6 M env steps (docs/ablation.md: the wall-clock of every run)
CURVE_POINTS = 10  # evaluations per run in the compare grid: the learning curves
METHODS = {"IBOL": "ibol.py", "DIAYN": "baselines/diayn.py", "VALOR": "baselines/valor.py", "DADS": "baselines/dads.py"}
SHIPPED_LINEARIZERS = {"Ant": "checkpoints/ant_linearizer.pt2", "HalfCheetah": "checkpoints/halfcheetah_linearizer.pt2",
                       "Hopper": "checkpoints/hopper_linearizer.pt2", "DKitty": "checkpoints/dkitty_linearizer.pt2"}
# The MuJoCo grid's budget is what two cores give in 90 minutes: 300 epochs x 16 trajectories x 200 env steps
# = 0.96 M env steps per run; an evaluation (2049 rollouts, 0.41 M env steps) costs as much as 130 epochs of
# VALOR's training, so a run is evaluated every 150 epochs (0.48 M env steps): 2 points at 300 epochs, 8 at
# 1200 (docs/ablation.md).
MUJOCO_COMPARE_EPOCHS = 300
MUJOCO_EVAL_EVERY = 150
# relative seconds per epoch on the Ant linearizer (charts/SPS, docs/ablation.md): the longest runs start first
MUJOCO_COST = {"IBOL": 1.2, "DIAYN": 2.9, "VALOR": 1.6, "DADS": 3.45}


def compare_grid(seeds, epochs=None, env="PointEnv", methods=None):
    """IBOL and the three baselines at the same epochs and hence the same env steps, each evaluated several
    times for the learning curves. PointEnv: the PointEnv defaults (64 trajectories x 50 steps per epoch),
    COMPARE_EPOCHS. Ant, HalfCheetah, Hopper: IBOL and the '-L' baselines on the shipped linearizer, each at
    its small MuJoCo preset (16 trajectories x 20 macro steps of 10 per epoch), MUJOCO_COMPARE_EPOCHS, one
    LinearizedBatch worker per run."""
    mujoco = env != "PointEnv"
    epochs = epochs or (MUJOCO_COMPARE_EPOCHS if mujoco else COMPARE_EPOCHS)
    every = str(min(MUJOCO_EVAL_EVERY, epochs) if mujoco else max(epochs // CURVE_POINTS, 1))
    extra = ["--linearizer", SHIPPED_LINEARIZERS[env], "--workers", "1"] if mujoco else []  # runs start in REPO
    prefix = f"{env.lower()}_" if mujoco else ""
    return [Cell(f"{prefix}{m.lower()}_s{seed}", METHODS[m], ["--env", env, *extra, "--seed", str(seed),
                                                              "--eval-every", every],
                 epochs, group=m, row=f"seed {seed}", col=m if m == "IBOL" else f"{m}-L" if mujoco else m,
                 cost=MUJOCO_COST[m] if mujoco else 1.0)
            for seed in seeds for m in (methods or METHODS)]


# The four methods at their --paper settings (appendix I.3-I.4: 64 trajectories an epoch, width 512, lr 1e-4,
# the authors' init and normalizer) at the small grid's env steps: 300 epochs x 64 trajectories x 200 env steps
# = 3.84 M, what records/ant_1200 reaches in 1200 epochs of 16. Evaluated every 75 epochs, the same env steps
# (0.96 M) between evaluations as there; a run continued to more epochs keeps that (a resume keeps its args).
PAPER_COMPARE_EPOCHS = 300
PAPER_EVAL_EVERY = 75
# relative seconds per epoch at --paper on the Ant linearizer (benchmarks/paper_epoch.py, docs/ablation.md)
PAPER_COST = {"IBOL": 1.0, "DIAYN": 1.0, "VALOR": 1.0, "DADS": 1.0}


def compare_paper_grid(seeds, epochs=None, env="Ant", methods=None):
    """The compare grid's MuJoCo cells (same names, the shipped linearizer, one worker each) with --paper,
    PAPER_COMPARE_EPOCHS, evaluated every PAPER_EVAL_EVERY epochs."""
    epochs = epochs or PAPER_COMPARE_EPOCHS
    cells = compare_grid(seeds, epochs, env=env, methods=methods)
    for c in cells:
        i = c.args.index("--eval-every")
        c.args = [*c.args[:i], "--eval-every", str(min(PAPER_EVAL_EVERY, epochs)), *c.args[i + 2:], "--paper"]
        c.cost = PAPER_COST[c.group]
    return cells


def xyo_grid(seeds, epochs=None, env="Ant", methods=None):
    """Appendix I.2, figure 7: DIAYN-XYO, VALOR-XYO and DADS-XYO on the shipped linearizer (--xyo: the x-y
    prior; the location dims hidden from the policy and given alone to the discriminator, decoder or skill
    dynamics), at the compare grid's epochs and evaluations."""
    cells = compare_grid(seeds, epochs, env=env, methods=[m for m in (methods or METHODS) if m != "IBOL"])
    for c in cells:
        c.name, c.col = c.name.replace("_s", "_xyo_s", 1), f"{c.group}-XYO"
        c.args = [*c.args, "--xyo"]
    return cells


# the variants of the init grid: {label: (the cell names' tag, ibol.py's flags)}; PyTorch's init puts the x10
# on the encoder's output Linear, as the small MuJoCo preset does
INIT_VARIANTS = {"torch init, shared u": ("torch_shared", ["--init", "torch", "--marginal-u", "shared",
                                                            "--encoder-scale-layer", "output"]),
                 "authors' init, shared u": ("authors_shared", ["--init", "authors", "--marginal-u", "shared"]),
                 "authors' init, u per pair": ("authors_pair", ["--init", "authors", "--marginal-u", "pair"])}  # the code's

# on the shipped linearizer, at the small MuJoCo preset: where the x10 goes, and the authors' normalizer
MUJOCO_INIT_VARIANTS = {"x10 on the output Linear, batch EMA": ("output", ["--encoder-scale-layer", "output"]),
                        "x10 on the last hidden Linear": ("hidden", ["--encoder-scale-layer", "hidden"]),
                        "x10 hidden, per-worker EMA": ("hidden_ema-step", ["--encoder-scale-layer", "hidden",
                                                                           "--obs-norm", "ema-step"])}


def init_grid(seeds, epochs=None, env="PointEnv", methods=None):
    """IBOL on PointEnv with PyTorch's and the authors' initialization, and the marginal's u shared or drawn
    per (s, g) pair as the authors' code does: learning curves over seeds (600 epochs, evaluated every 100).
    --env Ant or HalfCheetah: MUJOCO_INIT_VARIANTS at the small preset (1000 epochs, evaluated every 250),
    with u per pair as these runs were made."""
    mujoco = env != "PointEnv"
    epochs = epochs or (1000 if mujoco else 600)
    every = str(max(epochs // (4 if mujoco else 6), 1))
    extra = ["--linearizer", SHIPPED_LINEARIZERS[env], "--workers", "1", "--marginal-u", "pair"] if mujoco else []
    return [Cell(f"{env.lower() + '_' if mujoco else ''}ibol_{tag}_s{seed}", "ibol.py",
                 ["--env", env, *extra, "--seed", str(seed), "--eval-every", every, *flags], epochs, group=name)
            for seed in seeds for name, (tag, flags) in (MUJOCO_INIT_VARIANTS if mujoco else INIT_VARIANTS).items()]


# the marginal's u drawn per (s, g) pair (the authors' code) or shared by the batch (the small MuJoCo preset's
# default), on the shipped linearizer at the small MuJoCo preset
MARGINAL_U_EPOCHS = 1200  # 3.84 M env steps, evaluated every MUJOCO_EVAL_EVERY


def marginal_u_grid(seeds, epochs=None, env="Ant", methods=None):
    """IBOL alone with u per pair and u shared, at the compare grid's MuJoCo settings, MARGINAL_U_EPOCHS. The
    u-shared runs (the preset's default) are the compare grid's IBOL runs (same names and flags), so a compare
    grid with the same --out or --records and --epochs takes them as finished."""
    pair = compare_grid(seeds, epochs or MARGINAL_U_EPOCHS, env=env, methods=["IBOL"])
    shared = compare_grid(seeds, epochs or MARGINAL_U_EPOCHS, env=env, methods=["IBOL"])
    for c in pair:
        c.name, c.args = c.name.replace("ibol_", "ibol_u-pair_", 1), [*c.args, "--marginal-u", "pair"]
        c.group = c.col = "u per pair"
    for c in shared:
        c.group = c.col = "u shared (the default)"
    return [c for two in zip(pair, shared) for c in two]


def coverage_grid(seeds, epochs=None, env="Ant"):
    """Figure 6: linearizer coverage for the inner-product and Euclidean rewards and l in {1, 10, 100}."""
    cells = []
    for seed in seeds:
        for reward in ("inner", "euclidean"):
            for l in (1, 10, 100):
                cells.append(Cell(f"lin_{reward}_l{l}_s{seed}", "linearizer_sac.py",
                                  ["--env", env, "--reward", reward, "--macro-step", str(l), "--seed", str(seed)],
                                  epochs or 800, group=f"{reward}\nl = {l}"))
    return cells


DOWNSTREAM_TASKS = {"AntGoal": "Ant", "AntMultiGoals": "Ant", "CheetahGoal": "HalfCheetah"}  # downstream.TASKS
DOWNSTREAM_EPOCHS = 500  # downstream.py's small default


def downstream_grid(seeds, epochs=None, skills_from="runs/ablation"):
    """Appendix I.5: every task x {IBOL, DIAYN-L, VALOR-L, DADS-L, goal space, random z} x seeds, at
    downstream.py's default budget, one worker each. Seed s runs on the skills of the compare grid's seed-s
    run of the task's env (SKILLS_FROM/compare_ENV/ENV_METHOD_sS/skill_policy.pt2); `random` draws z for
    IBOL's skills. Cells whose skills do not exist yet are left out (the caller says which)."""
    cells = []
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
                cells.append(Cell(f"{task.lower()}_{m.lower()}_s{seed}", "downstream.py", args,
                                  epochs or DOWNSTREAM_EPOCHS, group=col, row=task, col=col,
                                  needs=None if m == "goal" else skills))
    return cells


@dataclass
class Grid:
    """One grid: how its cells are made and what it takes and composes."""
    make: Callable
    seeds: tuple  # the default seeds
    epochs: str  # the default epochs, for --help
    figure: str  # the composer (grids/figures.py COMPOSERS)
    envs: tuple = ()  # the --env values it takes beyond none (its first is the default); () takes no --env
    methods: bool = False  # takes --methods
    tasks: bool = False  # takes --tasks and --skills-from
    title: str = ""  # the traces figure's title


MUJOCO_ENVS = tuple(SHIPPED_LINEARIZERS)
GRIDS = {
    "ibol": Grid(ibol_grid, (1,), "800", "traces", title="IBOL on PointEnv (appendix J, figure 8)"),
    "baselines": Grid(baselines_grid, (1,), "the scripts' defaults", "traces", methods=True,
                      title="baselines on PointEnv (appendix J, figure 9)"),
    "compare": Grid(compare_grid, (1, 2, 3), f"{COMPARE_EPOCHS} ({MUJOCO_COMPARE_EPOCHS} on MuJoCo)", "compare",
                    envs=("PointEnv", *MUJOCO_ENVS), methods=True),
    "compare-paper": Grid(compare_paper_grid, (1, 2), f"{PAPER_COMPARE_EPOCHS}", "compare", envs=MUJOCO_ENVS,
                          methods=True),
    "xyo": Grid(xyo_grid, (1,), f"{MUJOCO_COMPARE_EPOCHS}", "traces", envs=MUJOCO_ENVS, methods=True,
                title="appendix I.2, figure 7: the baselines with the x-y prior (-XYO)"),
    "init": Grid(init_grid, (1, 2, 3), "600 (1000 on MuJoCo)", "curves", envs=("PointEnv", *MUJOCO_ENVS)),
    "marginal-u": Grid(marginal_u_grid, (1, 2, 3), f"{MARGINAL_U_EPOCHS}", "marginal-u", envs=MUJOCO_ENVS),
    "coverage": Grid(coverage_grid, (1, 2, 3, 4), "800", "coverage"),
    "downstream": Grid(downstream_grid, (1, 2), f"{DOWNSTREAM_EPOCHS}", "downstream", tasks=True),
}


def cells_of(name: str, seeds=None, epochs=None, env=None, methods=None, skills_from=None):
    """The cells of grid `name` (its default seeds and env where None)."""
    grid = GRIDS[name]
    seeds = seeds or grid.seeds
    if grid.envs:
        return grid.make(seeds, epochs, env=env or grid.envs[0], **({"methods": methods} if grid.methods else {}))
    if grid.tasks:
        return grid.make(seeds, epochs, skills_from=skills_from or os.path.join("runs", "ablation"))
    return grid.make(seeds, epochs, **({"methods": methods} if grid.methods else {}))
