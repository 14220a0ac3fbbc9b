"""Where a `--paper` epoch on the Ant linearizer goes, for IBOL and each '-L' baseline, against its floor.

    python benchmarks/paper_epoch.py [--methods ibol diayn valor dads] [--epochs 3] [--threads 2] [--workers 2]
                                     [--trajectories N]   (N: fewer than the paper's 64, a quick look)

Each method's own `main()` runs `--paper` on checkpoints/ant_linearizer.pt2 for --epochs epochs (the first is
a warm-up and not counted; the evaluation at the end is cut to 16 trajectories and not counted), with timers
around the parts of its loop:
- env step: `LinearizedBatch.step`, the round trip to the worker processes, which run the linearizer and the
  physics of their share of the envs;
- the rest of the rollout: the policy, the state normalizer and the action sampling in this process;
- IBOL's L-sample marginal (`log_pi_s_marginal`) and its gradient steps (forward, backward, Adam); a
  baseline's updates (`sac_update`, or VALOR's `gradient_steps`) and, for DADS, its skill-dynamics and
  relabelling passes (the rest of its epoch).
Then one worker's share of the envs is stepped here, in this process, for one epoch's steps, which splits the
worker's time into the linearizer's passes, the physics (`mujoco.mj_step`, frame skip included) and the rest
of gymnasium's `step`; what the round trip takes beyond that worker time is the cost of the pipes.

Floors: physics at this machine's `mj_step` rate, measured here alone on one thread; the networks (the
linearizer's passes, the marginal, the updates) at their matrix products' FLOPs, counted by
torch.utils.flop_counter on one call, over this machine's float32 GEMM rate on --threads threads (a
(4096, 512) x (512, 512) product). Prints one markdown table per method: seconds per epoch, share, floor.
"""

import argparse
import importlib.util
import os
import sys
import tempfile
import time

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

HERE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, HERE)
import pointenv  # noqa: E402

ANT_LIN = os.path.join(HERE, "checkpoints", "ant_linearizer.pt2")
SCRIPTS = {"ibol": "ibol.py", "diayn": "baselines/diayn.py", "valor": "baselines/valor.py", "dads": "baselines/dads.py"}
UPDATES = {"ibol": "gradient_steps", "diayn": "sac_update", "valor": "gradient_steps", "dads": "sac_update"}


def load(name: str):
    path = os.path.join(HERE, SCRIPTS[name])
    sys.path.insert(0, os.path.dirname(path))
    spec = importlib.util.spec_from_file_location(f"paper_epoch_{name}", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


class Timers:
    """Seconds inside each wrapped callable, and of whole epochs (the progress bar's iterations), from the
    second epoch on; `flops` counts one call of each wrapped network part."""

    def __init__(self):
        self.t, self.calls, self.epoch_starts, self.flops, self.counting = {}, {}, [], {}, False
        self.end = None  # when the last epoch's evaluation starts: the end of the timed training

    def on(self) -> bool:
        return len(self.epoch_starts) >= 2  # the first epoch is a warm-up

    def wrap(self, owner, attr: str, key: str, count_flops: bool = False):
        fn = getattr(owner, attr)

        def timed(*a, **k):
            if count_flops and key not in self.flops and not self.counting:
                self.counting = True
                with FlopCounterMode(display=False) as fc:
                    out = fn(*a, **k)
                self.counting, self.flops[key] = False, fc.get_total_flops()
                return out
            t0 = time.perf_counter()
            if key == "evaluation":  # the end of the timed training: its env steps are not counted
                self.end = t0
            out = fn(*a, **k)
            if self.on() and not self.counting and self.end is None:
                self.t[key] = self.t.get(key, 0.0) + time.perf_counter() - t0
                self.calls[key] = self.calls.get(key, 0) + 1
            return out
        setattr(owner, attr, timed)
        return fn


def run_method(name: str, a, gemm_rate: float) -> dict:
    import runs

    module, timers = load(name), Timers()
    progress = runs.progress

    def bar(script, start, total, every=60.0):  # epoch boundaries, from the loop's own iterator
        inner = progress(script, start, total, every=1e9)

        class Bar:
            def __iter__(self):
                for epoch in inner:
                    timers.epoch_starts.append(time.perf_counter())
                    yield epoch

            def __getattr__(self, k):
                return getattr(inner, k)
        return Bar()
    runs.progress = bar
    restore = []
    restore.append((pointenv.LinearizedBatch, "step", timers.wrap(pointenv.LinearizedBatch, "step", "env step")))
    restore.append((module, "collect", timers.wrap(module, "collect", "rollout")))
    restore.append((module, UPDATES[name], timers.wrap(module, UPDATES[name], "updates", count_flops=True)))
    restore.append((module, "evaluate", timers.wrap(module, "evaluate", "evaluation")))
    if name == "ibol":
        restore.append((module, "log_pi_s_marginal", timers.wrap(module, "log_pi_s_marginal", "marginal",
                                                                 count_flops=True)))
        restore.append((module, "ibol_losses", timers.wrap(module, "ibol_losses", "forward")))
        restore.append((torch.optim.Adam, "step", timers.wrap(torch.optim.Adam, "step", "adam")))
    out = tempfile.mkdtemp(prefix=f"paper_epoch_{name}_")
    args = module.Args(env="Ant", paper=True, linearizer=ANT_LIN, epochs=a.epochs + 1, threads=a.threads,
                       workers=a.workers, eval_trajectories=16, eval_every=10 ** 6, run_dir=os.path.join(out, "r"),
                       num_trajectories=a.trajectories)
    try:
        module.main(args)
    finally:
        runs.progress = progress
        for owner, attr, fn in restore:
            setattr(owner, attr, fn)
    epochs = len(timers.epoch_starts) - 1  # the timed ones
    per = {k: v / epochs for k, v in timers.t.items() if k != "evaluation"}
    per["total"] = (timers.end - timers.epoch_starts[1]) / epochs  # the final evaluation excluded
    # a floor per epoch: the FLOPs of one call times the calls per epoch
    floors = {k: timers.flops[k] * timers.calls.get(k, 0) / epochs / gemm_rate for k in timers.flops}
    resolved = module.resolve_args(module.Args(env="Ant", paper=True, linearizer=ANT_LIN,
                                               num_trajectories=a.trajectories))
    return {"per": per, "floors": floors, "calls": {k: v / epochs for k, v in timers.calls.items()},
            "args": resolved, "epochs": epochs, "gemm": gemm_rate}


def gemm_rate(threads: int) -> float:
    """float32 FLOP/s of a (4096, 512) x (512, 512) product on `threads` threads (the updates' shape class)."""
    torch.set_num_threads(threads)
    x, w = torch.randn(4096, 512), torch.randn(512, 512)
    for _ in range(5):
        x @ w
    n, t0 = 50, time.perf_counter()
    for _ in range(n):
        x @ w
    return n * 2 * 4096 * 512 * 512 / (time.perf_counter() - t0)


def worker_share(n_envs: int, steps: int, macro_step: int, threads: int = 1) -> dict:
    """One worker's share of an epoch stepped here: n_envs Ant envs under the linearizer for `steps` env steps
    each, timing the linearizer's passes, gymnasium's step and, separately, the raw physics (mj_step)."""
    import mujoco

    torch.set_num_threads(threads)
    policy, meta = pointenv.load_linearizer(ANT_LIN, "Ant")
    envs = [pointenv.make_mujoco("Ant") for _ in range(n_envs)]
    obs = np.stack([e.reset(seed=i)[0] for i, e in enumerate(envs)]).astype(np.float32)
    goals = np.random.default_rng(0).uniform(-1, 1, (n_envs, len(meta["goal_dims"])))
    goals = torch.as_tensor(goals, dtype=torch.float32)
    t_pol = t_env = 0.0
    with FlopCounterMode(display=False) as fc:
        policy(torch.as_tensor(obs), goals)
    lin_flops = fc.get_total_flops()
    for k in range(steps):
        t0 = time.perf_counter()
        with torch.no_grad():
            actions = policy(torch.as_tensor(obs), goals).numpy()
        t1 = time.perf_counter()
        for i, (e, act) in enumerate(zip(envs, actions)):
            o, _, term, trunc, _ = e.step(act)
            obs[i] = o
            if term or trunc:
                obs[i] = e.reset(seed=k)[0]
        t_env += time.perf_counter() - t1
        t_pol += t1 - t0
    u = envs[0].unwrapped
    model, data, skip = u.model, u.data, u.frame_skip
    t0 = time.perf_counter()
    for _ in range(steps * n_envs):
        mujoco.mj_step(model, data, skip)
    t_phys = time.perf_counter() - t0
    for e in envs:
        e.close()
    return {"linearizer": t_pol, "gym step": t_env, "physics": t_phys, "linearizer_flops": lin_flops * steps,
            "mj_steps": steps * n_envs * skip}


def table(name: str, r: dict, w: dict, workers: int, gemm1: float):
    per, total, gemm, floors = r["per"], r["per"]["total"], r["gemm"], r["floors"]
    rows = []
    env_step = per.get("env step", 0.0)
    worker_time = w["linearizer"] + w["gym step"]
    lin_floor = w["linearizer_flops"] / gemm1  # the workers run one thread each
    rows.append(("env step (round trip to the workers)", env_step, None))
    rows.append(("  in a worker: the linearizer's passes", w["linearizer"], lin_floor))
    rows.append(("  in a worker: the physics (mj_step)", w["physics"], w["physics"]))
    rows.append(("  in a worker: the rest of gymnasium's step", max(w["gym step"] - w["physics"], 0.0), 0.0))
    rows.append(("  the pipes and waiting (round trip - worker)", max(env_step - worker_time, 0.0), 0.0))
    rollout = per.get("rollout", 0.0) - per.get("marginal", 0.0)
    rows.append(("rollout in this process (policy, normalizer, sampling)", max(rollout - env_step, 0.0), None))
    if "marginal" in per:
        rows.append(("L-sample marginal", per["marginal"], floors.get("marginal")))
    upd = per.get("updates", 0.0)
    calls = r["calls"].get("updates", 0)
    rows.append((f"updates: `{UPDATES[name]}` x {calls:g}", upd, floors.get("updates")))
    if name == "ibol":
        fwd, adam = per.get("forward", 0.0), per.get("adam", 0.0)
        rows.append(("  forward (ibol_losses)", fwd, None))
        rows.append(("  backward", max(upd - fwd - adam, 0.0), None))
        rows.append(("  Adam", adam, None))
    accounted = env_step + max(rollout - env_step, 0.0) + per.get("marginal", 0.0) + upd
    rows.append(("the rest of the epoch" + (" (DADS: skill dynamics, relabelling)" if name == "dads" else ""),
                 max(total - accounted, 0.0), None))
    print(f"\n{name}: --paper on the Ant linearizer, {r['epochs']} epochs timed; {r['args'].num_trajectories} "
          f"trajectories, width {r['args'].hidden}; {workers} workers, torch {torch.__version__}, "
          f"{torch.backends.cpu.get_cpu_capability()}; GEMM {gemm / 1e9:.1f} GFLOP/s")
    print("| part | s / epoch | share | floor (s) |")
    print("|---|---|---|---|")
    for label, s, floor in rows:
        print(f"| {label} | {s:.3f} | {100 * s / total:.0f} % | {'' if floor is None else f'{floor:.3f}'} |")
    print(f"| **the epoch** | **{total:.3f}** | 100 % | |")


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--methods", nargs="+", default=list(SCRIPTS), choices=list(SCRIPTS))
    p.add_argument("--epochs", type=int, default=3, help="epochs timed, after one warm-up epoch")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--trajectories", type=int, default=None, help="trajectories an epoch (default: --paper's 64)")
    a = p.parse_args()
    if a.epochs < 1 or a.threads < 1 or a.workers < 1 or (a.trajectories is not None and a.trajectories < 1):
        p.error("--epochs, --threads, --workers and --trajectories must be >= 1")
    rate, rate1 = gemm_rate(a.threads), gemm_rate(1)
    w = None
    for name in a.methods:
        r = run_method(name, a, rate)
        if w is None:  # the same share of envs for every method: num_trajectories / workers, 20 x 10 steps
            n = -(-r["args"].num_trajectories // a.workers)
            w = worker_share(n, 200, 10)
        table(name, r, w, a.workers, rate1)


if __name__ == "__main__":
    main()
