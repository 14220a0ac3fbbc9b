"""The grid runner (ablation.py): expansion, the resume rule, the composed figures, local runs."""

import json
import os
import shutil

import numpy as np
import pytest

import ablation
from grids import cells as G
from grids import figures, local, records
from conftest import run

TINY = ["--epochs", "1", "--seeds", "1", "--workers", "2",
        "--extra", "--num-trajectories 4 --eval-trajectories 16"]


def test_ibol_grid_is_figure_8():
    runs = G.ibol_grid((1,))
    assert len(runs) == 12 and {r.script for r in runs} == {"ibol.py"}
    cells = {(r.row, r.col): r.args for r in runs}
    assert cells[("lambda = 1.5", "beta = 0.225")] == ["--env", "PointEnv", "--beta", "0.225", "--lam", "1.5",
                                                       "--seed", "1"]
    assert cells[("no u (LSTM pi_s)", "beta = 0")][:5] == ["--env", "PointEnv", "--beta", "0.0", "--no-u"]
    assert {r.col for r in runs} == {"beta = 0.225", "beta = 0.00225", "beta = 0"}
    assert runs[0].command("d", 1)[-6:] == ["--epochs", "800", "--threads", "1", "--run-dir", "d"]


def test_baselines_grid_is_figure_9():
    runs = {r.name: r for r in G.baselines_grid((2,))}
    assert len(runs) == 11  # DIAYN and DADS x 4, VALOR x 3 (no automatic entropy for VPG)
    assert runs["dads_alpha10_s2"].args == ["--env", "PointEnv", "--alpha", "10.0", "--no-autotune", "--seed", "2"]
    assert runs["diayn_alpha0.1_s2"].args == ["--env", "PointEnv", "--alpha", "0.1", "--no-autotune", "--seed", "2"]
    assert runs["valor_alpha0.001_s2"].args == ["--env", "PointEnv", "--alpha", "0.001", "--seed", "2"]
    assert "--autotune" in runs["diayn_alpha-auto_s2"].args and "valor_alpha-auto_s2" not in runs
    assert runs["valor_alpha0.1_s2"].epochs == 2000 and runs["dads_alpha0.1_s2"].epochs == 500
    # --methods: one row's cells, the same cells as in the whole grid (so their records match it)
    valor = G.cells_of("baselines", (2,), methods=["VALOR"])
    assert [c.name for c in valor] == ["valor_alpha10_s2", "valor_alpha0.1_s2", "valor_alpha0.001_s2"]
    assert [c.args for c in valor] == [runs[c.name].args for c in valor]


def test_compare_and_coverage_grids():
    runs = G.compare_grid((1, 2, 3))
    assert len(runs) == 12 and {r.epochs for r in runs} == {G.COMPARE_EPOCHS}
    assert {r.group for r in runs} == {"IBOL", "DIAYN", "VALOR", "DADS"}
    cov = G.coverage_grid((1,))
    assert sorted((r.args[3], r.args[5]) for r in cov) == sorted(
        (rw, l) for rw in ("inner", "euclidean") for l in ("1", "10", "100"))


def test_init_grid_and_the_compare_grid_evaluate_for_learning_curves():
    runs = G.init_grid((1, 2))
    assert len(runs) == 6 and {r.epochs for r in runs} == {600}
    flags = {r.group: r.args[r.args.index("--init"):] for r in runs if r.name.endswith("_s1")}
    assert flags == {"torch init, shared u": ["--init", "torch", "--marginal-u", "shared", "--encoder-scale-layer", "output"],
                     "authors' init, shared u": ["--init", "authors", "--marginal-u", "shared"],
                     "authors' init, u per pair": ["--init", "authors", "--marginal-u", "pair"]}
    assert all(r.args[r.args.index("--eval-every") + 1] == "100" for r in runs)
    assert sorted(r.name for r in runs if r.name.endswith("_s1")) == ["ibol_authors_pair_s1", "ibol_authors_shared_s1",
                                                                      "ibol_torch_shared_s1"]
    compare = G.compare_grid((1,), epochs=300)
    assert all(r.args[r.args.index("--eval-every") + 1] == "30" for r in compare)


def fake_curve(d, points, seed):
    """curve.jsonl as metrics.evaluate_skills appends it: one line per evaluation."""
    with open(os.path.join(d, "curve.jsonl"), "w") as f:
        for epoch, mi in points:
            f.write(json.dumps({"epoch": epoch, "env_steps": epoch * 3200, "train_seconds": epoch * 0.1 + seed,
                                "low_bias_mi": mi + seed, "low_bias_chance": 0.01}) + "\n")


def test_curve_composer_averages_seeds_at_each_evaluation(tmp_path):
    runs = G.compare_grid((1, 2), epochs=20)
    for i, r in enumerate(runs):
        fake_run(tmp_path / r.name, epoch=20, seed=i)
        fake_curve(tmp_path / r.name, [(10, 1.0), (20, 1.5)], seed=int(r.name[-1]) - 1)  # seeds 1, 2: +0, +1
    with open(tmp_path / runs[0].name / "curve.jsonl", "a") as f:  # a resumed run repeats epoch 20: last wins
        f.write(json.dumps({"epoch": 20, "env_steps": 64000, "train_seconds": 2.0, "low_bias_mi": 1.7,
                            "low_bias_chance": 0.01}) + "\n")
    figures.compose("compare", runs, str(tmp_path))
    assert os.path.getsize(tmp_path / "compare_curves.png") > 10_000
    rows = (tmp_path / "compare_curves.md").read_text().splitlines()
    (row10,) = [r for r in rows if r.startswith("| 10 | 32000 |")]
    assert row10.split(" | ")[2] == "1.500 ± 0.500 (0.010), 0.0"  # IBOL: seeds at 1.0 and 2.0; 1.5 s = 0.0 min
    (row20,) = [r for r in rows if r.startswith("| 20 | 64000 |")]
    assert row20.split(" | ")[2].startswith("2.100 ± 0.400 (0.010)")  # 1.7 (the repeat) and 2.5


def fake_run(d, epoch, seed=0):
    """A run directory with the files the composers read (the low-bias block as metrics.evaluate_run writes it)."""
    os.makedirs(d)
    rng = np.random.default_rng(seed)
    z = rng.normal(size=(50, 2))
    np.savez(os.path.join(d, "eval_samples.npz"), z=z, s=z * 0.5, z_low=z, s_low=z * 0.5,
             s_low_range=np.array([[-5.05, 5.05], [-5.05, 5.05]]), z_fixed=z[:3],
             traces=np.cumsum(rng.normal(size=(3, 51, 2)) * 0.1, 1))
    with open(os.path.join(d, "metrics.json"), "w") as f:
        json.dump({"epoch": epoch, "low_bias": {"mi": 1.25, "sepin@1": 0.75, "wsepin": 0.5, "chance": {
            "mi": 0.03, "sepin@1": 0.02, "wsepin": 0.01}}, "coverage": 100 + seed, "coverage_random": 50}, f)


def test_resume_rule_skips_finished_and_moves_unfinished_aside(tmp_path):
    runs = G.compare_grid((1,), epochs=7)
    fake_run(tmp_path / runs[0].name, epoch=7)  # finished
    fake_run(tmp_path / runs[1].name, epoch=3)  # interrupted after an intermediate evaluation
    os.makedirs(tmp_path / runs[2].name)  # interrupted before any evaluation
    todo = local.pending(runs, str(tmp_path))
    assert [r.name for r in todo] == [r.name for r in runs[1:]]
    assert (tmp_path / runs[0].name / "metrics.json").exists()
    moved = sorted(p.name for p in tmp_path.iterdir() if ".interrupted-" in p.name)
    assert [m.split(".interrupted-")[0] for m in moved] == sorted([runs[1].name, runs[2].name])


def test_trace_composer_on_fabricated_runs(tmp_path):
    runs = G.ibol_grid((1,), epochs=5)
    for i, r in enumerate(runs[:5]):
        fake_run(tmp_path / r.name, epoch=5, seed=i)
    fake_curve(tmp_path / runs[0].name, [(2, 0.5), (120, 1.25)], seed=0)
    (tmp_path / runs[0].name / "provenance.json").write_text(json.dumps({"machine": {"cpu_capability": "AVX512"}}))
    path = figures.compose("ibol", runs, str(tmp_path))
    assert path.endswith("ibol_traces.png") and os.path.getsize(path) > 10_000
    rows = (tmp_path / "ibol_table.md").read_text().splitlines()
    std = np.load(tmp_path / runs[0].name / "eval_samples.npz")["s"].std(0)  # z * 0.5 of fake_run
    assert f"| lambda = 1.5 | beta = 0.225 | 1.250 (0.030) | 0.750 (0.020) | 0.500 (0.010) | " \
           f"({std[0]:.2f}, {std[1]:.2f}) | 2: 0.500, 120: 1.250 | 12 | AVX512 |" in rows  # 120 * 0.1 s
    assert rows[-11].endswith("|  | not recorded |")  # the next cell: no curve, no provenance.json
    assert sum("| not run |" in row for row in rows) == 7  # the 7 cells without a run


def test_compare_composer_table_has_mean_and_std_over_seeds(tmp_path):
    runs = G.compare_grid((1, 2), epochs=5)
    for i, r in enumerate(runs):
        fake_run(tmp_path / r.name, epoch=5, seed=i)
    figures.compose("compare", runs, str(tmp_path))
    table = (tmp_path / "compare_table.md").read_text()
    assert "| IBOL | 2 |" in table and "±" in table and (tmp_path / "compare_vs_bins.png").exists()
    pooled = json.loads((tmp_path / "compare_pooled.json").read_text())
    assert set(pooled) == {r.name for r in runs}


def test_interrupted_grid_reruns_only_the_unfinished_runs(tmp_path):
    out = tmp_path / "g"
    grid = ["compare", "--methods", "IBOL", "VALOR", *TINY, "--out", out]  # two runs: one finished, one not
    proc = run("ablation.py", *grid, cwd=tmp_path)
    assert "2 to run" in proc.stdout and "composed" in proc.stdout
    names = ["ibol_s1", "valor_s1"]
    assert all(local.is_finished(str(out / n), 1) for n in names)
    import torch

    assert json.loads((out / "ibol_s1" / "provenance.json").read_text())["machine"]["cpu_capability"] == \
        torch.backends.cpu.get_cpu_capability()  # the machine that finished the run, for its records
    before = {n: os.path.getmtime(out / n / "metrics.json") for n in names}
    os.remove(out / "valor_s1" / "metrics.json")  # as if killed before its evaluation
    proc = run("ablation.py", *grid, cwd=tmp_path)
    assert "1 already finished, 1 to run" in proc.stdout and "valor_s1: done" in proc.stdout
    assert all(os.path.getmtime(out / n / "metrics.json") == before[n] for n in names if n != "valor_s1")
    assert local.is_finished(str(out / "valor_s1"), 1)
    assert len(list(out.glob("valor_s1.interrupted-*"))) == 1


def test_an_interrupted_run_with_a_checkpoint_resumes_instead_of_moving_aside(tmp_path):
    import torch

    runs = G.compare_grid((1,), epochs=7)
    fake_run(tmp_path / runs[0].name, epoch=3)
    torch.save({"epoch": 5}, tmp_path / runs[0].name / "checkpoint.pt")
    todo = local.pending(runs[:1], str(tmp_path))
    assert todo[0].resume and (tmp_path / runs[0].name).exists()
    assert todo[0].command("d", 1) == ["ibol.py", "--resume", os.path.join("d", "checkpoint.pt"), "--epochs", "7"]


def test_the_mujoco_compare_grid_gives_every_method_the_same_env_steps():
    runs = G.compare_grid((1, 2), env="Ant")
    assert len(runs) == 8 and {r.epochs for r in runs} == {300}  # x 16 trajectories x 200 steps for all
    for r in runs:
        assert r.args[:6] == ["--env", "Ant", "--linearizer", "checkpoints/ant_linearizer.pt2", "--workers", "1"]
        assert r.args[r.args.index("--eval-every") + 1] == "150" and r.name.startswith("ant_")
    assert [r.col for r in runs[:4]] == ["IBOL", "DIAYN-L", "VALOR-L", "DADS-L"]
    costs = [r.cost for r in runs[:4]]  # the local runner starts the costliest first: DADS, DIAYN, VALOR, IBOL
    assert sorted(costs, reverse=True) == [costs[3], costs[1], costs[2], costs[0]]
    assert [r.group for r in G.compare_grid((1,), env="HalfCheetah", methods=["DADS", "IBOL"])] == ["DADS", "IBOL"]
    hopper = G.compare_grid((1,), env="Hopper")  # on the shipped Hopper linearizer
    assert [r.name for r in hopper] == ["hopper_ibol_s1", "hopper_diayn_s1", "hopper_valor_s1", "hopper_dads_s1"]
    assert {r.args[3] for r in hopper} == {"checkpoints/hopper_linearizer.pt2"}
    assert os.path.isfile(os.path.join(G.REPO, "checkpoints", "hopper_linearizer.pt2"))


def test_the_paper_settings_grid_is_the_compare_grid_with_paper_at_its_env_steps():
    """300 epochs x 64 trajectories (--paper) = the small grid's 1200 x 16: the same cells, names and
    linearizer, --paper last, evaluated every 75 epochs (0.96 M env steps, as the small grid's 300)."""
    small, (paper, env) = G.compare_grid((1, 2), env="Ant"), ablation.grid_cells(ablation.parse(["compare-paper"])[1])
    assert env == "Ant" and [c.name for c in paper] == [c.name for c in small] and {c.epochs for c in paper} == {300}
    for s, p in zip(small, paper):
        i = s.args.index("--eval-every")
        assert p.args == [*s.args[:i], "--eval-every", "75", *s.args[i + 2:], "--paper"] and p.col == s.col
    one = ["compare-paper", "--seeds", "3", "--methods", "IBOL", "--epochs", "50"]
    ibol, _ = ablation.grid_cells(ablation.parse(one)[1])
    assert [(c.name, c.epochs, c.args[c.args.index("--eval-every") + 1]) for c in ibol] == [("ant_ibol_s3", 50, "50")]


def test_the_settings_composer_puts_each_methods_two_settings_side_by_side(tmp_path, capsys):
    """Designed curves: IBOL at two seeds under both settings, DIAYN under one; the table's means, stds and
    chance levels are the exact values, and ablation.py --beside composes the same from the CLI."""
    def curve(folder, name, points):
        os.makedirs(tmp_path / folder / name)
        with open(tmp_path / folder / name / "curve.jsonl", "w") as f:
            for steps, mi, cells in points:
                f.write(json.dumps({"epoch": steps // 12800, "env_steps": steps, "low_bias_mi": mi,
                                    "low_bias_chance": 0.4, "visited_cells_1m": cells, "sepin1": 2.5,
                                    "sepin1_chance": 2.6, "wsepin": 2.4, "wsepin_chance": 2.5}) + "\n")
    curve("small", "ant_ibol_s1", [(960000, 0.7, 500), (1920000, 1.1, 800)])
    curve("small", "ant_ibol_s2", [(960000, 0.9, 600), (1920000, 1.3, 900)])
    curve("paper", "ant_ibol_s1", [(960000, 1.5, 1000)])
    curve("small", "ant_diayn_s1", [(960000, 1.2, 700)])
    cells = G.compare_paper_grid((1, 2), methods=["IBOL", "DIAYN"])
    settings = {"small preset": str(tmp_path / "small"), "--paper": str(tmp_path / "paper")}
    path = figures.compose_settings(cells, settings, str(tmp_path / "s.png"))
    rows = [r for r in open(path.replace(".png", ".md")).read().splitlines() if r.startswith("| IBOL") or
            r.startswith("| DIAYN")]
    same = "2.500 ± 0.000 (2.600) | 2.400 ± 0.000 (2.500) |"  # SEPIN@1 and WSEPIN: equal in both seeds
    assert rows == [
        "| IBOL | small preset | 0.96 M | 2 | 0.800 ± 0.100 (0.400) | 550 ± 50 | " + same,
        "| IBOL | small preset | 1.92 M | 2 | 1.200 ± 0.100 (0.400) | 850 ± 50 | " + same,
        "| IBOL | --paper | 0.96 M | 1 | 1.500 (0.400) | 1000 | 2.500 (2.600) | 2.400 (2.500) |",
        "| DIAYN-L | small preset | 0.96 M | 1 | 1.200 (0.400) | 700 | 2.500 (2.600) | 2.400 (2.500) |"]
    assert os.path.getsize(path) > 10_000
    for grid, folder, message in (("compare", "small", "is for the compare-paper grid"),
                                  ("compare-paper", "none", "no such folder")):
        with pytest.raises(SystemExit) as e:
            ablation.main([grid, "--beside", str(tmp_path / folder), "--compose-only"])
        err = capsys.readouterr().err.strip()
        assert e.value.code == 2 and len(err.splitlines()) == 1 and err.endswith(message), err


def test_returns_composer_stacks_each_methods_returns_by_the_angle_of_z(tmp_path):
    runs = G.compare_grid((1,), epochs=5, env="Ant")
    for i, r in enumerate(runs):
        fake_run(tmp_path / r.name, epoch=5, seed=i)
        with np.load(tmp_path / r.name / "eval_samples.npz") as f:
            data = dict(f)
        np.savez(tmp_path / r.name / "eval_samples.npz", **data, external_return=data["z"][:, 0] * (i + 1))
    path = figures.compose_returns(runs, str(tmp_path), str(tmp_path / "returns.png"))
    assert path and os.path.getsize(path) > 10_000
    assert figures.compose_returns(runs, str(tmp_path / "none"), str(tmp_path / "x.png")) is None


@pytest.mark.parametrize("args, message", [
    (["compare", "--env", "Humanoid"], "--env Humanoid: no shipped linearizer in checkpoints/"),
    (["compare", "--methods", "IBOL", "Nope"], "unknown method Nope"),
    (["ibol", "--env", "Ant"], "--env is for the compare, compare-paper, xyo, init, marginal-u grids"),
    (["downstream", "--tasks", "AntGoal", "HumanoidGoal"], "unknown task HumanoidGoal"),
    (["compare", "--tasks", "AntGoal"], "--tasks is for the downstream grid"),
    (["baselines", "--methods", "IBOL"], "the baselines grid has only the baselines: DIAYN, VALOR, DADS"),
    (["ibol", "--methods", "DIAYN"], "--methods is for the baselines, compare, compare-paper, xyo grids"),
])
def test_bad_compare_input_is_one_line(tmp_path, args, message):
    proc = run("ablation.py", *args, "--out", "o", cwd=tmp_path, check=False)
    assert proc.returncode == 2 and message in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_the_xyo_grid_is_figure_7():
    runs = G.xyo_grid((1,))
    assert [r.col for r in runs] == ["DIAYN-XYO", "VALOR-XYO", "DADS-XYO"]
    assert all(r.args[-1] == "--xyo" and "checkpoints/ant_linearizer.pt2" in r.args for r in runs)
    assert [r.name for r in runs] == ["ant_diayn_xyo_s1", "ant_valor_xyo_s1", "ant_dads_xyo_s1"]


def test_downstream_grid_pairs_each_seed_with_that_seeds_skills_and_composes_curves(tmp_path):
    runs = G.downstream_grid((1, 2), epochs=20, skills_from=str(tmp_path / "skills"))
    assert len(runs) == 2 * 3 * 6 and {r.epochs for r in runs} == {20}
    ibol = next(r for r in runs if r.name == "cheetahgoal_ibol_s2")
    assert ibol.needs == str(tmp_path / "skills" / "compare_HalfCheetah" / "halfcheetah_ibol_s2" / "skill_policy.pt2")
    assert ibol.args[ibol.args.index("--skills") + 1] == ibol.needs
    assert ibol.args[ibol.args.index("--linearizer") + 1] == "checkpoints/halfcheetah_linearizer.pt2"
    goal = next(r for r in runs if r.name == "antgoal_goal_s1")
    assert goal.needs is None and "--skills" not in goal.args and goal.args[-2:] == ["--controller", "goal"]
    rnd = next(r for r in runs if r.name == "antgoal_random_s1")
    assert "ant_ibol_s1" in rnd.needs and rnd.args[-2:] == ["--controller", "random"]
    for i, r in enumerate(runs):  # fabricated outputs: a rising return per controller
        d = tmp_path / "out" / r.name
        d.mkdir(parents=True)
        with open(d / "curve.jsonl", "w") as f:
            for e in (10, 20):
                f.write(json.dumps({"epoch": e, "env_steps": e * 2000, "return": -50 + e + i % 6,
                                    "final_distance": 50 - e}) + "\n")
        (d / "metrics.json").write_text(json.dumps({"epoch": 20, "smoothed_return": -40.0 + i % 6 + r.args.count("2"),
                                                    "smoothed_final_distance": 30.0, "smooth_epochs": 20}))
    path = figures.compose_downstream(runs, str(tmp_path / "out"), str(tmp_path / "down.png"))
    assert path and os.path.getsize(path) > 10_000
    table = (tmp_path / "down.md").read_text().splitlines()
    assert len(table) == 2 + 3 * 6 and "| AntGoal | IBOL | " in table[2] and "| 2 | 20 |" in table[2]
    assert figures.compose_downstream(runs, str(tmp_path / "none"), str(tmp_path / "x.png")) is None


def test_downstream_grid_leaves_out_runs_whose_skills_are_missing(tmp_path):
    proc = run("ablation.py", "downstream", "--seeds", "1", "--skills-from", "nowhere", "--dry-run", cwd=tmp_path)
    assert "left out 15 cells whose skills are missing" in proc.stdout
    assert [line.split()[3] for line in proc.stdout.splitlines()[1:]] == ["AntGoal", "AntMultiGoals", "CheetahGoal"]


def test_downstream_grid_runs_only_the_tasks_asked_for(tmp_path):
    proc = run("ablation.py", "downstream", "--seeds", "1", "2", "--tasks", "CheetahGoal", "--skills-from", "nowhere",
               "--dry-run", cwd=tmp_path)
    assert "left out 10 cells whose skills are missing" in proc.stdout
    commands = proc.stdout.splitlines()[1:]
    assert [c.split()[3] for c in commands] == ["CheetahGoal", "CheetahGoal"]  # the goal-space runs, seeds 1, 2


def fake_args(d, cell, threads=1, extra=()):
    """args.json as the cell's script writes it: the arguments it resolves from the cell's flags."""
    (d / "args.json").write_text(json.dumps({**records.resolved(cell, threads, extra), "run_dir": str(d)}))


def test_records_let_a_fresh_checkout_compose_and_rerun_only_the_missing_cell(tmp_path, monkeypatch):
    """--records DIR keeps each finished run's small record (tens of KB: no checkpoint, no TensorBoard, no
    low-bias samples) with what made it; another checkout that has the records and not the runs composes the
    same figure without running anything, and a cell whose record is missing, stale (made with other
    arguments than the cell resolves today) or unreadable is the only one left to run, each named."""
    monkeypatch.setattr(local.STOP, "install", lambda: None)
    runs = G.ibol_grid((1,), epochs=7)
    first, recs = tmp_path / "machine1", tmp_path / "records"
    for i, r in enumerate(runs):
        fake_run(first / r.name, epoch=7, seed=i)
        fake_curve(first / r.name, [(7, 1.0)], seed=i)
        fake_args(first / r.name, r)
        records.write_provenance(str(first / r.name), r, {"cpu_capability": "AVX2", "torch": "x"}, {})
        (first / r.name / "checkpoint.pt").write_bytes(b"x" * 100_000)  # never part of a record
    grid = ["ibol", "--epochs", "7", "--records", str(recs)]
    ablation.main([*grid, "--out", str(first), "--compose-only"])
    for r in runs:
        assert sorted(os.listdir(recs / r.name)) == ["args.json", "command.json", "curve.jsonl", "eval_samples.npz",
                                                     "metrics.json", "provenance.json"]
        assert sum(f.stat().st_size for f in (recs / r.name).iterdir()) < 20_000
        args = json.loads((recs / r.name / "args.json").read_text())
        assert args["run_dir"] == os.path.join("..", "..", "machine1", r.name)  # relative to the record
    prov = json.loads((recs / runs[0].name / "provenance.json").read_text())
    assert prov["machine"]["cpu_capability"] == "AVX2" and prov["script"] == "ibol.py" and "commit" in prov["code"]
    with np.load(recs / runs[0].name / "eval_samples.npz") as f:
        assert "z_low" not in f.files and f["traces"].dtype == np.float32
    fresh = tmp_path / "machine2"  # a fresh clone: the records, no runs
    assert ablation.main([*grid, "--out", str(fresh)]) == runs  # nothing to run: 12 from records
    assert "| 7: 1.000 | 1 | AVX2 |" in (fresh / "ibol_table.md").read_text()  # the kind that made the record
    assert (fresh / "ibol_traces.png").stat().st_size > 10_000
    for r in runs:
        np.testing.assert_allclose(np.load(fresh / r.name / "eval_samples.npz")["traces"],
                                   np.load(first / r.name / "eval_samples.npz")["traces"], rtol=1e-6)
    missing, changed, broken = runs[3].name, runs[5].name, runs[7].name
    import shutil

    shutil.rmtree(recs / missing)
    args = json.loads((recs / changed / "args.json").read_text())
    (recs / changed / "args.json").write_text(json.dumps({**args, "lr": 0.01}))  # made under another default
    (recs / broken / "metrics.json").write_text("{not json")
    third = tmp_path / "machine3"
    seen = records.sync(runs, str(third), str(recs), threads=1)
    assert (seen["missing"], seen["stale"], seen["unreadable"]) == ([missing], [changed], [broken])
    assert sorted(r.name for r in local.pending(runs, str(third))) == sorted([missing, changed, broken])
    # a run directory made with other arguments (here: a copy of a record made under another default) is
    # moved aside, with a line naming the field, and replaced by the matching record, never composed
    older = fresh / runs[6].name
    (older / "metrics.json").write_text(json.dumps({"epoch": 7, "low_bias_mi": -1.0}))  # finished, other figures
    args = json.loads((older / "args.json").read_text())
    (older / "args.json").write_text(json.dumps({**args, "marginal_u": "shared"}))
    records.sync(runs[6:7], str(fresh), str(recs), threads=1)
    assert [p.name.split(".stale-")[0] for p in fresh.glob("*.stale-*")] == [runs[6].name]
    assert (older / "metrics.json").read_bytes() == (recs / runs[6].name / "metrics.json").read_bytes()


def test_compose_only_says_what_it_did_with_the_records(tmp_path):
    """--compose-only with records made at another --epochs: one line says none matched and why, per record."""
    runs = G.ibol_grid((1,), epochs=7)[:1]
    d = tmp_path / "out" / runs[0].name
    fake_run(d, epoch=7)
    fake_args(d, runs[0])
    records.write_record(str(d), str(tmp_path / "records" / runs[0].name), {})
    proc = run("ablation.py", "ibol", "--records", tmp_path / "records", "--out", tmp_path / "o", "--compose-only",
               cwd=tmp_path)
    assert f"records {tmp_path / 'records'}: 0 of 12 cells match a record (finished), 1 stale" in proc.stdout
    assert f"{runs[0].name}: stale record (epochs is 7 in the record, 800 now; " in proc.stdout


def test_a_stale_input_file_is_named(tmp_path):
    """A record's input (the linearizer) is matched by content: another file at the same path makes it stale."""
    cell = G.compare_grid((1,), epochs=3, env="Ant", methods=["IBOL"])[0]
    d = tmp_path / "run"
    fake_run(d, epoch=3)
    fake_args(d, cell)
    lin = os.path.join(G.REPO, "checkpoints", "ant_linearizer.pt2")
    records.write_provenance(str(d), cell, records.machine(), records.inputs_of({"linearizer": lin}, G.REPO))
    assert records.differences(records.resolved(cell, 1), str(d)) == []
    prov = json.loads((d / "provenance.json").read_text())
    prov["inputs"]["linearizer"]["sha256"] = "0" * 64
    (d / "provenance.json").write_text(json.dumps(prov))
    (diff,) = records.differences(records.resolved(cell, 1), str(d))
    assert diff.startswith("linearizer checkpoints/ant_linearizer.pt2 has other content than the record's input")


def test_the_shipped_records_match_their_grids():
    """Every record in records/ has provenance.json and matches the cell its command.json resolves to today,
    but the four x10-placement cells made at ibol.py's old --eval-every (docs/ablation.md)."""
    from grids import migrate

    found, stale = migrate.main([os.path.join(G.REPO, "records"), "--check"])
    on_disk = [d for d, _, files in os.walk(os.path.join(G.REPO, "records")) if "command.json" in files]
    assert sorted(found) == sorted(on_disk) and len(found) >= 51  # 51 when the paper-settings grid began
    assert all(os.path.isfile(os.path.join(r, "provenance.json")) for r in found)
    assert all(not os.path.exists(os.path.join(r, "machine.json")) for r in found)
    assert sorted(os.path.basename(os.path.dirname(r)) for r in stale) == ["ibol_5000_x10output"] * 4
    assert all(d == ["eval_every is 800 in the record, 1000 now"] for d in stale.values())
    def strings(obj):  # every key and string value of a JSON document
        if isinstance(obj, dict):
            for k, v in obj.items():
                yield k
                yield from strings(v)
        elif isinstance(obj, list):
            for v in obj:
                yield from strings(v)
        elif isinstance(obj, str):
            yield obj
    texts = [t for r in found for f in ("args.json", "metrics.json", "provenance.json")
             for t in strings(json.load(open(os.path.join(r, f))))]
    assert not [t for t in texts if os.path.isabs(t)]  # every path relative: none of a machine's
    assert "note" not in texts  # no notes beside the facts about the run


def test_each_finished_run_leaves_its_record_before_the_next_run_starts(tmp_path, monkeypatch):
    """The record of a run is written when the run ends, not when the grid does, so a grid that loses its
    machine mid-way keeps (and can commit) every run it finished. A failed run leaves none."""
    runs = G.ibol_grid((1,), epochs=7)[:3]
    out, recs = tmp_path / "g", tmp_path / "records"
    os.makedirs(out)
    seen = []
    extra = ["--eval-every", "3"]

    def fake_one(run_, out_, threads, extra_):
        seen.append(sorted(os.listdir(recs)) if recs.exists() else [])
        if run_.name == runs[2].name:
            return run_.name, 1, 0.0  # a failed run
        fake_run(os.path.join(out_, run_.name), epoch=7)
        fake_curve(os.path.join(out_, run_.name), [(7, 1.0)], seed=0)
        fake_args(out / run_.name, run_, extra=extra)
        return run_.name, 0, 0.0

    def finished(cell, machine, inputs):
        records.write_provenance(str(out / cell.name), cell, machine, inputs)
        records.sync([cell], str(out), str(recs), 1, extra)

    monkeypatch.setattr(local, "run_one_local", fake_one)
    local.LocalExecutor(1).run(runs, str(out), 1, extra, finished)
    names = [r.name for r in sorted(runs, key=lambda r: -r.cost * r.epochs)]
    assert seen == [[], names[:1], sorted(names[:2])]  # each run started after the previous run's record
    assert sorted(os.listdir(recs)) == sorted(names[:2])
    assert json.loads((recs / names[0] / "command.json").read_text())["extra"] == extra


def test_the_marginal_u_grid_pairs_the_compare_grids_ibol_runs_with_u_per_pair(tmp_path):
    """IBOL alone on Ant, u shared (the small MuJoCo default: the compare grid's own IBOL runs, names
    and flags alike, so a compare grid at the same epochs takes them as finished) against u per pair; the
    curves carry the 1 m cells and the external return, each with its own table."""
    runs = G.marginal_u_grid((1, 2))
    compare = G.compare_grid((1, 2), epochs=1200, env="Ant", methods=["IBOL"])
    assert [(r.name, r.args) for r in runs[1::2]] == [(r.name, r.args) for r in compare]
    assert [r.name for r in runs[::2]] == ["ant_ibol_u-pair_s1", "ant_ibol_u-pair_s2"]
    assert all(r.args == c.args + ["--marginal-u", "pair"] for r, c in zip(runs[::2], compare))
    assert {r.epochs for r in runs} == {1200}
    assert all(r.args[r.args.index("--eval-every") + 1] == "150" for r in runs)  # 8 points to 3.84 M steps
    for i, r in enumerate(runs):
        seed = int(r.name[-1])
        fake_run(tmp_path / r.name, epoch=1200, seed=i)
        with open(tmp_path / r.name / "curve.jsonl", "w") as f:
            for epoch in (150, 300):
                f.write(json.dumps({"epoch": epoch, "env_steps": epoch * 3200, "train_seconds": 60.0 * seed,
                                    "low_bias_mi": 1.0 + i, "low_bias_chance": 0.4,
                                    "visited_cells_1m": 100 * seed + epoch, "external_return": -10.0 * i}) + "\n")
    assert figures.compose("marginal-u", runs, str(tmp_path)).endswith("marginal-u_curves.png")
    assert (tmp_path / "marginal-u_traces.png").exists()
    text = (tmp_path / "marginal-u_curves.md").read_text()
    assert "| 150 | 480000 | 2.000 ± 1.000 (0.400), 1.5 | 3.000 ± 1.000 (0.400), 1.5 |" in text  # runs 0, 2 | 1, 3
    cells = text[text.index("1 m x 1 m cells"):]
    assert "| 300 | 960000 | 450 ± 50 | 450 ± 50 |" in cells  # seeds 1, 2: 400, 500
    assert "| 150 | 480000 | -10.0 ± 10.0 | -20.0 ± 10.0 |" in text[text.index("External return"):]


def test_ray_without_ray_installed_is_one_line(tmp_path):
    """--ray where Ray is not installed: one line that says what to install, nothing run, nothing written."""
    code = ("import sys; sys.modules['ray'] = None; sys.argv = ['ablation.py', 'ibol', '--ray', 'auto', '--out', 'o']; "
            f"sys.path.insert(0, {G.REPO!r}); import runpy; runpy.run_path({os.path.join(G.REPO, 'ablation.py')!r}, "
            "run_name='__main__')")
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stderr.strip() == (
        "ablation.py: error: --ray needs Ray, which is not installed: pip install -r requirements-cluster.txt")
    assert not (tmp_path / "o").exists()


def test_a_downstream_cell_leaves_a_record_without_samples_and_with_relative_paths(tmp_path):
    """A downstream run has no eval_samples.npz: its record keeps metrics.json and curve.jsonl, matches, and
    names its skill file relative to the record, with the file's hash."""
    skills = tmp_path / "sk" / "compare_Ant" / "ant_ibol_s1" / "skill_policy.pt2"
    skills.parent.mkdir(parents=True)
    skills.write_bytes(open(os.path.join(G.REPO, "checkpoints", "ant_ibol_skill_policy.pt2"), "rb").read())
    (cell,) = [c for c in G.downstream_grid((1,), epochs=3, skills_from=str(tmp_path / "sk"))
               if c.name == "antgoal_ibol_s1"]
    d = tmp_path / "out" / cell.name
    d.mkdir(parents=True)
    fake_args(d, cell)
    (d / "metrics.json").write_text(json.dumps({"epoch": 3, "smoothed_return": -1.0, "skills": str(skills)}))
    (d / "curve.jsonl").write_text(json.dumps({"epoch": 3, "env_steps": 6000, "return": -1.0}) + "\n")
    args = json.loads((d / "args.json").read_text())
    records.write_provenance(str(d), cell, records.machine(), records.inputs_of(args, G.REPO))
    seen = records.sync([cell], str(tmp_path / "out"), str(tmp_path / "records"), threads=1)
    rec = tmp_path / "records" / cell.name
    assert seen["written"] == [cell.name] and not (rec / "eval_samples.npz").exists()
    assert json.loads((rec / "metrics.json").read_text())["skills"] == os.path.join(
        "..", "..", "sk", "compare_Ant", "ant_ibol_s1", "skill_policy.pt2")
    prov = json.loads((rec / "provenance.json").read_text())
    assert prov["inputs"]["skills"]["sha256"] == records.sha256(str(skills))
    assert records.sync([cell], str(tmp_path / "fresh"), str(tmp_path / "records"), threads=1)["matched"] == [cell.name]


def test_coverage_composer_boxes_every_setting_with_random_actions_beside_it(tmp_path, capsys):
    runs = G.coverage_grid((1, 2))
    for r in runs[:2] + runs[6:7]:  # seed 1's inner l = 1 and l = 10, seed 2's inner l = 1
        seed = int(r.args[r.args.index("--seed") + 1])
        fake_run(tmp_path / r.name, epoch=800, seed=seed if r.args[5] == "1" else 10 * seed)
    (tmp_path / runs[0].name / "provenance.json").write_text(json.dumps({"machine": {"cpu_capability": "AVX2"}}))
    path = figures.compose("coverage", runs, str(tmp_path))
    assert path.endswith("coverage_coverage.png") and os.path.getsize(path) > 10_000
    rows = (tmp_path / "coverage_coverage.md").read_text().splitlines()
    # fake_run: coverage 100 + seed, random actions 50; seed 1 at l = 1 is the one with a provenance.json
    assert "| inner | 1 | 2 | s1: 101, s2: 102 | 101.5 ± 0.5 | 50, 50 | 2.03 | AVX2, not recorded |" in rows
    assert "| inner | 10 | 1 | s1: 110 | 110.0 ± 0.0 | 50 | 2.20 | not recorded |" in rows
    assert sum("| not run |" in row for row in rows) == 4  # inner l = 100 and the three Euclidean settings
    assert "| inner | 10 | 1 | s1: 110 |" in capsys.readouterr().out


def test_migrate_fills_an_argument_added_after_the_run_from_older_args(tmp_path, capsys):
    """A record made before linearizer_sac.py had --goal-scale: migrate writes in the value its code had in
    effect (OLDER_ARGS: normalized), and the record matches its cell again; --check changes nothing."""
    from grids import migrate

    rec = tmp_path / "coverage" / "lin_inner_l1_s1"
    shutil.copytree(os.path.join(G.REPO, "records", "coverage", "lin_inner_l1_s1"), rec)
    args = json.loads((rec / "args.json").read_text())
    del args["goal_scale"]
    (rec / "args.json").write_text(json.dumps(args))
    _, stale = migrate.main([str(tmp_path), "--check"])
    assert stale == {} and "goal_scale" not in json.loads((rec / "args.json").read_text())
    assert "goal_scale filled from linearizer_sac.py's OLDER_ARGS: 1" in capsys.readouterr().out
    _, stale = migrate.main([str(tmp_path)])
    assert stale == {} and json.loads((rec / "args.json").read_text())["goal_scale"] == "normalized"


def test_a_ray_cell_sends_its_provenance_with_its_last_files(tmp_path, monkeypatch):
    """The launcher killed after a Ray cell's last files reached its output folder but before it saw the
    task's result: the run already holds provenance.json (the task sends it with those files, the store
    writes it before metrics.json), so the next command's record says what made it. The task runs here
    against the store, with Ray's calls made directly."""
    from types import SimpleNamespace

    from grids import cluster

    class Handle:  # an actor's method or a remote function: .remote(...) runs it at once
        def __init__(self, f):
            self.remote = f

    store = cluster._Store(str(tmp_path / "out"), records.code_version())
    handles = SimpleNamespace(**{k: Handle(getattr(store, k)) for k in ("claim", "put", "stop", "stopping")})
    uploads = []  # (the epoch of each upload's metrics.json or None, whether provenance came with it)

    def put(name, attempt, files, log=b"", made=None):
        uploads.append((json.loads(files["metrics.json"])["epoch"] if "metrics.json" in files else None, made))
        return store.put(name, attempt, files, log, made)
    handles.put = Handle(put)
    monkeypatch.setattr(cluster, "POLL", 0.001)  # many looks: checkpoints go up as they are written
    node = SimpleNamespace(get_node_id=lambda: "f" * 56)
    monkeypatch.setattr(cluster, "ray", SimpleNamespace(get=lambda x: x, get_runtime_context=lambda: node))
    monkeypatch.setattr(cluster.tempfile, "tempdir", str(tmp_path / "node"))
    monkeypatch.chdir(G.REPO)  # a Ray worker's working directory: the shipped repo
    (cell,) = G.ibol_grid((1,), epochs=2)[:1]
    extra = ["--num-trajectories", "4", "--num-u-samples", "8", "--num-z-samples", "2", "--eval-trajectories", "16"]
    r = cluster._run_cell(cell, 1, extra, handles, {}, str(tmp_path / "out"))
    assert r["rc"] == 0 and r["machine"] == records.machine()
    run_dir = tmp_path / "out" / cell.name
    prov = json.loads((run_dir / "provenance.json").read_text())
    assert {k: prov[k] for k in ("script", "inputs", "machine", "code")} == {
        "script": "ibol.py", "inputs": {}, "machine": records.machine(), "code": records.code_version()}
    assert (run_dir / "provenance.json").stat().st_mtime_ns <= (run_dir / "metrics.json").stat().st_mtime_ns
    assert [made is not None for epoch, made in uploads if epoch == cell.epochs] == [True]  # only the last upload
    # the launcher never called finished(): the next command's sync writes the record from the folder
    cell.resume = False
    seen = records.sync([cell], str(tmp_path / "out"), str(tmp_path / "records"), 1, tuple(extra))
    assert seen["written"] == [cell.name]
    assert json.loads((tmp_path / "records" / cell.name / "provenance.json").read_text()) == prov


def test_the_last_epochs_metrics_go_up_only_with_the_final_upload(tmp_path):
    """A Ray task uploads its run's changed files at each new checkpoint; the last epoch's metrics.json (it
    marks the run finished) waits for the final upload, which carries the provenance, even when a checkpoint
    written after it is uploaded first."""
    from grids import cluster

    (tmp_path / "metrics.json").write_text(json.dumps({"epoch": 3}))
    (tmp_path / "checkpoint.pt").write_bytes(b"3")
    w = cluster.Watcher(str(tmp_path), str(tmp_path / "log"), epochs=4)
    assert sorted(w.changed(False)) == ["checkpoint.pt", "metrics.json"]  # an earlier epoch's: at once
    (tmp_path / "metrics.json").write_text(json.dumps({"epoch": 4}))
    (tmp_path / "checkpoint.pt").write_bytes(b"44")
    assert sorted(w.changed(False)) == ["checkpoint.pt"]
    assert sorted(w.changed(False)) == []
    (tmp_path / "metrics.json").write_text("{\"epo")  # being written
    assert sorted(w.changed(False)) == []
    (tmp_path / "metrics.json").write_text(json.dumps({"epoch": 4}))
    assert sorted(w.changed(True)) == ["metrics.json"]
