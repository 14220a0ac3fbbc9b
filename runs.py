"""The shared run module: how every training script makes, saves, resumes and stops a run.

Each training script (ibol.py, linearizer_sac.py, baselines/*.py, downstream.py) imports it beside
pointenv.py (the envs) and metrics.py (the evaluation), so copying one script takes these three files.
It holds only what two or more scripts share; nothing here knows IBOL or an env.

- the run directory: `new_run_dir` (runs/{env}__{exp_name}__{seed}__{time} unless --run-dir, never an
  existing one, args.json inside); `seed_everything` (random, numpy, torch, the thread count);
- checkpoints: `atomic_save` (a temporary file, then a rename), `to_cpu` (loadable without the training
  device), `rng_state` and `set_rng_state`, `read_checkpoint` and `resume_args` (--resume: the saved args,
  only --epochs changes);
- logging: `summary_writer` (TensorBoard with the hyperparameter table), `Clock` (training seconds,
  evaluations excluded);
- presets and bad input: `apply_presets` (the env presets and --paper), `check_args` (non-finite floats,
  counts below 1, an unknown or missing device), one line and exit 2;
- --device and --bf16: `torch_device`, `autocast`;
- stopping: `RunControl` (Ctrl-C and SIGTERM stop at an epoch boundary with a checkpoint, a non-finite
  loss or weight stops the run, a dead env worker ends it with the resume line);
- progress: `progress`, tqdm's bar on a terminal, else a `LogProgress` line a minute;
- what a run keeps between epochs: `ReplayBuffer` (the SAC scripts' transitions, saved in the checkpoint);
- the end of a run: `close_all`, the same teardown in every script.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import random
import signal
import sys
import time

import numpy as np


def fail(script: str, msg: str, status: int = 2):
    """A clear one-line error and exit status 2 (bad input), instead of a traceback."""
    print(f"{script}: error: {msg}", file=sys.stderr)
    sys.exit(status)


def apply_presets(args, script: str, presets: dict, paper: dict):
    """Every field left at None takes its env preset (the small default), or --paper's value where --paper
    gives one; an env the presets do not know is one line and exit 2."""
    if args.env not in presets:
        fail(script, f"unknown env {args.env!r}; known: {', '.join(presets)}")
    for k, v in {**presets[args.env], **(paper[args.env] if args.paper else {})}.items():
        if getattr(args, k) is None:
            setattr(args, k, v)


def check_args(args, script: str, counts=(), non_negative=()):
    """The checks every script's Args share, each one line and exit 2: every float finite, the `counts`
    fields >= 1, the `non_negative` ones >= 0, and --device (with --bf16) usable here; args.device becomes
    the device's name ("cpu" for None)."""
    bad = nonfinite_fields(args)
    if bad:
        fail(script, f"{', '.join(bad)} must be finite")
    for k, least in [*((k, 1) for k in counts), *((k, 0) for k in non_negative)]:
        if getattr(args, k) < least:
            fail(script, f"--{k.replace('_', '-')} must be >= {least}, got {getattr(args, k)}")
    try:
        args.device = torch_device(args.device, args.bf16).type
    except ValueError as e:
        fail(script, str(e))


def new_run_dir(args, *name) -> str:
    """The run directory of a new run, made with its args.json: --run-dir, or
    runs/{name[0]}__{name[1]}__...__{unix time}. ValueError (one line) if it exists: a run never
    overwrites another."""
    run_dir = args.run_dir or os.path.join("runs", "__".join([*map(str, name), str(int(time.time()))]))
    if os.path.exists(run_dir):
        raise ValueError(f"run directory {run_dir} exists; a run never overwrites another (pick --run-dir)")
    os.makedirs(run_dir)
    with open(os.path.join(run_dir, "args.json"), "w") as f:
        json.dump(vars(args), f, indent=1)
    return run_dir


def seed_everything(seed: int, threads: int):
    """Seed random, numpy's global generator and torch (the envs and action spaces are seeded by each
    script), and set torch's CPU threads."""
    import torch

    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    torch.set_num_threads(threads)


def atomic_save(obj, path: str, save=None):
    """torch.save (or `save`) to a temporary file beside `path`, then rename: a crash never leaves a
    half-written checkpoint. The temporary name keeps the extension, for savers that read it."""
    import torch

    tmp = os.path.join(os.path.dirname(path), f".tmp{os.getpid()}.{os.path.basename(path)}")
    (save or torch.save)(obj, tmp)
    os.replace(tmp, path)


def rng_state(numpy_rng, device) -> dict:
    """The random streams a checkpoint keeps, so that --resume continues bit for bit: torch's (and CUDA's
    on --device cuda) and the script's numpy generator (the env's)."""
    import torch

    return {"torch": torch.get_rng_state(), "numpy": numpy_rng.bit_generator.state,
            "cuda": torch.cuda.get_rng_state(device) if device.type == "cuda" else None}


def set_rng_state(state: dict, numpy_rng, device):
    """The inverse of `rng_state`, on --resume."""
    import torch

    torch.set_rng_state(state["torch"])
    if device.type == "cuda" and state.get("cuda") is not None:
        torch.cuda.set_rng_state(state["cuda"], device)
    numpy_rng.bit_generator.state = state["numpy"]


def summary_writer(run_dir: str, args, start: int):
    """TensorBoard's writer for the run, with the table of hyperparameters when the run starts (epoch 0)."""
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(run_dir)
    if start == 0:
        writer.add_text("hyperparameters", "|param|value|\n|-|-|\n" +
                        "\n".join(f"|{k}|{v}|" for k, v in vars(args).items()))
    return writer


class Clock:
    """The training wall-clock, evaluations excluded (the learning curves' x axis), carried across --resume
    by the checkpoint's train_seconds."""

    def __init__(self, seconds_before: float = 0.0):
        self.before, self.t0, self.excluded = seconds_before, time.time(), 0.0

    def elapsed(self) -> float:
        """Seconds since this process started training, evaluations included."""
        return time.time() - self.t0

    def train_seconds(self) -> float:
        return self.before + self.elapsed() - self.excluded

    @contextlib.contextmanager
    def excluding(self):
        """`with clock.excluding(): evaluate(...)`: that time is not training time."""
        t = time.time()
        try:
            yield
        finally:
            self.excluded += time.time() - t


def nonfinite_fields(args) -> list[str]:
    """The float fields of a script's Args that are NaN or infinite, as flags (--lr, ...)."""
    return [f"--{k.replace('_', '-')}" for k, v in vars(args).items() if isinstance(v, float) and not math.isfinite(v)]


def read_checkpoint(path: str, algo: str) -> dict:
    """A training script's checkpoint.pt; ValueError (one line) for a missing, corrupt or foreign file."""
    import torch

    if not os.path.isfile(path):
        raise ValueError(f"no checkpoint at {path}")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many types for a truncated or foreign file
        raise ValueError(f"cannot read checkpoint {path}: {type(e).__name__}: {str(e).splitlines()[0][:200]}") from None
    if not isinstance(ckpt, dict) or "model" not in ckpt or "args" not in ckpt:
        raise ValueError(f"{path} is not a checkpoint of this repo's scripts")
    if ckpt.get("algo") != algo:
        raise ValueError(f"{path} is a checkpoint of {ckpt.get('algo')!r}, not of {algo!r}")
    return ckpt


def resume_args(args_cls, path: str, algo: str, epochs: int | None, defaults: dict | None = None,
                device: str | None = None):
    """--resume: (the checkpoint, its saved args with --epochs as the only change, and --device when
    given: a run moves to another device, or back to the CPU); ValueError (one line). `defaults` fill
    fields that older checkpoints lack."""
    ckpt = read_checkpoint(path, algo)
    try:
        args = args_cls(**{**(defaults or {}), **ckpt["args"]})
    except TypeError as e:
        raise ValueError(f"{path} holds args this script does not know: {e}") from None
    args.resume, args.epochs = None, epochs or args.epochs
    if device is not None:
        args.device = device
    return ckpt, args


def misfit(path: str, error: Exception) -> str:
    """The one line for a checkpoint whose tensors do not fit the networks built from its own args."""
    return f"checkpoint {path} does not fit these networks: {type(error).__name__}: {str(error).splitlines()[0][:200]}"


DEVICES = ("cpu", "cuda", "mps")


def torch_device(name: str | None, bf16: bool = False):
    """--device and --bf16 -> the torch.device of the networks and their updates; ValueError (one line) for
    a device this machine or this torch build lacks. None is the CPU."""
    import torch

    name = name or "cpu"
    if name not in DEVICES:
        raise ValueError(f"unknown device {name!r}; known: {', '.join(DEVICES)}")
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"--device cuda: no CUDA device here (torch {torch.__version__}"
                         f"{', a CPU-only build' if torch.version.cuda is None else ''})")
    if name == "mps" and not torch.backends.mps.is_available():
        raise ValueError("--device mps: no Apple MPS device here")
    if bf16 and name == "mps":
        raise ValueError("--bf16 runs on --device cpu or cuda (bfloat16 autocast), not on --device mps")
    return torch.device(name)


def autocast(device, bf16: bool):
    """The context of the network updates: bfloat16 autocast on the device with --bf16 (the matrix products
    in bf16, the weights, optimizer state and loss reductions in float32), a no-op without it."""
    import torch

    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16)


def to_cpu(obj):
    """obj (state dicts, optimizer states, nested dicts, lists and tuples) with every tensor on the CPU: what
    a checkpoint holds, so that it loads on a machine without the training device. CPU tensors are returned
    as they are."""
    import torch

    if isinstance(obj, torch.Tensor):
        return obj.cpu()
    if isinstance(obj, dict):
        out = type(obj)((k, to_cpu(v)) for k, v in obj.items())
        if hasattr(obj, "_metadata"):  # a module's state dict keeps its version information
            out._metadata = obj._metadata
        return out
    if isinstance(obj, (list, tuple)):
        return type(obj)(to_cpu(v) for v in obj)
    return obj


class RunControl:
    """Ends a training run that cannot go on, the same way in every script, never losing the last checkpoint.

    - Ctrl-C (SIGINT) and SIGTERM only set `stop`. The script finishes the epoch, writes its checkpoint and
      calls `stopped(epoch)`: a line with the exact --resume command, exit status 128 + signal (130, 143).
      A second signal exits at once; the last checkpoint on disk stays.
    - `check(epoch, terms)`: the first non-finite loss term ends the run (exit 1) before its backward pass.
    - `check_weights(epoch, modules)` before every checkpoint: non-finite weights are never written, so the
      checkpoint on disk is always the last one with finite weights.
    - `exit(status, message)`: any other failure (a worker that died), with the last checkpoint's resume line.
    """

    def __init__(self, script: str):
        self.script, self.signum, self.checkpoint = script, None, None  # checkpoint: (path, epoch)
        self._previous = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}

    def _on_signal(self, signum, frame):
        name = signal.Signals(signum).name
        if self.signum is not None:  # os.write: safe inside a handler, unlike print
            os.write(2, f"\n{self.script}: second {name}: stopping now; {self.last()}\n".encode())
            os._exit(128 + signum)
        self.signum = signum
        os.write(2, f"\n{self.script}: {name}: stopping after this epoch, with a checkpoint "
                    f"(send it again to stop at once)\n".encode())

    @property
    def stop(self) -> bool:
        return self.signum is not None

    def saved(self, path: str, epoch: int):
        self.checkpoint = (path, epoch)

    def last(self) -> str:
        if self.checkpoint is None:
            return "no checkpoint was written yet"
        path, epoch = self.checkpoint
        return f"last checkpoint {path} (epoch {epoch}); resume with: python {sys.argv[0]} --resume {path}"

    def exit(self, status: int, message: str):
        self.close()
        print(f"{self.script}: {message}; {self.last()}", file=sys.stderr, flush=True)
        sys.exit(status)

    def stopped(self, epoch: int):
        self.exit(128 + self.signum, f"stopped by {signal.Signals(self.signum).name} after epoch {epoch}")

    def worker_died(self, error: Exception):
        """A LinearizedBatch worker ended: exit 1, or 128 + signal when a signal to the whole process group
        stopped the workers too."""
        if self.stop:
            self.exit(128 + self.signum, f"stopped during an epoch whose workers got the signal too ({error})")
        self.exit(1, f"error: {error}")

    def save(self, path: str, epoch: int, modules: dict, payload: dict):
        """Write a checkpoint: the weights of `modules` checked finite first (never written otherwise), then
        `payload` moved to the CPU (loadable without the training device) and saved atomically."""
        self.check_weights(epoch, modules)
        atomic_save(to_cpu(payload), path)
        self.saved(path, epoch)

    def check(self, epoch: int, terms: dict):
        bad = [f"{k} = {v}" for k, v in terms.items() if not math.isfinite(v)]
        if bad:
            self.exit(1, f"error: non-finite loss at epoch {epoch} ({', '.join(bad)}), stopped before its "
                         "gradient step; nothing of this epoch is saved")

    def check_weights(self, epoch: int, modules: dict):
        import torch

        for k, m in modules.items():
            tensors = m.state_dict().values() if hasattr(m, "state_dict") else [m]
            if not all(bool(torch.isfinite(t).all()) for t in tensors if t.is_floating_point()):
                self.exit(1, f"error: non-finite weights in {k} after epoch {epoch}; not written")

    def close(self):
        """Give the signals back to their previous handlers (the end of main, or a script run in-process)."""
        for s, h in self._previous.items():
            signal.signal(s, h)
        self._previous = {}


class ReplayBuffer:
    """A ring buffer of transitions, one CPU tensor (size, dim) per field (`dims`: {field: dim}), for the
    SAC scripts (linearizer_sac.py, diayn.py, dads.py). Its state travels in the checkpoint, so --resume
    samples the same minibatches as the uninterrupted run."""

    def __init__(self, size: int, dims: dict):
        import torch

        self.size, self.n, self.i = size, 0, 0  # capacity, filled, next write
        self.data = {k: torch.zeros(size, d) for k, d in dims.items()}

    def add(self, rows: dict):
        """rows: {field: (m, dim)}; past `size`, the oldest are overwritten."""
        import torch

        m = len(next(iter(rows.values())))
        idx = (torch.arange(m) + self.i) % self.size
        for k, v in rows.items():
            self.data[k][idx] = v.cpu()
        self.i, self.n = (self.i + m) % self.size, min(self.n + m, self.size)

    def sample(self, batch_size: int, device=None) -> dict:
        """A minibatch drawn uniformly, with replacement, from what is filled (torch's global generator)."""
        import torch

        return self.take(torch.randint(0, self.n, (batch_size,)), device)

    def take(self, rows, device=None) -> dict:
        """The transitions at `rows` (an index tensor), moved to `device`."""
        return {k: v[rows].to(device) if device is not None else v[rows] for k, v in self.data.items()}

    def state(self) -> dict:
        return {"buffer": {k: v[:self.n].clone() for k, v in self.data.items()}, "buffer_n": self.n, "buffer_i": self.i}

    def load(self, state: dict):
        self.n, self.i = state["buffer_n"], state["buffer_i"]
        for k, v in self.data.items():
            v[:self.n] = state["buffer"][k]


def close_all(*things):
    """The end of every training script, in one order: its RunControl (the signals given back), its
    SummaryWriter, its progress bar, then its envs (a list of them, or a batch env's worker processes)."""
    for thing in things:
        for t in thing if isinstance(thing, (list, tuple)) else [thing]:
            t.close()


class LogProgress:
    """The epoch loop's progress where stdout is not a terminal (a log file, nohup, CI, ablation.py's runs):
    one line on stdout every `every` seconds, "ibol.py: epoch 120/800 (15%)  1.5 min  sps=5300 ret=-1.20",
    with the figures of the last `set_postfix`. The same interface as the tqdm bar it stands in for."""

    def __init__(self, script: str, start: int, total: int, every: float, out=None):
        self.script, self.n, self.total, self.every, self.out = script, start, total, every, out
        self.postfix, self.t0 = {}, time.monotonic()
        self.last = self.t0

    def __iter__(self):
        for epoch in range(self.n, self.total):
            yield epoch
            self.n = epoch + 1
            now = time.monotonic()
            if now - self.last >= self.every:
                self.last = now
                figures = " ".join(f"{k}={v}" for k, v in self.postfix.items())
                print(f"{self.script}: epoch {self.n}/{self.total} ({100 * self.n / self.total:.0f}%)  "
                      f"{(now - self.t0) / 60:.1f} min  {figures}", file=self.out or sys.stdout, flush=True)

    def set_postfix(self, refresh: bool = False, **figures):
        self.postfix = figures

    def close(self):
        pass


def progress(script: str, start: int, total: int, every: float = 60.0):
    """The loop over epochs start..total-1: tqdm's bar on a terminal, else a `LogProgress` line every
    `every` seconds, so that a run in a log file says where it is instead of nothing for minutes."""
    if sys.stdout.isatty():
        from tqdm import tqdm

        return tqdm(range(start, total), initial=start, total=total, desc=script, mininterval=1.0)
    return LogProgress(script, start, total, every)
