import json
import math
import shutil

import numpy as np
import pytest
import torch

import ibol
from conftest import REPO, SMALL, TINY, run


# ---------------------------------------------------------------------------------------------------
# the terms of the objective on hand-checkable inputs
def test_kl_z_closed_form():
    mean, std = torch.tensor([[1.0, 0.0]]), torch.tensor([[1.0, 0.5]])
    # 0.5 * sum(std^2 + mean^2 - 1 - 2 log std) = 0.5 * (1 + 1 - 1 - 0) + 0.5 * (0.25 - 1 + 2 log 2)
    expected = 0.5 + 0.5 * (0.25 - 1 + 2 * math.log(2))
    assert ibol.kl_z(mean, std).item() == pytest.approx(expected, rel=1e-6)
    assert ibol.kl_z(torch.zeros(3, 2), torch.ones(3, 2)).tolist() == [0.0, 0.0, 0.0]


def test_log_normal_matches_torch():
    x, m, s = torch.randn(5, 2), torch.randn(5, 2), torch.rand(5, 2) + 0.1
    ref = torch.distributions.Normal(m, s).log_prob(x).sum(-1)
    torch.testing.assert_close(ibol.log_normal(x, m, s), ref)


def test_beta_log_prob_matches_torch():
    ab = torch.rand(7, 4) * 5 + 1.05
    x = torch.rand(7, 2).clamp(1e-3, 1 - 1e-3)
    ref = torch.distributions.Beta(ab[:, :2], ab[:, 2:]).log_prob(x).sum(-1)
    torch.testing.assert_close(ibol.beta_log_prob(ab, ibol.beta_suff_stats(x)), ref)


def policy_depending_on_u1(seed=0):
    """A pi_s whose Beta parameters depend on the state and on u_1 only."""
    torch.manual_seed(seed)
    pi = ibol.BetaPolicy(obs_dim=2, cond_dim=2, act_dim=2, hidden=8)
    with torch.no_grad():
        pi.fc_c.weight[:, 1] = 0.0
        pi.fc_c.weight[:, 0] *= 3
    return pi


def test_sample_beta_draws_the_numbers_of_torch_beta():
    """ibol.sample_beta (the rollout's draw, without distribution objects) gives torch.distributions.Beta's
    samples bit for bit from the same generator state, so the runs are unchanged."""
    ab = torch.rand(64, 6, generator=torch.Generator().manual_seed(0)) * 5 + 1.05
    torch.manual_seed(7)
    expected = torch.distributions.Beta(*ibol.split_ab(ab), validate_args=False).sample()
    torch.manual_seed(7)
    assert torch.equal(ibol.sample_beta(ab), expected) and expected.shape == (64, 3)


def test_marginal_equals_conditional_when_pi_s_ignores_u():
    pi = policy_depending_on_u1()
    with torch.no_grad():
        pi.fc_c.weight.zero_()
    obs, x = torch.randn(3, 4, 2), torch.rand(3, 4, 2) * 0.9 + 0.05
    suff_x = ibol.beta_suff_stats(x)
    exact = ibol.beta_log_prob(pi(obs, torch.zeros(2)), suff_x)
    torch.testing.assert_close(ibol.log_pi_s_marginal(pi, obs, suff_x, num_u=10), exact)


def test_marginal_against_quadrature():
    """The L-sample estimate of log int N(u) pi_s(g | s, u) du against Gauss-Hermite quadrature over u_1."""
    pi = policy_depending_on_u1()
    obs, x = torch.randn(2, 3, 2), torch.rand(2, 3, 2) * 0.9 + 0.05
    suff_x = ibol.beta_suff_stats(x)
    nodes, weights = np.polynomial.hermite_e.hermegauss(80)  # int f(u) N(u) du = sum w f(u_k) / sqrt(2 pi)
    u = torch.tensor(np.stack([nodes, np.zeros_like(nodes)], 1), dtype=torch.float32)
    with torch.no_grad():
        log_p = ibol.beta_log_prob(pi(obs.unsqueeze(2), u), suff_x.unsqueeze(2)).double()  # (2, 3, 80)
    exact = torch.logsumexp(log_p + torch.tensor(np.log(weights / math.sqrt(2 * math.pi))), -1).float()
    torch.manual_seed(1)
    est = ibol.log_pi_s_marginal(pi, obs, suff_x, num_u=200_000, chunk=1)
    torch.testing.assert_close(est, exact, atol=0.02, rtol=0)
    assert est.shape == (2, 3)


def test_per_pair_u_draws_fresh_samples_for_every_pair():
    """Identical (s, g) pairs: one shared set of u gives the same estimate for every pair, fresh u per pair
    does not. "The same" is to float32 round-off, not bit for bit: the broadcast GEMM computes the 12 pairs in
    different tiles and lanes, which round differently on some CPUs (2.4e-7 apart on an AVX512 one)."""
    pi = policy_depending_on_u1()  # seeds torch's generator, so the draws below are fixed
    obs, x = torch.zeros(3, 4, 2), torch.full((3, 4, 2), 0.3)
    suff_x = ibol.beta_suff_stats(x)
    shared = ibol.log_pi_s_marginal(pi, obs, suff_x, num_u=5, per_pair=False)
    pair = ibol.log_pi_s_marginal(pi, obs, suff_x, num_u=5, per_pair=True)
    assert (shared - shared[0, 0]).abs().max() < 1e-6
    gaps = (pair.reshape(-1, 1) - pair.reshape(1, -1)).abs() + torch.eye(pair.numel())
    assert gaps.min() > 1e-4  # 12 pairs, 12 different sets of u: every two estimates apart beyond round-off


def xavier_bound(fan_in, fan_out):
    return math.sqrt(6 / (fan_in + fan_out))


def test_authors_init_is_xavier_uniform_with_zero_biases():
    """SPEC 8c: Xavier-uniform weights and zero biases in pi_s, pi_z and the encoder's heads; the first layer
    as one Linear on [s, c]; one bound per Beta head; x10 on the encoder mean's last hidden layer; log-std bias
    log 0.1."""
    torch.manual_seed(0)
    obs, cond, act, hidden = 5, 2, 3, 64
    pi = ibol.BetaPolicy(obs, cond, act, hidden, init="authors")
    first = torch.cat([pi.fc_s.weight, pi.fc_c.weight], 1)  # (hidden, obs + cond)
    for w, bound in ((first, xavier_bound(obs + cond, hidden)), (pi.fc2.weight, xavier_bound(hidden, hidden)),
                     (pi.head.weight[:act], xavier_bound(hidden, act)), (pi.head.weight[act:], xavier_bound(hidden, act))):
        assert w.abs().max() <= bound and w.abs().max() > 0.9 * bound  # uniform on [-bound, bound]
        assert abs(w.std().item() - bound / math.sqrt(3)) < 0.15 * bound / math.sqrt(3)
    assert all(torch.all(b == 0) for b in (pi.fc_s.bias, pi.fc2.bias, pi.head.bias))
    enc = ibol.TrajectoryEncoder(obs, 2, hidden, init_std=0.1, mean_scale=10.0, init="authors")
    for head in (enc.mean, enc.log_std):
        for layer, (fi, fo) in zip((head[0], head[2]), ((2 * hidden, hidden), (hidden, hidden))):
            scale = 10 if head is enc.mean and layer is head[2] else 1
            assert layer.weight.abs().max() <= scale * xavier_bound(fi, fo) and torch.all(layer.bias == 0)
    last = xavier_bound(hidden, 2)  # the x10 is on the last hidden Linear, as get_last_linear_layers()['mean']
    assert enc.mean[-1].weight.abs().max() <= last and torch.all(enc.mean[-1].bias == 0)
    assert 0.9 * 10 * xavier_bound(hidden, hidden) < enc.mean[2].weight.abs().max() <= 10 * xavier_bound(hidden, hidden)
    assert enc.log_std[-1].weight.abs().max() <= last
    torch.testing.assert_close(enc.log_std[-1].bias, torch.full((2,), math.log(0.1)))
    # PyTorch's default (--init torch) is a different rule: U(+-1/sqrt(fan_in)) with non-zero biases
    old = ibol.BetaPolicy(obs, cond, act, hidden, init="torch")
    assert old.fc2.weight.abs().max() <= 1 / math.sqrt(hidden) and old.fc2.bias.abs().sum() > 0


def test_encoder_scale_layer_is_the_authors_last_hidden_linear():
    """--encoder-scale-layer hidden multiplies the last hidden Linear of the mean MLP (the layer the authors'
    get_last_linear_layers()['mean'] returns), output the output Linear; nothing else changes."""
    def build(scale, layer):
        torch.manual_seed(0)
        return ibol.TrajectoryEncoder(3, 2, 16, 0.1, scale, "authors", layer)
    plain, hidden, output = build(1.0, "hidden"), build(10.0, "hidden"), build(10.0, "output")
    assert torch.equal(hidden.mean[2].weight, 10 * plain.mean[2].weight)
    assert torch.equal(output.mean[4].weight, 10 * plain.mean[4].weight)
    for enc, untouched in ((hidden, 4), (output, 2)):
        assert torch.equal(enc.mean[untouched].weight, plain.mean[untouched].weight)
        assert all(torch.equal(a, b) for a, b in zip(enc.log_std.parameters(), plain.log_std.parameters()))


def test_encoder_std_floor():
    """[code] garage's min_std: the log-std is clamped at log 1e-6, so below it the std is 1e-6 and its
    gradient 0; above it nothing changes."""
    enc = ibol.TrajectoryEncoder(2, 2, 8, 0.1, 10.0)
    states = torch.randn(3, 5, 2)
    _, std = enc(states)
    assert torch.all(std > 1e-3)
    with torch.no_grad():
        enc.log_std[-1].bias.fill_(-30.0)
    _, std = enc(states)
    assert torch.all(std == torch.tensor(1e-6).log().exp())
    std.sum().backward()
    assert torch.all(enc.log_std[-1].bias.grad == 0)


def test_losses_on_a_batch_have_the_paper_signs():
    """With beta = lam = 0 and a constant return, the pi_s loss is -mean(sum_t log pi_s) * R."""
    torch.manual_seed(0)
    args = ibol.resolve_args(ibol.Args(beta=0.0, lam=0.0, num_u_samples=4, num_z_samples=3))
    nets = {"pi_s": ibol.BetaPolicy(2, 2, 2, 8), "pi_z": ibol.BetaPolicy(2, 2, 2, 8),
            "encoder": ibol.TrajectoryEncoder(2, 2, 8, 0.1, 10.0)}
    obs, x = torch.randn(3, 5, 2), torch.rand(3, 5, 2) * 0.9 + 0.05
    suff_x = ibol.beta_suff_stats(x)
    batch = {"obs": obs, "suff_x": suff_x, "enc_in": obs, "u": torch.randn(3, 2),
             "log_pi_s_marginal": torch.zeros(3, 5)}
    loss, info = ibol.ibol_losses(args, nets, batch, log_scale=0.0)
    assert info["losses/kl_z"] > 0 and math.isfinite(loss.item())
    # return = mean_t E_z log pi_z - 0 (marginal 0), so R = E_z log pi_z averaged over t
    assert info["losses/return"] == pytest.approx(info["losses/log_pi_z"], rel=1e-5)
    assert info["losses/encoder_skill"] == pytest.approx(-info["losses/log_pi_z"], rel=1e-5)


def _mask_case(seed=0):
    """Two trajectories of 5 steps; the second ends after its 3rd action (its states from s_4 on and its
    actions from step 4 on are padding). Returns the nets, the args and the padded batch."""
    torch.manual_seed(seed)
    args = ibol.resolve_args(ibol.Args(num_u_samples=4, num_z_samples=3, lam=0.45, beta=0.1))
    nets = {"pi_s": ibol.BetaPolicy(2, 2, 2, 8), "pi_z": ibol.BetaPolicy(2, 2, 2, 8),
            "encoder": ibol.TrajectoryEncoder(2, 2, 8, 0.1, 10.0)}
    states, x = torch.randn(2, 6, 2), torch.rand(2, 5, 2) * 0.9 + 0.05
    alive = torch.tensor([[1.0] * 5, [1.0, 1, 1, 0, 0]])
    batch = {"obs": states[:, :-1], "suff_x": ibol.beta_suff_stats(x), "enc_in": states, "u": torch.randn(2, 2),
             "log_pi_s_marginal": torch.randn(2, 5), "alive": alive, "enc_len": torch.tensor([6, 4])}
    return args, nets, batch


def _losses(args, nets, batch, seed=1):
    torch.manual_seed(seed)  # the same K draws of z in both calls
    loss, info = ibol.ibol_losses(args, nets, batch, log_scale=0.0)
    return loss.item(), info


def test_a_trajectory_that_ends_early_counts_only_its_live_steps():
    """A trajectory ending at step 3 of 5 gives the losses of the 3-step trajectory alone, and
    what lies past its end (states, actions, marginal) changes nothing."""
    args, nets, batch = _mask_case()
    short = {"obs": batch["obs"][1:, :3], "suff_x": batch["suff_x"][1:, :3], "enc_in": batch["enc_in"][1:, :4],
             "u": batch["u"][1:], "log_pi_s_marginal": batch["log_pi_s_marginal"][1:, :3]}
    padded = {k: v[1:] for k, v in batch.items()}
    loss_short, info_short = _losses(args, nets, short)
    loss_padded, info_padded = _losses(args, nets, padded)
    # float32 rounding only: the padded batch goes through the packed LSTM, the short one through the plain
    # (oneDNN) LSTM, whose sums round differently by CPU (1.3e-6 relative on an AVX2 machine); on this case the
    # encoder reading past the end moves the loss by 9 %, the losses without the alive mask by a factor of 4
    assert loss_padded == pytest.approx(loss_short, rel=1e-5, abs=1e-5)
    for k in info_short:
        assert info_padded[k] == pytest.approx(info_short[k], rel=1e-5, abs=1e-5), k

    # garbage past the end of the second trajectory: bit-identical losses for the whole batch
    loss_a, info_a = _losses(args, nets, batch)
    junk = {k: v.clone() for k, v in batch.items()}
    junk["obs"][1, 3:] += 7.0
    junk["enc_in"][1, 4:] -= 5.0
    junk["suff_x"][1, 3:] = ibol.beta_suff_stats(torch.full((2, 2), 0.01))
    junk["log_pi_s_marginal"][1, 3:] = 100.0
    loss_b, info_b = _losses(args, nets, junk)
    assert loss_a == loss_b and info_a == info_b
    # and the mask does something: the same batch read as if both ran to the horizon gives other losses
    assert _losses(args, nets, batch)[0] != _losses(args, nets, {**batch, "alive": torch.ones(2, 5),
                                                                  "enc_len": torch.tensor([6, 6])})[0]


def test_encoder_reads_each_trajectory_up_to_its_end():
    """The bidirectional encoder on a padded batch gives each trajectory's output alone; with full lengths it
    equals the unpacked path."""
    torch.manual_seed(0)
    enc = ibol.TrajectoryEncoder(3, 2, 8, 0.1, 10.0)
    s = torch.randn(2, 6, 3)
    m, sd = enc(s, torch.tensor([6, 4]))
    m1, sd1 = enc(s[1:, :4])
    assert torch.allclose(m[1], m1[0], atol=1e-6) and torch.allclose(sd[1], sd1[0], atol=1e-6)
    m_full, sd_full = enc(s)
    m_len, sd_len = enc(s, torch.tensor([6, 6]))
    assert torch.allclose(m_full, m_len, atol=1e-6) and torch.allclose(sd_full, sd_len, atol=1e-6)


class _EndingEnv:
    """A batch env of 2 that moves by the action; env 1 (if `ends`) terminates at its 2nd step and then
    holds its state, as pointenv.LinearizedBatch does."""
    horizon, loc_dims = 4, (0, 1)

    def __init__(self, ends: bool):
        self.ends = ends

    def reset(self, n):
        self.t, self.s = 0, np.zeros((n, 2), np.float32)
        return self.s.copy()

    def step(self, a):
        self.t += 1
        held = np.array([False, self.ends and self.t > 2])
        self.s = np.where(held[:, None], self.s, self.s + a).astype(np.float32)
        self.done = np.array([False, self.ends and self.t >= 2])
        return self.s.copy()


def test_collect_masks_the_steps_after_an_episode_ends():
    torch.manual_seed(0)
    args = ibol.resolve_args(ibol.Args(num_trajectories=2, num_u_samples=4, hidden=8, obs_norm="none"))
    space = type("Space", (), {"shape": (2,)})
    nets = ibol.make_nets(args, type("Env", (), {"observation_space": space, "action_space": space})())
    low, high = torch.full((2,), -1.0), torch.full((2,), 1.0)
    batch = ibol.collect(args, _EndingEnv(ends=True), nets, low, high)
    assert batch["alive"].tolist() == [[1, 1, 1, 1], [1, 1, 0, 0]]
    assert batch["enc_len"].tolist() == [5, 3]  # s_0, s_1 and s_2, the state it ended in
    # an env that never ends gets no mask: the unmasked path, the one every run on Ant or PointEnv takes
    batch = ibol.collect(args, _EndingEnv(ends=False), nets, low, high)
    assert "alive" not in batch and "enc_len" not in batch
    # the EMA normalizer learns from the live states only (the 5 + 3 above, not the held copies)
    args = ibol.resolve_args(ibol.Args(num_trajectories=2, num_u_samples=4, hidden=8, obs_norm="ema", ema_rate=0.1))
    nets = ibol.make_nets(args, type("Env", (), {"observation_space": space, "action_space": space})())
    batch = ibol.collect(args, _EndingEnv(ends=True), nets, low, high)  # normalized by the identity: raw
    expected = ibol.ObsNormalizer(torch.zeros(2), torch.ones(2))
    expected.update(torch.cat([batch["enc_in"][0, :5], batch["enc_in"][1, :3]]), 0.1)
    assert torch.equal(nets["obs_norm"].mean, expected.mean) and torch.equal(nets["obs_norm"].std, expected.std)


def test_ema_normalizer():
    x = torch.randn(500, 3) * torch.tensor([1.0, 2.0, 0.5]) + torch.tensor([3.0, -1.0, 0.0])
    norm = ibol.ObsNormalizer(torch.zeros(3), torch.ones(3))
    norm.update(x, rate=0.0)  # no update
    assert norm.mean.tolist() == [0.0, 0.0, 0.0] and norm.std.tolist() == [1.0, 1.0, 1.0]
    norm.update(x, rate=1.0)  # full weight on the batch: its own statistics
    torch.testing.assert_close(norm.mean, x.mean(0))
    torch.testing.assert_close(norm.std, x.std(0, unbiased=False))
    torch.testing.assert_close(norm(x).mean(0), torch.zeros(3), atol=1e-5, rtol=0)


def test_ema_step_normalizer_is_the_authors_per_worker_update():
    """--obs-norm ema-step against [code] NormalizedEnvEx written out in float64: per worker, for each of its
    states in turn, delta = x - mean, mean += a delta, var = (1 - a)(var + a delta^2), then x is normalized
    by (x - mean) / (sqrt(var) + 1e-8). Trajectory n is worker n % W's; a state after the end updates nothing."""
    a, workers, n, steps = 0.3, 2, 3, 4
    raw = torch.randn(steps, n, 2) * 3 + 1
    live = torch.ones(steps, n)
    live[2:, 1] = 0  # trajectory 1 ended after step 1
    norm = ibol.ObsNormalizer(torch.zeros(2), torch.ones(2), workers)
    out = torch.stack([norm.step(raw[t], a, live[t]) for t in range(steps)])
    mean, var = np.zeros((workers, 2)), np.ones((workers, 2))
    expected = np.zeros((steps, n, 2))
    for t in range(steps):
        for i in range(n):  # worker 0 takes trajectories 0 and 2, in that order; worker 1 trajectory 1
            w, x = i % workers, raw[t, i].double().numpy()
            if live[t, i]:
                delta = x - mean[w]
                mean[w] = mean[w] + a * delta
                var[w] = (1 - a) * (var[w] + a * delta ** 2)
            expected[t, i] = (x - mean[w]) / (np.sqrt(var[w]) + 1e-8)
    torch.testing.assert_close(out.double(), torch.from_numpy(expected), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(norm.mean.double(), torch.from_numpy(mean.mean(0)), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(norm.std.double(), torch.from_numpy(np.sqrt(var.mean(0)) + 1e-8), rtol=1e-5, atol=1e-6)


# ---------------------------------------------------------------------------------------------------
# the CLI end to end
def adam_steps(ckpt_path):
    """Every parameter's Adam step count and whether its first moment is non-zero."""
    ckpt = torch.load(ckpt_path, weights_only=True)
    states = ckpt["optimizer"]["state"]
    return ckpt, [(int(s["step"]), bool(s["exp_avg"].abs().sum() > 0)) for s in states.values()]


@pytest.mark.parametrize("variant", [[], ["--no-u"]])
def test_cli_end_to_end_reaches_every_optimizer_step(tmp_path, variant):
    run("ibol.py", *TINY, *variant, "--run-dir", "r", "--eval-every", "1", cwd=tmp_path)
    r = tmp_path / "r"
    for f in ("args.json", "checkpoint.pt", "eval_samples.npz", "metrics.json", "traces.png"):
        assert (r / f).stat().st_size > 0, f
    assert list(r.glob("events.out.tfevents.*"))
    ckpt, steps = adam_steps(r / "checkpoint.pt")
    n_params = sum(len(ckpt["model"][k]) for k in ("pi_s", "pi_z", "encoder"))  # the normalizer is apart
    assert len(steps) == n_params  # every parameter of the three networks is optimized ...
    assert all(step == 2 * 4 and moved for step, moved in steps)  # ... and got a gradient at every step
    m = json.loads((r / "metrics.json").read_text())
    assert m["policy"] == "mode" and m["epoch"] == 2
    assert (m["paper"]["n"], m["paper"]["bins"], m["low_bias"]["n"], m["low_bias"]["bins"]) == (2000, 32, 20000, 8)
    assert m["low_bias"]["s_range"] == [[-5.05, 5.05], [-5.05, 5.05]]
    assert "chance" in m["paper"] and "chance" in m["low_bias"]
    with np.load(r / "eval_samples.npz") as f:
        assert f["z"].shape == (2000, 2) and f["s"].shape == (2000, 2) and f["s_low"].shape == (20000, 2)
    assert json.loads((r / "args.json").read_text())["no_u"] == bool(variant)


def test_same_seed_same_numbers_and_resume_is_exact(tmp_path):
    four = ["--epochs", "4", *SMALL]
    run("ibol.py", *four, "--run-dir", "a", cwd=tmp_path)
    run("ibol.py", *TINY, "--run-dir", "c", cwd=tmp_path)  # 2 epochs, then resumed to 4 in another process
    run("ibol.py", "--resume", "c/checkpoint.pt", "--epochs", "4", cwd=tmp_path)
    ma, mc = (json.loads((tmp_path / d / "metrics.json").read_text()) for d in "ac")
    assert ma["epoch"] == 4
    assert mc == ma  # the same seed in other processes, and resuming, reproduce the uninterrupted run exactly
    with np.load(tmp_path / "a" / "eval_samples.npz") as fa, np.load(tmp_path / "c" / "eval_samples.npz") as fb:
        for k in fa.files:
            np.testing.assert_array_equal(fa[k], fb[k])
    ka = torch.load(tmp_path / "a" / "checkpoint.pt", weights_only=True)["model"]
    kc = torch.load(tmp_path / "c" / "checkpoint.pt", weights_only=True)["model"]
    for net in ka:
        for name in ka[net]:
            assert torch.equal(ka[net][name], kc[net][name]), (net, name)
    # a different seed gives different numbers
    run("ibol.py", *four, "--seed", "2", "--run-dir", "d", cwd=tmp_path)
    assert json.loads((tmp_path / "d" / "metrics.json").read_text())["paper"]["mi"] != ma["paper"]["mi"]


@pytest.mark.parametrize("args, message", [
    (["--env", "Nope"], "unknown env 'Nope'"),
    (["--env", "Ant"], "Ant runs on a linearizer: pass --linearizer PATH"),
    (["--env", "Ant", "--obs-norm", "random"], "--obs-norm random is for PointEnv"),
    (["--linearizer", "x.pt2"], "PointEnv is already linearized"),
    (["--beta", "-1"], "--beta must be >= 0"),
    (["--capture-video"], "--capture-video renders MuJoCo"),
    (["--lam", "-0.5"], "--lam must be >= 0"),
    (["--run-dir", "exists"], "exists"),
    (["--resume", "missing.pt"], "no checkpoint at missing.pt"),
    (["--resume", "corrupt.pt"], "cannot read checkpoint corrupt.pt"),
    (["--resume", "foreign.pt"], "not a checkpoint of this repo's scripts"),
    (["--lr", "inf"], "--lr must be finite"),
    (["--beta", "nan"], "--beta must be finite"),
])
def test_bad_input_is_a_one_line_error(tmp_path, args, message):
    (tmp_path / "exists").mkdir()
    (tmp_path / "corrupt.pt").write_bytes(b"\x80\x02 definitely not a checkpoint")
    torch.save({"weights": torch.zeros(2)}, tmp_path / "foreign.pt")
    proc = run("ibol.py", *TINY, *args, cwd=tmp_path, check=False)
    assert proc.returncode != 0
    assert message in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["corrupt.pt", "exists", "foreign.pt"]  # no run dir


def test_learning_curve_has_one_line_per_evaluation(tmp_path):
    run("ibol.py", "--epochs", "4", *SMALL, "--eval-every", "2", "--run-dir", "r", cwd=tmp_path)
    points = [json.loads(line) for line in (tmp_path / "r" / "curve.jsonl").read_text().splitlines()]
    assert [p["epoch"] for p in points] == [2, 4]
    assert [p["env_steps"] for p in points] == [2 * 4 * 50, 4 * 4 * 50]  # epochs x trajectories x T
    assert 0 < points[0]["train_seconds"] < points[1]["train_seconds"]
    m = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert points[1]["low_bias_mi"] == m["low_bias"]["mi"] and points[1]["chance"] == m["paper"]["chance"]["mi"]
    assert points[1]["visited_cells_1m"] == m["visited_cells_1m"] > 0  # the curves' 1 m cells
    assert points[1]["external_return"] == m["external_return"]["mean"]  # and the external return


def test_resume_of_a_checkpoint_from_before_the_init_flags(tmp_path):
    """A checkpoint whose args lack init and marginal_u was trained with PyTorch's init and shared u."""
    run("ibol.py", *TINY, "--init", "torch", "--marginal-u", "shared", "--run-dir", "r", cwd=tmp_path)
    ckpt = torch.load(tmp_path / "r" / "checkpoint.pt", weights_only=True)
    del ckpt["args"]["init"], ckpt["args"]["marginal_u"]
    torch.save(ckpt, tmp_path / "r" / "old.pt")
    (tmp_path / "r" / "checkpoint.pt").unlink()
    run("ibol.py", "--resume", "r/old.pt", "--epochs", "3", cwd=tmp_path)
    run("ibol.py", *SMALL, "--epochs", "3", "--init", "torch", "--marginal-u", "shared", "--run-dir", "u", cwd=tmp_path)
    resumed, straight = (json.loads((tmp_path / d / "metrics.json").read_text()) for d in ("r", "u"))
    assert resumed == straight  # resumed as the run it was, not with the new defaults


def test_resume_refuses_mismatched_or_finished_checkpoints(tmp_path):
    run("ibol.py", *TINY, "--run-dir", "r", cwd=tmp_path)
    ckpt = torch.load(tmp_path / "r" / "checkpoint.pt", weights_only=True)
    ckpt["model"]["pi_z"] = {"fc_s.weight": torch.zeros(3, 3)}
    torch.save(ckpt, tmp_path / "edited.pt")
    for args, message in ((["--resume", "edited.pt", "--epochs", "4"], "does not fit these networks"),
                          (["--resume", "r/checkpoint.pt"], "already at epoch 2")):
        proc = run("ibol.py", *args, cwd=tmp_path, check=False)
        assert proc.returncode != 0 and message in proc.stderr and "Traceback" not in proc.stderr


def test_runs_when_copied_alone(tmp_path):
    """ibol.py with pointenv.py, metrics.py and runs.py in an empty folder, nothing else on the path."""
    for f in ("ibol.py", "pointenv.py", "metrics.py", "runs.py"):
        shutil.copy(REPO / f, tmp_path / f)
    run("ibol.py", *TINY, "--no-u", cwd=tmp_path)  # the copy in tmp_path is the one run
    (run_dir,) = (tmp_path / "runs").iterdir()
    assert run_dir.name.startswith("PointEnv__ibol__1__") and (run_dir / "metrics.json").exists()


def test_readme_quick_start_command_runs(tmp_path):
    """The README's training command, with a tiny budget appended, runs as written."""
    readme = (REPO / "README.md").read_text()
    (cmd,) = [line.split(" #")[0].strip() for line in readme.splitlines()
              if line.strip().startswith("python ibol.py --env PointEnv")][:1]
    args = cmd.split()[2:]
    assert args == ["--env", "PointEnv", "--beta", "2.25e-3"]
    run("ibol.py", *args, *TINY, "--run-dir", "q", cwd=tmp_path)
    assert json.loads((tmp_path / "q" / "args.json").read_text())["beta"] == 2.25e-3


def test_presets_small_and_paper():
    small = ibol.resolve_args(ibol.Args(env="Ant", linearizer="x.pt2"))
    assert (small.epochs, small.num_trajectories, small.hidden, small.lr) == (1000, 16, 64, 1e-3)
    assert (small.beta, small.lam, small.obs_norm) == (1e-2, 2.0, "ema")  # appendix I.4, kept
    # the small MuJoCo preset keeps PyTorch's init and shares u; PointEnv and --paper draw it per pair
    assert (small.init, small.marginal_u) == ("torch", "shared")
    paper = ibol.resolve_args(ibol.Args(env="Ant", linearizer="x.pt2", paper=True))
    assert (paper.epochs, paper.num_trajectories, paper.hidden, paper.lr, paper.init) == (10_000, 64, 512, 1e-4, "authors")
    assert paper.obs_norm == "ema-step"  # [code] NormalizedEnvEx per sampling worker
    assert paper.marginal_u == ibol.resolve_args(ibol.Args(env="PointEnv")).marginal_u == "pair"  # [code] iod.py
    assert (paper.encoder_scale_layer, small.encoder_scale_layer) == ("hidden", "output")  # each preset's own
    torch_init = ibol.resolve_args(ibol.Args(init="torch"))  # a preset value, not a rule on --init
    assert (torch_init.init, torch_init.encoder_scale_layer) == ("torch", "hidden")
    assert not hasattr(ibol.Args(), "baseline")  # the authors' REINFORCE has no baseline, nor has ibol.py
    hopper = ibol.resolve_args(ibol.Args(env="Hopper", linearizer="x.pt2", paper=True))
    assert hopper.num_trajectories == 32
    point = ibol.resolve_args(ibol.Args(env="PointEnv", paper=True))
    assert (point.epochs, point.num_trajectories, point.hidden, point.lr, point.beta) == (5000, 64, 32, 3e-4, 2.25e-3)
    assert point.init == "authors" and ibol.resolve_args(ibol.Args()).epochs == 800
    explicit = ibol.resolve_args(ibol.Args(env="Ant", linearizer="x.pt2", paper=True, lr=5e-4))
    assert explicit.lr == 5e-4  # a flag always wins over the preset
