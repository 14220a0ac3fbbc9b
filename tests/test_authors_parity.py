"""benchmarks/authors_parity.py: ibol.py's losses beside the authors' code (jaekyeom/IBOL).

The comparison with their code runs when IBOL_AUTHORS_DIR names a checkout of it (CI has no network); the
machinery it rests on (the recorded and replayed noise, the negative control's detection) is tested on our
side alone."""

import importlib.util
import os
import sys

import numpy as np
import pytest
import torch

from conftest import REPO, run


def load_parity():
    spec = importlib.util.spec_from_file_location("authors_parity", REPO / "benchmarks" / "authors_parity.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["authors_parity"] = module
    spec.loader.exec_module(module)
    return module


AUTHORS = os.environ.get("IBOL_AUTHORS_DIR")


@pytest.mark.skipif(not AUTHORS, reason="IBOL_AUTHORS_DIR (a checkout of github.com/jaekyeom/IBOL) not set")
def test_matches_the_authors_code(tmp_path):
    """Under --match every term, gradient and Adam step agrees to 1e-5, over two marginal chunks with masks;
    one redrawn u sample in theirs is caught; ibol.py's defaults depart (s_T in the encoder)."""
    proc = run("benchmarks/authors_parity.py", "--authors", AUTHORS, "--match", "--trajectories", "12",
               "--end-early", cwd=tmp_path)
    assert "all within 1e-05" in proc.stdout
    proc = run("benchmarks/authors_parity.py", "--authors", AUTHORS, "--match", "--negative-control",
               "--steps", "1", cwd=tmp_path)
    assert "caught 1e-05" in proc.stdout and "NOT" not in proc.stdout
    proc = run("benchmarks/authors_parity.py", "--authors", AUTHORS, "--steps", "1", cwd=tmp_path, check=False)
    assert proc.returncode == 1 and "some beyond 1e-05" in proc.stdout


def test_not_the_authors_repo_is_one_line(tmp_path):
    proc = run("benchmarks/authors_parity.py", "--authors", tmp_path, cwd=tmp_path, check=False)
    assert proc.returncode == 2 and proc.stderr.strip().count("\n") == 0
    assert "jaekyeom/IBOL" in proc.stderr and "Traceback" not in proc.stderr


def ours_batch(parity, **flags):
    ibol, pointenv = parity.ibol, parity.pointenv
    args = ibol.resolve_args(ibol.Args(env="PointEnv", num_trajectories=9, recompute_marginal=True, **flags))
    torch.manual_seed(0)
    env = pointenv.make_batch_env("PointEnv", 0)
    low, high = torch.as_tensor(env.action_space.low), torch.as_tensor(env.action_space.high)
    nets = ibol.make_nets(args, env)
    batch = ibol.collect(args, env, nets, low, high)
    return args, nets, batch, -float(torch.log(high - low).sum())


def test_replayed_noise_gives_the_same_numbers_and_one_redrawn_u_is_caught():
    """The negative control on our side alone: ibol.py against itself on one batch (9 trajectories: two
    marginal chunks). With the recorded draws replayed, every term, the per-pair marginal and every gradient
    is equal bit for bit; with one of the 9 x 50 x 100 u samples redrawn, the table's per-pair row is beyond
    the 1e-5 tolerance (the sample redrawn is the one that pair weights most)."""
    parity = load_parity()
    args, nets, batch, log_scale = ours_batch(parity)
    terms, marginal, grads, draws = parity.ours_step(args, nets, batch, log_scale)
    assert [tuple(d.shape) for d in draws] == [(16, 9, 2), (8, 50, 100, 2), (1, 50, 100, 2)]
    again = parity.ours_step(args, nets, batch, log_scale, draws)
    assert again[0] == terms and torch.equal(again[1], marginal)
    assert all(torch.equal(a, b) for k in grads for a, b in zip(grads[k], again[2][k]))
    redrawn = [d.clone() for d in draws]
    j = parity.dominant_sample(nets["pi_s"], batch["obs"][8, 17], batch["suff_x"][8, 17], draws[2][0, 17])
    redrawn[2][0, 17, j] = torch.tensor([2.0, -1.5])  # one u_j of one (s, g) pair in the second chunk
    other = parity.ours_step(args, nets, batch, log_scale, redrawn)
    d, rel = parity.diff(other[1], marginal)
    assert rel > 1e-5 and (other[1] != marginal).sum() == 1  # exactly that pair moved
    assert parity.diff(other[0]["log pi_z"], terms["log pi_z"]) == (0.0, 0.0)  # z's noise untouched
    with pytest.raises(AssertionError):  # a replay of another shape is refused, never silently redrawn
        parity.ours_step(args, nets, batch, log_scale, draws[:1] + draws[2:] + draws[1:2])


def test_marginal_u_order_is_theirs():
    """u (N, T, L, d) flattened L outer, transitions inner: their unsqueeze_expand_flat_dim0 order."""
    parity = load_parity()
    chunks = [torch.randn(8, 5, 3, 2), torch.randn(1, 5, 3, 2)]
    u = parity.marginal_u(chunks + [torch.randn(16, 9, 2)], 9, 5, 3)
    valid = torch.ones(9, 5, dtype=torch.bool)
    flat = parity.their_u_order(u, valid)
    assert flat.shape == (3 * 45, 2)
    assert np.array_equal(flat[1 * 45 + 8 * 5 + 4], chunks[1][0, 4, 1].numpy())  # j = 1, trajectory 8, step 4
    valid[0, 3:] = False  # trajectory 0 ended after 3 steps: its later pairs are not theirs
    flat = parity.their_u_order(u, valid)
    assert flat.shape == (3 * 43, 2) and np.array_equal(flat[2 * 43 + 3], chunks[0][1, 0, 2].numpy())
