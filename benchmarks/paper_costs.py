"""What every `--paper` command costs here: seconds per epoch from a short run, and the projected wall-clock
of the paper's epoch count.

    python benchmarks/paper_costs.py [--epochs 10] [--only ibol diayn] [--out runs/paper_costs] [--beside]

Each command of COMMANDS runs for --epochs epochs (the losses and charts/SPS are logged every 10 epochs),
with the evaluation cut down to a few trajectories (it is not part of the per-epoch cost). Seconds per epoch
are the env steps of one epoch over the run's own charts/SPS at its last logged epoch (training only, the
first epoch's start-up included); the projection multiplies them by the paper's epochs. The variants rows
(--bf16, --workers 1) measure those flags on the same command. Every run has its own directory under --out
(refused if it exists). Prints a markdown table.

Alone (the default), the commands run one at a time and each has the machine. --beside starts a second copy
of each command (seed 2, its own directory) at the same moment, as two cells of a grid share two cores,
and prints the mean of the two copies' seconds per epoch (both are in the row's comment): use it with
--threads 1, how the grids run their cells.
"""

import argparse
import json
import os
import subprocess
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
import pointenv  # noqa: E402

REPO = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
ANT_LIN = os.path.join(REPO, "checkpoints", "ant_linearizer.pt2")
FEW = ["--eval-trajectories", "16"]  # the evaluation at the last epoch, kept small
# name -> (script, flags, the paper's epochs)
COMMANDS = {
    "linearizer Ant": ("linearizer_sac.py", ["--env", "Ant", "--paper", *FEW], 100_000),
    "linearizer Ant --bf16": ("linearizer_sac.py", ["--env", "Ant", "--paper", "--bf16", *FEW], 100_000),
    "linearizer Humanoid": ("linearizer_sac.py", ["--env", "Humanoid", "--paper", *FEW], 300_000),
    "ibol PointEnv": ("ibol.py", ["--env", "PointEnv", "--paper", *FEW], 5_000),
    "ibol Ant": ("ibol.py", ["--env", "Ant", "--paper", "--linearizer", ANT_LIN, *FEW], 10_000),
    "ibol Ant --workers 1": ("ibol.py", ["--env", "Ant", "--paper", "--linearizer", ANT_LIN, "--workers", "1", *FEW],
                             10_000),
    "diayn Ant": ("baselines/diayn.py", ["--env", "Ant", "--paper", "--linearizer", ANT_LIN, *FEW], 10_000),
    "valor Ant": ("baselines/valor.py", ["--env", "Ant", "--paper", "--linearizer", ANT_LIN, *FEW], 10_000),
    "dads Ant": ("baselines/dads.py", ["--env", "Ant", "--paper", "--linearizer", ANT_LIN, *FEW], 10_000),
    "downstream AntGoal": ("downstream.py", ["--task", "AntGoal", "--paper", "--smooth", "10"], 5_001),
}


def last_sps(run_dir: str) -> float:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    ea = EventAccumulator(run_dir)
    ea.Reload()
    return ea.Scalars("charts/SPS")[-1].value


def steps_per_epoch(script: str, run_dir: str) -> float:
    """Env steps of one epoch: the linearizer's trajectories x the env's horizon; the others' metrics.json."""
    if script == "linearizer_sac.py":
        with open(os.path.join(run_dir, "args.json")) as f:
            args = json.load(f)
        return args["trajectories"] * pointenv.MUJOCO[args["env"]]["horizon"]
    with open(os.path.join(run_dir, "metrics.json")) as f:
        m = json.load(f)
    return m["env_steps"] / m["epoch"]


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--epochs", type=int, default=10, help="epochs of each short run (>= 10: SPS is logged every 10)")
    p.add_argument("--only", nargs="+", default=None, metavar="WORD", help="only the commands whose name has a word")
    p.add_argument("--threads", type=int, default=2, help="torch threads of each run")
    p.add_argument("--out", default=os.path.join("runs", "paper_costs"))
    p.add_argument("--beside", action="store_true", help="run each command beside a copy of itself (seed 2)")
    a = p.parse_args()
    if a.epochs < 10 or a.threads < 1:
        p.error("--epochs must be >= 10 (charts/SPS is logged every 10 epochs) and --threads >= 1")
    names = [n for n in COMMANDS if not a.only or any(w in n.split() for w in a.only)]
    if not names:
        p.error(f"--only {' '.join(a.only)} matches no command; names: {', '.join(COMMANDS)}")
    if os.path.exists(a.out):
        print(f"paper_costs.py: error: {a.out} exists; a run never overwrites another (pick --out)", file=sys.stderr)
        sys.exit(2)
    os.makedirs(a.out)
    how = "beside a copy of itself" if a.beside else "alone"
    print(f"| `--paper` command | s / epoch here, {how} | env steps / epoch | the paper's epochs | "
          f"projected, 2 cores |\n|---|---|---|---|---|", flush=True)
    for name in names:
        script, flags, paper_epochs = COMMANDS[name]
        run_dir = os.path.join(a.out, name.replace(" ", "_").replace("-", ""))
        cmd = [sys.executable, os.path.join(REPO, script), *flags, "--epochs", str(a.epochs),
               "--threads", str(a.threads)]
        copies = [(run_dir, [])] + ([(run_dir + "_beside", ["--seed", "2"])] if a.beside else [])
        t0 = time.time()
        logs = [open(d + ".log", "w") for d, _ in copies]  # files, not pipes: one copy never waits on the other's
        procs = [subprocess.Popen(cmd + seed + ["--run-dir", d], stdout=log, stderr=subprocess.STDOUT)
                 for (d, seed), log in zip(copies, logs)]
        for proc, log in zip(procs, logs):
            proc.wait()
            log.close()
        failed = [d for (d, _), proc in zip(copies, procs) if proc.returncode != 0]
        if failed:
            with open(failed[0] + ".log") as f:
                print(f"| `{script} {' '.join(flags)}` | failed: {f.read().strip().splitlines()[-1:]} | | | |")
            continue
        steps = steps_per_epoch(script, run_dir)
        each = [steps / last_sps(d) for d, _ in copies]
        sec = sum(each) / len(each)
        hours = sec * paper_epochs / 3600
        shown = " ".join(f if not f.startswith("/") else os.path.relpath(f, REPO) for f in flags if f not in FEW)
        seen = f"copies {' and '.join(f'{e:.2f}' for e in each)} s / epoch, " if a.beside else ""
        print(f"| `{script} {shown}` | {sec:.2f} | {steps:.0f} | {paper_epochs:,} | "
              f"{hours:.1f} h ({hours / 24:.1f} days) |  <!-- {seen}run {time.time() - t0:.0f} s -->", flush=True)


if __name__ == "__main__":
    main()
