"""IBOL: Information Bottleneck Option Learning (Kim, Park, Kim, ICML 2021), appendix B-D, I.3-I.4 and J.

  sampling policy   pi_s(g | s, u), u ~ N(0, I) per trajectory   (MLP, Beta per action dim)
  trajectory encoder p_phi(z | s_0:T)                             (bidirectional LSTM, mean-pooled, Gaussian)
  skill policy      pi_z(g | s, z)                                (MLP, Beta per action dim)

  per trajectory tau of pi_s with its u, and z ~ p_phi(z | s_0:T):
  R(tau) = mean_t [ log pi_z(g_t | s_t, z) - alpha_s log pi_s(g_t | s_t) ]   (appendix B eq. 1, main eq. 4)
           - beta KL(p_phi(z | s_0:T) || r(z)), r(z) = N(0, I)            (appendix B eq. 2, C-D)
           + lambda log p_phi(u | s_0:T)                                      (the auxiliary term, appendix J)

The encoder and pi_z maximize E[R(tau)] by backprop through K reparameterized z (`ibol_losses`); pi_s by
REINFORCE on R(tau) detached, whose marginal log pi_s(g_t | s_t) is the L-sample estimate
log (1/L) sum_j pi_s(g_t | s_t, u_j) (`log_pi_s_marginal`). With --no-u, pi_s is an LSTM over the history,
log pi_s exact and no u term (appendix J, figure 8's last row). Facts the appendix does not state follow the
authors' code (jaekyeom/IBOL) and are marked [code]; the departures from it, each behind a flag, and the
runs behind every default are in docs/ibol.md.

    python ibol.py --env PointEnv --beta 2.25e-3                    # small default: 800 epochs
    python ibol.py --env PointEnv --beta 2.25e-3 --paper            # appendix J: 5e3 epochs
    python ibol.py --env Ant --linearizer checkpoints/ant_linearizer.pt2 [--paper]

Appendix J's grid: --beta {2.25e-1, 2.25e-3, 0} x --lam {1.5, 0.45, 0.15}, and --no-u (ablation.py ibol).
On MuJoCo the action g in [-1, 1]^D is a goal held for l = 10 steps of a frozen linearizer (appendix H,
linearizer_sac.py) and states are normalized by an EMA (appendix I.4); --paper gives the paper's sizes
(width 512, 64 trajectories, lr 1e-4, 1e4 epochs), the small preset is in PRESETS. A run on a linearizer
also writes skill_policy.pt2 for downstream.py (appendix I.5); --capture-video renders 8 skills.
--device cuda (or mps) puts the networks and losses on a GPU, the envs staying on the CPU; --bf16 autocasts
their matrix products to bfloat16. The flags come in three groups: the run, the paper's hyperparameters, and
how the authors' code does what the appendix leaves open, marked [parity] where only the parity tool
(benchmarks/authors_parity.py) sets them and [study] where a grid of ablation.py varies them.

The file follows the paper: the networks (appendix I.3), the terms of the objective (appendix B, J), the
rollout and its L-sample marginal (I.4), the evaluation (I.6), then the loop (I.4).
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass
from typing import Literal, Optional

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import tyro

import metrics
import pointenv
import runs


@dataclass
class Args:
    """IBOL (appendix B-D, I.3-I.4, J). The flags come in three groups, in this order: the run (--env to
    --bf16); the paper's hyperparameters (--num-trajectories to --no-u); how the authors' code does what the
    appendix leaves open (--init to --eval-sample), marked [parity] where only benchmarks/authors_parity.py
    sets a flag and [study] where a grid of ablation.py varies it. None: the env preset (PRESETS, PAPER)."""

    # the run
    env: str = "PointEnv"
    """PointEnv, or Ant, HalfCheetah, Hopper, Humanoid, DKitty with --linearizer (pointenv.ENV_NAMES)"""
    linearizer: Optional[str] = None
    """linearizer.pt2 of a linearizer_sac.py run: IBOL's actions are goals held for l steps of it (appendix H)"""
    paper: bool = False
    """the paper's settings (appendix I.3-I.4, J): epochs, width, trajectories, lr, init, normalizer"""
    seed: int = 1
    """seed of random, numpy, torch and the env"""
    epochs: Optional[int] = None
    """training epochs (800 on PointEnv; appendix J trains 5e3: --paper)"""
    eval_every: int = 1000
    """epochs between evaluations (metrics.json, traces.png); the last epoch always evaluates"""
    eval_trajectories: int = 2000
    """skills z ~ r(z) evaluated for the metrics (appendix I.6: 2000)"""
    capture_video: bool = False
    """MuJoCo: at the end, skills.gif of 8 skills z (radius 1.5, 8 angles) rendered headless (about 1 minute)"""
    exp_name: str = "ibol"
    """the experiment name in the run directory runs/{env}__{exp_name}__{seed}__{time}"""
    run_dir: Optional[str] = None
    """run directory (refused if it exists); default runs/{env}__{exp_name}__{seed}__{time}"""
    checkpoint_every: int = 500
    """epochs between (atomic) checkpoints; the last epoch always writes one"""
    resume: Optional[str] = None
    """continue the run of this checkpoint.pt with its saved args (only --epochs may change)"""
    export_skills: bool = False
    """with --resume on a linearizer run: only write that checkpoint's skill_policy.pt2 (downstream.py's input)"""
    threads: int = 2
    """torch CPU threads; 1 per run when running several side by side (docs/running.md)"""
    workers: int = 2
    """processes stepping the linearized MuJoCo envs"""
    device: Optional[Literal["cpu", "cuda", "mps"]] = None
    """where the networks and losses run (default cpu; the envs and checkpoints stay on it; --resume: the run's)"""
    bf16: bool = False
    """bfloat16 autocast of the losses and the marginal (cpu or cuda; the Beta and Gaussian parameters stay float32)"""

    # the paper's hyperparameters (appendix I.3-I.4, J)
    num_trajectories: Optional[int] = None
    """trajectories sampled per epoch (appendix I.4: 64)"""
    grad_steps: int = 4
    """gradient steps per epoch on the whole batch (appendix I.4: 4)"""
    lr: Optional[float] = None
    """Adam learning rate (appendix J: 3e-4 on PointEnv)"""
    hidden: Optional[int] = None
    """width of every network (appendix J: 32 on PointEnv; appendix I.3: 512 on MuJoCo)"""
    dim_z: int = 2
    """dimension of the skill z and of u (appendix J: 2-d skill latents)"""
    beta: Optional[float] = None
    """beta, weight of KL(p_phi(z|s_0:T) || r(z)) (appendix B eq. 2; J grid {2.25e-1, 2.25e-3, 0})"""
    lam: Optional[float] = None
    """lambda, weight of the auxiliary term log p_phi(u|s_0:T) (appendix J grid {1.5, 0.45, 0.15})"""
    num_u_samples: int = 100
    """L, samples of u for the marginal log pi_s(g|s) (appendix I.4: L = 100)"""
    num_z_samples: int = 16
    """K, samples z ~ p_phi(z|s_0:T) per trajectory ([code] 16)"""
    obs_norm: Optional[Literal["random", "ema", "ema-step", "none"]] = None
    """state normalization (appendix I.4): random = random-action statistics (PointEnv); ema = a moving average
    over each epoch's batch (small MuJoCo); ema-step = [code] NormalizedEnvEx, per state and worker (--paper)"""
    no_u: bool = False
    """appendix J's ablation (figure 8, last row): no u, an LSTM sampling policy, exact log pi_s, no lambda term"""

    # how the authors' code does what the appendix leaves open ([code])
    init: Optional[Literal["authors", "torch"]] = None
    """[study] weight init: authors = [code] Xavier-uniform weights, zero biases; torch = PyTorch's (small MuJoCo)"""
    marginal_u: Optional[Literal["pair", "shared"]] = None
    """[study] the marginal's u_j: pair = L fresh per (s, g) ([code] iod.py:1092); shared = one set (small MuJoCo)"""
    encoder_scale_layer: Optional[Literal["hidden", "output"]] = None
    """[study] the x10 on the encoder mean's last hidden Linear ([code] get_last_linear_layers) or its output one"""
    encoder_init_std: float = 0.1
    """initial std of p_phi(z|s_0:T) ([code] te_init_std)"""
    encoder_mean_scale: float = 10.0
    """the x10: scale of the initial weights of one layer of the encoder mean's MLP ([code] te_w_scale)"""
    alpha_s: float = 1.0
    """weight of the marginal entropy reward -log pi_s(g|s) in pi_s's return ([code] alpha, 1.0)"""
    ema_rate: float = 0.001
    """per-observation rate of the ema normalizers ([code] 0.001)"""
    norm_workers: int = 8
    """ema-step: sets of statistics, one per sampling worker of the authors' code ([code] --n_parallel 8)"""
    recompute_marginal: bool = False
    """[parity] re-estimate log pi_s(g|s) before each gradient step (default: once an epoch, docs/ibol.md)"""
    encode_final_state: bool = True
    """feed s_T to the encoder (appendix B: s_0:T); [parity] False feeds s_0..s_{T-1} as the authors' code"""
    eval_sample: bool = False
    """evaluate with actions sampled from pi_z instead of its mode"""


# Env presets (appendix I.4, J): the small defaults for two CPU cores, and what --paper changes. The small
# MuJoCo preset keeps the paper's beta, lambda and EMA normalization at a budget two cores afford, with lr
# 1e-3, PyTorch's init, the x10 on the encoder's output Linear and one set of u for the marginal: the runs
# behind each of these are in docs/ibol.md and docs/ablation.md.
_MUJOCO_SMALL = dict(epochs=1000, num_trajectories=16, lr=1e-3, hidden=64, beta=1e-2, lam=2.0, obs_norm="ema",
                     init="torch", marginal_u="shared", encoder_scale_layer="output")
_AUTHORS = dict(init="authors", marginal_u="pair", encoder_scale_layer="hidden")  # [code]
PRESETS = {
    "PointEnv": dict(epochs=800, num_trajectories=64, lr=3e-4, hidden=32, beta=2.25e-3, lam=0.45, obs_norm="random",
                     **_AUTHORS),
    **{name: _MUJOCO_SMALL for name in pointenv.MUJOCO},
}
PAPER = {
    "PointEnv": dict(epochs=5000),
    **{name: dict(epochs=10_000, hidden=512, num_trajectories=64, lr=1e-4, obs_norm="ema-step", **_AUTHORS)
       for name in ("Ant", "HalfCheetah", "DKitty")},
    **{name: dict(epochs=10_000, hidden=512, num_trajectories=32, lr=1e-4, obs_norm="ema-step", **_AUTHORS)
       for name in ("Hopper", "Humanoid")},
}
BETA_EPS = 1e-6  # [code] Beta samples clipped into [eps, 1 - eps]
LOG_MIN_STD = math.log(1e-6)  # [code] garage's Gaussian modules: min_std 1e-6 on the encoder's std
# what a checkpoint or record saved before these fields existed was trained with: it resumes, and its record
# (grids/migrate.py) matches, as that run (norm_workers acts only with --obs-norm ema-step, added with it)
OLDER_ARGS = {"init": "torch", "marginal_u": "shared", "encoder_scale_layer": "output", "norm_workers": 8}
fail = functools.partial(runs.fail, "ibol.py")  # fail(msg): one line on stderr, exit status 2


def resolve_args(args: Args) -> Args:
    """Validate and fill the env preset into every field left at None (the one place for derived values)."""
    runs.apply_presets(args, "ibol.py", PRESETS, PAPER)  # the fields left at None
    runs.check_args(args, "ibol.py", counts=("epochs", "num_trajectories", "grad_steps", "hidden", "dim_z",
                                             "num_u_samples", "num_z_samples", "threads", "eval_every",
                                             "checkpoint_every", "workers", "eval_trajectories", "norm_workers"),
                    non_negative=("beta", "lam", "alpha_s"))  # and finite floats, a device this machine has
    if args.capture_video and args.env == "PointEnv":
        fail("--capture-video renders MuJoCo; PointEnv has no renderer (its traces are in traces.png)")
    if args.obs_norm == "random" and args.env != "PointEnv":
        fail("--obs-norm random is for PointEnv; the linearized MuJoCo envs take ema, ema-step (appendix I.4) or none")
    if not (args.lr > 0 and args.encoder_init_std > 0):
        fail("--lr and --encoder-init-std must be > 0")
    return args


# ----------------------------------------------------------------------------------------------------
# networks (appendix I.3)
def xavier_zero_(layer: nn.Linear) -> nn.Linear:
    """[code] garage's MLP init: Xavier-uniform weights, U(+-sqrt(6 / (fan_in + fan_out))), zero biases."""
    nn.init.xavier_uniform_(layer.weight)
    nn.init.zeros_(layer.bias)
    return layer


@torch.no_grad()
def xavier_heads_(layer: nn.Linear, n_heads: int):
    """Xavier per head: the authors' alpha and beta heads are separate Linear(hidden, A) layers, here packed
    into one Linear(hidden, 2A), so each half gets the bound of a (hidden, A) layer."""
    for w in layer.weight.chunk(n_heads, 0):
        w.copy_(nn.init.xavier_uniform_(torch.empty_like(w)))
    nn.init.zeros_(layer.bias)


class ObsNormalizer(nn.Module):
    """(s - mean) / std with the statistics kept as buffers, so they travel in the checkpoint; with `workers`
    (--obs-norm ema-step) also a mean and variance per sampling worker, whose average is (mean, std)."""

    def __init__(self, mean: torch.Tensor, std: torch.Tensor, workers: int = 0):
        super().__init__()
        self.register_buffer("mean", mean.float())
        self.register_buffer("std", std.float())
        if workers:
            self.register_buffer("worker_mean", mean.float().repeat(workers, 1))  # (W, obs)
            self.register_buffer("worker_var", std.float().pow(2).repeat(workers, 1))

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        return (s - self.mean) / self.std

    @torch.no_grad()
    def update(self, states: torch.Tensor, rate: float):
        """EMA of mean and variance ([code] NormalizedEnvEx: rate per observation), states (..., obs)."""
        x = states.reshape(-1, states.shape[-1])
        w = 1 - (1 - rate) ** len(x)  # n per-observation updates, applied as one batch update
        delta = x.mean(0) - self.mean
        var = (1 - w) * self.std.pow(2) + w * x.var(0, unbiased=False) + w * (1 - w) * delta.pow(2)
        self.mean += w * delta
        self.std.copy_(var.sqrt().clamp_min(1e-6))

    @torch.no_grad()
    def step(self, raw: torch.Tensor, rate: float, live: torch.Tensor) -> torch.Tensor:
        """[code] NormalizedEnvEx, per sampling worker: each state updates its worker's EMA, then is normalized by
        it. raw (N, obs), trajectory n sampled by worker n % W; the live rows (N,) update -> normalized (N, obs)."""
        w, out = len(self.worker_mean), torch.empty_like(raw)
        for i in range(0, len(raw), w):  # the (i / W)-th trajectory of each worker, worker by worker at once
            x, keep = raw[i:i + w], live[i:i + w, None] > 0
            mean, var = self.worker_mean[:len(x)], self.worker_var[:len(x)]
            delta = x - mean
            mean.copy_(torch.where(keep, mean + rate * delta, mean))
            var.copy_(torch.where(keep, (1 - rate) * (var + rate * delta.pow(2)), var))
            out[i:i + w] = (x - mean) / (var.sqrt() + 1e-8)
        self.mean.copy_(self.worker_mean.mean(0))  # [code] the other samplers (evaluation) take the workers'
        self.std.copy_(self.worker_var.mean(0).sqrt() + 1e-8)  # mean of means and of variances
        return out


def beta_suff_stats(x: torch.Tensor) -> torch.Tensor:
    """The Beta's sufficient statistics of an action x (..., A) in (0, 1): [log x_1 .. log x_A,
    log(1 - x_1) .. log(1 - x_A)] (..., 2A). Computed once per action and reused by every log-density of it
    (pi_z's K samples of z, pi_s's L samples of u), so log and log1p never run inside those loops."""
    return torch.cat([torch.log(x), torch.log1p(-x)], -1)


def beta_log_prob(ab: torch.Tensor, suff_x: torch.Tensor) -> torch.Tensor:
    """log prod_i Beta(x_i; alpha_i, beta_i), summed over the A action dims -> (...).

    Both arguments are packed the same way, a first half and a second half of the last dim:
      ab     = [alpha_1 .. alpha_A, beta_1 .. beta_A]       (..., 2A), a policy's output
      suff_x = [log x_1 .. log x_A, log(1-x_1) .. log(1-x_A)] (..., 2A), `beta_suff_stats(x)`
    so that log Beta(x; a, b) = (a - 1) log x + (b - 1) log(1 - x) - [lgamma(a) + lgamma(b) - lgamma(a + b)]
    is one product over the whole 2A dims: sum((ab - 1) * suff_x) - sum(lgamma(ab)) + sum(lgamma(a + b)).
    Written on the whole contiguous tensor because on CPU elementwise ops on the strided halves
    alpha = ab[..., :A] are up to 10x slower, and this function is the hot loop of the L-sample marginal.
    """
    alpha_plus_beta = ab.unflatten(-1, (2, -1)).sum(-2)  # (..., 2, A) summed over the pair -> a + b, (..., A)
    return ((ab - 1) * suff_x).sum(-1) - torch.lgamma(ab).sum(-1) + torch.lgamma(alpha_plus_beta).sum(-1)


def split_ab(ab: torch.Tensor):
    return ab.chunk(2, -1)


def sample_beta(ab: torch.Tensor) -> torch.Tensor:
    """x ~ Beta(alpha, beta) per action dim (ab packed as in `beta_log_prob`), drawn as torch.distributions.Beta
    draws it, the first coordinate of a Dirichlet: the same numbers, without its objects at every step."""
    return torch._sample_dirichlet(torch.stack(split_ab(ab), -1)).select(-1, 0)


class BetaPolicy(nn.Module):
    """pi(g | s, c) for c = u (pi_s) or z (pi_z): 2-layer tanh MLP, one Beta per action dim.

    [code] alpha, beta = softplus(head) + 1.05, so the density is unimodal and finite at the edges. The first
    layer is split as fc_s(s) + fc_c(c), equal to one Linear on [s, c], so that s (.., 1, obs) broadcasts
    against L samples of u or K samples of z without copying the states.
    """

    def __init__(self, obs_dim: int, cond_dim: int, act_dim: int, hidden: int, init: str = "authors"):
        super().__init__()
        self.fc_s = nn.Linear(obs_dim, hidden)
        self.fc_c = nn.Linear(cond_dim, hidden, bias=False)
        self.fc2 = nn.Linear(hidden, hidden)
        self.head = nn.Linear(hidden, 2 * act_dim)
        if init == "authors":
            with torch.no_grad():  # Xavier over the joint input [s, c], as one Linear would be initialized
                w = nn.init.xavier_uniform_(torch.empty(hidden, obs_dim + cond_dim))
                self.fc_s.weight.copy_(w[:, :obs_dim])
                self.fc_c.weight.copy_(w[:, obs_dim:])
                nn.init.zeros_(self.fc_s.bias)
            xavier_zero_(self.fc2)
            xavier_heads_(self.head, 2)

    def forward(self, s: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        """s (..., obs) and c (..., cond), broadcast -> [alpha, beta] (..., 2 * act)."""
        h = torch.tanh(self.fc2(torch.tanh(self.fc_s(s) + self.fc_c(c))))
        return F.softplus(self.head(h).float()) + 1.05  # float32 under --bf16: lgamma needs it

    def mode(self, s: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        """The mode of each Beta(a, b), (a - 1) / (a + b - 2) in (0, 1) (a, b > 1): the deterministic skill."""
        a, b = split_ab(self(s, c))
        return (a - 1) / (a + b - 2)


class LSTMBetaPolicy(nn.Module):
    """pi_s(g_t | s_0..s_t) for --no-u: an LSTM over the states, then a Beta head (appendix J)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: int, init: str = "authors"):
        super().__init__()
        self.lstm = nn.LSTM(obs_dim, hidden, batch_first=True)  # PyTorch's init, as the code's LSTM modules
        self.head = nn.Linear(hidden, 2 * act_dim)
        if init == "authors":
            xavier_heads_(self.head, 2)

    def forward(self, s: torch.Tensor, state=None):
        """s (N, T, obs) -> [alpha, beta] (N, T, 2 * act), and the LSTM state to continue from."""
        with torch.autocast(s.device.type, enabled=False):  # float32 under --bf16, as the encoder's LSTM
            h, state = self.lstm(s.float(), state)
        return F.softplus(self.head(h).float()) + 1.05, state


class TrajectoryEncoder(nn.Module):
    """p_phi(z | s_0:T): bidirectional LSTM, [code] mean-pooled over time, then two FC layers to the mean
    and (separately) to the log-std of a diagonal Gaussian (appendix I.3)."""

    def __init__(self, obs_dim: int, dim_z: int, hidden: int, init_std: float, mean_scale: float,
                 init: str = "authors", scale_layer: str = "hidden"):
        super().__init__()
        self.lstm = nn.LSTM(obs_dim, hidden, batch_first=True, bidirectional=True)  # PyTorch's init

        def mlp():
            layers = [nn.Linear(2 * hidden, hidden), nn.Linear(hidden, hidden), nn.Linear(hidden, dim_z)]
            if init == "authors":
                layers = [xavier_zero_(layer) for layer in layers]  # [code] garage's MLP init
            return nn.Sequential(layers[0], nn.ReLU(), layers[1], nn.ReLU(), layers[2])

        self.mean, self.log_std = mlp(), mlp()
        with torch.no_grad():  # [code] te_w_scale: x10 on get_last_linear_layers()['mean'], the last hidden Linear
            self.mean[-1 if scale_layer == "output" else 2].weight.mul_(mean_scale)
            self.log_std[-1].bias.fill_(math.log(init_std))  # [code] te_init_std

    def forward(self, states: torch.Tensor, lengths: Optional[torch.Tensor] = None):
        """states (N, T', obs) -> mean, std (N, dim_z). lengths (N,): each trajectory's states up to its end
        (a termination, appendix I.2); the LSTM reads only those and the mean pools over them ([code] the
        encoder reads each path at its own length). None: every trajectory is T' long."""
        with torch.autocast(states.device.type, enabled=False):  # --bf16: the LSTM stays in float32 (oneDNN has
            states = states.float()  # no bf16 LSTM on CPUs without AVX512-BF16); the FC layers below autocast
            if lengths is None:
                h = self.lstm(states)[0].mean(1)  # (N, 2 * hidden)
            else:
                packed = nn.utils.rnn.pack_padded_sequence(states, lengths.cpu(), batch_first=True,
                                                           enforce_sorted=False)
                h = nn.utils.rnn.pad_packed_sequence(self.lstm(packed)[0], batch_first=True)[0]  # 0 past the end
                h = h.sum(1) / lengths.unsqueeze(1).to(h.dtype)  # (N, 2 * hidden)
        return self.mean(h).float(), self.log_std(h).float().clamp_min(LOG_MIN_STD).exp()


def make_nets(args: Args, env) -> dict:
    """pi_s, pi_z, the encoder and the state normalizer, sized from the env's spaces."""
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    stats = (map(torch.as_tensor, pointenv.random_state_stats(env, 10_000, args.seed)) if args.obs_norm == "random"
             else (torch.zeros(obs_dim), torch.ones(obs_dim)))  # appendix I.4
    return {
        "pi_s": (LSTMBetaPolicy(obs_dim, act_dim, args.hidden, args.init) if args.no_u
                 else BetaPolicy(obs_dim, args.dim_z, act_dim, args.hidden, args.init)),
        "pi_z": BetaPolicy(obs_dim, args.dim_z, act_dim, args.hidden, args.init),
        "encoder": TrajectoryEncoder(obs_dim, args.dim_z, args.hidden, args.encoder_init_std,
                                     args.encoder_mean_scale, args.init, args.encoder_scale_layer),
        "obs_norm": ObsNormalizer(*stats, args.norm_workers if args.obs_norm == "ema-step" else 0),
    }


# ----------------------------------------------------------------------------------------------------
# the terms of the objective (appendix B, J)
def kl_z(mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """KL(N(mean, std^2) || N(0, I)) per trajectory (N,): appendix B eq. (2)."""
    return 0.5 * (std.pow(2) + mean.pow(2) - 1 - 2 * std.log()).sum(-1)


def log_normal(x: torch.Tensor, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """log N(x; mean, std^2) summed over the last dim."""
    return (-0.5 * ((x - mean) / std).pow(2) - std.log() - 0.5 * math.log(2 * math.pi)).sum(-1)


@torch.no_grad()
def log_pi_s_marginal(pi_s: BetaPolicy, obs: torch.Tensor, suff_x: torch.Tensor, num_u: int,
                      per_pair: bool = True, chunk: int = 8) -> torch.Tensor:
    """log pi_s(g | s) = log (1/L) sum_j pi_s(g | s, u_j), u_j ~ N(0, I): [code] the L-sample estimate.

    obs (N, T, obs), suff_x (N, T, 2 act) -> (N, T), in Beta space. per_pair: L fresh u_j for every (s, g)
    pair, as the authors' code draws them (iod.py:1092), so the estimates' errors are independent across
    the batch; otherwise one set of L samples serves every pair. `chunk` trajectories at a time keep the
    (chunk, T, L, hidden) activations in cache.
    """
    d = pi_s.fc_c.in_features
    u = None if per_pair else torch.randn(num_u, d, device=obs.device)  # (L, d), shared
    out = []
    for i in range(0, len(obs), chunk):
        o = obs[i:i + chunk]  # (chunk, T, obs)
        u_i = torch.randn(*o.shape[:2], num_u, d, device=o.device) if per_pair else u  # (chunk, T, L, d) or (L, d)
        ab = pi_s(o.unsqueeze(2), u_i)  # (chunk, T, L, 2 act)
        out.append(torch.logsumexp(beta_log_prob(ab, suff_x[i:i + chunk].unsqueeze(2)), -1))  # (chunk, T)
    return torch.cat(out) - math.log(num_u)


def ibol_losses(args: Args, nets: dict, batch: dict, log_scale: float):
    """One evaluation of both losses on the epoch's batch (main-paper eq. 4 through appendix B eq. 1-2,
    plus appendix J's auxiliary term; the module docstring gives R(tau) and which network takes which term).

    batch: obs (N, T, obs) the states acted on, suff_x (N, T, 2 act) the actions' Beta statistics (see
    `beta_suff_stats`), enc_in (N, T', obs) the encoder's input; without --no-u also u (N, d) and
    log_pi_s_marginal (N, T), the L-sample marginal that `collect` estimated under the sampling policy
    (here only with --recompute-marginal). alive (N, T): 1 where the action was taken before the episode
    ended (appendix I.2: Humanoid's falls), or None when every trajectory runs to the horizon; steps after
    the end enter no loss and no return, and the encoder reads enc_len (N,) states.

    log_scale = -sum log(high - low): the Jacobian of the affine map x in (0, 1) -> g = low + (high - low) x,
    added to every log-density so that each is that of the env action g. It is a constant: it changes no
    gradient of the encoder and pi_z loss, and in pi_s's return it adds (1 - alpha_s) log_scale to every
    trajectory alike, which cancels at alpha_s = 1 (the paper's and the default) and otherwise shifts every
    return by the same amount (REINFORCE's expected gradient is unchanged; its variance is not).
    """
    obs, suff_x, alive = batch["obs"], batch["suff_x"], batch.get("alive")
    if alive is None:  # the unmasked path, bit-identical to the code before masks
        def time_mean(x):  # (N, T) -> (N,), the mean over t
            return x.mean(1)

        def time_sum(x):
            return x.sum(1)
    else:  # [code] per-trajectory means over its own steps (iod.py: sum / valids)
        n_live = alive.sum(1)

        def time_mean(x):
            return (x * alive).sum(1) / n_live

        def time_sum(x):
            return (x * alive).sum(1)
    mean, std = nets["encoder"](batch["enc_in"], batch.get("enc_len"))  # (N, d) each
    kl = kl_z(mean, std)  # (N,)

    # reconstruction: K reparameterized z_k ~ p_phi(z | s_0:T), appendix B eq. (1)
    eps = torch.randn(args.num_z_samples, *mean.shape, device=mean.device)  # (K, N, d)
    z = mean + std * eps  # (K, N, d)
    # states (1, N, T, obs) against z (K, N, 1, d): pi_z broadcasts to every (k, n, t) -> (K, N, T, 2 act)
    ab = nets["pi_z"](obs.unsqueeze(0), z.unsqueeze(2))
    log_pi_z = beta_log_prob(ab, suff_x).mean(0) + log_scale  # E_z log pi_z(g_t | s_t, z), mean over K -> (N, T)

    if args.no_u:
        ab, _ = nets["pi_s"](obs)
        log_pi_s = beta_log_prob(ab, suff_x) + log_scale  # exact log pi_s(g_t | s_0..s_t), (N, T)
        log_pi_s_hat = log_pi_s.detach()
        log_p_u = torch.zeros_like(kl)  # no u, no auxiliary term
    else:
        u = batch["u"]  # (N, d)
        # pi_s(g_t | s_t, u): states (N, T, obs) against u (N, 1, d) -> (N, T, 2 act) -> (N, T)
        log_pi_s = beta_log_prob(nets["pi_s"](obs, u.unsqueeze(1)), suff_x) + log_scale
        if args.recompute_marginal:  # [code] re-estimated before each of the 4 steps
            batch["log_pi_s_marginal"] = log_pi_s_marginal(nets["pi_s"], obs, suff_x, args.num_u_samples,
                                                           args.marginal_u == "pair")
        log_pi_s_hat = batch["log_pi_s_marginal"] + log_scale  # the marginal log pi_s(g_t | s_t), (N, T)
        log_p_u = log_normal(u, mean, std)  # log p_phi(u | s_0:T), (N,): [code] the z-encoder evaluated at u

    # encoder and skill policy: minimize -E[log pi_z] + beta KL - lambda log p_phi(u | s_0:T)
    log_pi_z_mean = log_pi_z.mean() if alive is None else time_mean(log_pi_z).mean()
    loss_ez = -log_pi_z_mean + args.beta * kl.mean() - args.lam * log_p_u.mean()

    # sampling policy: REINFORCE ([code] no discount, no baseline) with the detached per-trajectory return
    # R(tau) = mean_t[log pi_z - alpha_s log pi_s_hat] - beta KL + lambda log p_phi(u | s_0:T): the integrand
    # of main-paper eq. (4) (appendix B eq. 1-2) plus appendix J's term. (log_p_u is 0 with --no-u.)
    ret = (time_mean(log_pi_z - args.alpha_s * log_pi_s_hat) - args.beta * kl + args.lam * log_p_u).detach()  # (N,)
    loss_s = -(time_sum(log_pi_s) * ret).mean()  # -mean_n [sum_t log pi_s(g_t | s_t, u)] R(tau_n)

    log_pi_s_hat_mean = log_pi_s_hat.mean() if alive is None else time_mean(log_pi_s_hat).mean()
    info = {"losses/encoder_skill": loss_ez.item(), "losses/sampling_policy": loss_s.item(),
            "losses/log_pi_z": log_pi_z_mean.item(), "losses/log_pi_s_marginal": log_pi_s_hat_mean.item(),
            "losses/kl_z": kl.mean().item(), "losses/log_p_u": log_p_u.mean().item(),
            "losses/return": ret.mean().item(), "charts/encoder_std": std.mean().item()}
    return loss_ez + loss_s, info


# ----------------------------------------------------------------------------------------------------
# the rollout and the evaluation (appendix I.4, I.6)
def to_action(x: torch.Tensor, low: torch.Tensor, high: torch.Tensor) -> np.ndarray:
    return (low + (high - low) * x).cpu().numpy()  # the env steps on the CPU


@torch.no_grad()
def collect(args: Args, env, nets: dict, low, high) -> dict:
    """Sample args.num_trajectories trajectories with pi_s (stochastic) -> the training batch.

    The marginal log pi_s(g_t | s_t) is estimated here, once, under the policy that sampled the batch:
    it enters pi_s's return only, detached, so the REINFORCE estimator wants it at the sampling policy.
    An episode that ends (Humanoid's fall, appendix I.2) holds its last state; the batch then carries the
    mask alive (N, T) of the actions taken before the end and enc_len (N,), the states the encoder reads.
    """
    n, horizon, norm = args.num_trajectories, env.horizon, nets["obs_norm"]
    device = low.device  # --device: the networks' (the env's arrays go there and the goals come back)
    raw = [torch.from_numpy(env.reset(n)).to(device)]
    step_norm = args.obs_norm == "ema-step"  # [code] each state normalized after its own update
    live = torch.ones(n, device=device)
    s = norm.step(raw[0], args.ema_rate, live) if step_norm else norm(raw[0])  # networks see normalized states
    states, xs, alive = [s], [], []
    u = None if args.no_u else torch.randn(n, args.dim_z, device=device)  # one u per trajectory
    lstm_state = None
    for _ in range(horizon):
        alive.append(live)
        if args.no_u:
            ab, lstm_state = nets["pi_s"](s.unsqueeze(1), lstm_state)
            ab = ab.squeeze(1)
        else:
            ab = nets["pi_s"](s, u)
        x = sample_beta(ab).clamp(BETA_EPS, 1 - BETA_EPS)
        raw.append(torch.from_numpy(env.step(to_action(x, low, high))).to(device))
        s = norm.step(raw[-1], args.ema_rate, live) if step_norm else norm(raw[-1])
        states.append(s)
        xs.append(x)
        live = live * torch.as_tensor(~env.done, dtype=torch.float32, device=device)  # 0 from the step after the end on
    alive = torch.stack(alive, 1)  # (N, T)
    ended = bool((alive == 0).any())
    if args.obs_norm == "ema":  # appendix I.4: the statistics follow the data the policy visits
        raw = torch.stack(raw)  # (T + 1, N, obs)
        if ended:  # the live states only: s_0 and the state after each live action
            raw = raw[torch.cat([torch.ones(1, n, device=device), alive.T]) > 0]
        norm.update(raw, args.ema_rate)
    states = torch.stack(states, 1)  # (N, T + 1, obs), normalized
    batch = {"obs": states[:, :-1], "suff_x": beta_suff_stats(torch.stack(xs, 1)),
             "enc_in": states if args.encode_final_state else states[:, :-1]}
    if ended:  # masks only when an episode ended, so runs that never end keep the unmasked (bit-exact) path
        batch["alive"] = alive
        batch["enc_len"] = alive.sum(1).long() + (1 if args.encode_final_state else 0)
    if u is not None:
        batch["u"] = u
    if u is not None and not args.recompute_marginal:
        with runs.autocast(device, args.bf16):
            batch["log_pi_s_marginal"] = log_pi_s_marginal(nets["pi_s"], batch["obs"], batch["suff_x"],
                                                           args.num_u_samples, args.marginal_u == "pair")
    return batch


def evaluate(args: Args, env, nets: dict, low, high, run_dir: str, epoch: int, **progress) -> dict:
    """Appendix I.6 metrics on 2000 z ~ r(z), the low-bias figure on 20000, and the traces figure
    (metrics.evaluate_skills, the protocol every script shares), with pi_z's mode (or a sample with
    --eval-sample); `progress` (env_steps, train_seconds) goes into the learning curve curve.jsonl."""
    @torch.no_grad()
    def act(s, z):  # numpy states and skills -> env actions
        s, z = nets["obs_norm"](torch.from_numpy(s).to(low.device)), torch.from_numpy(z).to(low.device)
        if args.eval_sample:
            return to_action(sample_beta(nets["pi_z"](s, z)).clamp(BETA_EPS, 1 - BETA_EPS), low, high)
        return to_action(nets["pi_z"].mode(s, z), low, high)

    with torch.random.fork_rng():  # evaluation never perturbs the training random stream
        torch.manual_seed(args.seed + 10_000)
        return metrics.evaluate_skills(lambda z, rng, chunk: pointenv.rollout(env, act, z, rng, chunk),
                                       lambda n: torch.randn(n, args.dim_z).numpy(), env.loc_range,
                                       args.eval_trajectories, args.seed, run_dir,
                                       f"{os.path.basename(run_dir)}  epoch {epoch}", epoch=epoch,
                                       policy="sample" if args.eval_sample else "mode", env=args.env, **progress)


def export_skill_policy(args: Args, env, pi, norm, low, high, epoch: int, run_dir: str) -> str:
    """skill_policy.pt2 beside checkpoint.pt: (raw obs, z) -> the goal of pi_z's mode, for downstream.py."""
    obs_dim = env.observation_space.shape[0]
    path = os.path.join(run_dir, "skill_policy.pt2")
    pointenv.export_skill_policy(pi, norm, range(obs_dim), low, high, dict(
        env=args.env, method="IBOL", dim_z=args.dim_z, obs_dim=obs_dim, goal_dim=len(low),
        linearizer=args.linearizer, epoch=epoch, seed=args.seed), path)
    return path


def capture_video(args: Args, nets: dict, low, high, run_dir: str) -> str:
    """skills.gif: 8 skills z = 1.5 (cos, sin) of 8 angles in z's first two dims (1-d z: 8 values in
    [-1.5, 1.5]), the mode of pi_z, on the rendered MuJoCo env."""
    zs = torch.zeros(8, args.dim_z)
    if args.dim_z == 1:
        zs[:, 0] = torch.linspace(-1.5, 1.5, 8)
    else:
        angles = torch.arange(8) * math.pi / 4
        zs[:, 0], zs[:, 1] = 1.5 * torch.cos(angles), 1.5 * torch.sin(angles)

    def goal_fn(z):
        def goal(obs):  # pi_z's mode, as in the evaluation
            with torch.no_grad():
                return to_action(nets["pi_z"].mode(nets["obs_norm"](torch.as_tensor(obs).to(low.device)),
                                                   z.to(low.device)), low, high)
        return goal

    path = os.path.join(run_dir, "skills.gif")
    pointenv.record_video(args.env, args.linearizer, [goal_fn(z) for z in zs], path)
    return path


# ----------------------------------------------------------------------------------------------------
# the loop (appendix I.4): collect, 4 gradient steps, log, evaluate, checkpoint
def gradient_steps(args: Args, nets: dict, optimizer, batch: dict, log_scale: float, control, epoch: int) -> dict:
    """Appendix I.4: args.grad_steps Adam steps on the whole batch, the losses recomputed at each. One Adam over
    the three networks equals the authors' three (its state is per parameter), and one backward of
    loss_ez + loss_s gives each network only its own gradient (pi_s's return is detached)."""
    for _ in range(args.grad_steps):
        with runs.autocast(batch["obs"].device, args.bf16):  # --bf16: the forward passes in bfloat16
            loss, info = ibol_losses(args, nets, batch, log_scale)
        control.check(epoch, info)  # a non-finite term stops the run before its backward pass
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return info


def restore(ckpt: dict, path: str, nets: dict, optimizer, env, device) -> int:
    """The networks, the optimizer and the random streams of a checkpoint -> its epoch (a checkpoint that does
    not fit these networks is one line and exit 2)."""
    try:
        for k, net in nets.items():
            net.load_state_dict(ckpt["model"][k])
        optimizer.load_state_dict(ckpt["optimizer"])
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
            export_only, device = args.export_skills, args.device
            ckpt, args = runs.resume_args(Args, ckpt_in, "ibol", args.epochs, device=device, defaults=OLDER_ARGS)
            args.export_skills = export_only
        except ValueError as e:  # missing, truncated, another script's, or unknown args
            fail(str(e))
    args = resolve_args(args)
    try:  # the env first: a missing or foreign linearizer is refused before any run directory exists
        env = pointenv.make_batch_env(args.env, args.seed, args.linearizer, args.workers)
    except ValueError as e:  # unknown env, missing or foreign linearizer, bad macro step
        fail(str(e))
    try:  # a fresh run never takes an existing directory
        run_dir = os.path.dirname(os.path.abspath(ckpt_in)) if ckpt else runs.new_run_dir(args, args.env, args.exp_name,
                                                                                           args.seed)
    except ValueError as e:
        env.close()
        fail(str(e))

    runs.seed_everything(args.seed, args.threads)  # random, numpy, torch; then the action space's
    env.action_space.seed(args.seed)
    device = torch.device(args.device)  # --device: networks, batch and losses; the env stays on the CPU
    low, high = torch.as_tensor(env.action_space.low).to(device), torch.as_tensor(env.action_space.high).to(device)
    log_scale = -float(torch.log(high - low).sum())  # the Jacobian of x in (0, 1) -> g (ibol_losses)
    nets = {k: net.to(device) for k, net in make_nets(args, env).items()}
    optimizer = torch.optim.Adam([p for net in nets.values() for p in net.parameters()], lr=args.lr)
    start = 0 if ckpt is None else restore(ckpt, ckpt_in, nets, optimizer, env, device)
    if ckpt is not None and args.export_skills:  # the skill policy of this checkpoint, nothing trained
        env.close()
        if not args.linearizer:
            fail("--export-skills: this run is on PointEnv; skill policies are for the linearized envs")
        print(f"wrote {export_skill_policy(args, env, nets['pi_z'], nets['obs_norm'], low, high, start, run_dir)}")
        return run_dir
    if ckpt is not None and (start > args.epochs or (start == args.epochs and metrics.metrics_epoch(run_dir) == start)):
        fail(f"{ckpt_in} is already at epoch {start}; pass --epochs N with N > {start} to continue")

    writer = runs.summary_writer(run_dir, args, start)
    control = runs.RunControl("ibol.py")  # Ctrl-C / SIGTERM, non-finite losses, dead workers
    if ckpt is not None:
        control.saved(ckpt_in, start)
    clock = runs.Clock(float(ckpt.get("train_seconds", 0.0)) if ckpt else 0.0)  # evaluations excluded
    steps_per_epoch = args.num_trajectories * env.horizon * env.macro_step  # env steps

    def checkpoint(epoch):  # atomic, and never with non-finite weights
        control.save(os.path.join(run_dir, "checkpoint.pt"), epoch, nets, {
            "algo": "ibol", "args": vars(args), "epoch": epoch, "train_seconds": clock.train_seconds(),
            "model": {k: n.state_dict() for k, n in nets.items()}, "optimizer": optimizer.state_dict(),
            "rng": runs.rng_state(env.np_random, device)})

    def run_evaluation(done):
        with clock.excluding():
            result = evaluate(args, env, nets, low, high, run_dir, done, env_steps=done * steps_per_epoch,
                              train_seconds=round(clock.train_seconds(), 2))
        metrics.log_result(writer, result, done)
        return result

    bar, result = runs.progress("ibol.py", start, args.epochs), None  # tqdm on a terminal, else a line a minute
    try:
        for epoch in bar:
            done = epoch + 1
            batch = collect(args, env, nets, low, high)
            info = gradient_steps(args, nets, optimizer, batch, log_scale, control, done)
            if done % 10 == 0 or done == args.epochs:
                info["charts/SPS"] = (done - start) * steps_per_epoch / clock.elapsed()
                for k, v in info.items():
                    writer.add_scalar(k, v, done)
                bar.set_postfix(ret=f"{info['losses/return']:.2f}", log_pi_z=f"{info['losses/log_pi_z']:.2f}",
                                kl=f"{info['losses/kl_z']:.2f}", sps=f"{info['charts/SPS']:.0f}", refresh=False)
            saved = done % args.checkpoint_every == 0 or done == args.epochs
            if saved:
                checkpoint(done)
            if done % args.eval_every == 0 or done == args.epochs:
                result = run_evaluation(done)
            if control.stop and done < args.epochs:  # Ctrl-C or SIGTERM: end at this epoch boundary
                if not saved:
                    checkpoint(done)
                bar.close()
                control.stopped(done)
        if result is None:  # resumed from the last checkpoint of a run stopped during its final evaluation
            result = run_evaluation(args.epochs)
    except pointenv.WorkerDied as e:
        bar.close()
        control.worker_died(e)
    runs.close_all(control, writer, bar, env)
    if args.linearizer:  # appendix I.5: the frozen skill policy downstream.py loads (pointenv.load_skill_policy)
        path = export_skill_policy(args, env, nets["pi_z"], nets["obs_norm"], low, high, result["epoch"], run_dir)
        print(f"wrote {path}")
    if args.capture_video:
        print(f"wrote {capture_video(args, nets, low, high, run_dir)}")
    print(f"{run_dir}: {metrics.summary(result)}  {clock.elapsed():.0f}s (evaluation {clock.excluded:.1f}s)")
    return run_dir


if __name__ == "__main__":
    main(tyro.cli(Args))
