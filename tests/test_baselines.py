"""The baselines of appendix I and J: DIAYN, VALOR and DADS (baselines/)."""

import json
import math
import shutil
import sys

import numpy as np
import pytest
import torch

from conftest import REPO, run

sys.path.insert(0, str(REPO / "baselines"))
import dads  # noqa: E402
import diayn  # noqa: E402
import valor  # noqa: E402

TINY = ["--epochs", "2", "--num-trajectories", "4", "--eval-trajectories", "16", "--threads", "1"]
SAC_TINY = ["--grad-steps", "3", "--batch-size", "32"]


def log_normal(x, mean, std):
    return sum(-0.5 * ((xi - m) / s) ** 2 - math.log(s) - 0.5 * math.log(2 * math.pi)
               for xi, m, s in zip(x, mean, std))


def constant_mlp(net, value):
    """Make an MLP output `value` whatever its input (zero last weights, bias = value)."""
    with torch.no_grad():
        net[-1].weight.zero_()
        net[-1].bias.copy_(torch.as_tensor(value))


def test_diayn_reward_for_a_known_gaussian():
    disc = diayn.Discriminator(obs_dim=2, dim_z=2, hidden=8)
    constant_mlp(disc.mean, [0.5, -1.0])
    constant_mlp(disc.log_std, [math.log(0.5), math.log(2.0)])
    z = torch.tensor([[1.0, 0.0], [0.0, -1.0]])
    s = torch.randn(2, 2)
    r = diayn.diayn_reward(disc, s, z, add_log_pz=True)
    for i, zi in enumerate(z.tolist()):
        expected = log_normal(zi, [0.5, -1.0], [0.5, 2.0]) - log_normal(zi, [0, 0], [1, 1])
        assert r[i].item() == pytest.approx(expected, abs=1e-5)
    r2 = diayn.diayn_reward(disc, s, z, add_log_pz=False)
    assert r2[0].item() == pytest.approx(log_normal([1.0, 0.0], [0.5, -1.0], [0.5, 2.0]), abs=1e-5)


def identity_dynamics(obs_dim=2, dim_z=2, hidden=8):
    """A one-component skill dynamics whose mean is exactly z: q(ds | s, z) = N(ds_n; z, I)."""
    dyn = dads.SkillDynamics(obs_dim, dim_z, hidden, components=1).eval()
    with torch.no_grad():
        for p in dyn.parameters():
            p.zero_()
        dyn.fc_s.bias[:dim_z] = 10.0  # keeps the ReLUs in their linear part for |z| < 10
        dyn.fc_z.weight[:dim_z] = torch.eye(dim_z)
        dyn.fc2.weight[:dim_z, :dim_z] = torch.eye(dim_z)
        dyn.means.weight[:, :dim_z] = torch.eye(dim_z)
        dyn.means.bias[:] = -10.0
        dyn.in_norm.weight.fill_(1.0)
    return dyn


def test_dads_reward_closed_form_for_a_unit_variance_single_component_model():
    dyn = identity_dynamics()
    s = torch.randn(3, 2)
    z = torch.tensor([[0.3, -0.2], [1.0, 1.0], [-2.0, 0.5]])
    ds = torch.tensor([[0.3, -0.2], [0.0, 0.0], [1.0, -1.0]])
    ds_n = ds / math.sqrt(1 + 1e-5)  # BatchNorm in eval mode with running mean 0, var 1
    torch.manual_seed(0)
    r = dads.dads_reward(dyn, s, z, ds, num_alt=5)
    torch.manual_seed(0)
    z_alt = torch.randn(5, 2)
    for i in range(3):
        lq = log_normal(ds_n[i].tolist(), z[i].tolist(), [1, 1])
        diffs = [log_normal(ds_n[i].tolist(), zl.tolist(), [1, 1]) - lq for zl in z_alt]
        expected = math.log(6) - math.log(1 + sum(math.exp(d) for d in diffs))
        assert r[i].item() == pytest.approx(expected, abs=1e-4)
    assert float(r.max()) <= math.log(6)  # bounded by log(L + 1)
    assert not dyn.training  # evaluated with the running statistics


def test_mixture_log_prob_matches_torch():
    logits, means, x = torch.randn(5, 4), torch.randn(5, 4, 3), torch.randn(5, 3)
    mix = torch.distributions.MixtureSameFamily(
        torch.distributions.Categorical(logits=logits),
        torch.distributions.Independent(torch.distributions.Normal(means, torch.ones_like(means)), 1))
    torch.testing.assert_close(dads.mixture_log_prob(logits, means, x), mix.log_prob(x))


def test_valor_reward_is_the_decoder_log_likelihood_and_vpg_has_its_gradient():
    torch.manual_seed(0)
    pi = valor.BetaPolicy(2, 2, 2, 8)
    dec = valor.TrajectoryEncoder(2, 2, 8, init_std=0.1, mean_scale=1.0)
    constant_mlp(dec.mean, [0.5, -0.5])
    constant_mlp(dec.log_std, [0.0, 0.0])
    z = torch.tensor([[0.5, -0.5], [1.5, 0.5]])
    batch = {"obs": torch.randn(2, 3, 2), "x": torch.rand(2, 3, 2) * 0.8 + 0.1, "z": z,
             "alive": torch.ones(2, 3), "dec_in": torch.randn(2, 4, 2)}
    args = valor.Args(alpha=0.0, baseline=True)
    loss, info = valor.valor_losses(args, pi, dec, batch)
    ret = [log_normal(zi, [0.5, -0.5], [1, 1]) for zi in z.tolist()]
    assert info["charts/reward"] == pytest.approx(sum(ret) / 2, abs=1e-5)
    # the policy part is -mean_i (sum_t log pi) (R_i - mean R): with two trajectories, +-(R_0 - R_1) / 2
    a, b = pi(batch["obs"], z.unsqueeze(1).expand(-1, 3, -1)).chunk(2, -1)
    log_pi = torch.distributions.Beta(a, b).log_prob(batch["x"]).sum((1, 2))
    adv = torch.tensor(ret) - sum(ret) / 2
    expected = -(log_pi * adv).mean() - sum(ret) / 2
    assert loss.item() == pytest.approx(expected.item(), abs=1e-4)


def test_valor_trajectory_that_ends_early_counts_only_its_live_steps():
    """A trajectory ending at step 3 of 5 gives VALOR the losses of the 3-step trajectory alone; the
    decoder reads its states up to the end (here every state: --decoder-stride 1)."""
    torch.manual_seed(0)
    pi = valor.BetaPolicy(2, 2, 2, 8)
    dec = valor.TrajectoryEncoder(2, 2, 8, init_std=0.1, mean_scale=1.0)
    states, x, z = torch.randn(1, 6, 2), torch.rand(1, 5, 2) * 0.8 + 0.1, torch.randn(1, 2)
    args = valor.Args(decoder_stride=1)
    padded = {"obs": states[:, :-1], "x": x, "z": z, "alive": torch.tensor([[1.0, 1, 1, 0, 0]]),
              "dec_in": states, "dec_len": torch.tensor([4])}
    short = {"obs": states[:, :3], "x": x[:, :3], "z": z, "alive": torch.ones(1, 3), "dec_in": states[:, :4]}
    loss_p, info_p = valor.valor_losses(args, pi, dec, padded)
    loss_s, info_s = valor.valor_losses(args, pi, dec, short)
    assert loss_p.item() == pytest.approx(loss_s.item(), rel=1e-6, abs=1e-6)
    for k in ("losses/policy", "losses/decoder", "charts/reward"):
        assert info_p[k] == pytest.approx(info_s[k], rel=1e-6, abs=1e-6), k
    junk = {**padded, "dec_in": torch.cat([states[:, :4], states[:, 4:] + 9.0], 1)}
    assert valor.valor_losses(args, pi, dec, junk)[0].item() == loss_p.item()


def test_valor_logs_the_entropy_of_the_action_in_minus_one_one():
    """charts/entropy is H(y) of y = 2x - 1 = H(x) + log 2 per dim: checked against a Monte-Carlo estimate
    -E[log pi(y)] with the policy's own density of y (the earlier sign read 4 log 2 = 2.77 nats low here)."""
    torch.manual_seed(0)
    pi = valor.BetaPolicy(2, 2, 2, 8)
    dec = valor.TrajectoryEncoder(2, 2, 8, init_std=0.1, mean_scale=1.0)
    obs, z = torch.randn(1, 1, 2), torch.randn(1, 2)
    batch = {"obs": obs, "x": torch.full((1, 1, 2), 0.5), "z": z, "alive": torch.ones(1, 1), "dec_in": obs}
    _, info = valor.valor_losses(valor.Args(), pi, dec, batch)
    with torch.no_grad():
        _, log_p_y = pi.sample(obs[0].expand(200_000, -1), z.expand(200_000, -1))
    assert info["charts/entropy"] == pytest.approx(-log_p_y.mean().item(), abs=0.01)


class _FallingEnv:
    """A batch env of 3 that moves by the action, with pointenv.LinearizedBatch's flags: env 0 runs to the
    time limit (done at the last step, never terminated), env 1 falls at its 2nd step, env 2 at its 4th and
    last step (terminated as well as at the time limit); an env that ended holds its state."""
    horizon, loc_dims = 4, (0, 1)

    def reset(self, n):
        self.t, self.s = 0, np.zeros((n, 2), np.float32)
        return self.s.copy()

    def step(self, a):
        held = np.array([False, self.t >= 2, False])
        self.t += 1
        self.s = np.where(held[:, None], self.s, self.s + a).astype(np.float32)
        self.terminated = np.array([False, self.t >= 2, self.t == 4])
        self.done = self.terminated | (self.t == self.horizon)
        return self.s.copy()


@pytest.mark.parametrize("module", [diayn, dads], ids=["diayn", "dads"])
def test_sac_baselines_bootstrap_the_time_limit_but_not_a_fall_at_the_last_step(module):
    """done (the Q target's 1 - done) marks the step after which an episode fell, the last step included;
    the time limit at the horizon is not terminal (the earlier rule alive[t] - alive[t+1] could not see a
    fall at the last step, and bootstrapped it as a time limit)."""
    torch.manual_seed(0)
    args = module.Args(num_trajectories=3, dim_z=2, hidden=8)
    pi = module.BetaPolicy(2, 2, 2, 8)
    norm = module.ObsNormalizer(torch.zeros(2), torch.ones(2))
    low, high = torch.full((2,), -1.0), torch.full((2,), 1.0)
    states, z, xs, alive, done = module.collect(args, _FallingEnv(), pi, norm, low, high)
    assert alive.tolist() == [[1, 1, 1, 1], [1, 1, 0, 0], [1, 1, 1, 1]]
    assert done.tolist() == [[0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 1]]
    assert states.shape == (3, 5, 2) and xs.shape == (3, 4, 2) and z.shape == (3, 2)


def test_diayn_entropy_is_automatic_from_appendix_i4_values():
    """Appendix I.4: automatic entropy adjustment, from 1e-1 for DIAYN and 1e-2 for DIAYN-L."""
    point = diayn.resolve_args(diayn.Args())
    ant = diayn.resolve_args(diayn.Args(env="Ant"))
    assert point.autotune and point.alpha == 0.1 and ant.autotune and ant.alpha == 0.01


def steps(opt_state):
    return {int(s["step"]) for s in opt_state["state"].values()}


def check_run_dir(r, algo):
    for f in ("args.json", "checkpoint.pt", "metrics.json", "eval_samples.npz", "traces.png"):
        assert (r / f).stat().st_size > 0, f
    assert any(p.name.startswith("events.out.tfevents") for p in r.iterdir())
    m = json.loads((r / "metrics.json").read_text())
    assert m["paper"]["n"] == 16 and m["low_bias"]["n"] == 20000 and m["epoch"] == 2
    ckpt = torch.load(r / "checkpoint.pt", weights_only=True)
    assert ckpt["algo"] == algo and ckpt["epoch"] == 2
    return ckpt


def test_diayn_cli_reaches_every_optimizer_step(tmp_path):
    run("baselines/diayn.py", *TINY, *SAC_TINY, "--run-dir", "r", cwd=tmp_path)
    ckpt = check_run_dir(tmp_path / "r", "diayn")
    for name in ("q", "pi", "disc", "alpha"):  # 2 epochs x 3 steps each
        assert steps(ckpt["optimizer"][name]) == {6}, name
    assert float(ckpt["model"]["log_alpha"]) != pytest.approx(math.log(0.1))  # automatic by default: it moved
    run("baselines/diayn.py", *TINY, *SAC_TINY, "--no-autotune", "--run-dir", "fixed", cwd=tmp_path)
    fixed = torch.load(tmp_path / "fixed" / "checkpoint.pt", weights_only=True)
    assert float(fixed["model"]["log_alpha"]) == pytest.approx(math.log(0.1), abs=1e-7)  # fixed: untouched


def test_dads_cli_reaches_every_optimizer_step(tmp_path):
    run("baselines/dads.py", *TINY, *SAC_TINY, "--dynamics-steps", "2", "--num-prior-samples", "7",
        "--run-dir", "r", cwd=tmp_path)
    ckpt = check_run_dir(tmp_path / "r", "dads")
    for name, n in (("q", 6), ("pi", 6), ("alpha", 6), ("dynamics", 4)):
        assert steps(ckpt["optimizer"][name]) == {n}, name
    assert int(ckpt["model"]["dynamics"]["in_norm.num_batches_tracked"]) == 4  # BatchNorm trained only there


def test_valor_cli_reaches_every_optimizer_step(tmp_path):
    run("baselines/valor.py", *TINY, "--run-dir", "r", cwd=tmp_path)
    ckpt = check_run_dir(tmp_path / "r", "valor")
    n_params = sum(len(ckpt["model"][k]) for k in ("pi", "decoder"))
    assert len(ckpt["optimizer"]["state"]) == n_params and steps(ckpt["optimizer"]) == {8}  # 2 x 4 VPG steps


@pytest.mark.parametrize("script", ["diayn", "dads", "valor"])
def test_runs_when_copied_alone(tmp_path, script):
    shutil.copy(REPO / "baselines" / f"{script}.py", tmp_path / f"{script}.py")
    for f in ("pointenv.py", "metrics.py", "runs.py"):
        shutil.copy(REPO / f, tmp_path / f)
    run(f"{script}.py", *TINY, *([] if script == "valor" else SAC_TINY), cwd=tmp_path)
    (run_dir,) = (tmp_path / "runs").iterdir()
    assert (run_dir / "metrics.json").exists() and run_dir.name.startswith(f"PointEnv__{script}__1__")


@pytest.mark.parametrize("script", ["diayn", "dads", "valor"])
@pytest.mark.parametrize("args, message", [
    (["--env", "Nope"], "unknown env 'Nope'"),
    (["--env", "Ant"], "pass --linearizer"),
    (["--env", "Ant", "--linearizer", "missing.pt2"], "not a linearizer checkpoint"),
    (["--xyo"], "--xyo hides x-y"),
    (["--run-dir", "exists"], "exists"),
    (["--lr", "-1"], "--lr"),
    (["--lr", "nan"], "--lr must be finite"),
    (["--resume", "missing.pt"], "no checkpoint at missing.pt"),
    (["--resume", "exists/corrupt.pt"], "cannot read checkpoint exists/corrupt.pt"),
    (["--resume", "exists/ibol.pt"], "is a checkpoint of 'ibol', not of"),
])
def test_bad_input_is_a_one_line_error(tmp_path, script, args, message):
    (tmp_path / "exists").mkdir()
    (tmp_path / "exists" / "corrupt.pt").write_bytes(b"\x80\x02 definitely not a checkpoint")
    torch.save({"algo": "ibol", "args": {}, "model": {}}, tmp_path / "exists" / "ibol.pt")
    proc = run(f"baselines/{script}.py", *TINY, *args, cwd=tmp_path, check=False)
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["exists"]  # no run directory was created


def test_same_seed_same_numbers(tmp_path):
    for d in ("a", "b"):
        run("baselines/dads.py", *TINY, *SAC_TINY, "--dynamics-steps", "2", "--num-prior-samples", "7",
            "--run-dir", d, cwd=tmp_path)
    ma, mb = (json.loads((tmp_path / d / "metrics.json").read_text()) for d in ("a", "b"))
    assert ma["paper"] == mb["paper"] and ma["low_bias"] == mb["low_bias"]


@pytest.mark.parametrize("script, extra", [("diayn", ["--xyo"]), ("dads", []), ("valor", ["--xyo"])])
def test_l_variant_on_the_tiny_linearizer(tiny_linearizer, tmp_path, script, extra):
    """'-L' (and '-XYO'): the baseline acts with 29-d goals on the linearized Ant, 20 macro steps."""
    lin = str(tiny_linearizer / "linearizer.pt2")
    run(f"baselines/{script}.py", *TINY, *([] if script == "valor" else SAC_TINY), "--env", "Ant",
        "--linearizer", lin, *extra, "--run-dir", "r", cwd=tmp_path)
    r = tmp_path / "r"
    m = json.loads((r / "metrics.json").read_text())
    assert m["env"] == "Ant" and m["low_bias_ranges"] == "min-max of S_T" and m["paper"]["n"] == 16
    ckpt = torch.load(r / "checkpoint.pt", weights_only=True)
    assert ckpt["args"]["hidden"] == 64 and ckpt["args"]["obs_norm"] == "ema"  # the small MuJoCo preset
    first = next(v for k, v in ckpt["model"]["pi"].items() if k.endswith("weight"))
    assert first.shape[1] == (27 if extra else 29) + 2  # the policy's input: state (x-y hidden with --xyo) and z
    # the exported skill policy (downstream.py's) is the script's pi mode on the policy's view of the state
    import pointenv

    policy, meta = pointenv.load_skill_policy(str(r / "skill_policy.pt2"), "Ant", lin)
    assert meta["method"] == f"{script.upper()}{'-XYO' if extra else '-L'}" and meta["dim_z"] == 2
    mod = {"diayn": diayn, "dads": dads, "valor": valor}[script]
    pi = mod.BetaPolicy(first.shape[1] - 2, 2, 29, 64)
    pi.load_state_dict(ckpt["model"]["pi"])
    norm = mod.ObsNormalizer(ckpt["model"]["obs_norm"]["mean"], ckpt["model"]["obs_norm"]["std"])
    obs, z = torch.randn(5, 29) * 3, torch.randn(5, 2)
    args = mod.Args(env="Ant", xyo=bool(extra))
    env = type("E", (), {"loc_dims": (0, 1)})()
    with torch.no_grad():
        want = -1 + 2 * pi.mode(mod.views(args, env, norm, obs)[0], z)  # to_action onto the goal box [-1, 1]
        assert torch.allclose(policy(obs, z), want, atol=1e-6)
    written = (r / "skill_policy.pt2").read_bytes()  # --export-skills rewrites it from the checkpoint alone
    (r / "skill_policy.pt2").unlink()
    run(f"baselines/{script}.py", "--resume", "r/checkpoint.pt", "--export-skills", cwd=tmp_path)
    assert (r / "skill_policy.pt2").read_bytes() == written
