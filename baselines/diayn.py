"""DIAYN (Eysenbach et al., ICLR 2019) with continuous skills, as the IBOL paper runs it (appendix I.3, I.4, J).

  skill prior       z ~ N(0, I), one per trajectory, 2-d
  skill policy      pi(g | s, z)                      (2-layer tanh MLP, one Beta per action dim)
  discriminator     q(z | s) = N(mu(s), diag sigma(s)^2) (2-layer ReLU MLPs, learned diagonal std)
  reward            r_t = log q(z | s_{t+1}) - log p(z), recomputed with the current discriminator at
                    every gradient step (rewards are never stored in the buffer)

The policy is trained with SAC (twin Q, ReLU MLPs on [s, z, a]) from a replay buffer: each epoch samples
`num_trajectories` trajectories, then takes 64 gradient steps of minibatch 256 on the discriminator, the
Q functions, the policy and the entropy coefficient (appendix I.4: automatic entropy adjustment, from
1e-1 for DIAYN and 1e-2 for DIAYN-L); --no-autotune fixes it (appendix J grid --alpha {1e1, 1e-1, 1e-3}
and auto).

SAC with a Beta policy: actions are sampled with Beta's reparameterized rsample, and log pi is taken of
the action rescaled to [-1, 1] (the entropy is then independent of the env's action box, so the automatic
target -dim(A) means the same on every env).

Small default on PointEnv (appendix J's width 32 and lr 3e-4, 500 epochs instead of 5e3 (--paper)):
    python baselines/diayn.py --env PointEnv
On a linearizer (DIAYN-L: alpha automatic from 1e-2, appendix I.4; width 512 and lr 1e-4 with --paper):
    python baselines/diayn.py --env Ant --linearizer checkpoints/ant_linearizer.pt2
--xyo hides the location dims from the policy and the Q functions and gives them alone to the
discriminator (the x-y prior of DADS, appendix I.2 and figure 7).

--device cuda (or mps) runs the networks and the SAC updates on a GPU (the envs, the replay buffer and the
checkpoints stay on the CPU); --bf16 autocasts their matrix products to bfloat16 (benchmarks/sac_bf16.py:
slower on CPUs without bf16 units).

The run directory is that of ibol.py (args.json, TensorBoard, checkpoint.pt, eval_samples.npz,
metrics.json, traces.png with the same 49 fixed skills), so `python metrics.py` compares them.
"""

from __future__ import annotations

import functools
import math
import os
import sys
from dataclasses import dataclass
from typing import Literal, Optional

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import tyro

try:
    import metrics
    import pointenv
    import runs
except ImportError:  # run from the repo as baselines/diayn.py: the shared modules sit one level up
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    import metrics
    import pointenv
    import runs


@dataclass
class Args:
    env: str = "PointEnv"
    """environment name (pointenv.ENV_NAMES): PointEnv, or Ant, HalfCheetah, Hopper, Humanoid, DKitty with --linearizer"""
    linearizer: Optional[str] = None
    """linearizer.pt2 of a linearizer_sac.py run: DIAYN-L acts with goals held for l steps of it"""
    xyo: bool = False
    """'-XYO' (appendix I.2, figure 7): the location dims are hidden from the policy and the Q functions,
    and the discriminator reads only them"""
    workers: int = 2
    """processes stepping the linearized MuJoCo envs"""
    paper: bool = False
    """the paper's sizes (appendix I.3-I.4, J): epochs and width"""
    exp_name: str = "diayn"
    """the experiment name in the run directory runs/{env}__{exp_name}__{seed}__{time}"""
    seed: int = 1
    """seed of random, numpy, torch and the env"""
    threads: int = 1
    """torch CPU threads (width-32 networks run faster on one)"""
    device: Optional[Literal["cpu", "cuda", "mps"]] = None
    """where the networks and the SAC updates run (default cpu); the envs step on the CPU, the replay buffer
    and the checkpoints stay there. On --resume: the run's own device unless given"""
    bf16: bool = False
    """bfloat16 autocast for the SAC updates (--device cpu or cuda); it pays only on hardware with bf16
    matrix units (benchmarks/sac_bf16.py)"""
    epochs: Optional[int] = None
    """training epochs (default: the env preset; appendix J trains 5e3 on PointEnv)"""
    num_trajectories: Optional[int] = None
    """trajectories sampled per epoch (default: the env preset)"""
    grad_steps: int = 64
    """SAC gradient steps per epoch (appendix I.4: 64)"""
    batch_size: int = 256
    """minibatch size (appendix I.4: 256)"""
    buffer_size: int = 1_000_000
    """replay buffer capacity in transitions"""
    lr: Optional[float] = None
    """Adam learning rate of every network (appendix I.4: 1e-4; J: 3e-4 on PointEnv)"""
    hidden: Optional[int] = None
    """width of every network (appendix I.3: 512; J: 32 on PointEnv)"""
    dim_z: int = 2
    """skill dimension (2-d continuous skills)"""
    alpha: Optional[float] = None
    """initial entropy coefficient (appendix I.4: 1e-1 DIAYN, 1e-2 DIAYN-L), fixed with --no-autotune
    (appendix J grid {1e1, 1e-1, 1e-3})"""
    autotune: bool = True
    """automatic entropy adjustment (Haarnoja et al. 2018b; appendix I.4 uses it for DIAYN and DIAYN-L)
    towards --target-entropy-scale x -dim(A)"""
    target_entropy_scale: float = 1.0
    """target entropy = -scale * dim(A), of the action in [-1, 1]"""
    gamma: float = 0.99
    """discount"""
    tau: float = 0.005
    """target smoothing coefficient, after every gradient step"""
    add_log_pz: bool = True
    """include -log p(z) in the reward (official DIAYN; a constant per trajectory)"""
    obs_norm: Optional[str] = None
    """state normalization (appendix I.4): random (PointEnv default), ema (linearizer default), none"""
    ema_rate: float = 0.001
    """per-observation rate of the ema normalizer"""
    eval_every: int = 1000
    """epochs between evaluations; the last epoch always evaluates"""
    eval_trajectories: int = 2000
    """trajectories with z ~ N(0, I) for the metrics (appendix I.6: 2000)"""
    eval_sample: bool = False
    """evaluate with sampled actions instead of the policy's mode"""
    checkpoint_every: int = 500
    """epochs between (atomic) checkpoints; the last epoch always writes one"""
    run_dir: Optional[str] = None
    """run directory (refused if it exists); default runs/{env}__{exp_name}__{seed}__{time}"""
    resume: Optional[str] = None
    """continue the run of this checkpoint.pt (replay buffer included) with its saved args (only --epochs
    may change); bit-exact with the uninterrupted run"""
    export_skills: bool = False
    """with --resume on a linearizer run: only write its skill_policy.pt2 (downstream.py's input) from that
    checkpoint, then exit"""


_MUJOCO = dict(epochs=300, num_trajectories=16, lr=1e-4, hidden=64, alpha=1e-2, obs_norm="ema")
PRESETS = {
    "PointEnv": dict(epochs=500, num_trajectories=64, lr=3e-4, hidden=32, alpha=1e-1, obs_norm="random"),
    **{name: _MUJOCO for name in pointenv.MUJOCO},
}
PAPER = {"PointEnv": dict(epochs=5000), **{n: dict(epochs=10_000, hidden=512, num_trajectories=64)
                                          for n in pointenv.MUJOCO}}
BETA_EPS = 1e-6
LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


# ----------------------------------------------------------------------------------------------------
# helpers
fail = functools.partial(runs.fail, "diayn.py")  # fail(msg): one line on stderr, exit status 2


def resolve_args(args: Args) -> Args:
    runs.apply_presets(args, "diayn.py", PRESETS, PAPER)  # the fields left at None
    runs.check_args(args, "diayn.py", counts=("epochs", "num_trajectories", "grad_steps", "batch_size", "buffer_size",
                                              "hidden", "dim_z", "threads", "eval_every", "eval_trajectories",
                                              "checkpoint_every", "workers"))  # and finite floats, a usable device
    if not (args.alpha > 0 and args.lr > 0 and 0 < args.gamma <= 1 and 0 < args.tau <= 1):
        fail("--alpha and --lr must be > 0, --gamma and --tau in (0, 1]")
    if args.obs_norm not in ("random", "ema", "none"):
        fail(f"--obs-norm must be random, ema or none, got {args.obs_norm!r}")
    if args.obs_norm == "random" and args.env != "PointEnv":
        fail("--obs-norm random is for PointEnv; on the linearized MuJoCo envs use ema (appendix I.4) or none")
    if args.xyo and args.env == "PointEnv":
        fail("--xyo hides x-y, which is all of PointEnv's state")
    return args


class ObsNormalizer(nn.Module):
    """(s - mean) / std with the statistics kept as buffers, so they travel in the checkpoint."""

    def __init__(self, mean: torch.Tensor, std: torch.Tensor):
        super().__init__()
        self.register_buffer("mean", mean.float())
        self.register_buffer("std", std.float())

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        return (s - self.mean) / self.std

    @torch.no_grad()
    def update(self, states: torch.Tensor, rate: float):
        x = states.reshape(-1, states.shape[-1])
        w = 1 - (1 - rate) ** len(x)
        delta = x.mean(0) - self.mean
        var = (1 - w) * self.std.pow(2) + w * x.var(0, unbiased=False) + w * (1 - w) * delta.pow(2)
        self.mean += w * delta
        self.std.copy_(var.sqrt().clamp_min(1e-6))


def mlp(n_in: int, hidden: int, n_out: int, act) -> nn.Sequential:
    return nn.Sequential(nn.Linear(n_in, hidden), act(), nn.Linear(hidden, hidden), act(), nn.Linear(hidden, n_out))


# ----------------------------------------------------------------------------------------------------
# networks (appendix I.3: tanh in the policy, ReLU elsewhere)
class BetaPolicy(nn.Module):
    """pi(g | s, z): one Beta per action dim, alpha, beta = softplus + 1.05 ([code] IBOL's Beta head)."""

    def __init__(self, obs_dim: int, dim_z: int, act_dim: int, hidden: int):
        super().__init__()
        self.net = mlp(obs_dim + dim_z, hidden, 2 * act_dim, nn.Tanh)

    def forward(self, s: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return F.softplus(self.net(torch.cat([s, z], -1)).float()) + 1.05  # float32 under --bf16: lgamma needs it

    def sample(self, s, z):
        """-> x in (0, 1) (reparameterized) and log pi of the action 2x - 1 in [-1, 1]."""
        a, b = self(s, z).chunk(2, -1)
        dist = torch.distributions.Beta(a, b, validate_args=False)
        x = dist.rsample().clamp(BETA_EPS, 1 - BETA_EPS)
        return x, (dist.log_prob(x) - math.log(2.0)).sum(-1)

    def mode(self, s, z):
        a, b = self(s, z).chunk(2, -1)
        return (a - 1) / (a + b - 2)


class QNet(nn.Module):
    def __init__(self, obs_dim: int, dim_z: int, act_dim: int, hidden: int):
        super().__init__()
        self.net = mlp(obs_dim + dim_z + act_dim, hidden, 1, nn.ReLU)

    def forward(self, s, z, x):
        return self.net(torch.cat([s, z, 2 * x - 1], -1)).float().squeeze(-1)


class Discriminator(nn.Module):
    """q(z | s) = N(mu(s), diag sigma(s)^2): separate ReLU MLPs for the mean and the log-std."""

    def __init__(self, obs_dim: int, dim_z: int, hidden: int):
        super().__init__()
        self.mean, self.log_std = mlp(obs_dim, hidden, dim_z, nn.ReLU), mlp(obs_dim, hidden, dim_z, nn.ReLU)

    def log_prob(self, s: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        std = self.log_std(s).float().clamp(LOG_STD_MIN, LOG_STD_MAX).exp()
        return log_normal(z, self.mean(s).float(), std)


def log_normal(x, mean, std):
    """log N(x; mean, std^2) summed over the last dim."""
    return (-0.5 * ((x - mean) / std).pow(2) - std.log() - 0.5 * math.log(2 * math.pi)).sum(-1)


def diayn_reward(disc: Discriminator, s_next: torch.Tensor, z: torch.Tensor, add_log_pz: bool) -> torch.Tensor:
    """r = log q(z | s') - log p(z), p = N(0, I) (Eysenbach et al. 2019, eq. 3 for continuous z)."""
    r = disc.log_prob(s_next, z)
    if add_log_pz:
        r = r - log_normal(z, torch.zeros_like(z), torch.ones_like(z))
    return r


def make_nets(args: Args, env, device) -> dict:
    """The policy, the twin Q functions and their targets, the discriminator q(z | s') and the state
    normalizer, sized from the env's spaces (under --xyo the policy and Q see all but the location dims, the
    discriminator only those), on `device`."""
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    stats = (map(torch.as_tensor, pointenv.random_state_stats(env, 10_000, args.seed)) if args.obs_norm == "random"
             else (torch.zeros(obs_dim), torch.ones(obs_dim)))  # appendix I.4
    norm = ObsNormalizer(*stats)
    n_loc = len(env.loc_dims)
    pi_dim, disc_dim = (obs_dim - n_loc, n_loc) if args.xyo else (obs_dim, obs_dim)
    pi = BetaPolicy(pi_dim, args.dim_z, act_dim, args.hidden)
    q1, q2 = QNet(pi_dim, args.dim_z, act_dim, args.hidden), QNet(pi_dim, args.dim_z, act_dim, args.hidden)
    q1_t, q2_t = QNet(pi_dim, args.dim_z, act_dim, args.hidden), QNet(pi_dim, args.dim_z, act_dim, args.hidden)
    q1_t.load_state_dict(q1.state_dict())
    q2_t.load_state_dict(q2.state_dict())
    disc = Discriminator(disc_dim, args.dim_z, args.hidden)
    nets = {"pi": pi, "q1": q1, "q2": q2, "q1_t": q1_t, "q2_t": q2_t, "disc": disc, "obs_norm": norm}
    return {k: nets[k].to(device) for k in nets}


# ----------------------------------------------------------------------------------------------------
# SAC losses
def critic_loss(args, b, pi, q1, q2, q1_t, q2_t, alpha, reward):
    """0.5 MSE of both Q functions to r + gamma (1 - d) (min Q'(s', a') - alpha log pi(a' | s'))."""
    with torch.no_grad():
        x2, logp2 = pi.sample(b["pi_next"], b["z"])
        q_next = torch.min(q1_t(b["pi_next"], b["z"], x2), q2_t(b["pi_next"], b["z"], x2)) - alpha * logp2
        target = reward + args.gamma * (1 - b["done"]) * q_next
    return 0.5 * ((q1(b["pi_obs"], b["z"], b["x"]) - target).pow(2).mean()
                  + (q2(b["pi_obs"], b["z"], b["x"]) - target).pow(2).mean())


def actor_loss(b, pi, q1, q2, alpha):
    x, logp = pi.sample(b["pi_obs"], b["z"])
    return (alpha * logp - torch.min(q1(b["pi_obs"], b["z"], x), q2(b["pi_obs"], b["z"], x))).mean(), logp.detach()


@torch.no_grad()
def soft_update(tau: float, *pairs):
    for net, tgt in pairs:
        torch._foreach_lerp_(list(tgt.parameters()), list(net.parameters()), tau)


# ----------------------------------------------------------------------------------------------------
def views(args, env, norm: ObsNormalizer, s_raw: torch.Tensor):
    """Normalized state -> (what the policy and Q see, what the discriminator sees)."""
    s = norm(s_raw)
    if not args.xyo:
        return s, s
    loc = list(env.loc_dims)
    keep = [i for i in range(s.shape[-1]) if i not in loc]
    return s[..., keep], s[..., loc]


def export_skill_policy(args: Args, env, pi, norm, low, high, epoch: int, run_dir: str) -> str:
    """skill_policy.pt2 beside checkpoint.pt: (raw obs, z) -> the goal of pi's mode on the dims the policy
    sees (views: all but the location dims under --xyo), for downstream.py."""
    obs_dim = env.observation_space.shape[0]
    keep = [i for i in range(obs_dim) if not (args.xyo and i in env.loc_dims)]
    path = os.path.join(run_dir, "skill_policy.pt2")
    pointenv.export_skill_policy(pi, norm, keep, low, high, dict(
        env=args.env, method="DIAYN-XYO" if args.xyo else "DIAYN-L", dim_z=args.dim_z, obs_dim=obs_dim,
        goal_dim=len(low), linearizer=args.linearizer, epoch=epoch, seed=args.seed), path)
    return path


def to_action(x: torch.Tensor, low: torch.Tensor, high: torch.Tensor) -> np.ndarray:
    return (low + (high - low) * x).cpu().numpy()  # the env steps on the CPU


@torch.no_grad()
def collect(args, env, pi, norm, low, high):
    """args.num_trajectories trajectories with the stochastic policy -> raw states (N, T+1, obs), skills
    (N, d), actions in (0, 1) (N, T, A), alive mask (N, T) (0 after a termination), and done (N, T): 1 at the
    action after which the episode terminated (a fall, gymnasium's `terminated`; the time limit at the horizon
    is not terminal, so the last transition of an episode that runs to the end still bootstraps)."""
    n, device = args.num_trajectories, low.device  # --device: the networks' (the env's arrays go there)
    s = torch.from_numpy(env.reset(n)).to(device)
    z = torch.randn(n, args.dim_z, device=device)
    states, xs, alive, done = [s], [], [], []
    live = torch.ones(n, device=device)
    for _ in range(env.horizon):
        x, _ = pi.sample(views(args, env, norm, s)[0], z)
        s = torch.from_numpy(env.step(to_action(x, low, high))).to(device)
        states.append(s)
        xs.append(x)
        alive.append(live.clone())
        done.append(live * torch.as_tensor(env.terminated, dtype=torch.float32, device=device))  # fell at this step
        live = live * torch.as_tensor(~env.done, dtype=torch.float32, device=device)  # PointBatch and LinearizedBatch
    return torch.stack(states, 1), z, torch.stack(xs, 1), torch.stack(alive, 1), torch.stack(done, 1)


def evaluate(args, env, pi, norm, low, high, run_dir: str, epoch: int, **progress) -> dict:
    """Appendix I.6 metrics on 2000 z ~ N(0, I), the low-bias figure on 20000, and the traces figure
    (metrics.evaluate_skills: the same protocol as ibol.py's)."""
    @torch.no_grad()
    def act(s, z):  # numpy states and skills -> env actions, with pi's mode (or a sample, --eval-sample)
        obs, z = views(args, env, norm, torch.from_numpy(s).to(low.device))[0], torch.from_numpy(z).to(low.device)
        return to_action(pi.sample(obs, z)[0] if args.eval_sample else pi.mode(obs, z), low, high)

    with torch.random.fork_rng():
        torch.manual_seed(args.seed + 10_000)
        return metrics.evaluate_skills(lambda z, rng, chunk: pointenv.rollout(env, act, z, rng, chunk),
                                       lambda n: torch.randn(n, args.dim_z).numpy(), env.loc_range,
                                       args.eval_trajectories, args.seed, run_dir,
                                       f"{os.path.basename(run_dir)}  epoch {epoch}", epoch=epoch,
                                       policy="sample" if args.eval_sample else "mode", env=args.env,
                                       **progress)


# ----------------------------------------------------------------------------------------------------
# the loop: collect, SAC steps from the buffer, log, evaluate, checkpoint
def sac_update(args: Args, b: dict, env, nets: dict, optimizers: dict, log_alpha, target_entropy: float,
               control, epoch: int) -> dict:
    """One step on a minibatch b of raw transitions {obs, z, x, next, done}: the discriminator first
    (maximize log q(z | s')), then the reward under it, then SAC's Q functions, policy and (with --autotune)
    alpha, each loss checked finite before its backward pass; the target networks follow."""
    pi, q1, q2, q1_t, q2_t, disc, norm = (nets[k] for k in ("pi", "q1", "q2", "q1_t", "q2_t", "disc", "obs_norm"))
    device = log_alpha.device

    def step(name, loss, key):
        control.check(epoch, {key: loss.item()})
        optimizers[name].zero_grad()
        loss.backward()
        optimizers[name].step()

    b["done"] = b["done"].squeeze(-1)
    b["pi_obs"], _ = views(args, env, norm, b["obs"])  # normalized by the statistics in use now
    b["pi_next"], d_next = views(args, env, norm, b["next"])
    with runs.autocast(device, args.bf16):  # --bf16: the forward passes in bfloat16
        d_loss = -disc.log_prob(d_next, b["z"]).mean()  # the discriminator: maximize log q(z | s')
    step("disc", d_loss, "losses/discriminator")
    with torch.no_grad(), runs.autocast(device, args.bf16):  # the reward, under the current discriminator
        reward = diayn_reward(disc, d_next, b["z"], args.add_log_pz)
    alpha = log_alpha.exp().detach()
    with runs.autocast(device, args.bf16):
        q_loss = critic_loss(args, b, pi, q1, q2, q1_t, q2_t, alpha, reward)
    step("q", q_loss, "losses/q")
    with runs.autocast(device, args.bf16):
        pi_loss, logp = actor_loss(b, pi, q1, q2, alpha)
    step("pi", pi_loss, "losses/policy")
    if args.autotune:  # appendix I.4: automatic entropy, target -dim(A)/2
        step("alpha", -(log_alpha * (logp + target_entropy)).mean(), "losses/alpha_loss")
    soft_update(args.tau, (q1, q1_t), (q2, q2_t))
    return {"losses/discriminator": d_loss.item(), "losses/q": q_loss.item(), "losses/policy": pi_loss.item(),
            "losses/log_pi": logp.mean().item(), "charts/reward": reward.mean().item()}


def restore(ckpt: dict, path: str, nets: dict, optimizers: dict, log_alpha, buffer, env, device) -> int:
    """Everything the next epoch reads: the networks, alpha, the optimizers, the buffer, the random streams ->
    the epoch; a checkpoint that does not fit is one line and exit 2."""
    try:
        for k, m in nets.items():
            m.load_state_dict(ckpt["model"][k])
        for k, o in optimizers.items():
            o.load_state_dict(ckpt["optimizer"][k])
        with torch.no_grad():
            log_alpha.copy_(ckpt["model"]["log_alpha"])
        buffer.load(ckpt)
        runs.set_rng_state(ckpt["rng"], env.np_random, device)
        return int(ckpt["epoch"])
    except (KeyError, RuntimeError, ValueError, TypeError) as e:
        fail(runs.misfit(path, e))


def main(args: Args):
    ckpt, ckpt_in = None, args.resume
    if args.export_skills and not args.resume:
        fail("--export-skills needs --resume RUN/checkpoint.pt of a run on a linearizer")
    if ckpt_in:  # the saved args, with --epochs as the only change
        try:
            export_only = args.export_skills
            ckpt, args = runs.resume_args(Args, ckpt_in, "diayn", args.epochs, device=args.device)
            args.export_skills = export_only
        except ValueError as e:  # missing, truncated, another script's, or unknown args
            fail(str(e))
    args = resolve_args(args)
    try:  # the env first: a missing or foreign linearizer is refused before any run directory exists
        env = pointenv.make_batch_env(args.env, args.seed, args.linearizer, args.workers)
    except ValueError as e:
        fail(str(e))
    try:  # a fresh run never takes an existing directory
        run_dir = os.path.dirname(os.path.abspath(ckpt_in)) if ckpt else runs.new_run_dir(args, args.env, args.exp_name,
                                                                                           args.seed)
    except ValueError as e:
        env.close()
        fail(str(e))
    runs.seed_everything(args.seed, args.threads)
    env.action_space.seed(args.seed)
    device = torch.device(args.device)  # --device: the networks and their updates; the env stays on the CPU
    low, high = torch.as_tensor(env.action_space.low).to(device), torch.as_tensor(env.action_space.high).to(device)

    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    nets = make_nets(args, env, device)
    pi, q1, q2, disc, norm = (nets[k] for k in ("pi", "q1", "q2", "disc", "obs_norm"))
    log_alpha = torch.tensor(math.log(args.alpha), device=device, requires_grad=True)
    target_entropy = -args.target_entropy_scale * act_dim
    optimizers = {"q": torch.optim.Adam([*q1.parameters(), *q2.parameters()], lr=args.lr),
                  "pi": torch.optim.Adam(pi.parameters(), lr=args.lr),
                  "disc": torch.optim.Adam(disc.parameters(), lr=args.lr),
                  "alpha": torch.optim.Adam([log_alpha], lr=args.lr)}
    # raw states, so the (EMA) normalization in use applies at every update; on the CPU (each minibatch moves)
    buffer = runs.ReplayBuffer(args.buffer_size, {"obs": obs_dim, "z": args.dim_z, "x": act_dim, "next": obs_dim,
                                                  "done": 1})
    start = 0 if ckpt is None else restore(ckpt, ckpt_in, nets, optimizers, log_alpha, buffer, env, device)
    if ckpt is not None and args.export_skills:  # the skill policy of this checkpoint, nothing trained
        env.close()
        if not args.linearizer:
            fail("--export-skills: this run is on PointEnv; skill policies are for the linearized envs")
        print(f"wrote {export_skill_policy(args, env, pi, norm, low, high, start, run_dir)}")
        return run_dir
    if ckpt is not None and start >= args.epochs:
        fail(f"{ckpt_in} is already at epoch {start}; pass --epochs N with N > {start} to continue")

    writer = runs.summary_writer(run_dir, args, start)
    control = runs.RunControl("diayn.py")  # Ctrl-C / SIGTERM, non-finite losses, dead workers
    if ckpt is not None:
        control.saved(ckpt_in, start)
    clock = runs.Clock(float(ckpt.get("train_seconds", 0.0)) if ckpt else 0.0)  # evaluations excluded
    steps_per_epoch = args.num_trajectories * env.horizon * env.macro_step

    def checkpoint(epoch):  # atomic, and never with non-finite weights
        control.save(os.path.join(run_dir, "checkpoint.pt"), epoch, nets, {
            "algo": "diayn", "args": vars(args), "epoch": epoch, "train_seconds": clock.train_seconds(),
            "model": {**{k: m.state_dict() for k, m in nets.items()}, "log_alpha": log_alpha.detach()},
            "optimizer": {k: o.state_dict() for k, o in optimizers.items()}, **buffer.state(),
            "rng": runs.rng_state(env.np_random, device)})

    def run_evaluation(done):
        with clock.excluding():
            result = evaluate(args, env, pi, norm, low, high, run_dir, done, env_steps=done * steps_per_epoch,
                              train_seconds=round(clock.train_seconds(), 2))
        metrics.log_result(writer, result, done)
        return result

    bar, result = runs.progress("diayn.py", start, args.epochs), None  # tqdm on a terminal, else a line a minute
    try:
        for epoch in bar:
            done = epoch + 1
            # collect, then keep the live transitions (raw states) in the buffer
            states, z, xs, alive, fell = collect(args, env, pi, norm, low, high)
            if args.obs_norm == "ema":  # the live states only: s_0 and the state after each live action
                ended = bool((alive == 0).any())  # an episode ended early (Humanoid's fall)
                norm.update(states[torch.cat([torch.ones_like(alive[:, :1]), alive], 1) > 0] if ended else states,
                            args.ema_rate)
            horizon, keep = xs.shape[1], alive.reshape(-1) > 0
            buffer.add({"obs": states[:, :-1].reshape(-1, obs_dim)[keep],
                        "z": z[:, None].expand(-1, horizon, -1).reshape(-1, args.dim_z)[keep],
                        "x": xs.reshape(-1, act_dim)[keep], "next": states[:, 1:].reshape(-1, obs_dim)[keep],
                        "done": fell.reshape(-1, 1)[keep]})
            # update
            for _ in range(args.grad_steps):
                info = sac_update(args, buffer.sample(args.batch_size, device), env, nets, optimizers, log_alpha,
                                  target_entropy, control, done)
            # log
            if done % 10 == 0 or done == args.epochs:
                info.update({"losses/alpha": log_alpha.exp().item(),
                             "charts/SPS": (done - start) * steps_per_epoch / clock.elapsed()})
                for k, v in info.items():
                    writer.add_scalar(k, v, done)
                bar.set_postfix(reward=f"{info['charts/reward']:.2f}", disc=f"{info['losses/discriminator']:.2f}",
                                q=f"{info['losses/q']:.3g}", alpha=f"{info['losses/alpha']:.3g}",
                                sps=f"{info['charts/SPS']:.0f}", refresh=False)
            # checkpoint and evaluate
            saved = done % args.checkpoint_every == 0 or done == args.epochs
            if saved:
                checkpoint(done)
            if done % args.eval_every == 0 or done == args.epochs:
                result = run_evaluation(done)
            if control.stop and done < args.epochs:  # Ctrl-C or SIGTERM: stop at this epoch boundary
                if not saved:
                    checkpoint(done)
                bar.close()
                control.stopped(done)
    except pointenv.WorkerDied as e:
        bar.close()
        control.worker_died(e)
    runs.close_all(control, writer, bar, env)
    if args.linearizer:  # appendix I.5: the frozen skill policy downstream.py loads (pointenv.load_skill_policy)
        print(f"wrote {export_skill_policy(args, env, pi, norm, low, high, result['epoch'], run_dir)}")
    print(f"{run_dir}: {metrics.summary(result)}  {clock.elapsed():.0f}s (evaluation {clock.excluded:.1f}s)")
    return run_dir


if __name__ == "__main__":
    main(tyro.cli(Args))
