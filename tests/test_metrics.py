"""Exact cases of the plug-in metrics (reference/baselines_and_metrics_notes.md section 6.5)."""
import math

import numpy as np
import pytest

import metrics as M
from grids import records
from conftest import run

K = 8
LOG_K = math.log(K)
R1 = [(-0.5, K - 0.5)]  # K bins whose centres are the integers 0..K-1
R2 = R1 * 2


def grid(repeats=5):
    i, j = np.meshgrid(np.arange(K), np.arange(K), indexing="ij")
    return np.repeat(i.ravel(), repeats), np.repeat(j.ravel(), repeats)


def col(*xs):
    return np.stack(xs, 1).astype(float)


def test_quantize_edges_and_clipping():
    q = M.quantize(np.array([[-1.0], [0.0], [0.49], [0.5], [1.0], [2.0]]), [(0.0, 1.0)], 2)
    assert q.ravel().tolist() == [0, 0, 0, 1, 1, 1]  # outside -> end bins, hi -> last bin
    assert M.quantize(np.ones((3, 1)), [(1.0, 1.0)], 32).ravel().tolist() == [0, 0, 0]


def test_independence_on_full_grid_is_exactly_zero():
    i, j = grid()
    assert M.skill_metrics(col(i), col(j), R1, R1, K)["mi"] == pytest.approx(0.0, abs=1e-12)
    r = M.skill_metrics(col(i, j), col(j), R2, R1, K)  # S depends on Z_2 only
    assert r["mi_per_dim"][0] == pytest.approx(0.0, abs=1e-12)


def test_random_independent_draws_are_near_zero():
    rng = np.random.default_rng(0)
    z, s = rng.integers(0, K, (2000, 1)), rng.integers(0, K, (2000, 1))
    assert 0 < M.skill_metrics(z, s, R1, R1, K)["mi"] < 0.03


def test_identity_gives_entropy_of_z():
    i, j = grid()
    z = col(i, j)
    r = M.skill_metrics(z, z, R2, R2, K)
    assert r["mi"] == pytest.approx(M.entropy(M.joint_symbol(M.quantize(z, R2, K), K)), abs=1e-12)
    assert r["mi"] == pytest.approx(2 * LOG_K, abs=1e-12)
    # continuous data: S = aZ + b with per-variable min-max edges bins exactly like Z
    zc = np.random.default_rng(1).normal(size=(2000, 2))
    rc = M.skill_metrics(zc, 3 * zc + 1, M.minmax_range(zc), M.minmax_range(3 * zc + 1), 32)
    assert rc["mi"] == pytest.approx(M.entropy(M.joint_symbol(M.quantize(zc, M.minmax_range(zc), 32), 32)))


def test_disentangled():
    i, j = grid()
    r = M.skill_metrics(col(i, j), col(i, j), R2, R2, K)
    assert r["mi_per_dim"] == pytest.approx([LOG_K, LOG_K])
    assert r["sepin"] == pytest.approx([LOG_K, LOG_K])
    for k in ("sepin@1", "sepin@2", "wsepin"):
        assert r[k] == pytest.approx(LOG_K)


def test_one_active_latent():
    i, j = grid()
    r = M.skill_metrics(col(i, j), col(i, 0 * i), R2, R2, K)
    assert r["sepin"] == pytest.approx([LOG_K, 0.0], abs=1e-12)
    assert r["sepin@1"] == pytest.approx(LOG_K)
    assert r["sepin@2"] == pytest.approx(LOG_K / 2)
    assert r["wsepin"] == pytest.approx(LOG_K)  # rho = (1, 0)


def test_xor_synergy():
    i, j = grid()
    r = M.skill_metrics(col(i, j), col((i + j) % K), R2, R1, K)
    assert r["mi_per_dim"] == pytest.approx([0.0, 0.0], abs=1e-12)
    assert r["mi"] == pytest.approx(LOG_K)
    assert r["sepin"] == pytest.approx([LOG_K, LOG_K])
    assert math.isnan(r["wsepin"])  # 0/0: undefined, reported as NaN


def test_redundant_latents():
    i = np.repeat(np.arange(K), 40)
    r = M.skill_metrics(col(i, i), col(i), R2, R1, K)
    assert r["mi_per_dim"] == pytest.approx([LOG_K, LOG_K])
    assert r["sepin@1"] == pytest.approx(0.0, abs=1e-12)
    assert r["wsepin"] == pytest.approx(0.0, abs=1e-12)


def test_constant_inputs():
    i, j = grid()
    r = M.skill_metrics(col(i, j), np.zeros((len(i), 2)), R2, R2, K)
    assert r["mi"] == 0 and r["sepin@1"] == 0 and r["sepin@2"] == 0 and math.isnan(r["wsepin"])
    r = M.skill_metrics(col(i, 0 * i), col(i, j), R2, R2, K)  # Z_2 constant
    assert r["sepin"][1] == 0 and r["mi_per_dim"][1] == 0 and r["wsepin"] == pytest.approx(LOG_K)


def test_coverage():
    rng = [(0.0, 32.0), (0.0, 32.0)]
    assert M.coverage(np.full((50, 2), 3.3), rng) == 1
    centres = np.stack(np.meshgrid(np.arange(32) + 0.5, np.arange(32) + 0.5), -1).reshape(-1, 2)
    assert M.coverage(centres, rng) == 1024
    assert M.coverage(np.array([[32.0, 32.0]]), rng) == 1  # the upper edge lands in the last bin
    assert M.coverage(np.array([[40.0, 1.0], [-1.0, 1.0]]), rng) == 0  # outside: not counted
    assert M.coverage(np.array([[0.5], [1.5], [1.6]]), [(0.0, 32.0)]) == 2  # 1-d


def test_permutation_baseline_matches_estimate_on_independent_data():
    """Characterisation: at N = 2000, B = 32, 2-d/2-d the plug-in estimate of independent data is far
    from 0 (the bias the chance level exposes), and the chance level matches it."""
    rng = np.random.default_rng(0)
    z, s = rng.normal(size=(2000, 2)), rng.normal(size=(2000, 2))
    rz, rs = M.minmax_range(z), M.minmax_range(s)
    est, chance = M.skill_metrics(z, s, rz, rs)["mi"], M.permutation_baseline(z, s, rz, rs)["mi"]
    assert 3.0 < est < 5.5 and abs(est - chance) < 0.1


def test_low_bias_fixed_ranges_see_scale():
    """Min-max bins score a 1 cm skill spread like a 1 m one; fixed ranges do not."""
    rng = np.random.default_rng(0)
    z = rng.normal(size=(20000, 2))
    fixed_s, fixed_z = [(-5.05, 5.05)] * 2, [M.Z_FIXED_RANGE] * 2
    small, large = 0.01 * z + 0.6, 1.0 * z  # the small cloud sits inside one fixed bin, [0, 1.26]
    minmax = [M.skill_metrics(z, s, M.minmax_range(z), M.minmax_range(s), 8)["mi"] for s in (small, large)]
    assert minmax[0] == pytest.approx(minmax[1])
    fixed = [M.skill_metrics(z, s, fixed_z, fixed_s, 8)["mi"] for s in (small, large)]
    assert fixed[0] == 0.0 and fixed[1] > 1.0
    # with an even B there is a bin edge at 0: a centimetre cloud around the origin still splits into
    # quadrants and scores log 4 (what untrained policies partly score on this figure)
    at_origin = M.skill_metrics(z, 0.01 * z, fixed_z, fixed_s, 8)["mi"]
    assert at_origin == pytest.approx(math.log(4), abs=0.01)


def fake_run(path, scale, seed, offset=0.0):
    rng = np.random.default_rng(seed)
    z, z_low = rng.normal(size=(2000, 2)), rng.normal(size=(20000, 2))
    path.mkdir()
    np.savez(path / "eval_samples.npz", z=z, s=scale * z + offset, z_low=z_low, s_low=scale * z_low + offset,
             s_low_range=np.array([[-5.05, 5.05]] * 2))


def test_cli_table_and_bin_figure(tmp_path):
    fake_run(tmp_path / "spread", 1.0, 0)
    fake_run(tmp_path / "tiny", 0.01, 1, offset=0.6)
    out = run("metrics.py", "spread", "tiny", "--out", "fig.png", "--json", "m.json", cwd=tmp_path).stdout
    rows = {line.split()[0]: [float(v) for v in line.split()[1:]] for line in out.splitlines()
            if line.split() and line.split()[0] in ("spread", "tiny")}
    # columns: I, chance, SEPIN@1, chance, WSEPIN, chance, low-bias I, chance
    assert rows["spread"][0] > rows["spread"][1] + 1  # far above its chance level
    assert rows["spread"][6] > 2.0 and rows["tiny"][6] < 0.01  # the fixed-range figure sees the scale
    assert (tmp_path / "fig.png").stat().st_size > 10_000 and (tmp_path / "m.json").exists()


def test_runs_are_coloured_by_method_and_styled_by_seed():
    """A figure that mixes methods and seeds gives a method one colour (the paper's convention) and a
    seed one line style and marker, whatever the order of the runs; a name without _sN is a method alone."""
    names = ["ant_ibol_s1", "ant_diayn_s2", "ant_ibol_s2", "ant_diayn_s1", "goal"]
    assert [M.method_and_seed(n) for n in names] == [("ant_ibol", 1), ("ant_diayn", 2), ("ant_ibol", 2),
                                                    ("ant_diayn", 1), ("goal", None)]
    assert M.run_styles(names) == [("C0", "-", "o"), ("C1", "--", "s"), ("C0", "--", "s"), ("C1", "-", "o"),
                                   ("C2", "-", "o")]


def test_the_bin_sweep_of_two_methods_on_two_seeds_colours_by_method(tmp_path):
    """The composed figure itself (fabricated runs): one colour per method, one line style per seed, each
    run's chance level dotted in its colour."""
    for k, name in enumerate(["ibol_s1", "ibol_s2", "diayn_s1", "diayn_s2"]):
        fake_run(tmp_path / name, 1.0 if "ibol" in name else 0.3, k)
    names = ["ibol_s1", "ibol_s2", "diayn_s1", "diayn_s2"]
    samples = [M._load_samples(str(tmp_path / n)) for n in names]
    ranges = (M.minmax_range(*[x["z"] for x in samples]), M.minmax_range(*[x["s"] for x in samples]))
    lines = M._plot_bin_sweep(names, samples, ranges, str(tmp_path / "fig.png"))
    drawn = [ln for ln in lines if not ln[0].startswith("_")]  # the runs; the chance lines are unlabelled
    assert drawn == [("ibol_s1", "C0", "-", "o"), ("ibol_s2", "C0", "--", "s"), ("diayn_s1", "C1", "-", "o"),
                     ("diayn_s2", "C1", "--", "s")]
    chance = [ln for ln in lines if ln[0].startswith("_")]
    assert [(c, st) for _, c, st, _ in chance] == [("C0", ":"), ("C0", ":"), ("C1", ":"), ("C1", ":")]
    assert (tmp_path / "fig.png").stat().st_size > 10_000


def test_the_cli_pools_a_mujoco_record_as_its_run_and_refuses_a_pointenv_record(tmp_path):
    """A record (grids/records.py write_record) keeps no low-bias samples: on MuJoCo (min-max ranges) they are the prior
    samples themselves, so the CLI gives the run's own figures; a PointEnv record is one clear line."""
    import json

    fake_run(tmp_path / "run", 0.5, 0)
    z, s = (np.load(tmp_path / "run" / "eval_samples.npz")[k] for k in ("z", "s"))
    np.savez(tmp_path / "run" / "eval_samples.npz", z=z, s=s, z_low=z, s_low=s, s_low_range=M.minmax_range(s),
             traces=np.zeros((3, 5, 2)), z_fixed=np.zeros((3, 2)))
    for ranges in ("min-max of S_T", "fixed"):
        (tmp_path / "run" / "metrics.json").write_text(json.dumps({"epoch": 1, "low_bias_ranges": ranges}))
        records.write_record(str(tmp_path / "run"), str(tmp_path / ranges))
    assert "z_low" not in np.load(tmp_path / "min-max of S_T" / "eval_samples.npz").files
    full, record = M._load_samples(str(tmp_path / "run")), M._load_samples(str(tmp_path / "min-max of S_T"))
    assert all(np.allclose(full[k], record[k], rtol=1e-6) for k in full)
    with pytest.raises(SystemExit, match="fixed ranges"):
        M._load_samples(str(tmp_path / "fixed"))
    # the compare grid composes records through the CLI, --json included (the record's ranges are float32)
    table = tmp_path / "table.json"
    M.main([str(tmp_path / "min-max of S_T"), str(tmp_path / "run"), "--out", str(tmp_path / "bins.png"),
            "--json", str(table)])
    both = json.loads(table.read_text())
    assert both["min-max of S_T"]["low_bias"]["mi"] == pytest.approx(both["run"]["low_bias"]["mi"], abs=1e-9)


def test_cli_missing_samples_is_a_clear_error(tmp_path):
    proc = run("metrics.py", "nowhere", cwd=tmp_path, check=False)
    assert proc.returncode != 0 and "cannot read" in proc.stderr and "Traceback" not in proc.stderr


def test_entropy_is_scipys_bit_for_bit():
    """metrics.entropy stands in for scipy.stats.entropy of the counts (most of metrics.py's import time):
    the same float64 value, to the last bit, on designed and random samples."""
    from scipy.stats import entropy as scipy_entropy

    assert M.entropy(np.zeros(7, dtype=np.int64)) == 0.0
    assert M.entropy(np.arange(8)) == pytest.approx(math.log(8), abs=1e-15)
    rng = np.random.default_rng(0)
    for i in range(300):
        n, k = int(rng.integers(1, 20000)), int(rng.integers(1, 5000))
        sym = rng.integers(0, k, size=n) if i % 2 else (rng.standard_normal(n) * k).astype(np.int64)
        assert M.entropy(sym) == float(scipy_entropy(np.unique(sym, return_counts=True)[1])), i
