"""SAC gradient steps per second with and without --bf16 (bfloat16 autocast), side by side in one run.

    python benchmarks/sac_bf16.py [--env Ant] [--hidden 1024] [--batch 2048] [--threads 2] [--seconds 5]

One step is what linearizer_sac.py does per gradient step: the critic loss of both Q functions (with the
target's policy sample), its backward and Adam step, then the actor loss, its backward and Adam step (the
alpha update, a scalar, is left out). The default is the paper's size: 2 x 1024 networks, minibatch 2048, the
paper's 29-d goal on Ant (--paper --goal-dims all). The two settings alternate in rounds, so that both see the
same machine load; each line is the mean over the rounds. bfloat16 autocast pays only on CPUs with bf16 matrix
units (AVX512-BF16 or AMX: `lscpu | grep -o 'avx512_bf16\\|amx_bf16'`) and on CUDA GPUs; elsewhere it emulates
bf16 and is slower. Also prints the largest difference of the two settings' losses on the same weights and
batch, the size of the rounding bf16 introduces.
"""

import argparse
import os
import subprocess
import sys
import time

import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
import linearizer_sac as L  # noqa: E402
import pointenv  # noqa: E402
import runs  # noqa: E402


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--env", default="Ant")
    p.add_argument("--hidden", type=int, default=1024)
    p.add_argument("--batch", type=int, default=2048)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--seconds", type=float, default=5.0, help="time per setting per round")
    p.add_argument("--rounds", type=int, default=3)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    args = L.resolve_args(L.Args(env=a.env, paper=True, hidden=a.hidden, batch_size=a.batch))
    env = pointenv.make_mujoco(a.env)
    dim, act = env.observation_space.shape[0], env.action_space.shape[0]
    goal_dim = len(L.goal_dims(args, dim))
    inputs = L.Inputs(torch.zeros(dim), torch.ones(dim), pointenv.MUJOCO[a.env]["loc_dims"])
    actor = L.Actor(inputs, dim, goal_dim, act, a.hidden, env.action_space.low, env.action_space.high)
    q1, q2, q1t, q2t = (L.QNet(inputs, dim, goal_dim, act, a.hidden) for _ in range(4))
    qo = torch.optim.Adam([*q1.net.parameters(), *q2.net.parameters()], 3e-4)
    po = torch.optim.Adam(actor.net.parameters(), 3e-4)
    b = a.batch
    batch = dict(obs=torch.randn(b, dim), goal=torch.rand(b, goal_dim) * 2 - 1, a=torch.rand(b, act) * 2 - 1,
                 r=torch.randn(b), next=torch.randn(b, dim), done=torch.zeros(b))
    alpha = torch.tensor(0.1)
    cpu = torch.device("cpu")

    def step(bf16):
        with runs.autocast(cpu, bf16):
            ql = L.critic_loss(args, batch, actor, q1, q2, q1t, q2t, alpha)
        qo.zero_grad()
        ql.backward()
        qo.step()
        with runs.autocast(cpu, bf16):
            pl, _ = L.actor_loss(batch, actor, q1, q2, alpha)
        po.zero_grad()
        pl.backward()
        po.step()

    with torch.no_grad():  # the rounding of bf16 on the same weights and batch (no sampling noise: the seed)
        losses = {}
        for bf16 in (False, True):
            torch.manual_seed(1)
            with runs.autocast(cpu, bf16):
                losses[bf16] = (float(L.critic_loss(args, batch, actor, q1, q2, q1t, q2t, alpha)),
                                float(L.actor_loss(batch, actor, q1, q2, alpha)[0]))
    flags = subprocess.run("lscpu", capture_output=True, text=True).stdout if sys.platform == "linux" else ""
    units = sorted({f for f in ("avx512_bf16", "amx_bf16") if f in flags}) or ["none"]
    print(f"torch {torch.__version__}, {a.threads} thread(s), bf16 matrix units: {', '.join(units)}")
    print(f"losses on the same weights and batch, float32 / bf16: critic {losses[False][0]:.5f} / "
          f"{losses[True][0]:.5f}, actor {losses[False][1]:.5f} / {losses[True][1]:.5f}")
    for bf16 in (False, True):  # warm-up
        step(bf16)
    rates = {False: [], True: []}
    for _ in range(a.rounds):
        for bf16 in (False, True):
            k, t = 0, time.perf_counter()
            while time.perf_counter() - t < a.seconds:
                step(bf16)
                k += 1
            rates[bf16].append(k / (time.perf_counter() - t))
    mean = {k: sum(v) / len(v) for k, v in rates.items()}
    for bf16 in (False, True):
        print(f"SAC gradient steps/s, 2 x {a.hidden}, {goal_dim}-d goal, minibatch {b}, "
              f"{'bf16 autocast' if bf16 else 'float32      '}: {mean[bf16]:6.2f}  "
              f"(rounds: {', '.join(f'{r:.2f}' for r in rates[bf16])})")
    print(f"bf16 / float32: {mean[True] / mean[False]:.2f}x")


if __name__ == "__main__":
    main()
