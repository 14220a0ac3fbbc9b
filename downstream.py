"""Downstream tasks (appendix I.5): a SAC meta-controller that solves AntGoal, AntMultiGoals and CheetahGoal
by choosing skills z for a frozen skill policy on the frozen linearizer.

  task        gymnasium's v5 env (pointenv.MUJOCO's settings) with a goal w over the location dims, appended
              to the observation; the only reward is -||loc - w|| when it is due (GoalTask):
                AntGoal        w ~ U[-50, 50]^2 at reset, paid at step 200
                AntMultiGoals  w ~ U[-15, 15]^2 at reset; every 50 steps -||xy - w|| is paid and a new
                               w ~ U[xy - 15, xy + 15] is drawn around the current position (4 goals)
                CheetahGoal    w ~ U[-60, 60] at reset, paid at step 200
              CheetahImitation is left out: its reference trajectories (data/hci_trajs.pkl) are not published.
  skills      the frozen skill policy (obs, z) -> goal g of the linearizer: pi_z's mode with its state
              normalization, skill_policy.pt2 as ibol.py and the baselines export it (pointenv.load_skill_policy);
              the goal features are cut off before the observation reaches it and the linearizer
  meta step   z in [-2, 2]^d held for `hold` macro steps of l = 10 env steps: 20 on AntGoal (one meta step
              per 200-step episode), 5 on the others (4 meta steps); the meta reward is the sum of the task
              rewards over the meta step ([code] ChildPolicyEnv, dcp_multi_step)
  controller  SAC ([code] iod_sac): tanh-Gaussian policy 2 x 512 (tanh) and twin Q 2 x 512 (ReLU), lr 3e-4,
              gamma 0.99, tau 5e-3, the entropy coefficient fixed (--alpha); --paper is the authors' setting:
              each epoch samples --trajectories (10) episodes, then 4 updates on that whole batch, alpha
              0.01, 5001 epochs. The small default learns from a small replay buffer instead (the last 1000
              meta transitions, 10000 on AntMultiGoals; 16 updates of 256 an epoch, alpha 0.1, 500 epochs):
              without one the critic only sees this epoch's actions (docs/downstream.md has the runs).

--controller skills (the default) runs the meta-controller on the skill policy; the two references a reader
needs to judge the skills: `goal` (the same meta-controller acting directly in the linearizer's goal space,
no skills) and `random` (z uniform in [-2, 2]^d, nothing learned).

Reported (metrics.json, and the last line printed): the mean over the last --smooth epochs of each epoch's
mean return (the authors' SmoothedReward500 with --paper) and of the final distance to the goal (the
distance paid at step 200; AntMultiGoals: the mean of its 4 paid distances).

    python downstream.py --task AntGoal                      # IBOL's shipped Ant skills
    python downstream.py --task AntGoal --controller random  # the random-z reference
    python downstream.py --task CheetahGoal --skills RUN/skill_policy.pt2 --linearizer RUN_LIN/linearizer.pt2

--device cuda (or mps) puts the meta-controller's networks on a GPU; --bf16 autocasts them to bfloat16. The
run directory holds args.json, TensorBoard events, curve.jsonl (env steps, return and final distance of
every logged epoch), checkpoint.pt (--resume) and metrics.json.
"""

from __future__ import annotations

import functools
import json
import math
import os
from dataclasses import dataclass
from typing import Literal, Optional

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import tyro

import pointenv
import runs

REPO = os.path.dirname(os.path.abspath(__file__))
TASKS = {  # appendix I.5 and [code] (authors_code_notes section 3): env, goal rule, skill hold
    "AntGoal": dict(env="Ant", first=50.0, every=200, around=None, hold=20),
    "AntMultiGoals": dict(env="Ant", first=15.0, every=50, around=15.0, hold=5),
    "CheetahGoal": dict(env="HalfCheetah", first=60.0, every=200, around=None, hold=5),
}
SHIPPED = {  # the small shipped checkpoints (README: the commands that made them)
    "Ant": ("checkpoints/ant_linearizer.pt2", "checkpoints/ant_ibol_skill_policy.pt2"),
    "HalfCheetah": ("checkpoints/halfcheetah_linearizer.pt2", "checkpoints/halfcheetah_ibol_skill_policy.pt2"),
}
CONTROLLERS = ("skills", "goal", "random")
# the small default's replay buffer per task (meta transitions): AntMultiGoals makes 40 an epoch, each paid
# for 1.6 m of progress at most in 4.3 m of goal noise; 1000 (25 epochs) did not learn there, 10000 did
# (docs/downstream.md). The other tasks keep the 1000 their runs were measured with.
BUFFER = {"AntMultiGoals": 10_000}
Z_RANGE = 2.0  # appendix I.4: the meta-controller selects z in [-2, 2]^d


@dataclass
class Args:
    task: str = "AntGoal"
    """AntGoal, AntMultiGoals or CheetahGoal"""
    controller: str = "skills"
    """skills: SAC picks z for the skill policy; goal: SAC picks the linearizer's goal (no skills);
    random: z uniform in [-2, 2]^d"""
    skills: Optional[str] = None
    """skill_policy.pt2 of ibol.py or a baseline (default: the shipped IBOL skills of the task's env)"""
    linearizer: Optional[str] = None
    """the linearizer the skills were trained on (default: the shipped one of the task's env)"""
    paper: bool = False
    """the authors' 5001 epochs, 4 updates per epoch, alpha 0.01 and a smoothing window of 500"""
    exp_name: str = "downstream"
    seed: int = 1
    threads: int = 1
    device: Optional[Literal["cpu", "cuda", "mps"]] = None
    """where the meta-controller's networks and updates run (default cpu); the envs and the skill policy run
    on the CPU, the replay buffer and the checkpoints stay there. On --resume: the run's own device unless given"""
    bf16: bool = False
    """bfloat16 autocast for the updates (--device cpu or cuda); it pays only on hardware with bf16 matrix
    units (benchmarks/sac_bf16.py)"""
    workers: int = 2
    """worker processes stepping MuJoCo"""
    epochs: Optional[int] = None
    """epochs (default 500; 5001 with --paper)"""
    trajectories: int = 10
    """episodes per epoch (appendix I.4: 10)"""
    grad_steps: Optional[int] = None
    """updates per epoch (default 16; the authors' 4 full-batch updates with --paper)"""
    buffer: Optional[int] = None
    """meta transitions kept from past epochs for the updates, FIFO (small default 1000, 10000 on
    AntMultiGoals: 40 noisy meta transitions an epoch, and 1000 did not learn; 0 with --paper: the authors'
    none, each update then on this epoch's batch only)"""
    minibatch: Optional[int] = None
    """meta transitions per update, drawn with replacement from the buffer (default 256; 0: all of it)"""
    hidden: int = 512
    lr: float = 3e-4
    alpha: Optional[float] = None
    """the fixed entropy coefficient (default 0.1; the authors' 0.01 with --paper)"""
    relative_goal: bool = False
    """append goal - location (divided by the goal scale) instead of the goal: a departure from the authors,
    who append the goal itself (the controller then has to learn the difference)"""
    gamma: float = 0.99
    tau: float = 5e-3
    smooth: Optional[int] = None
    """epochs averaged for the reported figures (default 100; 500 with --paper)"""
    log_every: int = 10
    """epochs between TensorBoard and curve.jsonl points"""
    checkpoint_every: int = 100
    """epochs between (atomic) checkpoints; the last epoch always writes one"""
    run_dir: Optional[str] = None
    resume: Optional[str] = None
    """continue the run of this checkpoint.pt with its saved args (only --epochs may change)"""


fail = functools.partial(runs.fail, "downstream.py")  # fail(msg): one line on stderr, exit status 2


def resolve_args(args: Args) -> Args:
    if args.task not in TASKS:
        fail(f"unknown task {args.task!r}; known: {', '.join(TASKS)} (CheetahImitation's data is not published)")
    if args.controller not in CONTROLLERS:
        fail(f"unknown controller {args.controller!r}; known: {', '.join(CONTROLLERS)}")
    presets = (("epochs", 500, 5001), ("smooth", 100, 500), ("grad_steps", 16, 4), ("alpha", 0.1, 0.01),
               ("buffer", BUFFER.get(args.task, 1000), 0), ("minibatch", 256, 0))  # (flag, small default, --paper)
    for k, small, paper in presets:
        if getattr(args, k) is None:  # the presets; a value given (even 0) is checked below
            setattr(args, k, paper if args.paper else small)
    runs.check_args(args, "downstream.py")  # finite floats, a device this machine has
    for k in ("epochs", "trajectories", "grad_steps", "hidden", "threads", "workers", "smooth", "log_every",
              "checkpoint_every"):
        if getattr(args, k) < 1:
            fail(f"--{k.replace('_', '-')} must be >= 1, got {getattr(args, k)}")
    for k in ("buffer", "minibatch"):
        if getattr(args, k) < 0:
            fail(f"--{k} must be >= 0, got {getattr(args, k)}")
    if not (args.lr > 0 and args.alpha >= 0 and 0 <= args.gamma <= 1 and 0 < args.tau <= 1):
        fail("--lr must be > 0, --alpha >= 0, --gamma in [0, 1], --tau in (0, 1]")
    env = TASKS[args.task]["env"]
    lin, skills = SHIPPED[env]
    args.linearizer = args.linearizer or os.path.join(REPO, lin)
    if args.controller != "goal":
        args.skills = args.skills or os.path.join(REPO, skills)
    return args


# ----------------------------------------------------------------------------------------------------
# the tasks (appendix I.5)
class GoalTask:
    """The goal rule of a task on a batch of n episodes; goals (n, k) over the env's k location dims."""

    def __init__(self, name: str):
        spec = TASKS[name]
        self.first, self.every, self.around = spec["first"], spec["every"], spec["around"]
        self.loc_dims = list(pointenv.MUJOCO[spec["env"]]["loc_dims"])
        self.scale = spec["first"]  # goals and locations enter the meta-controller divided by it

    def reset(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """The first goals: uniform in [-first, first]^k."""
        return rng.uniform(-self.first, self.first, (n, len(self.loc_dims)))

    def step(self, t: int, loc: np.ndarray, goals: np.ndarray, rng: np.random.Generator):
        """After env step t (1-based) with locations loc (n, k): (reward (n,), the goals from now on).
        Every `every` steps the reward is -||loc - goal||; AntMultiGoals then draws the next goal uniformly
        within +-15 of loc (appendix I.5: [x - 15, x + 15] x [y - 15, y + 15])."""
        if t % self.every:
            return np.zeros(len(loc)), goals
        reward = -np.linalg.norm(loc - goals, axis=-1)
        if self.around is not None:
            goals = loc + rng.uniform(-self.around, self.around, loc.shape)
        return reward, goals


class TaskEnv(gym.Env):
    """A task as a gymnasium env over pointenv.make_mujoco: observation [env obs, goal], reward GoalTask's
    (the env's own reward is kept in info["env_reward"]), 200 steps per episode; the goals are drawn from
    the env's np_random, seeded by reset(seed=...)."""

    def __init__(self, task: str):
        if task not in TASKS:
            raise ValueError(f"unknown task {task!r}; known: {', '.join(TASKS)}")
        self.env = pointenv.make_mujoco(TASKS[task]["env"], horizon=200)
        self.task = GoalTask(task)
        k = len(self.task.loc_dims)
        inner = self.env.observation_space
        self.observation_space = gym.spaces.Box(np.concatenate([inner.low, np.full(k, -np.inf)]),
                                                np.concatenate([inner.high, np.full(k, np.inf)]), dtype=np.float64)
        self.action_space = self.env.action_space
        self.t, self.goal = 0, np.zeros(k)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, info = self.env.reset(seed=None if seed is None else int(self.np_random.integers(2**31)), options=options)
        self.t, self.goal = 0, self.task.reset(1, self.np_random)[0]
        return np.concatenate([obs, self.goal]), info

    def step(self, action):
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        self.t += 1
        reward, goal = self.task.step(self.t, obs[None, self.task.loc_dims], self.goal[None], self.np_random)
        self.goal = goal[0]
        info = {**info, "env_reward": env_reward}
        return np.concatenate([obs, self.goal]), float(reward[0]), terminated, truncated, info

    def close(self):
        self.env.close()


# ----------------------------------------------------------------------------------------------------
# the meta-controller (appendix I.3-I.4, [code] iod_sac: SAC without a replay buffer)
def mlp(n_in: int, hidden: int, n_out: int, act) -> nn.Sequential:
    return nn.Sequential(nn.Linear(n_in, hidden), act(), nn.Linear(hidden, hidden), act(), nn.Linear(hidden, n_out))


class TanhGaussian(nn.Module):
    """pi(a | o): a = tanh(u), u ~ N(mu, sigma^2), 2-layer tanh MLP; actions in (-1, 1)^d."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: int):
        super().__init__()
        self.net = mlp(obs_dim, hidden, 2 * act_dim, nn.Tanh)

    def forward(self, o: torch.Tensor):
        """o (B, obs) -> a (B, d) reparameterized, log pi(a | o) (B,) with the tanh correction."""
        mu, log_std = self.net(o).float().chunk(2, -1)  # float32 under --bf16: the tanh correction needs it
        std = log_std.clamp(-5.0, 2.0).exp()
        u = mu + std * torch.randn_like(mu)
        log_p = (-0.5 * ((u - mu) / std).pow(2) - std.log() - 0.5 * math.log(2 * math.pi)).sum(-1)
        log_p = log_p - (2 * (math.log(2) - u - F.softplus(-2 * u))).sum(-1)  # log |d tanh(u) / du|
        return torch.tanh(u), log_p


class QNet(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, hidden: int):
        super().__init__()
        self.net = mlp(obs_dim + act_dim, hidden, 1, nn.ReLU)

    def forward(self, o, a):
        return self.net(torch.cat([o, a], -1)).float().squeeze(-1)


def q_loss(args: Args, nets: dict, batch: dict) -> torch.Tensor:
    """SAC's critic loss with the entropy coefficient fixed, on the whole batch:
    sum_i (Q_i(o, a) - y)^2,  y = r + gamma (1 - d) (min_j Qtarg_j(o', a') - alpha log pi(a' | o')),  a' ~ pi(o')."""
    o, a, r, o2, d = batch["obs"], batch["act"], batch["rew"], batch["next_obs"], batch["done"]
    with torch.no_grad():
        a2, logp2 = nets["pi"](o2)
        q_next = torch.min(nets["q1_targ"](o2, a2), nets["q2_targ"](o2, a2)) - args.alpha * logp2
        y = r + args.gamma * (1 - d) * q_next
    return F.mse_loss(nets["q1"](o, a), y) + F.mse_loss(nets["q2"](o, a), y)


def pi_loss(args: Args, nets: dict, batch: dict):
    """SAC's actor loss: alpha log pi(a~ | o) - min_j Q_j(o, a~), a~ ~ pi(o) reparameterized; and log pi."""
    a_new, logp = nets["pi"](batch["obs"])
    q_new = torch.min(nets["q1"](batch["obs"], a_new), nets["q2"](batch["obs"], a_new))
    return (args.alpha * logp - q_new).mean(), logp.mean()


def remember(buffer: Optional[dict], batch: dict, size: int) -> dict:
    """The replay buffer of the small preset: the last `size` meta transitions of buffer + batch (FIFO)."""
    if buffer is None:
        return {k: v[-size:] for k, v in batch.items()}
    return {k: torch.cat([buffer[k], v])[-size:] for k, v in batch.items()}


# ----------------------------------------------------------------------------------------------------
# rollouts: task env = linearized batch + goal rule; the skill policy in between
def meta_obs(obs: np.ndarray, goals: np.ndarray, task: GoalTask, relative: bool = False) -> torch.Tensor:
    """[env obs with its location dims divided by the task's goal scale, goal / scale]: what the
    meta-controller sees (the authors append the goal to the observation); relative: (goal - location) /
    scale in place of goal / scale."""
    o = obs.copy()
    o[:, task.loc_dims] /= task.scale
    w = goals - obs[:, task.loc_dims] if relative else goals
    return torch.as_tensor(np.concatenate([o, w / task.scale], -1), dtype=torch.float32)


@torch.no_grad()
def collect(args: Args, env, task: GoalTask, nets: dict, skills, dim: int, rng: np.random.Generator):
    """args.trajectories episodes -> the meta transitions (B = n x meta steps), each episode's return (n,)
    and final distance to the goal (n,)."""
    n, hold, loc = args.trajectories, TASKS[args.task]["hold"], task.loc_dims
    obs, goals = env.reset(n), task.reset(n, rng)
    t, steps = 0, env.horizon // hold  # env.horizon: macro steps per episode
    ret, paid, n_paid = np.zeros(n), np.zeros(n), 0
    batch = {k: [] for k in ("obs", "act", "rew", "next_obs", "done")}
    for m in range(steps):
        o = meta_obs(obs, goals, task, args.relative_goal)
        if args.controller == "random":
            a = torch.empty(n, dim).uniform_(-1.0, 1.0)  # z = 2 a uniform in [-2, 2]^d
        else:
            a = nets["pi"](o.to(args.device))[0].cpu()  # --device: the controller's; the env steps on the CPU
        r_meta = np.zeros(n)
        for _ in range(hold):
            if args.controller == "goal":
                g = a  # the linearizer's own goal space [-1, 1]^G
            else:
                g = skills(torch.as_tensor(obs, dtype=torch.float32), Z_RANGE * a)  # task features cut off
            obs = env.step(g.numpy())
            t += env.macro_step
            r, goals = task.step(t, obs[:, loc], goals, rng)
            if t % task.every == 0:
                paid, n_paid = paid - r, n_paid + 1
            r_meta += r
        ret += r_meta
        batch["obs"].append(o)
        batch["act"].append(a)
        batch["rew"].append(torch.as_tensor(r_meta, dtype=torch.float32))
        batch["next_obs"].append(meta_obs(obs, goals, task, args.relative_goal))
        batch["done"].append(torch.full((n,), float(m == steps - 1)))
    return {k: torch.cat(v) for k, v in batch.items()}, ret, paid / max(n_paid, 1)


# ----------------------------------------------------------------------------------------------------
def load_inputs(args: Args):
    """The linearized env and the skill policy, checked against each other: (env, skills or None, z dim or
    goal dim). A skill policy for another env or another linearizer is refused with one line."""
    name = TASKS[args.task]["env"]
    skills, dim = None, None
    if args.controller != "goal":
        try:
            skills, meta = pointenv.load_skill_policy(args.skills, name, args.linearizer)
        except ValueError as e:  # missing, not a skill policy, another env or another linearizer
            fail(str(e) + ("" if os.path.exists(args.skills) else
                           " (train one with ibol.py or a baseline on the linearizer; see docs/downstream.md)"))
        dim = int(meta["dim_z"])
    try:
        env = pointenv.LinearizedBatch(name, args.linearizer, args.seed, workers=args.workers)
    except ValueError as e:  # missing or foreign linearizer
        fail(str(e))
    if env.horizon * env.macro_step != 200 or env.horizon % TASKS[args.task]["hold"]:
        env.close()
        fail(f"{args.linearizer}: the tasks need 200-step episodes in macro steps dividing a meta step")
    return env, skills, dim or env.action_space.shape[0]


def sac_update(args: Args, nets: dict, optimizers: dict, mb: dict, control, epoch: int) -> dict:
    """One SAC step on a minibatch: the critics, then the policy on the updated critics, each loss checked
    finite before its backward pass, then Polyak averaging of the target Qs."""
    device = mb["obs"].device
    with runs.autocast(device, args.bf16):  # --bf16: the forward passes in bfloat16
        loss_q = q_loss(args, nets, mb)
    control.check(epoch, {"losses/q": loss_q.item()})
    optimizers["q"].zero_grad()
    loss_q.backward()
    optimizers["q"].step()
    with runs.autocast(device, args.bf16):
        loss_pi, log_pi = pi_loss(args, nets, mb)
    info = {"losses/q": loss_q.item(), "losses/policy": loss_pi.item(), "losses/log_pi": log_pi.item()}
    control.check(epoch, info)
    optimizers["pi"].zero_grad()
    loss_pi.backward()
    optimizers["pi"].step()
    with torch.no_grad():
        for q, qt in (("q1", "q1_targ"), ("q2", "q2_targ")):
            for p, pt in zip(nets[q].parameters(), nets[qt].parameters()):
                pt.mul_(1 - args.tau).add_(args.tau * p)
    return info


def restore(ckpt: dict, path: str, nets: dict, optimizers: dict, env, rng, device):
    """The networks, the optimizers, the random streams (the goals' too), the history and the buffer of a
    checkpoint -> (epoch, history, buffer); a checkpoint that does not fit is one line and exit 2."""
    try:
        for k, net in nets.items():
            net.load_state_dict(ckpt["model"][k])
        for k, o in optimizers.items():
            o.load_state_dict(ckpt["optimizer"][k])
        runs.set_rng_state(ckpt["rng"], env.np_random, device)
        rng.bit_generator.state = ckpt["rng"]["goals"]
        return int(ckpt["epoch"]), [tuple(h) for h in ckpt["history"]], ckpt["buffer"]
    except (KeyError, RuntimeError, ValueError, TypeError) as e:
        env.close()
        fail(runs.misfit(path, e))


def main(args: Args):
    ckpt, ckpt_in = None, args.resume
    if ckpt_in:  # the saved args, with --epochs as the only change
        try:
            ckpt, args = runs.resume_args(Args, ckpt_in, "downstream", args.epochs, device=args.device)
        except ValueError as e:
            fail(str(e))
    args = resolve_args(args)
    env, skills, dim = load_inputs(args)  # refused before any run directory exists
    task = GoalTask(args.task)
    try:  # a fresh run never takes an existing directory
        run_dir = (os.path.dirname(os.path.abspath(ckpt_in)) if ckpt else
                   runs.new_run_dir(args, args.task, args.exp_name, args.controller, args.seed))
    except ValueError as e:
        env.close()
        fail(str(e))

    runs.seed_everything(args.seed, args.threads)  # random, numpy, torch; the goals have their own generator
    rng = np.random.default_rng(args.seed + 1)
    obs_dim = env.observation_space.shape[0] + len(task.loc_dims)
    nets = {"pi": TanhGaussian(obs_dim, dim, args.hidden), "q1": QNet(obs_dim, dim, args.hidden),
            "q2": QNet(obs_dim, dim, args.hidden)}
    nets["q1_targ"], nets["q2_targ"] = QNet(obs_dim, dim, args.hidden), QNet(obs_dim, dim, args.hidden)
    nets["q1_targ"].load_state_dict(nets["q1"].state_dict())
    nets["q2_targ"].load_state_dict(nets["q2"].state_dict())
    device = torch.device(args.device)  # --device: the networks and their updates
    for net in nets.values():
        net.to(device)
    optimizers = {"pi": torch.optim.Adam(nets["pi"].parameters(), lr=args.lr),
                  "q": torch.optim.Adam([*nets["q1"].parameters(), *nets["q2"].parameters()], lr=args.lr)}
    # history: (epoch mean return, epoch mean final distance) of every epoch; buffer: the last --buffer meta
    # transitions (None until the first epoch; --buffer 0: none)
    start, history, buffer = (0, [], None) if ckpt is None else restore(ckpt, ckpt_in, nets, optimizers, env, rng,
                                                                        device)
    if ckpt is not None and start >= args.epochs:
        env.close()
        fail(f"{ckpt_in} is already at epoch {start}; pass --epochs N with N > {start} to continue")

    writer = runs.summary_writer(run_dir, args, start)
    control = runs.RunControl("downstream.py")
    if ckpt is not None:
        control.saved(ckpt_in, start)
    clock = runs.Clock(float(ckpt.get("train_seconds", 0.0)) if ckpt else 0.0)
    steps_per_epoch = args.trajectories * env.horizon * env.macro_step

    def checkpoint(epoch):  # atomic, and never with non-finite weights
        control.save(os.path.join(run_dir, "checkpoint.pt"), epoch, nets, {
            "algo": "downstream", "args": vars(args), "epoch": epoch, "train_seconds": clock.train_seconds(),
            "history": history, "buffer": buffer, "model": {k: n.state_dict() for k, n in nets.items()},
            "optimizer": {k: o.state_dict() for k, o in optimizers.items()},
            "rng": {**runs.rng_state(env.np_random, device), "goals": rng.bit_generator.state}})

    bar = runs.progress("downstream.py", start, args.epochs)  # tqdm on a terminal, else a line a minute
    try:
        for epoch in bar:
            done = epoch + 1
            # collect
            batch, ret, dist = collect(args, env, task, nets, skills, dim, rng)
            history.append((float(ret.mean()), float(dist.mean())))
            if args.buffer:  # the small preset: this epoch's batch joins the last --buffer transitions
                batch = buffer = remember(buffer, batch, args.buffer)
            # update (the random-z reference learns nothing); --paper: full-batch steps on this epoch's batch (I.4)
            info = {}
            for _ in range(args.grad_steps if args.controller != "random" else 0):
                mb = batch
                if args.minibatch and args.minibatch < len(batch["obs"]):
                    idx = torch.randint(len(batch["obs"]), (args.minibatch,))
                    mb = {k: v[idx] for k, v in batch.items()}
                info = sac_update(args, nets, optimizers, {k: v.to(device) for k, v in mb.items()}, control, done)
            # log: the mean of the last --log-every epochs, and the learning curve
            if done % args.log_every == 0 or done == args.epochs:
                recent = np.array(history[-args.log_every:])
                info.update({"charts/return": recent[:, 0].mean(), "charts/final_distance": recent[:, 1].mean(),
                             "charts/SPS": (done - start) * steps_per_epoch / clock.elapsed()})
                for k, v in info.items():
                    writer.add_scalar(k, v, done)
                with open(os.path.join(run_dir, "curve.jsonl"), "a") as f:
                    f.write(json.dumps({"epoch": done, "env_steps": done * steps_per_epoch,
                                        "return": recent[:, 0].mean(), "final_distance": recent[:, 1].mean()}) + "\n")
                bar.set_postfix(ret=f"{recent[:, 0].mean():.1f}", dist=f"{recent[:, 1].mean():.1f}",
                                sps=f"{info['charts/SPS']:.0f}", refresh=False)
            # checkpoint
            saved = done % args.checkpoint_every == 0 or done == args.epochs
            if saved:
                checkpoint(done)
            if control.stop and done < args.epochs:  # Ctrl-C or SIGTERM: stop at this epoch boundary
                if not saved:
                    checkpoint(done)
                bar.close()
                control.stopped(done)
    except pointenv.WorkerDied as e:
        bar.close()
        control.worker_died(e)
    runs.close_all(control, writer, bar, env)
    # evaluate: the mean return and final distance of the last --smooth epochs (appendix I.5)
    last = np.array(history[-args.smooth:])
    result = {"task": args.task, "controller": args.controller, "epoch": args.epochs,
              "env_steps": args.epochs * steps_per_epoch, "smoothed_return": float(last[:, 0].mean()),
              "smoothed_final_distance": float(last[:, 1].mean()), "smooth_epochs": len(last),
              "skills": args.skills if skills is not None else None}
    with open(os.path.join(run_dir, "metrics.json"), "w") as f:
        json.dump(result, f, indent=1)
    print(f"{run_dir}: {args.task} {args.controller} epoch {args.epochs}  return {result['smoothed_return']:.2f}  "
          f"final distance {result['smoothed_final_distance']:.2f} (mean of the last {len(last)} epochs)  "
          f"{clock.elapsed():.0f}s")
    return run_dir


if __name__ == "__main__":
    main(tyro.cli(Args))
