"""VALOR (Achiam et al. 2018) with continuous contexts, as the IBOL paper runs it (appendix I.3, I.4, J).

  context prior     z ~ N(0, I), one per trajectory, 2-d
  policy            pi(g | s, z)                        (2-layer tanh MLP, one Beta per action dim)
  decoder           q(z | s_0:T) = N(mu, diag sigma^2)  (bidirectional LSTM, mean-pooled over time, then
                    two 2-layer ReLU heads for the mean and the log-std: IBOL's trajectory encoder)
  objective         max E[ log q(z | tau) ] + alpha H(pi(. | s, z)),  alpha = 1e-3 (appendix I.4)

The decoder's log-likelihood log q(z | tau) is the reward at the end of the episode (no reward before it,
no discount), so every action of a trajectory gets the same return. The policy is trained by vanilla
policy gradient (VPG) with the batch-mean return as baseline, the decoder by maximum likelihood, both
with 4 gradient steps on the whole batch per epoch (appendix I.4). Without the linearizer the decoder
reads evenly spaced states (appendix I.3, following Achiam et al.): every --decoder-stride'th state, 10
by default on PointEnv, the 6 states s_0, s_10, ..., s_50 a VALOR-L with l = 10 would see.

No curriculum: Achiam et al. grow the number of *discrete* contexts when the decoder is accurate enough;
with continuous Gaussian contexts, as in the IBOL comparison, there is no count to grow.

Small default on PointEnv (appendix J's width 32 and lr 3e-4, 2000 epochs instead of 5e3 (--paper)):
    python baselines/valor.py --env PointEnv
On a linearizer (VALOR-L; small preset lr 1e-3, width 64; appendix I.4's width 512, lr 1e-4 with --paper):
    python baselines/valor.py --env Ant --linearizer checkpoints/ant_linearizer.pt2
--xyo hides the location dims from the policy and gives them alone to the decoder (appendix I.2, figure 7).

--device cuda (or mps) runs the networks and their updates on a GPU (the envs and the checkpoints stay
on the CPU); --bf16 autocasts their matrix products to bfloat16 (benchmarks/sac_bf16.py: slower on CPUs
without bf16 units).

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
except ImportError:  # run from the repo as baselines/valor.py: the shared modules sit one level up
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    import metrics
    import pointenv
    import runs


@dataclass
class Args:
    env: str = "PointEnv"
    """environment name (pointenv.ENV_NAMES): PointEnv, or Ant, HalfCheetah, Hopper, Humanoid, DKitty with --linearizer"""
    linearizer: Optional[str] = None
    """linearizer.pt2 of a linearizer_sac.py run: VALOR-L acts with goals held for l steps of it"""
    xyo: bool = False
    """'-XYO' (appendix I.2, figure 7): the location dims are hidden from the policy, and the decoder
    reads only them"""
    workers: int = 2
    """processes stepping the linearized MuJoCo envs"""
    paper: bool = False
    """the paper's sizes (appendix I.3-I.4, J): epochs and width"""
    exp_name: str = "valor"
    """the experiment name in the run directory runs/{env}__{exp_name}__{seed}__{time}"""
    seed: int = 1
    """seed of random, numpy, torch and the env"""
    threads: int = 1
    """torch CPU threads (width-32 networks run faster on one)"""
    device: Optional[Literal["cpu", "cuda", "mps"]] = None
    """where the networks and their updates run (default cpu); the envs step on the CPU and the
    checkpoints stay there. On --resume: the run's own device unless given"""
    bf16: bool = False
    """bfloat16 autocast for the network updates (--device cpu or cuda); it pays only on hardware with bf16
    matrix units (benchmarks/sac_bf16.py)"""
    epochs: Optional[int] = None
    """training epochs (default: the env preset; appendix J trains 5e3 on PointEnv)"""
    num_trajectories: Optional[int] = None
    """trajectories sampled per epoch (appendix I.4: 64)"""
    grad_steps: int = 4
    """gradient steps per epoch on the whole batch (appendix I.4: 4 for VPG)"""
    lr: Optional[float] = None
    """Adam learning rate (appendix I.4: 1e-4; J: 3e-4 on PointEnv)"""
    hidden: Optional[int] = None
    """width of every network (appendix I.3: 512; J: 32 on PointEnv)"""
    dim_z: int = 2
    """context dimension (2-d continuous contexts)"""
    alpha: float = 1e-3
    """entropy coefficient (appendix I.4: 1e-3 for VALOR and VALOR-L; J grid {1e1, 1e-1, 1e-3})"""
    decoder_stride: Optional[int] = None
    """the decoder reads s_0, s_k, s_2k, ..., s_T (default: 10 on PointEnv, 1 on a linearizer, whose macro
    steps already have l = 10; it must divide the horizon)"""
    baseline: bool = True
    """subtract the batch-mean return in VPG"""
    encoder_init_std: float = 0.1
    """initial std of the decoder (IBOL's encoder: [code] te_init_std)"""
    encoder_mean_scale: float = 10.0
    """scale of the initial weights of the decoder mean's last layer (IBOL's [code] te_w_scale)"""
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
    """continue the run of this checkpoint.pt with its saved args (only --epochs may change);
    bit-exact with the uninterrupted run"""
    export_skills: bool = False
    """with --resume on a linearizer run: only write its skill_policy.pt2 (downstream.py's input) from that
    checkpoint, then exit"""


# The small MuJoCo preset takes lr 1e-3 (the paper's 1e-4 is kept by --paper). Measured on the shipped Ant
# linearizer, seed 1, 16 trajectories, 1 worker: at lr 1e-4 the low-bias I(Z;S_T) stayed at chance (0.223
# against 0.211 at epoch 250, 0.280/0.251 at 500, 0.230/0.227 at 750); at lr 1e-3 it is 0.504/0.351 at 150
# and 0.551/0.319 at 300. The decoder's loss stays near the prior's entropy (2.84) either way.
_MUJOCO = dict(epochs=300, num_trajectories=16, lr=1e-3, hidden=64, decoder_stride=1, obs_norm="ema")
PRESETS = {
    "PointEnv": dict(epochs=2000, num_trajectories=64, lr=3e-4, hidden=32, decoder_stride=10, obs_norm="random"),
    **{name: _MUJOCO for name in pointenv.MUJOCO},
}
PAPER = {"PointEnv": dict(epochs=5000), **{n: dict(epochs=10_000, hidden=512, num_trajectories=64, lr=1e-4)
                                          for n in pointenv.MUJOCO}}
BETA_EPS = 1e-6
LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


# ----------------------------------------------------------------------------------------------------
# helpers
fail = functools.partial(runs.fail, "valor.py")  # fail(msg): one line on stderr, exit status 2


def resolve_args(args: Args) -> Args:
    runs.apply_presets(args, "valor.py", PRESETS, PAPER)  # the fields left at None
    runs.check_args(args, "valor.py", counts=("epochs", "num_trajectories", "grad_steps", "hidden", "dim_z",
                                              "decoder_stride", "threads", "eval_every", "eval_trajectories",
                                              "checkpoint_every", "workers"))  # and finite floats, a usable device
    if not (args.alpha >= 0 and args.lr > 0 and args.encoder_init_std > 0):
        fail("--alpha must be >= 0, --lr and --encoder-init-std > 0")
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


class TrajectoryEncoder(nn.Module):
    """q(z | s_0:T): bidirectional LSTM, mean-pooled over time, then two 2-layer ReLU MLPs to the mean and
    the log-std of a diagonal Gaussian (appendix I.3: the same trajectory encoder as IBOL's)."""

    def __init__(self, obs_dim: int, dim_z: int, hidden: int, init_std: float, mean_scale: float):
        super().__init__()
        self.lstm = nn.LSTM(obs_dim, hidden, batch_first=True, bidirectional=True)
        self.mean, self.log_std = mlp(2 * hidden, hidden, dim_z, nn.ReLU), mlp(2 * hidden, hidden, dim_z, nn.ReLU)
        with torch.no_grad():
            self.mean[-1].weight.mul_(mean_scale)
            self.log_std[-1].bias.fill_(math.log(init_std))

    def forward(self, states: torch.Tensor, lengths: Optional[torch.Tensor] = None):
        """states (N, T', obs) -> mean, std (N, dim_z). lengths (N,): each trajectory's states up to its end
        (a termination); the LSTM reads only those and the mean pools over them. None: all T' long."""
        with torch.autocast(states.device.type, enabled=False):  # --bf16: the LSTM stays in float32 (oneDNN has
            states = states.float()  # no bf16 LSTM on CPUs without AVX512-BF16); the MLPs below autocast
            if lengths is None:
                h = self.lstm(states)[0].mean(1)
            else:
                packed = nn.utils.rnn.pack_padded_sequence(states, lengths.cpu(), batch_first=True,
                                                           enforce_sorted=False)
                h = nn.utils.rnn.pad_packed_sequence(self.lstm(packed)[0], batch_first=True)[0]  # 0 past the end
                h = h.sum(1) / lengths.unsqueeze(1).to(h.dtype)
        return self.mean(h).float(), self.log_std(h).float().exp()  # float32 under --bf16


def make_nets(args: Args, env, device) -> dict:
    """The policy, the decoder q(z | s_0:T) and the state normalizer, sized from the env's spaces (under --xyo
    the policy sees all but the location dims, the decoder only those), on `device`."""
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    stats = (map(torch.as_tensor, pointenv.random_state_stats(env, 10_000, args.seed)) if args.obs_norm == "random"
             else (torch.zeros(obs_dim), torch.ones(obs_dim)))  # appendix I.4
    norm = ObsNormalizer(*stats)
    n_loc = len(env.loc_dims)
    pi_dim, dec_dim = (obs_dim - n_loc, n_loc) if args.xyo else (obs_dim, obs_dim)
    pi = BetaPolicy(pi_dim, args.dim_z, act_dim, args.hidden)
    decoder = TrajectoryEncoder(dec_dim, args.dim_z, args.hidden, args.encoder_init_std, args.encoder_mean_scale)
    return {"pi": pi.to(device), "decoder": decoder.to(device), "obs_norm": norm.to(device)}


def log_normal(x, mean, std):
    """log N(x; mean, std^2) summed over the last dim."""
    return (-0.5 * ((x - mean) / std).pow(2) - std.log() - 0.5 * math.log(2 * math.pi)).sum(-1)


def valor_losses(args, pi, decoder, batch):
    """VPG on the terminal reward log q(z | tau) with an entropy bonus, and the decoder's likelihood.

    batch: obs (N, T, obs) what the policy saw, x (N, T, A) its actions in (0, 1), alive (N, T) 0 after a
    termination, dec_in (N, T', obs') the decoder's input, z (N, d), and dec_len (N,) the decoder's states
    up to each trajectory's end when one ended (absent: all T' long). Returns the summed loss (one Adam
    over both networks: the reward is detached, so each network gets only its own gradient) and the
    logged values."""
    # states (N, T, obs) and z (N, 1, d) expanded over T -> [alpha, beta] (N, T, 2A) -> alpha, beta (N, T, A)
    a, b = pi(batch["obs"], batch["z"].unsqueeze(1).expand(-1, batch["obs"].shape[1], -1)).chunk(2, -1)
    dist = torch.distributions.Beta(a, b, validate_args=False)
    log_pi = dist.log_prob(batch["x"]).sum(-1) * batch["alive"]  # (N, T)
    entropy = (dist.entropy() + math.log(2.0)).sum(-1) * batch["alive"]  # of y = 2x - 1: H(y) = H(x) + log 2
    mean, std = decoder(batch["dec_in"], batch.get("dec_len"))
    log_q = log_normal(batch["z"], mean, std)  # (N,)
    ret = log_q.detach()  # the terminal reward, the return of every step (no discount)
    adv = ret - ret.mean() if args.baseline else ret
    loss_pi = -(log_pi.sum(1) * adv).mean() - args.alpha * entropy.sum(1).mean()
    loss_dec = -log_q.mean()
    info = {"losses/policy": loss_pi.item(), "losses/decoder": loss_dec.item(), "charts/reward": ret.mean().item(),
            "charts/entropy": entropy.mean().item(), "charts/decoder_std": std.mean().item()}
    return loss_pi + loss_dec, info


# ----------------------------------------------------------------------------------------------------
def views(args, env, norm: ObsNormalizer, s_raw: torch.Tensor):
    """Normalized state -> (what the policy sees, what the decoder sees)."""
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
        env=args.env, method="VALOR-XYO" if args.xyo else "VALOR-L", dim_z=args.dim_z, obs_dim=obs_dim,
        goal_dim=len(low), linearizer=args.linearizer, epoch=epoch, seed=args.seed), path)
    return path


def to_action(x: torch.Tensor, low: torch.Tensor, high: torch.Tensor) -> np.ndarray:
    return (low + (high - low) * x).cpu().numpy()  # the env steps on the CPU


@torch.no_grad()
def collect(args, env, pi, norm, low, high):
    """args.num_trajectories trajectories with the stochastic policy -> raw states (N, T+1, obs), skills
    (N, d), actions in (0, 1) (N, T, A), alive mask (N, T) (0 after a termination)."""
    n, device = args.num_trajectories, low.device  # --device: the networks' (the env's arrays go there)
    s = torch.from_numpy(env.reset(n)).to(device)
    z = torch.randn(n, args.dim_z, device=device)
    states, xs, alive = [s], [], []
    live = torch.ones(n, device=device)
    for _ in range(env.horizon):
        x, _ = pi.sample(views(args, env, norm, s)[0], z)
        s = torch.from_numpy(env.step(to_action(x, low, high))).to(device)
        states.append(s)
        xs.append(x)
        alive.append(live.clone())
        live = live * torch.as_tensor(~env.done, dtype=torch.float32, device=device)  # PointBatch and LinearizedBatch
    return torch.stack(states, 1), z, torch.stack(xs, 1), torch.stack(alive, 1)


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
def gradient_steps(args: Args, pi, decoder, optimizer, batch: dict, control, epoch: int) -> dict:
    """Appendix I.4: args.grad_steps steps of VPG (the policy) and maximum likelihood (the decoder) on the
    whole batch, the losses recomputed at each; a non-finite term stops the run before its backward pass."""
    for _ in range(args.grad_steps):
        with runs.autocast(batch["obs"].device, args.bf16):  # --bf16: the forward passes in bfloat16
            loss, info = valor_losses(args, pi, decoder, batch)
        control.check(epoch, info)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return info


def restore(ckpt: dict, path: str, nets: dict, optimizer, env, device) -> int:
    """The networks, the optimizer and the random streams of a checkpoint -> its epoch; a checkpoint that does
    not fit is one line and exit 2."""
    try:
        for k, m in nets.items():
            m.load_state_dict(ckpt["model"][k])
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
            export_only = args.export_skills
            ckpt, args = runs.resume_args(Args, ckpt_in, "valor", args.epochs, device=args.device)
            args.export_skills = export_only
        except ValueError as e:  # missing, truncated, another script's, or unknown args
            fail(str(e))
    args = resolve_args(args)
    try:  # the env first: a missing or foreign linearizer is refused before any run directory exists
        env = pointenv.make_batch_env(args.env, args.seed, args.linearizer, args.workers)
    except ValueError as e:
        fail(str(e))
    if env.horizon % args.decoder_stride:
        env.close()
        fail(f"--decoder-stride {args.decoder_stride} must divide the horizon of {env.horizon} (macro) steps")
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

    nets = make_nets(args, env, device)
    pi, decoder, norm = nets["pi"], nets["decoder"], nets["obs_norm"]
    optimizer = torch.optim.Adam([*pi.parameters(), *decoder.parameters()], lr=args.lr)
    start = 0 if ckpt is None else restore(ckpt, ckpt_in, nets, optimizer, env, device)
    if ckpt is not None and args.export_skills:  # the skill policy of this checkpoint, nothing trained
        env.close()
        if not args.linearizer:
            fail("--export-skills: this run is on PointEnv; skill policies are for the linearized envs")
        print(f"wrote {export_skill_policy(args, env, pi, norm, low, high, start, run_dir)}")
        return run_dir
    if ckpt is not None and start >= args.epochs:
        fail(f"{ckpt_in} is already at epoch {start}; pass --epochs N with N > {start} to continue")

    writer = runs.summary_writer(run_dir, args, start)
    control = runs.RunControl("valor.py")  # Ctrl-C / SIGTERM, non-finite losses, dead workers
    if ckpt is not None:
        control.saved(ckpt_in, start)
    clock = runs.Clock(float(ckpt.get("train_seconds", 0.0)) if ckpt else 0.0)  # evaluations excluded
    steps_per_epoch = args.num_trajectories * env.horizon * env.macro_step

    def checkpoint(epoch):  # atomic, and never with non-finite weights
        control.save(os.path.join(run_dir, "checkpoint.pt"), epoch, nets, {
            "algo": "valor", "args": vars(args), "epoch": epoch, "train_seconds": clock.train_seconds(),
            "model": {k: m.state_dict() for k, m in nets.items()}, "optimizer": optimizer.state_dict(),
            "rng": runs.rng_state(env.np_random, device)})

    def run_evaluation(done):
        with clock.excluding():
            result = evaluate(args, env, pi, norm, low, high, run_dir, done, env_steps=done * steps_per_epoch,
                              train_seconds=round(clock.train_seconds(), 2))
        metrics.log_result(writer, result, done)
        return result

    bar, result = runs.progress("valor.py", start, args.epochs), None  # tqdm on a terminal, else a line a minute
    try:
        for epoch in bar:
            done = epoch + 1
            # collect: the whole batch is the epoch's data (on-policy)
            states, z, xs, alive = collect(args, env, pi, norm, low, high)
            ended = bool((alive == 0).any())  # an episode ended early (Humanoid's fall)
            if args.obs_norm == "ema":  # the live states only: s_0 and the state after each live action
                norm.update(states[torch.cat([torch.ones_like(alive[:, :1]), alive], 1) > 0] if ended else states,
                            args.ema_rate)
            pi_obs, dec_obs = views(args, env, norm, states)
            batch = {"obs": pi_obs[:, :-1], "x": xs, "z": z, "alive": alive, "dec_in": dec_obs[:, ::args.decoder_stride]}
            if ended:  # the decoder reads every stride-th state up to the state the episode ended in
                batch["dec_len"] = alive.sum(1).long() // args.decoder_stride + 1
            # update
            info = gradient_steps(args, pi, decoder, optimizer, batch, control, done)
            # log
            if done % 10 == 0 or done == args.epochs:
                info["charts/SPS"] = (done - start) * steps_per_epoch / clock.elapsed()
                for k, v in info.items():
                    writer.add_scalar(k, v, done)
                bar.set_postfix(reward=f"{info['charts/reward']:.2f}", decoder=f"{info['losses/decoder']:.2f}",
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
