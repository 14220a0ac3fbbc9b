"""Parity with the authors' code: their IBOL losses (jaekyeom/IBOL, iod/iod.py) beside ibol.py's on one batch.

    git clone https://github.com/jaekyeom/IBOL /path/to/IBOL     # the authors' code; nothing of it is copied here
    python benchmarks/authors_parity.py --authors /path/to/IBOL                    # ibol.py's defaults
    python benchmarks/authors_parity.py --authors /path/to/IBOL --match            # the flags that match their code
    python benchmarks/authors_parity.py --authors DIR --match --trajectories 20 --end-early --negative-control
    python benchmarks/authors_parity.py --authors DIR -- --beta 0.225 --lam 1.5    # ibol.py flags after --

Their modules are imported unmodified from DIR; only what their losses never call is stubbed (their logging,
`akro`'s spaces, garage's package __init__, which imports the experiment runners). Their networks are built as
their tests/main.py builds them for skill discovery (appendix I.3: Beta policies on [s, u] and [s, z], a
bidirectional-LSTM encoder with separate mean and log-std MLPs, the x10 on `get_last_linear_layers()['mean']`)
at PointEnv's width 32, and their weights are copied into ibol.py's networks. One PointEnv batch is drawn with
`ibol.collect`; every standard-normal draw of ibol.py (the K samples of z, the L samples of u of the marginal)
is recorded and handed to their code in their order, so both sides see the same weights, states, actions and
noise. Then 4 gradient steps (appendix I.4) run on both sides, and the table gives, per quantity, the largest
difference over the steps: each loss term, the per-(s, g) marginal, each network's gradient and, after each
Adam step, its parameters. rel = max |ours - theirs| / max |theirs| over the elements of a quantity.

--match sets --recompute-marginal --no-encode-final-state, the two places where ibol.py's defaults depart
from their code by design (docs/ibol.md); --end-early ends trajectories at random steps (the masks of
appendix I.2), --trajectories above 8 spans several marginal chunks, and --negative-control redraws one u
sample of their marginal at the first step, a difference the table must catch. Exit 0 when every rel is
within --tol (with --negative-control: when the table caught it), 1 otherwise, 2 on bad input.
"""

import argparse
import contextlib
import functools
import importlib
import importlib.machinery
import io
import math
import os
import sys
import types

import numpy as np
import torch
import tyro

HERE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, HERE)
import ibol  # noqa: E402
import pointenv  # noqa: E402


def fail(msg: str):
    print(f"authors_parity.py: {msg}", file=sys.stderr)
    raise SystemExit(2)


# ----------------------------------------------------------------------------------------------------
# the standard-normal draws of ibol.py, recorded once and replayed
class Tape:
    """Records every torch.randn call inside `record()`, and serves the recorded tensors back in order
    inside `replay()` (a call of another shape is an error): the same noise for a second evaluation."""

    def __init__(self):
        self.draws = []

    def _patched(self, fn):
        real = torch.randn
        torch.randn = fn
        return real

    def record(self):
        tape = self

        class Ctx:
            def __enter__(self):
                self.real = tape._patched(lambda *shape, **kw: tape.draws.append(self.real(*shape, **kw)) or
                                          tape.draws[-1])
                self.start = len(tape.draws)
                return self

            def __exit__(self, *exc):
                torch.randn = self.real
                self.taken = tape.draws[self.start:]

        return Ctx()

    @staticmethod
    def replay(draws):
        queue = list(draws)

        class Ctx:
            def __enter__(self):
                self.real = torch.randn

                def serve(*shape, **kw):
                    shape = tuple(shape[0]) if len(shape) == 1 and not isinstance(shape[0], int) else shape
                    x = queue.pop(0)
                    assert tuple(x.shape) == tuple(shape), (x.shape, shape)
                    return x.clone()
                torch.randn = serve
                return self

            def __exit__(self, *exc):
                torch.randn = self.real
                assert not queue or exc[0] is not None, f"{len(queue)} recorded draws left unused"

        return Ctx()


def marginal_u(draws, n: int, horizon: int, num_u: int) -> torch.Tensor:
    """The u draws of one `log_pi_s_marginal` call, chunk by chunk (chunk, T, L, d), as one (N, T, L, d)."""
    chunks = [x for x in draws if x.dim() == 4 and x.shape[1:3] == (horizon, num_u)]
    u = torch.cat(chunks)
    assert u.shape[0] == n, u.shape
    return u


def their_u_order(u: torch.Tensor, valid: torch.Tensor) -> np.ndarray:
    """u (N, T, L, d) of the live (s, g) pairs, valid (N, T), as their marginal draws it: (L * transitions, d),
    sample j outer and the transitions (path by path) inner, their unsqueeze_expand_flat_dim0 order."""
    return u[valid].transpose(0, 1).reshape(-1, u.shape[-1]).numpy().copy()


# ----------------------------------------------------------------------------------------------------
# ibol.py's side
def ours_step(args, nets, batch, log_scale, draws=None):
    """One evaluation of ibol.py's losses and one backward: the terms, the marginal, the gradients, and the
    standard-normal draws it made (or replayed from `draws`)."""
    tape = Tape()
    ctx = tape.record() if draws is None else Tape.replay(draws)
    with ctx:
        loss, info = ibol.ibol_losses(args, nets, batch, log_scale)
    for net in nets.values():
        net.zero_grad()
    loss.backward()
    with torch.no_grad():  # log pi_s(g_t | s_t, u), which ibol_losses does not report: the same functions
        log_pi_s = ibol.beta_log_prob(nets["pi_s"](batch["obs"], batch["u"].unsqueeze(1)), batch["suff_x"])
        alive = batch.get("alive")
        per_traj = (log_pi_s.mean(1) if alive is None else (log_pi_s * alive).sum(1) / alive.sum(1)) + log_scale
    terms = {"log pi_z": info["losses/log_pi_z"], "log pi_s(g \\| s, u)": per_traj.mean().item(),
             "log pi_s(g \\| s), L-sample": info["losses/log_pi_s_marginal"],
             "KL(p(z \\| tau) \\|\\| r(z))": info["losses/kl_z"],
             "log p(u \\| tau)": info["losses/log_p_u"], "R(tau)": info["losses/return"],
             "loss: encoder and pi_z": info["losses/encoder_skill"], "loss: pi_s": info["losses/sampling_policy"]}
    marginal = batch["log_pi_s_marginal"] if alive is None else batch["log_pi_s_marginal"][alive > 0]
    grads = {k: [p.grad.detach().clone() if p.grad is not None else torch.zeros_like(p) for p in net.parameters()]
             for k, net in nets.items() if k != "obs_norm"}
    return terms, (marginal + log_scale).detach().reshape(-1), grads, (tape.draws if draws is None else draws)


@torch.no_grad()
def dominant_sample(pi_s, obs: torch.Tensor, suff_x: torch.Tensor, u: torch.Tensor) -> int:
    """The u_j among u (L, d) with the largest pi_s(g | s, u_j) for one (s, g) pair, obs (obs,), suff_x (2 act):
    the sample whose redraw moves that pair's L-sample marginal most (the negative control's)."""
    return int(ibol.beta_log_prob(pi_s(obs.expand(len(u), -1), u), suff_x.expand(len(u), -1)).argmax())


# ----------------------------------------------------------------------------------------------------
# the authors' side, imported from their checkout
def import_authors(root: str):
    """Their iod.IOD and the modules tests/main.py builds its networks from, with stubs for what their
    losses never call. Each stub says why it is there."""
    for part in ("iod/iod.py", "garagei/torch/modules/lstm_module.py", "garaged/src/garage/_dtypes.py",
                 "tests/main.py"):
        if not os.path.isfile(os.path.join(root, part)):
            fail(f"--authors {root}: no {part}; give a checkout of https://github.com/jaekyeom/IBOL")
    sys.path[:0] = [root, os.path.join(root, "garaged", "src")]
    garage_src = os.path.join(root, "garaged", "src", "garage")

    def stub(name, path=None):  # an empty module; with a path, a package whose __init__ is not run
        module = types.ModuleType(name)
        module.__spec__ = importlib.machinery.ModuleSpec(name, None, is_package=path is not None)
        if path is not None:
            module.__path__ = [path]
        sys.modules[name] = module
        return module

    def package(name, path):  # garage's __init__ imports its samplers and runners
        return stub(name, path)

    garage = package("garage", garage_src)
    package("garage.np", os.path.join(garage_src, "np"))
    package("garage.np.algos", os.path.join(garage_src, "np", "algos"))
    akro = stub("akro")  # spaces: only isinstance checks and the env spec, which is built here
    akro.Space = type("Space", (), {})
    akro.Box = type("Box", (akro.Space,), {})
    import gymnasium
    sys.modules.setdefault("gym", gymnasium)  # garage.envs imports the old gym; the losses use no env

    class NoLog:  # their logging (dowel, aim): every call does nothing
        def __getattr__(self, name):
            return lambda *a, **k: None
    dowel = stub("dowel")
    dowel.logger = dowel.tabular = NoLog()
    dowel.Histogram = list
    dowel_wrapper = stub("dowel_wrapper")
    dowel_wrapper.get_logger = dowel_wrapper.get_tabular = lambda *a, **k: NoLog()
    stub("aim").Session = object
    for name in ("sklearn", "sklearn.decomposition", "psutil"):  # their plots and runners; never called here
        if name not in sys.modules:
            stub(name)
    sys.modules["sklearn"].decomposition = sys.modules["sklearn.decomposition"]
    try:
        dtypes, functions = importlib.import_module("garage._dtypes"), importlib.import_module("garage._functions")
        for k in ("InOutSpec", "TimeStep", "TimeStepBatch", "TrajectoryBatch"):  # garage's top-level names
            setattr(garage, k, getattr(dtypes, k))
        for k in ("_Default", "log_multitask_performance", "log_performance", "make_optimizer"):
            setattr(garage, k, getattr(functions, k))
        garage.wrap_experiment = lambda *a, **k: None
        mods = {name: importlib.import_module(name) for name in (
            "iod.iod", "garagei.torch.modules.beta_mlp_module_ex", "garagei.torch.modules.gaussian_mlp_module_ex",
            "garagei.torch.modules.lstm_module", "garagei.torch.policies.policy_ex", "garagei.torch.utils",
            "garagei.torch.optimizers.optimizer_group_wrapper")}
    except Exception as e:  # a checkout of another version, or a missing dependency of theirs
        fail(f"--authors {root}: importing their code failed: {type(e).__name__}: {e}")
    return types.SimpleNamespace(**{name.rsplit(".", 1)[1]: m for name, m in mods.items()})


def authors_nets(A, obs_dim: int, act_dim: int, dim_z: int, hidden: int, low, high, te_init_std: float,
                 te_w_scale: float):
    """sampling policy, option policy and trajectory encoder as their tests/main.py builds them for
    --train_type skill_discovery (beta_twoheaded policies, GaussianMLPIndependentStdModuleEx after the LSTM)."""
    S = types.SimpleNamespace

    def policy(name):
        spec = S(observation_space=S(flat_dim=obs_dim + dim_z), action_space=S(flat_dim=act_dim, low=low, high=high))
        return A.policy_ex.PolicyEx(spec, name, module_cls=A.beta_mlp_module_ex.BetaMLPTwoHeadedModuleEx,
                                    module_kwargs=dict(
                                        hidden_sizes=[hidden, hidden], min_alpha=1.05, min_beta=1.05,
                                        output_w_init=functools.partial(torch.nn.init.xavier_uniform_, gain=1.0),
                                        distribution_transformations=[
                                            A.utils.get_affine_transform_for_beta_dist(low, high)]),
                                    clip_action=True, option_info={"dim_option": dim_z})
    xavier = torch.nn.init.xavier_uniform_
    post = A.gaussian_mlp_module_ex.GaussianMLPIndependentStdModuleEx(
        input_dim=2 * hidden, output_dim=dim_z, hidden_sizes=[hidden, hidden], hidden_nonlinearity=torch.relu,
        hidden_w_init=xavier, output_w_init=xavier, init_std=te_init_std, std_hidden_sizes=[hidden, hidden],
        std_hidden_nonlinearity=torch.relu, std_hidden_w_init=xavier, std_output_w_init=xavier,
        layer_normalization=0, std_parameterization="exp")
    encoder = A.lstm_module.LSTMModule(input_dim=obs_dim, hidden_dim=hidden, num_layers=1, post_lstm_module=post,
                                       bidirectional=True)
    encoder.get_last_linear_layers()["mean"].weight.data.mul_(te_w_scale)  # tests/main.py, --te_w_scale
    return {"pi_s": policy("sampling_policy"), "pi_z": policy("option_policy"), "encoder": encoder}


def to_ours(theirs: dict, obs_dim: int) -> dict:
    """Their parameters (or gradients) in ibol.py's layout: {net: {our parameter name: tensor}}."""
    out = {}
    for key in ("pi_s", "pi_z"):
        p = {n: t for n, t in theirs[key].items()}
        pre = "_module._shared_alpha_beta_network."
        w0 = p[pre + "_layers.0.linear.weight"]  # Linear on [s, c] -> fc_s(s) + fc_c(c)
        out[key] = {"fc_s.weight": w0[:, :obs_dim], "fc_s.bias": p[pre + "_layers.0.linear.bias"],
                    "fc_c.weight": w0[:, obs_dim:],
                    "fc2.weight": p[pre + "_layers.1.linear.weight"], "fc2.bias": p[pre + "_layers.1.linear.bias"],
                    "head.weight": torch.cat([p[pre + "_output_layers.0.linear.weight"],  # alpha head, beta head
                                              p[pre + "_output_layers.1.linear.weight"]]),
                    "head.bias": torch.cat([p[pre + "_output_layers.0.linear.bias"],
                                            p[pre + "_output_layers.1.linear.bias"]])}
    p = theirs["encoder"]
    enc = {n: t for n, t in p.items() if n.startswith("lstm.")}
    for ours, mod in (("mean", "_mean_module"), ("log_std", "_log_std_module")):
        for i, layer in ((0, "_layers.0"), (2, "_layers.1"), (4, "_output_layers.0")):
            for w in ("weight", "bias"):
                enc[f"{ours}.{i}.{w}"] = p[f"post_lstm_module.{mod}.{layer}.linear.{w}"]
    out["encoder"] = enc
    return out


def authors_algo(A, nets: dict, args, dim_obs: int):
    """Their IOD with the skill-discovery settings of tests/main.py (alpha, beta, xi_aux_coef = lambda,
    K = 16, L = 100, sums of log-probabilities over time), and its three Adams."""
    optim = {"sampling_policy": torch.optim.Adam(nets["pi_s"].parameters(), lr=args.lr),
             "option_policy": torch.optim.Adam(nets["pi_z"].parameters(), lr=args.lr),
             "traj_encoder": torch.optim.Adam(nets["encoder"].parameters(), lr=args.lr)}
    optimizer = A.optimizer_group_wrapper.OptimizerGroupWrapper(optimizers=optim, max_optimization_epochs=None,
                                                                  minibatch_size=args.num_trajectories)
    spec = types.SimpleNamespace(observation_space=types.SimpleNamespace(flat_dim=dim_obs))
    return A.iod.IOD(
        env_spec=spec, normalizer_type="garage_ex", normalizer_mean=None, normalizer_std=None,
        sampling_policy=nets["pi_s"], option_policy=nets["pi_z"], traj_encoder=nets["encoder"],
        option_prior_net=lambda obs: torch.distributions.Independent(torch.distributions.Normal(
            torch.zeros(len(obs), args.dim_z), torch.ones(len(obs), args.dim_z)), 1),
        optimizer=optimizer, alpha=args.alpha_s, beta=args.beta, max_path_length=50,
        max_optimization_epochs=[1], n_epochs_per_eval=1, n_epochs_per_first_n_eval=None, custom_eval_steps=None,
        n_epochs_per_tb=1, n_epochs_per_save=0, n_epochs_per_pt_save=0, dim_option=args.dim_z, dim_xi=args.dim_z,
        num_eval_options=49, eval_plot_axis=None, num_sampling_options=args.num_z_samples, xi_aux_coef=args.lam,
        sp_step_xi=True, sp_step_xi_beta_param=None, num_alt_samples=args.num_u_samples, split_group=10000,
        log_prob_mean=False)


def authors_data(batch, g: torch.Tensor, lengths):
    """The dict their process_samples makes, per path: normalized states s_0..s_{T-1}, env actions, u."""
    def per_path(x):
        arr = np.empty(len(x), dtype=object)  # their object arrays of per-path tensors
        for i, (xi, n) in enumerate(zip(x, lengths)):
            arr[i] = xi[:n].contiguous()
        return arr
    obs = batch["obs"]
    zeros = torch.zeros(obs.shape[:2])
    step_xi = batch["u"].unsqueeze(1).expand(-1, obs.shape[1], -1)
    data = dict(obs=per_path(obs), next_obs=per_path(obs), actions=per_path(g), rewards=per_path(zeros),
                dones=per_path(zeros), valids=np.asarray(lengths), step_xi=per_path(step_xi))
    data["next_step_xi"] = data["step_xi"]
    return data


def authors_step(algo, data, eps: torch.Tensor, u_flat: np.ndarray):
    """One evaluation of their losses (iod.py: _compute_common_tensors, _update_loss_sp,
    _update_loss_te_op_sd) and one backward of both, with z's noise `eps` (K, N, d) and the marginal's u
    `u_flat` (L * transitions, d) in their order."""
    normal = torch.distributions.normal
    real_standard_normal, state = normal._standard_normal, {"in_op": False, "next": 0}
    real_update_op, real_sample = algo._update_op, algo._sample_step_xi

    def standard_normal(shape, dtype, device):  # Normal.rsample's noise: only the K reparameterized z
        assert tuple(shape) == tuple(eps.shape), (shape, eps.shape)
        return eps.clone()

    def sample_step_xi(batch_shape=None):  # u ~ N(0, I): the marginal's L samples, in the order drawn
        if not state["in_op"]:
            return real_sample(batch_shape)  # their logged-only diagnostic in _update_sp
        n = batch_shape[0]
        out = u_flat[state["next"]:state["next"] + n]
        state["next"] += n
        return out

    def update_op(*a, **k):
        state["in_op"] = True
        try:
            return real_update_op(*a, **k)
        finally:
            state["in_op"] = False

    normal._standard_normal, algo._sample_step_xi, algo._update_op = standard_normal, sample_step_xi, update_op
    try:
        tensors, v = algo._compute_common_tensors(data)
        loss_sp = tensors[algo._update_loss_sp(tensors, v)]
        loss = tensors[algo._update_loss_te_op_sd(tensors, v)]
    finally:
        normal._standard_normal, algo._sample_step_xi, algo._update_op = real_standard_normal, real_sample, \
            real_update_op
    assert state["next"] == len(u_flat), (state["next"], len(u_flat))
    algo._optimizer.zero_grad()
    loss_sp.backward()
    loss.backward()
    with torch.no_grad():
        sp = v["sp_action_log_prob_mean"].item()
        terms = {"log pi_z": v["op_action_log_prob_mean"].item(), "log pi_s(g \\| s, u)": sp,
                 "log pi_s(g \\| s), L-sample": v["sp_marginal_log_probs_over_xi_means"].mean().item(),
                 "KL(p(z \\| tau) \\|\\| r(z))": v["option_penalty_mean"].item(),
                 "log p(u \\| tau)": v["te_option_log_prob_mean"].item(),
                 "R(tau)": v["funcs"]["pr_get_pseudo_episode_returns"]().mean().item(),
                 # their logged Loss adds alpha * log pi_s(g|s,u), a detached constant: taken out here
                 "loss: encoder and pi_z": loss.item() - algo.alpha * sp, "loss: pi_s": loss_sp.item()}
    return terms, v["sp_marginal_log_probs_over_xi"].detach().reshape(-1)


def named(module) -> dict:
    return dict(module.named_parameters())


# ----------------------------------------------------------------------------------------------------
def diff(a, b) -> tuple:
    """max |a - b| and that over max |b|, for numbers or lists of tensors."""
    a = torch.cat([torch.as_tensor(x, dtype=torch.float64).reshape(-1) for x in (a if isinstance(a, list) else [a])])
    b = torch.cat([torch.as_tensor(x, dtype=torch.float64).reshape(-1) for x in (b if isinstance(b, list) else [b])])
    d = (a - b).abs().max().item()
    return d, d / max(b.abs().max().item(), 1e-30)


def norm(x) -> float:
    return math.sqrt(sum(float(t.double().pow(2).sum()) for t in (x if isinstance(x, list) else [x])))


def parse(argv):
    p = argparse.ArgumentParser(prog="authors_parity.py", description=__doc__.split("\n")[0])
    p.add_argument("--authors", required=True, help="a checkout of https://github.com/jaekyeom/IBOL")
    p.add_argument("--match", action="store_true", help="--recompute-marginal --no-encode-final-state")
    p.add_argument("--trajectories", type=int, default=8, help="trajectories in the batch (8 per marginal chunk)")
    p.add_argument("--end-early", action="store_true", help="end each trajectory at a random step in [T/2, T]")
    p.add_argument("--negative-control", action="store_true",
                   help="redraw one u sample of their marginal at step 1: the table must catch it")
    p.add_argument("--steps", type=int, default=4, help="gradient steps (appendix I.4: 4)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--tol", type=float, default=1e-5, help="largest relative difference that passes")
    argv = list(sys.argv[1:] if argv is None else argv)
    rest = argv[argv.index("--") + 1:] if "--" in argv else []
    opts = p.parse_args(argv[:argv.index("--")] if "--" in argv else argv)
    if opts.trajectories < 1 or opts.steps < 1 or not (math.isfinite(opts.tol) and opts.tol > 0):
        fail("--trajectories and --steps must be >= 1, --tol a positive number")
    flags = ["--env", "PointEnv", "--num-trajectories", str(opts.trajectories), "--seed", str(opts.seed)]
    flags += (["--recompute-marginal", "--no-encode-final-state"] if opts.match else []) + rest
    try:
        with contextlib.redirect_stderr(io.StringIO()):  # tyro's box: one line instead, below
            args = tyro.cli(ibol.Args, args=flags)
    except SystemExit:
        fail(f"ibol.py flags not understood: {' '.join(rest)} (python ibol.py --help lists them)")
    args = ibol.resolve_args(args)
    if args.no_u:
        fail("--no-u: their code has no LSTM sampling policy in skill discovery to compare with")
    return opts, args


def main(argv=None) -> int:
    opts, args = parse(argv)
    A = import_authors(os.path.abspath(opts.authors))
    torch.set_num_threads(1)
    torch.manual_seed(opts.seed)
    np.random.seed(opts.seed)
    env = pointenv.make_batch_env("PointEnv", opts.seed)
    low, high = torch.as_tensor(env.action_space.low), torch.as_tensor(env.action_space.high)
    log_scale = -float(torch.log(high - low).sum())
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    theirs = authors_nets(A, obs_dim, act_dim, args.dim_z, args.hidden, env.action_space.low, env.action_space.high,
                          args.encoder_init_std, args.encoder_mean_scale)
    nets = ibol.make_nets(args, env)
    for key, weights in to_ours({k: named(m) for k, m in theirs.items()}, obs_dim).items():
        nets[key].load_state_dict({k: w.detach().clone() for k, w in weights.items()})
    algo = authors_algo(A, theirs, args, obs_dim + args.dim_z)
    optimizer = torch.optim.Adam([p for k, n in nets.items() for p in n.parameters()], lr=args.lr)

    tape = Tape()
    with tape.record() as collected:  # one batch of pi_s, as ibol.py trains on it
        batch = ibol.collect(args, env, nets, low, high)
    n, horizon = batch["obs"].shape[:2]
    # Both sides read the actions as their code does, x = (g - low) / (high - low) from the env action g.
    g = low + (high - low) * batch["suff_x"][..., :act_dim].exp()
    x = (g - low) / (high - low)
    batch["suff_x"] = ibol.beta_suff_stats(x)
    lengths = [horizon] * n
    if opts.end_early:  # appendix I.2: an episode that ends; its steps after the end enter no loss
        lengths = np.random.default_rng(opts.seed).integers(horizon // 2, horizon + 1, n).tolist()
        lengths[0] = horizon // 2  # at least one ends
        batch["alive"] = (torch.arange(horizon)[None] < torch.tensor(lengths)[:, None]).float()
        batch["enc_len"] = torch.tensor(lengths) + (1 if args.encode_final_state else 0)
    u_collect = None
    if not args.recompute_marginal:  # the marginal of collect, on the actions as both sides read them
        draws = [d for d in collected.taken if d.dim() == 4]
        with Tape.replay(draws):
            batch["log_pi_s_marginal"] = ibol.log_pi_s_marginal(nets["pi_s"], batch["obs"], batch["suff_x"],
                                                               args.num_u_samples, args.marginal_u == "pair")
        u_collect = marginal_u(draws, n, horizon, args.num_u_samples)
    data = authors_data(batch, g, lengths)
    valid = torch.ones(n, horizon, dtype=torch.bool) if not opts.end_early else batch["alive"] > 0

    rows = {}

    def note(name, a, b):
        d, r = diff(a, b)
        a, b = ([t.detach().clone() for t in x] if isinstance(x, list) else x.clone() if torch.is_tensor(x) else x
                for x in (a, b))  # the values at step 1 for the table (parameters change in place)
        old = rows.get(name, (0.0, 0.0, None, None))
        rows[name] = (max(old[0], d), max(old[1], r), old[2] if old[2] is not None else a,
                      old[3] if old[3] is not None else b)

    for step in range(opts.steps):
        ours_terms, ours_marginal, ours_grads, draws = ours_step(args, nets, batch, log_scale)
        eps = [d for d in draws if d.dim() == 3][0]  # (K, N, d)
        u = (marginal_u(draws, n, horizon, args.num_u_samples) if args.recompute_marginal
             else u_collect if step == 0 else torch.randn(n, horizon, args.num_u_samples, args.dim_z))
        u_flat = their_u_order(u, valid)
        if opts.negative_control and step == 0:  # one (s, g) pair mid-batch: its most weighted u_j redrawn
            pair = int(valid.sum()) // 2
            nt = torch.nonzero(valid)[pair]
            j = dominant_sample(nets["pi_s"], batch["obs"][nt[0], nt[1]], batch["suff_x"][nt[0], nt[1]],
                                u[nt[0], nt[1]])
            u_flat[j * int(valid.sum()) + pair] = np.random.default_rng(opts.seed + 1).standard_normal(args.dim_z)
        their_terms, their_marginal = authors_step(algo, data, eps, u_flat)
        for k in ours_terms:
            note(k, ours_terms[k], their_terms[k])
        note("log pi_s(g \\| s) per (s, g) pair", ours_marginal, their_marginal)
        their_grads = to_ours({k: {name: (p.grad if p.grad is not None else torch.zeros_like(p))
                                   for name, p in m.named_parameters()} for k, m in theirs.items()}, obs_dim)
        for k in ("pi_s", "pi_z", "encoder"):
            names = [name for name, _ in nets[k].named_parameters()]
            note(f"gradient: {k}", ours_grads[k], [their_grads[k][name] for name in names])
        optimizer.step()
        algo._optimizer.step()
        their_params = to_ours({k: named(m) for k, m in theirs.items()}, obs_dim)
        for k in ("pi_s", "pi_z", "encoder"):
            note(f"parameters after Adam: {k}",
                 [p.detach() for p in nets[k].parameters()],
                 [their_params[k][name].detach() for name, _ in nets[k].named_parameters()])

    flags = "--match" if opts.match else "ibol.py defaults"
    print(f"authors_parity.py: {flags}, {n} trajectories x {horizon} steps"
          f"{' ending early (masks)' if opts.end_early else ''}, {opts.steps} gradient steps"
          f"{', negative control: one u redrawn in theirs' if opts.negative_control else ''}; "
          f"torch {torch.__version__}, {torch.backends.cpu.get_cpu_capability()}")
    print("| quantity | ours (step 1) | theirs (step 1) | max abs diff | max rel diff |\n|---|---|---|---|---|")
    worst = 0.0
    for name, (d, r, a, b) in rows.items():  # a tensor or a network's tensors: their L2 norm at step 1
        shown = [f"{x:.6g}" if isinstance(x, float) else f"norm {norm(x):.6g}" for x in (a, b)]
        print(f"| {name} | {shown[0]} | {shown[1]} | {d:.2e} | {r:.2e} |")
        worst = max(worst, r)
    passed = worst <= opts.tol
    verdict = (("caught" if not passed else "NOT caught") if opts.negative_control else
               ("all within" if passed else "some beyond"))
    print(f"\nlargest relative difference {worst:.2e}: {verdict} {opts.tol:g}")
    return int(passed if opts.negative_control else not passed)


if __name__ == "__main__":
    sys.exit(main())
