"""downstream.py (appendix I.5): the task rules on hand-made states, the task env, the meta rollout's inputs,
the CLI end to end with resume, copy-alone and bad input."""

import json
import shutil

import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import downstream as D
from conftest import REPO, run


def test_ant_goal_pays_only_at_step_200():
    task = D.GoalTask("AntGoal")
    rng = np.random.default_rng(0)
    goals = task.reset(1000, rng)
    assert goals.shape == (1000, 2) and goals.min() >= -50 and goals.max() <= 50 and goals.max() > 45
    loc = np.array([[3.0, 4.0]])
    for t in (10, 50, 100, 190, 199):
        r, g = task.step(t, loc, np.zeros((1, 2)), rng)
        assert r.tolist() == [0.0] and g.tolist() == [[0.0, 0.0]]
    r, g = task.step(200, loc, np.zeros((1, 2)), rng)
    assert r.tolist() == [-5.0] and g.tolist() == [[0.0, 0.0]]  # -||xy - w||, the goal stays


def test_ant_multi_goals_pays_every_50_steps_and_draws_the_next_goal_around_the_position():
    task = D.GoalTask("AntMultiGoals")
    rng = np.random.default_rng(0)
    first = task.reset(2000, rng)
    assert np.abs(first).max() <= 15 and np.abs(first).max() > 14
    loc = np.tile([[100.0, -40.0]], (2000, 1))
    goals = np.tile([[97.0, -36.0]], (2000, 1))
    r, g = task.step(30, loc, goals, rng)
    assert (r == 0).all() and (g == goals).all()
    r, g = task.step(50, loc, goals, rng)
    assert np.allclose(r, -5.0)
    d = g - loc  # the new goal: uniform within +-15 of the position it was drawn at
    assert np.abs(d).max() <= 15 and np.abs(d).max() > 14 and abs(d.mean()) < 1


def test_cheetah_goal_is_one_dimensional_and_pays_at_step_200():
    task = D.GoalTask("CheetahGoal")
    rng = np.random.default_rng(0)
    goals = task.reset(1000, rng)
    assert goals.shape == (1000, 1) and np.abs(goals).max() <= 60 and np.abs(goals).max() > 55
    assert task.step(150, np.array([[1.0]]), np.array([[4.0]]), rng)[0].tolist() == [0.0]
    assert task.step(200, np.array([[1.0]]), np.array([[4.0]]), rng)[0].tolist() == [-3.0]


def test_task_env_passes_the_checker_and_appends_the_goal():
    env = D.TaskEnv("AntMultiGoals")
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=3)
    assert obs.shape == (31,) and (obs[-2:] == env.goal).all()
    rewards = []
    for t in range(1, 201):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        rewards.append(r)
        if t == 50:
            assert r == pytest.approx(-np.linalg.norm(obs[:2] - first)) and np.abs(obs[-2:] - obs[:2]).max() <= 15
        first = obs[-2:].copy()
    assert trunc and [t + 1 for t, r in enumerate(rewards) if r != 0] == [50, 100, 150, 200]
    with pytest.raises(ValueError, match="unknown task"):
        D.TaskEnv("CheetahImitation")


class FakeBatch:
    """A LinearizedBatch stand-in: 29-d states whose x-y move by the goal, 20 macro steps of 10."""
    horizon, macro_step, loc_dims = 20, 10, (0, 1)

    def reset(self, n):
        self.s = np.zeros((n, 29), np.float32)
        return self.s.copy()

    def step(self, goals):
        self.s[:, :2] += goals[:, :2]
        return self.s.copy()


@pytest.mark.parametrize("task, meta_steps", [("AntGoal", 1), ("AntMultiGoals", 4)])
def test_the_task_features_never_reach_the_skill_policy(task, meta_steps):
    seen = []

    def skills(obs, z):  # records what the skill policy is given
        seen.append(obs.clone())
        return torch.ones(len(obs), 2) * z[:, :1]

    args = D.resolve_args(D.Args(task=task, trajectories=3, hidden=8, skills="unused"))
    nets = {"pi": D.TanhGaussian(31, 2, 8)}
    batch, ret, dist = D.collect(args, FakeBatch(), D.GoalTask(task), nets, skills, 2, np.random.default_rng(0))
    assert len(seen) == 20 and all(o.shape == (3, 29) for o in seen)  # one call per macro step, 29-d states
    assert batch["obs"].shape == (3 * meta_steps, 31) and batch["done"].sum() == 3  # one terminal per episode
    assert torch.allclose(batch["rew"].view(meta_steps, 3).sum(0), torch.as_tensor(ret, dtype=torch.float32))
    assert np.allclose(dist, -ret / meta_steps)  # the mean paid distance


def test_meta_observation_appends_the_goal_or_its_offset_from_the_position():
    task = D.GoalTask("AntMultiGoals")  # goal scale 15
    obs = np.zeros((1, 29), np.float32)
    obs[0, :3] = [3.0, -6.0, 0.5]
    goals = np.array([[12.0, 9.0]])
    o = D.meta_obs(obs, goals, task).numpy()[0]
    assert o.shape == (31,) and o[:3] == pytest.approx([0.2, -0.4, 0.5]) and o[29:] == pytest.approx([0.8, 0.6])
    r = D.meta_obs(obs, goals, task, relative=True).numpy()[0]
    assert r[:29] == pytest.approx(o[:29]) and r[29:] == pytest.approx([0.6, 1.0])  # (12 - 3, 9 + 6) / 15


def test_the_replay_buffer_keeps_the_last_transitions_in_order():
    batch = lambda a, b: {"obs": torch.arange(a, b).float().view(-1, 1), "rew": torch.arange(a, b).float()}
    buf = D.remember(None, batch(0, 6), 4)  # the first batch alone is already cut to the size
    assert buf["obs"].view(-1).tolist() == [2, 3, 4, 5]
    buf = D.remember(buf, batch(6, 9), 4)
    assert buf["obs"].view(-1).tolist() == [5, 6, 7, 8] and buf["rew"].tolist() == [5, 6, 7, 8]
    small, paper = D.resolve_args(D.Args(skills="x")), D.resolve_args(D.Args(skills="x", paper=True))
    assert (small.buffer, small.minibatch, small.alpha, small.grad_steps) == (1000, 256, 0.1, 16)
    assert (paper.buffer, paper.minibatch, paper.alpha, paper.grad_steps, paper.epochs) == (0, 0, 0.01, 4, 5001)
    multi = [D.resolve_args(D.Args(skills="x", task="AntMultiGoals", **kw)) for kw in ({}, {"paper": True}, {"buffer": 7})]
    assert [m.buffer for m in multi] == [10_000, 0, 7]  # AntMultiGoals' small default keeps 250 epochs


def test_cli_end_to_end_reaches_every_optimizer_step_and_resumes_bit_exact(tiny_linearizer, tiny_skills, tmp_path):
    lin, skills = str(tiny_linearizer / "linearizer.pt2"), str(tiny_skills)
    tiny = ["--task", "AntMultiGoals", "--skills", skills, "--linearizer", lin, "--trajectories", "2",
            "--hidden", "16", "--workers", "1", "--log-every", "1", "--checkpoint-every", "2"]
    run("downstream.py", *tiny, "--epochs", "2", "--run-dir", "a", cwd=tmp_path)
    m = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert m["epoch"] == 2 and m["env_steps"] == 2 * 2 * 200 and m["smooth_epochs"] == 2
    assert m["smoothed_return"] == pytest.approx(-4 * m["smoothed_final_distance"])
    ckpt = torch.load(tmp_path / "a" / "checkpoint.pt", weights_only=True)
    for opt in ("pi", "q"):  # 2 epochs x 16 full-batch steps (the small preset) of each optimizer
        assert {int(s["step"]) for s in ckpt["optimizer"][opt]["state"].values()} == {32}
    assert len((tmp_path / "a" / "curve.jsonl").read_text().splitlines()) == 2
    run("downstream.py", *tiny, "--epochs", "1", "--run-dir", "b", cwd=tmp_path)
    run("downstream.py", "--resume", "b/checkpoint.pt", "--epochs", "2", cwd=tmp_path)
    assert torch.load(tmp_path / "b" / "checkpoint.pt", weights_only=True)["history"] == ckpt["history"]
    for controller in ("goal", "random"):  # the two references
        run("downstream.py", *tiny, "--controller", controller, "--epochs", "1", "--run-dir", controller, cwd=tmp_path)
        assert json.loads((tmp_path / controller / "metrics.json").read_text())["controller"] == controller


def test_runs_when_copied_alone(tiny_linearizer, tmp_path):
    for f in ("downstream.py", "pointenv.py", "metrics.py", "runs.py"):
        shutil.copy(REPO / f, tmp_path / f)
    lin = str(tiny_linearizer / "linearizer.pt2")
    run("downstream.py", "--task", "AntGoal", "--controller", "goal", "--linearizer", lin, "--epochs", "1",
        "--trajectories", "2", "--hidden", "8", "--workers", "1", "--run-dir", "r", cwd=tmp_path)
    assert (tmp_path / "r" / "metrics.json").exists()


@pytest.mark.parametrize("args, message", [
    (["--task", "CheetahImitation"], "unknown task 'CheetahImitation'"),
    (["--controller", "nope"], "unknown controller 'nope'"),
    (["--task", "CheetahGoal", "--skills", "SKILLS", "--linearizer", "LIN"],
     "is a skill policy for 'Ant', not for 'HalfCheetah'"),
    (["--skills", "SKILLS"], "was trained on the linearizer"),  # the shipped Ant linearizer, not the tiny one
    (["--skills", "LIN", "--linearizer", "LIN"], "is not a skill policy"),
    (["--skills", "missing.pt2"], "is not a skill policy (no such file)"),
    (["--lr", "nan"], "--lr must be finite"),
    (["--epochs", "0"], "--epochs must be >= 1, got 0"),  # not silently the preset
    (["--grad-steps", "0"], "--grad-steps must be >= 1, got 0"),
    (["--buffer", "-1"], "--buffer must be >= 0, got -1"),
])
def test_bad_input_is_one_line_and_no_run_directory(tiny_linearizer, tiny_skills, tmp_path, monkeypatch, capsys,
                                                    args, message):
    import tyro

    lin = str(tiny_linearizer / "linearizer.pt2")
    args = [str(tiny_skills) if a == "SKILLS" else lin if a == "LIN" else a for a in args]
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as e:  # in process: each case stops before any env or network exists
        D.main(tyro.cli(D.Args, args=[*args, "--run-dir", "r"]))
    err = capsys.readouterr().err
    assert e.value.code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "r").exists()
