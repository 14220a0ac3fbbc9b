"""Where an IBOL epoch on PointEnv goes: rollout, L-sample marginal, gradient steps (forward, backward, Adam).

    python benchmarks/ibol_epoch.py [--threads 1 2] [--epochs 30] [--against DIR]

Prints milliseconds per epoch for each part at the default settings (64 trajectories x 50 steps, width 32,
L = 100, K = 16, 4 gradient steps), with the share of each part, the implied wall-clock of the default and
of the paper's 5e3 epochs, for both ways of drawing the marginal's u (fresh per (s, g) pair, the default,
and one shared set) and for --recompute-marginal (the authors' schedule). With --against DIR (a checkout
of another commit, e.g. `git worktree add /tmp/parent HEAD~1`), that commit's ibol.py is measured in the
same run, interleaved with this one, so that a before/after pair shares the machine's state.
"""

import argparse
import dataclasses
import importlib.util
import os
import sys
import time

import torch

HERE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, HERE)
import pointenv  # noqa: E402

PARTS = ("rollout", "marginal", "forward", "backward", "adam")


def load_ibol(repo: str, name: str):
    """ibol.py of `repo` as module `name` (its own pointenv and metrics are the ones on the path)."""
    spec = importlib.util.spec_from_file_location(name, os.path.join(repo, "ibol.py"))
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


class Case:
    """One configuration to time: a module and its Args overrides, with its nets and optimizer."""

    def __init__(self, label: str, ibol, threads: int, **overrides):
        fields = {f.name for f in dataclasses.fields(ibol.Args)}
        self.label, self.ibol, self.threads = label, ibol, threads
        self.args = ibol.resolve_args(ibol.Args(**{k: v for k, v in overrides.items() if k in fields}))
        self.recompute = self.args.recompute_marginal
        torch.manual_seed(0)
        self.env = pointenv.make_batch_env(self.args.env, 0)
        self.low = torch.as_tensor(self.env.action_space.low)
        self.high = torch.as_tensor(self.env.action_space.high)
        self.nets = ibol.make_nets(self.args, self.env)
        self.opt = torch.optim.Adam([p for n in self.nets.values() for p in n.parameters()], lr=self.args.lr)
        self.t = dict.fromkeys(PARTS, 0.0)
        self.epochs = 0

    def marginal(self, batch):
        a, ibol = self.args, self.ibol
        actions = batch["suff_x"] if "suff_x" in batch else batch["log_x"]  # an older checkout's name for it
        if "marginal_u" in vars(a):
            return ibol.log_pi_s_marginal(self.nets["pi_s"], batch["obs"], actions, a.num_u_samples,
                                          a.marginal_u == "pair")
        return ibol.log_pi_s_marginal(self.nets["pi_s"], batch["obs"], actions, a.num_u_samples)

    def epoch(self, record: bool):
        torch.set_num_threads(self.threads)
        t, ibol = dict.fromkeys(PARTS, 0.0), self.ibol
        t0 = time.perf_counter()
        batch = ibol.collect(self.args, self.env, self.nets, self.low, self.high)  # rollout (+ marginal)
        t1 = time.perf_counter()
        if not self.recompute:  # one more marginal on the same batch splits collect's time
            self.marginal(batch)
        t2 = time.perf_counter()
        t["marginal"], t["rollout"] = t2 - t1, (t1 - t0) - (t2 - t1)
        for _ in range(self.args.grad_steps):
            a = time.perf_counter()
            loss, _ = ibol.ibol_losses(self.args, self.nets, batch, 0.0)
            b = time.perf_counter()
            self.opt.zero_grad()
            loss.backward()
            c = time.perf_counter()
            self.opt.step()
            d = time.perf_counter()
            t["forward"] += b - a
            t["backward"] += c - b
            t["adam"] += d - c
        if record:
            self.epochs += 1
            for k in PARTS:
                self.t[k] += t[k]

    def row(self, default_epochs: int) -> str:
        ms = {k: 1000 * v / self.epochs for k, v in self.t.items()}
        total = sum(ms.values())
        parts = "  ".join(f"{ms[k]:6.1f} ({100 * ms[k] / total:2.0f}%)" for k in PARTS)
        return (f"{self.threads:7d}  {self.label:40s}  {parts}  {total:6.1f}   {total * default_epochs / 6e4:5.1f} min"
                f"  {total * 5000 / 6e4:5.1f} min")


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--epochs", type=int, default=30)
    p.add_argument("--against", default=None, metavar="DIR", help="also time the ibol.py of this checkout")
    a = p.parse_args()
    here = load_ibol(HERE, "ibol_here")
    other = load_ibol(a.against, "ibol_against") if a.against else None
    default_epochs = here.PRESETS["PointEnv"]["epochs"]
    print(f"IBOL epoch on PointEnv, ms per epoch (share), mean of {a.epochs} epochs after 3 warm-up; the cases of "
          f"one thread count run interleaved, epoch by epoch")
    print(f"threads  {'case':40s}  {'rollout':>11s}  {'marginal':>11s}  {'forward':>11s}  {'backward':>11s}  "
          f"{'adam':>11s}   total   {default_epochs} ep.  5000 ep.")
    for threads in a.threads:
        cases = [Case("this: u per pair (default)", here, threads, marginal_u="pair"),
                 Case("this: u shared", here, threads, marginal_u="shared"),
                 Case("this: u per pair, --recompute-marginal", here, threads, marginal_u="pair",
                      recompute_marginal=True)]
        if other is not None:
            cases.insert(2, Case(f"{os.path.basename(os.path.normpath(a.against))}: defaults", other, threads))
        for epoch in range(a.epochs + 3):  # 3 warm-up epochs
            for case in cases:
                case.epoch(record=epoch >= 3)
        for case in cases:
            print(case.row(default_epochs), flush=True)
    print("(with --recompute-marginal the marginal is inside 'forward', re-estimated at each of the 4 steps)")


if __name__ == "__main__":
    main()
