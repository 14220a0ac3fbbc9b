"""The linearizer of IBOL (Kim, Park, Kim, ICML 2021): goal-conditioned SAC, appendix H, I.3 and I.4.

A policy pi_lin(a | s, g) learns to move the agent's (normalized) state along the direction of a goal
g in [-1, 1]^D, D = the full observation dimension (--goal-dims all; the small default takes g over the
location dims only, see below). It is trained with SAC on the inner-product reward
of appendix H: cut each episode into macro steps of l env steps; macro step i earns
<g, s_{(i+1)l} - s_{il}> on normalized states, [code] divided by sqrt(D) and spread evenly over its l
steps. The location dims (x-y, or x) are hidden from the policy and the Q functions (appendix I.2), but
still count in the reward. The goal is drawn once per episode from 2 Beta(a, a) - 1 per dim ([code]).

SAC (appendix I.4): tanh-Gaussian policy, twin Q, automatic entropy with initial alpha 0.1 and target
-dim(A)/2, tau 0.005, gamma 0.99, Adam 3e-4, 4 gradient steps per epoch, 10 trajectories per epoch (5 for
Humanoid), with a replay buffer of 1e6 and minibatch 2048 or without one (4 full-batch steps on fresh
data, rewards normalized by an EMA of their mean/std; [code] the Ant setting). [code] time-limit steps
are terminal and the target networks are updated once per epoch.

Evaluation (appendix H): the state coverage of 2000 trajectories whose goals vary only in the location
dims, on a 32 x 32 grid (32 bins in 1-d), beside that of uniformly random actions over the same horizon
and ranges; the x-y traces of goals along 8 directions.

Output: `linearizer.pt2`, a torch.export program (the deterministic policy tanh(mean) with its state
normalization and the hidden dims inside) plus its metadata (env, l, hidden dims), which
`pointenv.load_linearizer` reads without importing this file; and `checkpoint.pt` with every network,
optimizer state, the replay buffer and the random streams, so `--resume` continues a run bit for bit (the
buffer makes it large: up to 1e6 transitions, about 280 MB on Ant).

Small default for two cores (2 x 256, 800 epochs, 64 SAC steps of 256 per epoch from a replay buffer,
targets moved every step, goals over the location dims only; Hopper 300 epochs of 512 SAC steps):
    python linearizer_sac.py --env Ant
Paper settings (goals over all D dims, 2 x 1024, 4 SAC steps, 1e5 epochs; days on a CPU):
    python linearizer_sac.py --env Ant --paper
Why the small default departs: the paper's 4 SAC steps per 2000 env steps need its 1e5 epochs, and with
a 29-d goal x-y is 2 of the 29 terms of the reward, too weak a signal for a short run to learn to travel
(docs/linearizer.md has the runs, and the coverage the small default reaches). --goal-dims all restores
the paper's goal space.
Figure 6 variants: --reward euclidean (on Ant with HIRO's goal ranges, appendix H), --macro-step {1, 10, 100}.
Optional video: --capture-video writes goals.gif, the figure's 8 goals rendered headless (MUJOCO_GL=egl).
--device cuda (or mps) runs the networks and the SAC updates on a GPU (rollouts, buffer and checkpoints stay
on the CPU); --bf16 autocasts their matrix products to bfloat16.
"""

from __future__ import annotations

import copy
import functools
import json
import math
import os
from dataclasses import dataclass
from typing import Literal, Optional

import numpy as np
import torch
import torch.nn as nn
import tyro

import metrics
import pointenv
import runs


@dataclass
class Args:
    env: str = "Ant"
    """MuJoCo env (pointenv.MUJOCO): Ant, HalfCheetah, Hopper, Humanoid, DKitty"""
    exp_name: str = "linearizer"
    """the experiment name in the run directory runs/{env}__{exp_name}__{seed}__{time}"""
    seed: int = 1
    """seed of random, numpy, torch and the envs"""
    threads: int = 1
    """torch CPU threads"""
    device: Optional[Literal["cpu", "cuda", "mps"]] = None
    """where the networks and their SAC updates run (default cpu); the rollouts, the replay buffer and the
    checkpoints stay on the CPU. On --resume: the run's own device unless given"""
    bf16: bool = False
    """bfloat16 autocast for the SAC updates (--device cpu or cuda); it pays only on hardware with bf16
    matrix units (benchmarks/sac_bf16.py)"""
    paper: bool = False
    """the paper's sizes (appendix I.3-I.4): 2 x 1024 networks, 1e5 epochs (3e5 Humanoid, 8e4 DKitty)"""
    epochs: Optional[int] = None
    """training epochs (default: 800 small, 300 on Hopper; the paper's count with --paper)"""
    hidden: Optional[int] = None
    """width of the 2-layer policy and Q networks (default: 256 small, 1024 with --paper)"""
    trajectories: Optional[int] = None
    """trajectories per epoch (appendix I.4: 10, 5 for Humanoid)"""
    grad_steps: Optional[int] = None
    """SAC gradient steps per epoch (appendix I.4: 4, with --paper; small default 64, 512 on Hopper)"""
    replay_buffer: Optional[bool] = None
    """--replay-buffer True/False: a buffer of --buffer-size with minibatches of --batch-size (small
    default; with --paper [code] all but Ant); without one, full-batch steps on fresh data with
    EMA-normalized rewards ([code] Ant)"""
    buffer_size: int = 1_000_000
    """replay buffer capacity in transitions (appendix I.4: 1e6)"""
    batch_size: Optional[int] = None
    """minibatch size with the replay buffer (appendix I.4: 2048, with --paper; small default 256)"""
    lr: float = 3e-4
    """Adam learning rate of policy, Q functions and alpha (appendix I.4: 3e-4)"""
    gamma: float = 0.99
    """discount (appendix I.4)"""
    tau: float = 0.005
    """target smoothing coefficient (appendix I.4)"""
    target_update: Optional[Literal["step", "epoch"]] = None
    """when the targets move by tau: once per epoch ([code], with --paper's 4 steps per epoch) or after
    every gradient step (small default: with 64 steps per epoch, once per epoch lags 64x behind)"""
    alpha: float = 0.1
    """initial entropy coefficient (appendix I.4: 0.1), tuned automatically"""
    target_entropy_scale: float = 0.5
    """target entropy = -scale * dim(A) (appendix I.4: -dim(A)/2)"""
    goal_prior_beta: Optional[float] = None
    """a of the goal prior 2 Beta(a, a) - 1 (appendix I.4: 1 for Ant and Humanoid, 2 otherwise)"""
    goal_dims: Optional[Literal["all", "positions", "loc"]] = None
    """which state dims the goal g spans: all = every dim (appendix H; with --paper), positions = the qpos
    dims without velocities (appendix I.7, HIRO's goal space; the default with --reward euclidean), loc =
    the location dims only (the small default: x-y is 2 of Ant's 29 dims; see the module docstring)"""
    reward: Literal["inner", "euclidean"] = "inner"
    """inner: <g, s_{(i+1)l} - s_{il}> (appendix H); euclidean: HIRO-style distance (figure 6)"""
    goal_scale: Optional[Literal["hiro", "normalized"]] = None
    """--reward euclidean: hiro = the goal g in [-1, 1] scaled by HIRO's goal ranges, distances in raw state
    units (appendix H; the default on Ant, the only env HIRO gives ranges for); normalized = g and the
    distance in normalized state units, as the inner-product reward (the default elsewhere)"""
    macro_step: int = 10
    """l, the macro step of the reward (appendix H: 10; figure 6 compares 1, 10, 100)"""
    alive_bonus: Optional[float] = None
    """reward added per step (appendix I.2: 0.03 for Humanoid, 0 otherwise)"""
    reward_norm: Optional[bool] = None
    """--reward-norm True/False: rewards as (r - mean) / std with an EMA of the batch statistics ([code]
    without a buffer; with a buffer the sampled minibatches are scaled by the same statistics), r / std on
    the envs whose episodes end (TERMINATES: Humanoid, DKitty), where a shift would change the best policy. Default:
    on in the small preset; with --paper only without a buffer, as in the code"""
    reward_ema: float = 0.99
    """keep rate of the EMA of the reward mean/std ([code] 0.99)"""
    norm_trajectories: int = 200
    """random-action trajectories of length 50 for the state statistics (appendix I.4: 10000)"""
    eval_trajectories: int = 2000
    """trajectories for the state coverage (appendix H: 2000)"""
    eval_every: int = 0
    """epochs between evaluations (0: only at the end)"""
    workers: int = 2
    """processes stepping MuJoCo: the training rollouts (1: in this process) and the evaluation; the states,
    and so the run, are the same for any N (the actions are drawn in this process)"""
    checkpoint_every: int = 100
    """epochs between (atomic) checkpoints; the last epoch always writes one"""
    capture_video: bool = False
    """optional: at the end, goals.gif of the 8 goal directions of traces.png rendered headless
    (pointenv.record_video, about 1 minute)"""
    run_dir: Optional[str] = None
    """run directory (refused if it exists); default runs/{env}__{exp_name}__{seed}__{time}"""
    resume: Optional[str] = None
    """continue the run of this checkpoint.pt (replay buffer included) with its saved args (only --epochs
    may change); bit-exact with the uninterrupted run"""


ENV_PRESETS = {  # appendix I.2-I.4 and [code]
    "Ant": dict(goal_prior_beta=1.0, replay_buffer=False, trajectories=10, alive_bonus=0.0, paper_epochs=100_000),
    "HalfCheetah": dict(goal_prior_beta=2.0, replay_buffer=True, trajectories=10, alive_bonus=0.0, paper_epochs=100_000),
    "Hopper": dict(goal_prior_beta=2.0, replay_buffer=True, trajectories=10, alive_bonus=0.0, paper_epochs=100_000),
    "Humanoid": dict(goal_prior_beta=1.0, replay_buffer=True, trajectories=5, alive_bonus=0.03, paper_epochs=300_000),
    "DKitty": dict(goal_prior_beta=2.0, replay_buffer=True, trajectories=10, alive_bonus=0.0, paper_epochs=80_000),
}
POS_DIMS = {"Ant": 15, "HalfCheetah": 9, "Hopper": 6, "Humanoid": 24, "DKitty": 18}  # qpos part of the observation
# Envs whose episodes end early (appendix I.2: Humanoid's and D'Kitty's falls). There --reward-norm only divides by the std:
# subtracting the mean is harmless when every episode runs to the horizon, but with terminations it changes
# which policy is best (the normalized rewards average 0, so the alive bonus cancels and ending an episode
# costs nothing). Measured (docs/linearizer.md): with the mean subtracted the small default fell after 48 of 1000 steps
# on average; with the std only, 69.5 at 400 epochs. Longer, but it still falls.
TERMINATES = {"Humanoid", "DKitty"}
# appendix H: the Euclidean reward uses HIRO's goal ranges (Nachum et al., 2018: Ant's high-level action
# bounds), +-(x, y, z, the torso quaternion, then hip and ankle of each leg) over Ant's 15 qpos dims, raw units
HIRO_GOAL_RANGE = {"Ant": (10, 10, 0.5, 1, 1, 1, 1, 0.5, 0.3, 0.5, 0.3, 0.5, 0.3, 0.5, 0.3)}
# what a checkpoint or record saved before these fields existed was trained with: it resumes, and its record
# (grids/migrate.py) matches, as that run
OLDER_ARGS = {"goal_scale": "normalized"}
# Small default for two cores: the appendix's 4 SAC steps per 2000 env steps need its 1e5 epochs, so
# the small schedule takes 64 steps of minibatch 256 from a replay buffer per epoch instead.
SMALL = dict(epochs=800, hidden=256, grad_steps=64, batch_size=256, replay_buffer=True, reward_norm=True,
             target_update="step")
# Hopper's small default takes 8x the SAC steps per epoch, for 300 epochs (1.5 M env steps, 1.5e5 steps of
# 256): at 64 per epoch (one per 78 env steps) most goals lunge 1-1.6 m and stop, even after 1.5 M env steps;
# at 512 they travel 7-9 m either way by 0.5 M (docs/linearizer.md, "Hopper").
SMALL_ENV = {"Hopper": dict(epochs=300, grad_steps=512)}
LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


fail = functools.partial(runs.fail, "linearizer_sac.py")  # fail(msg): one line on stderr, exit status 2


def resolve_args(args: Args) -> Args:
    """Validate, and fill the env and size presets into every field left at None."""
    if args.env not in ENV_PRESETS:
        fail(f"unknown env {args.env!r}; known: {', '.join(ENV_PRESETS)}")
    runs.check_args(args, "linearizer_sac.py")  # finite floats, a device this machine has
    preset = ENV_PRESETS[args.env]
    sizes = (dict(epochs=preset["paper_epochs"], hidden=1024, grad_steps=4, batch_size=2048, target_update="epoch")
             if args.paper else {**SMALL, **SMALL_ENV.get(args.env, {})})
    for k, v in {**preset, **sizes}.items():
        if hasattr(args, k) and getattr(args, k) is None:
            setattr(args, k, v)
    if args.goal_dims is None:
        args.goal_dims = "positions" if args.reward == "euclidean" else ("all" if args.paper else "loc")
    if args.reward == "euclidean" and args.goal_dims == "all":
        fail("--reward euclidean excludes the velocity dims from the goal (HIRO): --goal-dims positions or loc")
    if args.goal_scale is None:
        args.goal_scale = "hiro" if args.reward == "euclidean" and args.env in HIRO_GOAL_RANGE else "normalized"
    if args.goal_scale == "hiro" and (args.reward != "euclidean" or args.env not in HIRO_GOAL_RANGE):
        fail(f"--goal-scale hiro is HIRO's goal ranges for --reward euclidean on {', '.join(HIRO_GOAL_RANGE)}")
    if args.reward_norm is None:  # --paper: [code] normalizes only without a replay buffer
        args.reward_norm = not args.replay_buffer
    horizon = pointenv.MUJOCO[args.env]["horizon"]
    if args.macro_step < 1 or horizon % args.macro_step:
        fail(f"--macro-step {args.macro_step} must divide {args.env}'s horizon {horizon}")
    for k in ("epochs", "hidden", "trajectories", "grad_steps", "batch_size", "eval_trajectories",
              "workers", "checkpoint_every", "norm_trajectories", "threads"):
        if getattr(args, k) < 1:
            fail(f"--{k.replace('_', '-')} must be >= 1")
    if not (args.goal_prior_beta > 0 and args.lr > 0 and args.alpha > 0 and 0 < args.gamma <= 1):
        fail("--goal-prior-beta, --lr, --alpha must be > 0 and --gamma in (0, 1]")
    return args


def goal_dims(args: Args, dim: int) -> list[int]:
    """The state dims the goal spans (--goal-dims), in order."""
    return {"all": list(range(dim)), "positions": list(range(POS_DIMS[args.env])),
            "loc": list(pointenv.MUJOCO[args.env]["loc_dims"])}[args.goal_dims]


# ----------------------------------------------------------------------------------------------------
# networks (appendix I.3: tanh in the policy, ReLU in Q)
class Inputs(nn.Module):
    """[normalized state with the location dims zeroed (appendix I.2, [code]), goal] as one vector."""

    def __init__(self, mean: torch.Tensor, std: torch.Tensor, hidden_dims):
        super().__init__()
        mask = torch.ones_like(mean)
        mask[list(hidden_dims)] = 0.0
        self.register_buffer("mean", mean.float())
        self.register_buffer("std", std.float())
        self.register_buffer("mask", mask.float())

    def forward(self, obs: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        return torch.cat([(obs - self.mean) / self.std * self.mask, goal], -1)


def mlp(n_in: int, hidden: int, n_out: int, act) -> nn.Sequential:
    return nn.Sequential(nn.Linear(n_in, hidden), act(), nn.Linear(hidden, hidden), act(), nn.Linear(hidden, n_out))


class Actor(nn.Module):
    """tanh-Gaussian pi_lin(a | s, g), rescaled to the env's action box."""

    def __init__(self, inputs: Inputs, dim: int, goal_dim: int, act_dim: int, hidden: int, low, high):
        super().__init__()
        self.inputs = inputs
        self.net = mlp(dim + goal_dim, hidden, 2 * act_dim, nn.Tanh)
        self.register_buffer("scale", torch.as_tensor((high - low) / 2, dtype=torch.float32))
        self.register_buffer("bias", torch.as_tensor((high + low) / 2, dtype=torch.float32))

    def forward(self, obs: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """The deterministic action tanh(mean), in env units: what the linearized env runs."""
        mean, _ = self.net(self.inputs(obs, goal)).float().chunk(2, -1)
        return torch.tanh(mean) * self.scale + self.bias

    def sample(self, obs: torch.Tensor, goal: torch.Tensor):
        """-> action in [-1, 1] (reparameterized) and its log-probability (with the tanh correction)."""
        # .float(): under --bf16 only the MLP runs in bfloat16; the tanh correction needs float32 near |a| = 1
        mean, log_std = self.net(self.inputs(obs, goal)).float().chunk(2, -1)
        log_std = log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
        normal = torch.distributions.Normal(mean, log_std.exp())
        pre = normal.rsample()
        a = torch.tanh(pre)
        log_prob = (normal.log_prob(pre) - torch.log(1 - a.pow(2) + 1e-6)).sum(-1)
        return a, log_prob


class QNet(nn.Module):
    def __init__(self, inputs: Inputs, dim: int, goal_dim: int, act_dim: int, hidden: int):
        super().__init__()
        self.inputs = inputs
        self.net = mlp(dim + goal_dim + act_dim, hidden, 1, nn.ReLU)

    def forward(self, obs, goal, a):
        return self.net(torch.cat([self.inputs(obs, goal), a], -1)).float().squeeze(-1)


def make_nets(args: Args, inputs: Inputs, dim: int, goal_dim: int, act_dim: int, low, high, device) -> dict:
    """The actor, the twin Q functions and their targets, all reading one Inputs (the state normalization and
    the hidden location dims), on `device`."""
    actor = Actor(inputs, dim, goal_dim, act_dim, args.hidden, low, high)
    q1, q2, q1_t, q2_t = (QNet(inputs, dim, goal_dim, act_dim, args.hidden) for _ in range(4))
    q1_t.load_state_dict(q1.state_dict())
    q2_t.load_state_dict(q2.state_dict())
    nets = {"actor": actor, "q1": q1, "q2": q2, "q1_t": q1_t, "q2_t": q2_t}
    return {k: m.to(device) for k, m in nets.items()}  # the shared Inputs move once, with the first of them


# ----------------------------------------------------------------------------------------------------
# rewards (appendix H)
def inner_product_reward(states_n: torch.Tensor, goal: torch.Tensor, macro_step: int) -> torch.Tensor:
    """states_n (n, T + 1, G) normalized, restricted to the goal dims, goal (n, G) -> rewards (n, T).

    Macro step i earns <g, s_{(i+1)l} - s_{il}> / sqrt(G), spread evenly over its l steps ([code]).
    """
    n, t1, dim = states_n.shape
    starts = states_n[:, :-1:macro_step]  # (n, T / l, D)
    ends = states_n[:, macro_step::macro_step]
    r = ((ends - starts) * goal[:, None]).sum(-1) / math.sqrt(dim) / macro_step  # (n, T / l)
    return r.repeat_interleave(macro_step, 1)


def euclidean_reward(states: torch.Tensor, goal: torch.Tensor, macro_step: int) -> torch.Tensor:
    """HIRO-style (figure 6): at each step of macro step i, -||s_{t+1} - (s_{il} + g)|| / sqrt(G) over the
    goal dims (positions: the velocity dims are excluded from the goal). states (n, T + 1, G) restricted to
    the goal dims and goal (n, G) in one unit: raw with HIRO's ranges (`hiro_goal`), else normalized.
    -> rewards (n, T)."""
    n, t1, dim = states.shape
    starts = states[:, :-1:macro_step].repeat_interleave(macro_step, 1)  # (n, T, G)
    return -(states[:, 1:] - (starts + goal[:, None])).norm(dim=-1) / math.sqrt(dim)


def hiro_goal(env: str, goal: torch.Tensor, gd: list) -> torch.Tensor:
    """goal (n, G) in [-1, 1] over the goal dims gd -> the HIRO goal in raw units: each dim times its range
    (appendix H), so a goal of 1 in x asks for 10 m where the normalized one asks for one std of x."""
    return goal * torch.tensor(HIRO_GOAL_RANGE[env], dtype=goal.dtype)[gd]


# ----------------------------------------------------------------------------------------------------
# the data SAC learns from: transitions with their rewards, a replay buffer, the reward normalizer
def transitions(args: Args, states: torch.Tensor, actions: torch.Tensor, alive: torch.Tensor, goals: torch.Tensor,
                mean: torch.Tensor, std: torch.Tensor, gd: list) -> tuple[dict, torch.Tensor]:
    """An epoch's episodes -> its live transitions {obs, goal, a, r, next, done} (each (M, .), M the live steps)
    and the rewards per step (n, T) for the logs. The reward (appendix H) is computed over the goal dims, on
    normalized states (on raw ones for the Euclidean reward with HIRO's ranges); [code] the time-limit step
    is terminal, and so is the step into a termination."""
    n, horizon = alive.shape
    if args.reward == "euclidean" and args.goal_scale == "hiro":  # appendix H: HIRO's ranges, raw units
        rewards = euclidean_reward(states[..., gd], hiro_goal(args.env, goals, gd), args.macro_step)
    else:
        reward = inner_product_reward if args.reward == "inner" else euclidean_reward
        rewards = reward(((states - mean) / std)[..., gd], goals, args.macro_step)
    rewards = rewards + args.alive_bonus  # (n, T)
    done = torch.zeros_like(rewards)
    done[:, -1] = 1.0  # [code] the time-limit step is terminal
    done = torch.maximum(done, 1 - torch.cat([alive[:, 1:], torch.zeros(n, 1)], 1))  # a termination
    keep = alive.reshape(-1) > 0
    dim, act_dim = states.shape[-1], actions.shape[-1]
    flat = {"obs": states[:, :-1].reshape(-1, dim), "goal": goals[:, None].expand(-1, horizon, -1).reshape(-1, len(gd)),
            "a": actions.reshape(-1, act_dim), "r": rewards.reshape(-1, 1), "next": states[:, 1:].reshape(-1, dim),
            "done": done.reshape(-1, 1)}
    return {k: x[keep] for k, x in flat.items()}, rewards


class RewardNormalizer:
    """--reward-norm ([code]): an EMA of the batch reward mean and variance, updated once an epoch before use;
    r -> (r - mean) / std, or r / std on the envs whose episodes end (TERMINATES)."""

    def __init__(self, rate: float, env: str, stats=(None, None)):
        self.rate, self.env = rate, env
        self.mean, self.var = stats

    def update(self, r: torch.Tensor):
        bm, bv = r.mean().item(), r.var().item()
        self.mean = bm if self.mean is None else self.rate * self.mean + (1 - self.rate) * bm
        self.var = bv if self.var is None else self.rate * self.var + (1 - self.rate) * bv

    def __call__(self, r: torch.Tensor) -> torch.Tensor:
        return (r - (0.0 if self.env in TERMINATES else self.mean)) / math.sqrt(self.var + 1e-8)


def random_state_stats(env_name: str, n: int, seed: int, length: int = 50):
    """Mean/std of the states of n random-action trajectories of `length` steps (appendix I.4)."""
    env = pointenv.make_mujoco(env_name, horizon=length)
    env.action_space.seed(seed)
    states = []
    for i in range(n):
        o, _ = env.reset(seed=seed + i)
        states.append(o)
        for _ in range(length):
            o, _, term, trunc, _ = env.step(env.action_space.sample())
            states.append(o)
            if term:
                break
    env.close()
    s = np.stack(states)
    return torch.as_tensor(s.mean(0), dtype=torch.float32), torch.as_tensor(s.std(0) + 1e-8, dtype=torch.float32)


def collect(envs, actor: Actor, goals: torch.Tensor, seeds, horizon: int):
    """One episode per env in lockstep with the stochastic policy -> states (n, T+1, D), actions
    (n, T, A) in [-1, 1], alive mask (n, T) (0 after a termination). envs: a list of envs stepped here, or
    (--workers N > 1) a pointenv.LinearizedBatch whose N processes step them: the same states, as the
    actions are drawn here either way."""
    workers = isinstance(envs, pointenv.LinearizedBatch)
    n = len(seeds)
    obs = (envs.reset(n, seeds) if workers else
           np.stack([e.reset(seed=int(s))[0] for e, s in zip(envs, seeds)]).astype(np.float32))
    states, actions, alive = [obs.copy()], [], []  # obs is updated in place below (here)
    live = np.ones(n, bool)
    for _ in range(horizon):
        with torch.no_grad():
            a, _ = actor.sample(torch.as_tensor(obs), goals)
        a_env = (a * actor.scale + actor.bias).numpy()
        alive.append(live.copy())
        if workers:  # one env step of each live env, in the worker processes
            obs = envs.act(a_env)
            live = ~envs.done
        else:
            for i in np.flatnonzero(live):
                o, _, term, _, _ = envs[i].step(a_env[i])
                obs[i] = o
                live[i] = not term
        states.append(obs.copy())
        actions.append(a.numpy())
    return (torch.as_tensor(np.stack(states, 1)), torch.as_tensor(np.stack(actions, 1)),
            torch.as_tensor(np.stack(alive, 1), dtype=torch.float32))


def figure_goals(args: Args, dim: int):
    """The 8 directions of the traces figure (1-d: 8 evenly spaced x-goals), and their goals (8, G),
    zero outside the location dims."""
    loc, gd = pointenv.MUJOCO[args.env]["loc_dims"], goal_dims(args, dim)
    angles = np.arange(8) * np.pi / 4
    directions = (np.stack([np.cos(angles), np.sin(angles)], 1) if len(loc) == 2
                  else np.linspace(-1, 1, 8)[:, None])
    goals = np.zeros((8, len(gd)), np.float32)
    goals[:, [gd.index(d) for d in loc]] = directions
    return directions, goals


def evaluate(args: Args, lin_path: str, run_dir: str, epoch: int) -> dict:
    """State coverage of the linearizer against random actions (appendix H), and the traces figure."""
    loc = pointenv.MUJOCO[args.env]["loc_dims"]
    rng = np.random.default_rng(args.seed + 10_000)
    horizon = pointenv.MUJOCO[args.env]["horizon"]
    probe = pointenv.make_mujoco(args.env)
    dim = probe.observation_space.shape[0]
    probe.close()
    gd = goal_dims(args, dim)
    loc_g = [gd.index(d) for d in loc]  # where the location dims sit in the goal vector
    goals = np.zeros((args.eval_trajectories, len(gd)), np.float32)  # goals vary only in the location dims
    goals[:, loc_g] = 2 * rng.beta(args.goal_prior_beta, args.goal_prior_beta, (len(goals), len(loc))) - 1
    directions, fig_goals = figure_goals(args, dim)
    paths = {}
    for key, ckpt, g in (("linearizer", lin_path, np.concatenate([goals, fig_goals])),
                         ("random", None, goals)):
        batch = pointenv.LinearizedBatch(args.env, ckpt, args.seed + 10_000, args.workers, macro_step=horizon)
        batch.reset(len(g))
        batch.step(g)
        paths[key] = batch.trace  # (n, T, len(loc))
        batch.close()
    lin, fig_paths, rnd = paths["linearizer"][:-8], paths["linearizer"][-8:], paths["random"]
    ranges = metrics.minmax_range(lin.reshape(-1, len(loc)), rnd.reshape(-1, len(loc)))  # the same ranges
    cov = {k: metrics.coverage(p.reshape(-1, len(loc)), ranges) for k, p in (("linearizer", lin), ("random", rnd))}
    result = {"epoch": epoch, "env": args.env, "trajectories": len(lin), "bins": 32, "cells": 32 ** len(loc),
              "ranges": ranges, "coverage": cov["linearizer"], "coverage_random": cov["random"],
              "coverage_ratio": cov["linearizer"] / max(cov["random"], 1), "policy": "mode"}
    with open(os.path.join(run_dir, "metrics.json"), "w") as f:
        json.dump(result, f, indent=1)
    plot_traces(fig_paths, directions, result, os.path.join(run_dir, "traces.png"),
                f"{os.path.basename(run_dir)}  epoch {epoch}")
    return result


def plot_traces(paths, directions, result, path, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import hsv_to_rgb

    fig, ax = plt.subplots(figsize=(5.5, 5.2))
    for i, (p, d) in enumerate(zip(paths, directions)):
        c = hsv_to_rgb([(i / len(paths)) % 1.0, 0.9, 0.85])
        if p.shape[1] == 2:
            ax.plot(p[:, 0], p[:, 1], color=c, lw=1.3)
            ax.plot(*p[-1], "o", color=c, ms=3)
        else:  # 1-d location: x against time
            ax.plot(np.arange(len(p)), p[:, 0], color=c, lw=1.3, label=f"g_x = {d[0]:+.2f}")
    ax.set_title(f"goals along 8 directions; coverage {result['coverage']}/{result['cells']} "
                 f"(random {result['coverage_random']})", fontsize=9)
    if paths.shape[-1] == 2:
        ax.set_aspect("equal")
    else:
        ax.set(xlabel="step", ylabel="x")
        ax.legend(fontsize=6)
    ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def export_linearizer(actor: Actor, args: Args, path: str):
    """The deterministic policy with its normalization inside, as a torch.export program with its metadata."""
    dim = int(actor.inputs.mean.numel())
    gd = goal_dims(args, dim)
    meta = {"env": args.env, "macro_step": args.macro_step, "loc_dims": list(pointenv.MUJOCO[args.env]["loc_dims"]),
            "obs_dim": dim, "act_dim": int(actor.scale.numel()), "reward": args.reward, "goal_dims": gd}
    batch = torch.export.Dim("batch", min=1)
    program = torch.export.export(actor.eval(), (torch.zeros(2, dim), torch.zeros(2, len(gd))),
                                  dynamic_shapes=({0: batch}, {0: batch}))
    runs.atomic_save(program, path, save=lambda p, f: torch.export.save(p, f, extra_files={"meta.json": json.dumps(meta)}))
    actor.train()


# ----------------------------------------------------------------------------------------------------
# SAC (appendix I.4)
def critic_loss(args, batch, actor, q1, q2, q1_t, q2_t, alpha):
    """0.5 MSE of both Q functions to r + gamma (1 - d) (min Q'(s', a') - alpha log pi(a' | s'))."""
    obs, goal, a, r, nxt, done = (batch[k] for k in ("obs", "goal", "a", "r", "next", "done"))
    with torch.no_grad():
        a2, logp2 = actor.sample(nxt, goal)
        target = r + args.gamma * (1 - done) * (torch.min(q1_t(nxt, goal, a2), q2_t(nxt, goal, a2)) - alpha * logp2)
    return 0.5 * ((q1(obs, goal, a) - target).pow(2).mean() + (q2(obs, goal, a) - target).pow(2).mean())


def actor_loss(batch, actor, q1, q2, alpha):
    """E[alpha log pi(a | s) - min Q(s, a)], a ~ pi reparameterized; also returns log pi (detached)."""
    obs, goal = batch["obs"], batch["goal"]
    a, logp = actor.sample(obs, goal)
    return (alpha * logp - torch.min(q1(obs, goal, a), q2(obs, goal, a))).mean(), logp.detach()


def alpha_loss(log_alpha, logp, target_entropy):
    """Automatic entropy adjustment: -log alpha (log pi + H_target)."""
    return -(log_alpha * (logp + target_entropy)).mean()


@torch.no_grad()
def soft_update(tau: float, *pairs):
    """target <- (1 - tau) target + tau online, for each (online, target) pair."""
    for net, tgt in pairs:
        for p, pt in zip(net.net.parameters(), tgt.net.parameters()):
            pt.mul_(1 - tau).add_(tau * p)


def sac_update(args: Args, batch: dict, nets: dict, optimizers: dict, log_alpha, target_entropy: float,
               control, epoch: int) -> dict:
    """One SAC step on a minibatch {obs, goal, a, r, next, done} (r normalized, r and done (B,)): [code] the Q
    functions, then the policy, then alpha, each loss checked finite before its backward pass; with
    --target-update step, the target networks follow."""
    actor, q1, q2, q1_t, q2_t = (nets[k] for k in ("actor", "q1", "q2", "q1_t", "q2_t"))
    device = log_alpha.device
    alpha = log_alpha.exp().detach()

    def step(optimizer, name, loss):
        control.check(epoch, {name: loss.item()})
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    with runs.autocast(device, args.bf16):  # --bf16: the forward passes in bfloat16
        q_loss = critic_loss(args, batch, actor, q1, q2, q1_t, q2_t, alpha)
    step(optimizers["q"], "losses/q", q_loss)
    with runs.autocast(device, args.bf16):
        pi_loss, logp = actor_loss(batch, actor, q1, q2, alpha)
    step(optimizers["pi"], "losses/policy", pi_loss)
    step(optimizers["alpha"], "losses/alpha_loss", alpha_loss(log_alpha, logp, target_entropy))
    if args.target_update == "step":
        soft_update(args.tau, (q1, q1_t), (q2, q2_t))
    return {"losses/q": q_loss.item(), "losses/policy": pi_loss.item(), "losses/log_pi": logp.mean().item()}


def restore(ckpt: dict, path: str, nets: dict, optimizers: dict, log_alpha, buffer, rng, device):
    """Everything the next epoch reads: the networks, alpha, the optimizers, the buffer, the random streams ->
    (the epoch, the reward statistics); a checkpoint that does not fit is one line and exit 2."""
    try:
        for k, m in nets.items():
            m.load_state_dict(ckpt["model"][k])
        for k, o in optimizers.items():
            o.load_state_dict(ckpt["optimizer"][k])
        with torch.no_grad():
            log_alpha.copy_(ckpt["model"]["log_alpha"])
        if buffer is not None:
            buffer.load(ckpt)
        runs.set_rng_state(ckpt["rng"], rng, device)
        return int(ckpt["epoch"]), ckpt["reward_stats"]
    except (KeyError, RuntimeError, ValueError, TypeError) as e:
        fail(runs.misfit(path, e))


def main(args: Args):
    ckpt, ckpt_in = None, args.resume
    if ckpt_in:  # the saved args, with --epochs as the only change
        try:
            ckpt, args = runs.resume_args(Args, ckpt_in, "linearizer_sac", args.epochs, device=args.device,
                                          defaults=OLDER_ARGS)
        except ValueError as e:  # missing, truncated, another script's, or unknown args
            fail(str(e))
    args = resolve_args(args)
    try:  # a fresh run never takes an existing directory
        run_dir = os.path.dirname(os.path.abspath(ckpt_in)) if ckpt else runs.new_run_dir(args, args.env, args.exp_name,
                                                                                           args.seed)
    except ValueError as e:
        fail(str(e))

    runs.seed_everything(args.seed, args.threads)
    rng = np.random.default_rng(args.seed)
    horizon, loc = pointenv.MUJOCO[args.env]["horizon"], pointenv.MUJOCO[args.env]["loc_dims"]
    probe = pointenv.make_mujoco(args.env)
    dim, act_dim = probe.observation_space.shape[0], probe.action_space.shape[0]
    low, high = probe.action_space.low, probe.action_space.high
    probe.close()
    # the training rollouts' envs: stepped here, or by --workers processes (the same states either way)
    envs = (pointenv.LinearizedBatch(args.env, None, args.seed, min(args.workers, args.trajectories), macro_step=1)
            if args.workers > 1 else [pointenv.make_mujoco(args.env) for _ in range(args.trajectories)])
    if ckpt is not None and "stats" in ckpt:  # the same statistics, without the random rollouts
        mean, std = ckpt["stats"]["mean"], ckpt["stats"]["std"]
    else:
        mean, std = random_state_stats(args.env, args.norm_trajectories, args.seed)

    device = torch.device(args.device)  # --device: the networks and their updates; rollouts stay on the CPU
    gd = goal_dims(args, dim)
    nets = make_nets(args, Inputs(mean, std, loc), dim, len(gd), act_dim, low, high, device)
    actor, q1, q2, q1_t, q2_t = (nets[k] for k in ("actor", "q1", "q2", "q1_t", "q2_t"))
    log_alpha = torch.tensor(math.log(args.alpha), device=device, requires_grad=True)
    target_entropy = -args.target_entropy_scale * act_dim  # appendix I.4: -dim(A)/2
    optimizers = {"q": torch.optim.Adam([*q1.net.parameters(), *q2.net.parameters()], lr=args.lr),
                  "pi": torch.optim.Adam(actor.net.parameters(), lr=args.lr),
                  "alpha": torch.optim.Adam([log_alpha], lr=args.lr)}
    buffer = (runs.ReplayBuffer(args.buffer_size, {"obs": dim, "goal": len(gd), "a": act_dim, "r": 1, "next": dim,
                                                   "done": 1}) if args.replay_buffer else None)
    start, reward_stats = (0, (None, None)) if ckpt is None else restore(ckpt, ckpt_in, nets, optimizers, log_alpha,
                                                                         buffer, rng, device)
    if ckpt is not None and (start > args.epochs or (start == args.epochs and metrics.metrics_epoch(run_dir) == start)):
        fail(f"{ckpt_in} is already at epoch {start}; pass --epochs N with N > {start} to continue")
    reward_norm = RewardNormalizer(args.reward_ema, args.env, reward_stats) if args.reward_norm else None

    writer = runs.summary_writer(run_dir, args, start)
    control = runs.RunControl("linearizer_sac.py")  # Ctrl-C / SIGTERM, non-finite losses, dead workers
    if ckpt is not None:
        control.saved(ckpt_in, start)
    lin_path = os.path.join(run_dir, "linearizer.pt2")
    clock = runs.Clock(float(ckpt.get("train_seconds", 0.0)) if ckpt else 0.0)  # evaluations excluded

    def cpu_actor():
        """The actor itself on the CPU, else a CPU copy: rollouts and the export run on the CPU."""
        return actor if device.type == "cpu" else copy.deepcopy(actor).cpu()

    def checkpoint(epoch):
        weights = {**nets, "log_alpha": log_alpha.detach()}
        control.check_weights(epoch, weights)  # never export non-finite weights
        export_linearizer(cpu_actor(), args, lin_path)
        control.save(os.path.join(run_dir, "checkpoint.pt"), epoch, weights, {
            "algo": "linearizer_sac", "args": vars(args), "epoch": epoch, "train_seconds": clock.train_seconds(),
            "model": {**{k: m.state_dict() for k, m in nets.items()}, "log_alpha": log_alpha.detach()},
            "optimizer": {k: o.state_dict() for k, o in optimizers.items()},
            **(buffer.state() if buffer is not None else {"buffer": None, "buffer_n": 0, "buffer_i": 0}),
            "reward_stats": (None, None) if reward_norm is None else (reward_norm.mean, reward_norm.var),
            "stats": {"mean": mean, "std": std}, "rng": runs.rng_state(rng, device)})

    def run_evaluation(done):
        with clock.excluding():
            result = evaluate(args, lin_path, run_dir, done)
        writer.add_scalar("eval/coverage", result["coverage"], done)
        writer.add_scalar("eval/coverage_random", result["coverage_random"], done)
        return result

    steps_per_epoch = args.trajectories * horizon
    bar, result = runs.progress("linearizer_sac.py", start, args.epochs), None  # tqdm, else a line a minute
    try:
        for epoch in bar:
            done = epoch + 1
            # collect: one episode per goal, the goal drawn once per episode from 2 Beta(a, a) - 1 ([code])
            a_ = args.goal_prior_beta
            goals = torch.as_tensor(2 * rng.beta(a_, a_, (args.trajectories, len(gd))) - 1, dtype=torch.float32)
            states, actions, alive = collect(envs, cpu_actor(), goals, rng.integers(0, 2**31 - 1, args.trajectories),
                                             horizon)
            flat, rewards = transitions(args, states, actions, alive, goals, mean, std, gd)
            if buffer is not None:
                buffer.add(flat)
            if reward_norm is not None:
                reward_norm.update(flat["r"])
                if buffer is None:  # the fresh batch, normalized once; the buffer's at each sample
                    flat["r"] = reward_norm(flat["r"])
            # update: args.grad_steps SAC steps, from the buffer or on the whole fresh batch
            for _ in range(args.grad_steps):
                batch = buffer.sample(args.batch_size) if buffer is not None else dict(flat)
                if buffer is not None and reward_norm is not None:  # raw rewards in, the current statistics
                    batch["r"] = reward_norm(batch["r"])
                batch["r"], batch["done"] = batch["r"].squeeze(-1), batch["done"].squeeze(-1)
                info = sac_update(args, {k: b.to(device) for k, b in batch.items()}, nets, optimizers, log_alpha,
                                  target_entropy, control, done)
            if args.target_update == "epoch":  # [code] the target networks once per epoch
                soft_update(args.tau, (q1, q1_t), (q2, q2_t))
            # log
            if done % 10 == 0 or done == args.epochs:
                moved = (states[:, -1, list(loc)] - states[:, 0, list(loc)]).norm(dim=-1).mean().item()
                info.update({"losses/alpha": log_alpha.exp().item(), "charts/reward": rewards.sum(1).mean().item(),
                             "charts/distance_moved": moved,
                             "charts/SPS": (done - start) * steps_per_epoch / clock.elapsed()})
                for k, v in info.items():
                    writer.add_scalar(k, v, done)
                bar.set_postfix(ret=f"{info['charts/reward']:.2f}", moved=f"{moved:.2f}",
                                alpha=f"{info['losses/alpha']:.3f}", q=f"{info['losses/q']:.3g}",
                                pi=f"{info['losses/policy']:.3g}", sps=f"{info['charts/SPS']:.0f}", refresh=False)
            # evaluate and checkpoint (the evaluation reads the epoch's export, so it checkpoints first)
            last = done == args.epochs
            evaluating = last or (args.eval_every and done % args.eval_every == 0)
            saved = done % args.checkpoint_every == 0 or evaluating
            if saved:
                checkpoint(done)
            if evaluating:
                result = run_evaluation(done)
            if control.stop and not last:  # Ctrl-C or SIGTERM: stop at this epoch boundary, with its checkpoint
                if not saved:
                    checkpoint(done)
                bar.close()
                control.stopped(done)
        if result is None:  # resumed from the last checkpoint of a run stopped during its final evaluation
            result = run_evaluation(args.epochs)
    except pointenv.WorkerDied as e:  # a LinearizedBatch worker: the rollouts' (--workers N > 1) or the evaluation's
        bar.close()
        control.worker_died(e)
    runs.close_all(control, writer, bar, envs)
    if args.capture_video:  # optional: the figure's 8 goals, each held for the whole episode
        gif = os.path.join(run_dir, "goals.gif")
        pointenv.record_video(args.env, lin_path, [lambda obs, g=g: g for g in figure_goals(args, dim)[1]], gif)
        print(f"wrote {gif}")
    print(f"{run_dir}: epoch {result['epoch']}  coverage {result['coverage']}/{result['cells']} "
          f"(random actions {result['coverage_random']}, ratio {result['coverage_ratio']:.2f}, "
          f"{result['trajectories']} trajectories)  {clock.elapsed():.0f}s (evaluation {clock.excluded:.1f}s)")
    return run_dir


if __name__ == "__main__":
    main(tyro.cli(Args))
