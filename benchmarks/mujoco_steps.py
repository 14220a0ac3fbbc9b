"""Environment steps per second on MuJoCo, and SAC gradient steps per second (the linearizer's costs).

    python benchmarks/mujoco_steps.py [--env Ant] [--steps 4000]

(a) raw single-process env.step with random actions, and (a') the same on env.unwrapped with the time limit
counted by hand (what gymnasium's wrappers cost); (b)
linearizer_sac.py's rollout collection (10 envs in lockstep, one batched policy forward per step) in this
process and (b') with --workers processes stepping the envs (linearizer_sac.py --workers N, the same states);
(c) pointenv.LinearizedBatch, the env IBOL steps on the linearizer (worker processes that each step a batch of
envs per message); and SAC updates per second at the small (2 x 256) and the paper's (2 x 1024) sizes with
minibatch 2048. The rates count the env steps that ran: where a fall ends an episode (Humanoid, DKitty), the
dead envs of a lockstep batch step no more.
"""

import argparse
import os
import sys
import tempfile
import time

import numpy as np
import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
import linearizer_sac as L  # noqa: E402
import pointenv  # noqa: E402


def make_actor(args, hidden):
    """A fresh actor for linearizer_sac.py's args (its goal dims), and the env it acts in."""
    env = pointenv.make_mujoco(args.env)
    dim, act = env.observation_space.shape[0], env.action_space.shape[0]
    goal_dim = len(L.goal_dims(args, dim))
    inputs = L.Inputs(torch.zeros(dim), torch.ones(dim), pointenv.MUJOCO[args.env]["loc_dims"])
    actor = L.Actor(inputs, dim, goal_dim, act, hidden, env.action_space.low, env.action_space.high)
    return env, actor, inputs, dim, goal_dim, act


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--env", default="Ant")
    p.add_argument("--steps", type=int, default=4000)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--sac-seconds", type=float, default=3.0, help="time per SAC rate measurement")
    a = p.parse_args()
    torch.set_num_threads(1)
    horizon = pointenv.MUJOCO[a.env]["horizon"]

    small, paper = L.resolve_args(L.Args(env=a.env)), L.resolve_args(L.Args(env=a.env, paper=True))
    env, actor, inputs, dim, goal_dim, act = make_actor(small, small.hidden)  # the small default
    env.reset(seed=0)
    t = time.perf_counter()
    for _ in range(a.steps):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset()
    raw = a.steps / (time.perf_counter() - t)
    print(f"(a) raw env.step, random actions, 1 process:        {raw:8.0f} steps/s")
    env.reset(seed=0)  # (a') the same steps past gymnasium's wrappers (TimeLimit, OrderEnforcing, the checker)
    t, n = time.perf_counter(), 0
    for _ in range(a.steps):
        _, _, term, _, _ = env.unwrapped.step(env.action_space.sample())
        n += 1
        if term or n == horizon:
            env.reset()
            n = 0
    bare = a.steps / (time.perf_counter() - t)
    print(f"(a') the same past gymnasium's wrappers:            {bare:8.0f} steps/s  ({bare / raw:.2f}x (a))")

    envs = [pointenv.make_mujoco(a.env) for _ in range(10)]
    episodes = max(1, a.steps // (10 * horizon))
    t, stepped = time.perf_counter(), 0  # the steps that ran: a fall ends an episode (Humanoid, DKitty)
    for ep in range(episodes):
        alive = L.collect(envs, actor, torch.zeros(10, goal_dim), range(ep * 10, ep * 10 + 10), horizon)[2]
        stepped += alive.sum()
    coll = float(stepped) / (time.perf_counter() - t)
    print(f"(b) linearizer rollout collection (10 envs, 2 x {small.hidden}): {coll:8.0f} steps/s  "
          f"({coll / raw:.0%} of (a))")
    for e in envs:
        e.close()
    batch = pointenv.LinearizedBatch(a.env, None, seed=0, workers=a.workers, macro_step=1)
    L.collect(batch, actor, torch.zeros(10, goal_dim), range(10), 2)  # warm-up: the workers' start
    t, stepped = time.perf_counter(), 0
    for ep in range(episodes):
        alive = L.collect(batch, actor, torch.zeros(10, goal_dim), range(ep * 10, ep * 10 + 10), horizon)[2]
        stepped += alive.sum()
    coll_w = float(stepped) / (time.perf_counter() - t)
    batch.close()
    print(f"(b') the same with {a.workers} worker processes:      {coll_w:8.0f} steps/s  ({coll_w / coll:.2f}x (b))")

    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "lin.pt2")
        L.export_linearizer(actor, small, path)
        batch = pointenv.LinearizedBatch(a.env, path, seed=0, workers=a.workers)
        n = 64
        batch.reset(n)
        batch.step(np.zeros((n, goal_dim), np.float32))  # warm-up
        t, stepped, live = time.perf_counter(), 0, n
        macro = max(1, a.steps // (n * batch.macro_step))
        for _ in range(macro):
            if live == 0:  # every env fell: new episodes (the reset is timed too)
                batch.reset(n)
                live = n
            batch.step(np.random.uniform(-1, 1, (n, goal_dim)).astype(np.float32))
            stepped += live * batch.macro_step  # at most: an env that falls mid-step steps fewer
            live = int((~batch.done).sum())
        lin = stepped / (time.perf_counter() - t)
        batch.close()
    print(f"(c) linearized env for IBOL ({a.workers} workers, {n} envs): {lin:8.0f} steps/s  ({lin / raw:.2f}x (a))")

    for args in (small, paper):  # 2 x 256 with a 2-d goal, 2 x 1024 with the paper's 29-d goal (Ant)
        hidden = args.hidden
        _, actor, inputs, dim, goal_dim, act = make_actor(args, hidden)
        q1, q2 = (L.QNet(inputs, dim, goal_dim, act, hidden) for _ in range(2))
        q1t, q2t = (L.QNet(inputs, dim, goal_dim, act, hidden) for _ in range(2))
        log_alpha = torch.tensor(-2.3, requires_grad=True)
        qo = torch.optim.Adam([*q1.parameters(), *q2.parameters()], 3e-4)
        po = torch.optim.Adam(actor.net.parameters(), 3e-4)
        b = 2048
        batch = dict(obs=torch.randn(b, dim), goal=torch.rand(b, goal_dim) * 2 - 1, a=torch.rand(b, act) * 2 - 1,
                     r=torch.randn(b), next=torch.randn(b, dim), done=torch.zeros(b))
        for threads in (1, 2):
            torch.set_num_threads(threads)
            k, t = 0, time.perf_counter()
            while time.perf_counter() - t < a.sac_seconds:
                alpha = log_alpha.exp().detach()
                ql = L.critic_loss(args, batch, actor, q1, q2, q1t, q2t, alpha)
                qo.zero_grad()
                ql.backward()
                qo.step()
                pl, _ = L.actor_loss(batch, actor, q1, q2, alpha)
                po.zero_grad()
                pl.backward()
                po.step()
                k += 1
            print(f"SAC gradient steps/s, 2 x {hidden:4d}, {goal_dim:2d}-d goal, minibatch {b}, {threads} thread(s): "
                  f"{k / (time.perf_counter() - t):6.1f}")
        torch.set_num_threads(1)


if __name__ == "__main__":
    main()
