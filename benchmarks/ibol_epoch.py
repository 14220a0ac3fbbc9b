"""Where an IBOL epoch on PointEnv goes: rollout, L-sample marginal, gradient steps (forward, backward, Adam).

    python benchmarks/ibol_epoch.py [--threads 1 2] [--epochs 30]

Prints milliseconds per epoch for each part at the default settings (64 trajectories x 50 steps, width 32,
L = 100, K = 16, 4 gradient steps), the implied wall-clock of the default and the paper's 5e3 epochs,
and the cost of --recompute-marginal (the authors' choice) for comparison.
"""

import argparse
import os
import sys
import time

import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
import ibol  # noqa: E402
import pointenv  # noqa: E402


def measure(threads: int, epochs: int, recompute: bool) -> dict:
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    args = ibol.resolve_args(ibol.Args(recompute_marginal=recompute))
    env = pointenv.make_batch_env(args.env, 0)
    low, high = torch.as_tensor(env.action_space.low), torch.as_tensor(env.action_space.high)
    nets = ibol.make_nets(args, env)
    opt = torch.optim.Adam([p for n in nets.values() for p in n.parameters()], lr=args.lr)
    t = {"rollout": 0.0, "marginal": 0.0, "forward": 0.0, "backward": 0.0, "adam": 0.0}
    for epoch in range(epochs + 3):  # 3 warm-up epochs
        if epoch == 3:
            t = dict.fromkeys(t, 0.0)
        t0 = time.perf_counter()
        batch = ibol.collect(args, env, nets, low, high)  # rollout, and the marginal unless recompute
        t1 = time.perf_counter()
        if not recompute:  # time one more marginal on the same batch to split collect's time
            ibol.log_pi_s_marginal(nets["pi_s"], batch["obs"], batch["log_x"], args.num_u_samples)
        t2 = time.perf_counter()
        t["marginal"] += t2 - t1
        t["rollout"] += (t1 - t0) - (t2 - t1)
        for _ in range(args.grad_steps):
            a = time.perf_counter()
            loss, _ = ibol.ibol_losses(args, nets, batch, 0.0)
            b = time.perf_counter()
            opt.zero_grad()
            loss.backward()
            c = time.perf_counter()
            opt.step()
            d = time.perf_counter()
            t["forward"] += b - a
            t["backward"] += c - b
            t["adam"] += d - c
    return {k: 1000 * v / epochs for k, v in t.items()}


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--epochs", type=int, default=30)
    a = p.parse_args()
    default_epochs = ibol.PRESETS["PointEnv"]["epochs"]
    print(f"IBOL epoch on PointEnv, ms per epoch (mean of {a.epochs} epochs after 3 warm-up)")
    print("threads  marginal-per-step  rollout  marginal  forward  backward  adam   total   "
          f"{default_epochs} epochs  5000 epochs")
    for threads in a.threads:
        for recompute in (False, True):
            r = measure(threads, a.epochs, recompute)
            total = sum(r.values())
            print(f"{threads:7d}  {str(recompute):17s}  {r['rollout']:7.1f}  {r['marginal']:8.1f}  {r['forward']:7.1f}  "
                  f"{r['backward']:8.1f}  {r['adam']:4.1f}  {total:6.1f}   {total * default_epochs / 6e4:8.1f} min  "
                  f"{total * 5000 / 6e4:6.1f} min")
    print("(with --recompute-marginal the marginal is inside 'forward', re-estimated at each of the 4 steps)")


if __name__ == "__main__":
    main()
