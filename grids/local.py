"""The local executor, and what every executor shares: the state of a cell's run directory (finished,
resumable, or to start again), Ctrl-C handling, and cells that die with a killed launcher.

An executor takes the cells still to run and runs each as its script's command, `--run-dir OUT/NAME` for a
fresh cell and `--resume OUT/NAME/checkpoint.pt` for an interrupted one, calling `finished(cell, machine,
inputs)` as soon as a cell ends well (the grid's records are written there, before the next cell starts).
`LocalExecutor` runs them as processes on this machine; `grids/cluster.py`'s `RayExecutor` on a Ray cluster.
"""

from __future__ import annotations

import ctypes
import fcntl
import functools
import os
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor, as_completed

import metrics

from . import records
from .cells import REPO, Cell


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


def claim(cell: Cell, out: str) -> str:
    """What a cell's run directory OUT/NAME says to do: "done" (finished), "resume" (a checkpoint before the
    last epoch: cell.resume is set) or "fresh" (nothing there, or an unfinished directory without a usable
    checkpoint, which is moved aside: never deleted, never overwritten)."""
    d = os.path.join(out, cell.name)
    if is_finished(d, cell.epochs):
        return "done"
    epoch = checkpoint_epoch(d) if os.path.isdir(d) else None
    cell.resume = epoch is not None and epoch < cell.epochs
    if os.path.exists(d) and not cell.resume:
        os.replace(d, f"{d}.interrupted-{int(time.time())}")
    return "resume" if cell.resume else "fresh"


def pending(cells, out: str):
    """The cells still to do (`claim` on each): the unfinished ones, those with a checkpoint to resume."""
    return [c for c in cells if claim(c, out) != "done"]


class Stop:
    """Ctrl-C / SIGTERM on the launcher: no new cell starts, and the signal is passed on once to every running
    cell, which then stops at its next epoch boundary with a checkpoint. Local cells sit in their own
    sessions, so a terminal's Ctrl-C reaches them only this way (once, not twice: a second signal stops a run
    at once); the Ray executor passes it on through its store."""

    def __init__(self):
        self.signum, self.procs, self.lock = None, set(), threading.Lock()

    def install(self):
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, self.on_signal)

    def on_signal(self, signum, frame):
        if self.signum is not None:
            return
        self.signum = signum
        os.write(2, f"\nablation.py: {signal.Signals(signum).name}: the running cells stop at their next epoch "
                    "boundary with a checkpoint; the same command resumes them\n".encode())
        with self.lock:
            for p in self.procs:
                p.send_signal(signum)


STOP = Stop()

try:
    _PRCTL = ctypes.CDLL("libc.so.6", use_errno=True).prctl  # loaded here: a forked child only calls it
except (OSError, AttributeError):  # not Linux
    _PRCTL = None


def die_with_launcher(parent: int | None = None):
    """In a cell's process, before exec: SIGKILL when the thread that started it ends (PR_SET_PDEATHSIG), so
    that a killed launcher leaves no cell running on beside the next command's resumed one; the cell's last
    checkpoint stays (the scripts write them atomically). `parent` (the launcher's pid): a launcher that died
    before this call ends the cell too."""
    if _PRCTL is not None:
        _PRCTL(1, signal.SIGKILL)
    if parent is not None and os.getppid() != parent:
        os._exit(1)


def status(name: str, rc, seconds: float) -> str:
    """How a cell ended, for the launcher's line."""
    if rc is None:
        return "not started (stopping)"
    took = f"in {seconds:.0f} s"
    if rc == 0:
        return f"done {took}"
    if rc in (130, 143):
        return f"stopped with a checkpoint (exit {rc}) {took}; the same command resumes it"
    return f"FAILED (exit {rc}) {took}, see {name}.log"


def run_one_local(cell: Cell, out: str, threads: int, extra) -> tuple[str, int, float]:
    t0 = time.time()
    if STOP.signum is not None:
        return cell.name, None, 0.0
    cmd = cell.command(os.path.join(out, cell.name), threads, extra)
    with open(os.path.join(out, f"{cell.name}.log"), "a" if cell.resume else "w") as log:
        with STOP.lock:
            proc = subprocess.Popen([sys.executable, os.path.join(REPO, cmd[0]), *cmd[1:]], stdout=log, stderr=log,
                                    cwd=REPO, start_new_session=True,
                                    preexec_fn=functools.partial(die_with_launcher, os.getpid()))
            STOP.procs.add(proc)
            if STOP.signum is not None:  # the signal came while this run was starting
                proc.send_signal(STOP.signum)
        proc.wait()
        with STOP.lock:
            STOP.procs.discard(proc)
    return cell.name, proc.returncode, time.time() - t0


class LocalExecutor:
    """`workers` cells at a time as processes on this machine, the costliest first (the grid ends sooner on
    few cores), each cell's output in OUT/NAME.log."""

    def __init__(self, workers: int):
        self.workers = workers

    def describe(self) -> str:
        return f"{self.workers} local workers"

    def run(self, cells, out: str, threads: int, extra, finished):
        cells = sorted(cells, key=lambda c: -c.cost * c.epochs)

        def one(cell):
            name, rc, secs = run_one_local(cell, out, threads, extra)
            if rc == 0:  # the record before this worker starts its next cell
                d = os.path.join(out, cell.name)
                finished(cell, records.machine(), records.inputs_of(metrics.load_json(os.path.join(d, "args.json")), REPO))
            return cell, rc, secs

        with ThreadPoolExecutor(self.workers) as pool:  # each thread waits on one subprocess
            for f in as_completed([pool.submit(one, c) for c in cells]):  # reported as they end, not in order
                cell, rc, secs = f.result()
                print(f"  {cell.name}: {status(cell.name, rc, secs)}{' (resumed)' if cell.resume else ''}", flush=True)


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
