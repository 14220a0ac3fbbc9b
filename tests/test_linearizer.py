import json
import math
import shutil
import subprocess
import sys

import numpy as np
import pytest
import torch

import ibol
import pointenv
from conftest import REPO, TINY_LIN, run



@pytest.mark.parametrize("name, obs_dim, loc", [("Ant", 29, (0, 1)), ("HalfCheetah", 18, (0,)),
                                                ("Hopper", 12, (0,)), ("Humanoid", 47, (0, 1))])
def test_mujoco_factory(name, obs_dim, loc):
    env = pointenv.make_mujoco(name)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (obs_dim,) and pointenv.MUJOCO[name]["loc_dims"] == loc
    assert env.spec.max_episode_steps == pointenv.MUJOCO[name]["horizon"]
    _, _, _, _, info = env.step(env.action_space.sample())
    assert env.unwrapped.data.qpos[0] == pytest.approx(info["x_position"])  # obs[0] is x
    env.close()


def test_inner_product_reward_on_a_hand_made_trajectory():
    import linearizer_sac as L

    # D = 4, T = 4, l = 2: states move by +1 in dim 0 every step, goal e_0
    states = torch.zeros(1, 5, 4)
    states[0, :, 0] = torch.arange(5.0)
    goal = torch.tensor([[1.0, 0.0, 0.0, 0.0]])
    r = L.inner_product_reward(states, goal, macro_step=2)
    # each macro step moves 2 along g: <g, delta> / sqrt(D) = 2 / 2 = 1, spread over l = 2 steps
    assert r.tolist() == [[0.5, 0.5, 0.5, 0.5]]
    assert L.inner_product_reward(states, -goal, macro_step=4).tolist() == [[-0.5, -0.5, -0.5, -0.5]]
    # Euclidean (HIRO-style): target s_{il} + g over the position dims; exact tracking gives 0
    s2 = torch.zeros(1, 3, 4)
    s2[0, 1:, 0] = 1.0
    assert L.euclidean_reward(s2[..., :2], goal[:, :2], macro_step=2).tolist() == [[0.0, 0.0]]
    # goal -e_0: target (-1, 0) while the state reaches (1, 0): distance 2, scaled by 1/sqrt(2)
    r3 = L.euclidean_reward(s2[..., :2], -goal[:, :2], macro_step=2)
    assert r3[0].tolist() == pytest.approx([-math.sqrt(2), -math.sqrt(2)])


def test_the_euclidean_reward_on_ant_uses_hiros_goal_ranges_in_raw_units():
    """Appendix H: a goal of (1, -1) over x-y asks for (+10 m, -10 m); a raw state that moves 1 m along +x per
    step earns -||(1, 0) t - (10, -10)|| / sqrt(2) at step t of a macro step of 10, from its start."""
    import linearizer_sac as L

    args = L.resolve_args(L.Args(env="Ant", reward="euclidean", goal_dims="loc", macro_step=10))
    assert args.goal_scale == "hiro" and L.resolve_args(L.Args(env="Ant")).goal_scale == "normalized"
    assert L.resolve_args(L.Args(env="Hopper", reward="euclidean")).goal_scale == "normalized"
    gd = L.goal_dims(args, 29)
    assert L.hiro_goal("Ant", torch.tensor([[1.0, -1.0]]), gd).tolist() == [[10.0, -10.0]]
    full = L.hiro_goal("Ant", torch.ones(1, 15), list(range(15)))[0].tolist()
    assert full == pytest.approx([10, 10, 0.5, 1, 1, 1, 1] + [0.5, 0.3] * 4)  # hips 0.5, ankles 0.3
    states = torch.zeros(1, 11, 29)
    states[0, :, 0] = torch.arange(11.0)  # raw x: +1 m a step
    std = torch.full((29,), 4.0)  # normalization must not enter the HIRO reward
    _, rewards = L.transitions(args, states, torch.zeros(1, 10, 8), torch.ones(1, 10), torch.tensor([[1.0, -1.0]]),
                               torch.zeros(29), std, gd)
    want = [-math.hypot(t - 10, 10) / math.sqrt(2) for t in range(1, 11)]
    assert rewards[0].tolist() == pytest.approx(want, rel=1e-6)
    args.goal_scale = "normalized"  # the same step in normalized units: goal (1, -1) std, states / 4
    _, rewards = L.transitions(args, states, torch.zeros(1, 10, 8), torch.ones(1, 10), torch.tensor([[1.0, -1.0]]),
                               torch.zeros(29), std, gd)
    assert rewards[0].tolist() == pytest.approx([-math.hypot(t / 4 - 1, 1) / math.sqrt(2) for t in range(1, 11)],
                                                rel=1e-6)


def test_reward_normalization_keeps_the_alive_bonus_where_episodes_end():
    """(r - mean) / std on envs that never end; r / std on Humanoid, whose falls end episodes: there a shift
    would cancel the alive bonus (the normalized rewards would average 0, and a fall would cost nothing)."""
    import linearizer_sac as L
    r = torch.tensor([0.03, 0.53, -0.47])  # alive bonus 0.03 plus the inner-product rewards 0, 0.5, -0.5
    mean, var = r.mean().item(), r.var().item()
    ant, humanoid = L.RewardNormalizer(0.99, "Ant"), L.RewardNormalizer(0.99, "Humanoid")
    for norm in (ant, humanoid):
        norm.update(r)  # the first batch sets the statistics
        assert (norm.mean, norm.var) == (mean, var)
    centred = ant(r)
    assert centred.mean().item() == pytest.approx(0.0, abs=1e-6)
    assert centred.std().item() == pytest.approx(1.0, abs=1e-3)
    scaled = humanoid(r)
    assert scaled.tolist() == pytest.approx((r / math.sqrt(var + 1e-8)).tolist())
    assert scaled.sum().item() > 0  # staying up still pays
    assert L.TERMINATES == {"Humanoid", "DKitty"}  # the envs whose falls end an episode
    assert "terminate_when_unhealthy" not in pointenv.MUJOCO["Humanoid"]["kwargs"]
    ant.update(torch.tensor([1.0, 3.0]))  # then an EMA: 0.99 old + 0.01 new, of the mean and of the variance
    assert (ant.mean, ant.var) == pytest.approx((0.99 * mean + 0.01 * 2.0, 0.99 * var + 0.01 * 2.0))


def test_transitions_keep_the_live_steps_with_the_time_limit_and_the_fall_terminal():
    """Two 4-step episodes of a 1-d state, macro step 2: the first runs to the horizon, the second ends after
    its second action. Rewards are the inner-product reward plus the alive bonus; done is 1 at the time limit
    and at the step into the fall; the steps after the fall are dropped."""
    import linearizer_sac as L
    args = L.Args(env="Humanoid", macro_step=2, alive_bonus=0.5, reward="inner")
    states = torch.tensor([[0.0, 1, 2, 3, 4], [0.0, 2, 4, 4, 4]])[..., None]  # (2, T + 1, 1)
    actions = torch.arange(8, dtype=torch.float32).reshape(2, 4, 1)
    alive = torch.tensor([[1.0, 1, 1, 1], [1.0, 1, 0, 0]])
    goals = torch.tensor([[1.0], [-1.0]])
    flat, rewards = L.transitions(args, states, actions, alive, goals, torch.zeros(1), torch.ones(1), [0])
    # macro step i earns <g, s_{2(i+1)} - s_{2i}> / sqrt(1), spread over its 2 steps: episode 1 moves +2 per macro step
    assert rewards.tolist() == [[1.5, 1.5, 1.5, 1.5], [-1.5, -1.5, 0.5, 0.5]]
    assert flat["a"].view(-1).tolist() == [0, 1, 2, 3, 4, 5]  # 4 + 2 live steps
    assert flat["done"].view(-1).tolist() == [0, 0, 0, 1, 0, 1]  # the time limit [code], then the fall
    assert flat["next"].view(-1).tolist() == [1, 2, 3, 4, 2, 4] and flat["goal"].view(-1).tolist() == [1] * 4 + [-1] * 2


def test_cli_end_to_end_without_buffer(tiny_linearizer):
    r = tiny_linearizer
    for f in ("args.json", "checkpoint.pt", "linearizer.pt2", "metrics.json", "traces.png"):
        assert (r / f).stat().st_size > 0, f
    args = json.loads((r / "args.json").read_text())
    assert args["replay_buffer"] is False and args["goal_prior_beta"] == 1.0  # Ant's goal prior ([code])
    m = json.loads((r / "metrics.json").read_text())
    assert m["cells"] == 1024 and m["trajectories"] == 6 and 1 <= m["coverage"] <= 1024
    assert 1 <= m["coverage_random"] <= 1024
    opt = torch.load(r / "checkpoint.pt", weights_only=True)["optimizer"]
    for name in ("q", "pi", "alpha"):  # every optimizer took 2 epochs x 4 steps
        assert {int(s["step"]) for s in opt[name]["state"].values()} == {8}, name


def test_presets():
    import linearizer_sac as L

    small, paper = L.resolve_args(L.Args(env="Ant")), L.resolve_args(L.Args(env="Ant", paper=True))
    assert (small.hidden, small.grad_steps, small.batch_size, small.replay_buffer) == (256, 64, 256, True)
    assert (paper.hidden, paper.epochs, paper.grad_steps, paper.batch_size) == (1024, 100_000, 4, 2048)
    assert paper.replay_buffer is False and L.resolve_args(L.Args(env="Hopper", paper=True)).replay_buffer
    assert small.reward_norm and paper.reward_norm  # Ant --paper: no buffer, so normalized ([code])
    assert not L.resolve_args(L.Args(env="Hopper", paper=True)).reward_norm
    assert (small.goal_dims, paper.goal_dims, small.target_update, paper.target_update) == ("loc", "all", "step", "epoch")
    assert L.resolve_args(L.Args(env="Ant", reward="euclidean")).goal_dims == "positions"
    hop, hop_paper = L.resolve_args(L.Args(env="Hopper")), L.resolve_args(L.Args(env="Hopper", paper=True))
    assert (hop.epochs, hop.grad_steps, hop.batch_size, hop.hidden) == (300, 512, 256, 256)  # Hopper's own budget
    assert (hop_paper.epochs, hop_paper.grad_steps) == (100_000, 4)  # --paper is the appendix's on every env
    flags = L.resolve_args(L.Args(env="Hopper", grad_steps=64, epochs=800))
    assert (flags.epochs, flags.grad_steps) == (800, 64)  # flags still win over Hopper's preset
    hum = L.resolve_args(L.Args(env="Humanoid", paper=True))
    assert (hum.epochs, hum.trajectories, hum.alive_bonus, hum.goal_prior_beta) == (300_000, 5, 0.03, 1.0)


def test_cli_end_to_end_with_buffer_and_1d_location(tmp_path):
    run("linearizer_sac.py", "--env", "HalfCheetah", *TINY_LIN, "--run-dir", "r", cwd=tmp_path)
    policy, meta = pointenv.load_linearizer(str(tmp_path / "r" / "linearizer.pt2"), "HalfCheetah")
    assert meta["goal_dims"] == [0]  # the small default: the goal spans the location (x) only
    assert policy(torch.zeros(3, 18), torch.ones(3, 1)).shape == (3, 6)
    m = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert m["cells"] == 32 and json.loads((tmp_path / "r" / "args.json").read_text())["replay_buffer"] is True
    opt = torch.load(tmp_path / "r" / "checkpoint.pt", weights_only=True)["optimizer"]
    assert {int(s["step"]) for s in opt["pi"]["state"].values()} == {8}


def test_an_evaluation_between_checkpoints_reads_the_linearizer_of_its_epoch(tmp_path):
    """--eval-every N off the checkpoints (every 100 epochs) evaluates the weights of its own epoch: each
    evaluation writes the checkpoint and export it reads. Before, the epoch-2 evaluation below found no
    linearizer.pt2, and a later one would have read the export of the last checkpoint."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run("linearizer_sac.py", "--env", "HalfCheetah", *TINY_LIN, "--run-dir", "two", cwd=tmp_path)  # 2 epochs
    four = [*TINY_LIN[2:], "--epochs", "4", "--eval-every", "2"]
    run("linearizer_sac.py", "--env", "HalfCheetah", *four, "--run-dir", "four", cwd=tmp_path)
    events = EventAccumulator(str(tmp_path / "four")).Reload()
    seen = {k: {e.step: e.value for e in events.Scalars(k)} for k in ("eval/coverage", "eval/coverage_random")}
    assert set(seen["eval/coverage"]) == {2, 4}
    m = json.loads((tmp_path / "two" / "metrics.json").read_text())  # the same first 2 epochs, evaluated last
    assert (seen["eval/coverage"][2], seen["eval/coverage_random"][2]) == (m["coverage"], m["coverage_random"])


def test_checkpoint_loads_without_linearizer_sac(tiny_linearizer, tmp_path):
    code = f"""
import sys, numpy as np, torch
sys.path.insert(0, {str(REPO)!r})
import ibol
import pointenv
policy, meta = pointenv.load_linearizer({str(tiny_linearizer / 'linearizer.pt2')!r}, "Ant")
assert meta["env"] == "Ant" and meta["macro_step"] == 10 and meta["loc_dims"] == [0, 1]
a = policy(torch.zeros(3, 29), torch.zeros(3, 29))
assert a.shape == (3, 8) and bool((a.abs() <= 1).all())
assert "linearizer_sac" not in sys.modules
try:
    pointenv.load_linearizer({str(tiny_linearizer / 'linearizer.pt2')!r}, "HalfCheetah")
except ValueError as e:
    assert "for 'Ant', not for 'HalfCheetah'" in str(e)
else:
    raise AssertionError("a foreign linearizer was accepted")
print("ok")
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert out.stdout.strip().endswith("ok"), out.stderr


def test_linearized_batch_steps_and_reports_inner_trace(tiny_linearizer):
    batch = pointenv.LinearizedBatch("Ant", str(tiny_linearizer / "linearizer.pt2"), seed=0, workers=2)
    try:
        assert batch.macro_step == 10 and batch.horizon == 20 and batch.action_space.shape == (29,)
        obs = batch.reset(3)
        assert obs.shape == (3, 29) and np.abs(obs[:, :2]).max() < 0.2  # reset near the origin
        for _ in range(batch.horizon):
            obs2 = batch.step(np.zeros((3, 29), np.float32))
        assert obs2.shape == (3, 29) and batch.trace.shape == (3, 10, 2) and batch.done.all()
        assert not batch.terminated.any()  # the time limit ended them: done, not terminated
        np.testing.assert_allclose(batch.trace[:, -1], obs2[:, :2], rtol=1e-6)
    finally:
        batch.close()
    with pytest.raises(ValueError, match="does not divide"):
        pointenv.LinearizedBatch("Ant", None, seed=0, workers=1, macro_step=7)
    with pytest.raises(ValueError, match="not a linearizer checkpoint"):
        pointenv.load_linearizer(str(tiny_linearizer / "checkpoint.pt"))


@pytest.mark.parametrize("args, message", [
    (["--env", "Nope"], "unknown env 'Nope'"),
    (["--env", "Ant", "--macro-step", "7"], "must divide Ant's horizon 200"),
    (["--run-dir", "exists"], "exists"),
    (["--reward", "euclidean", "--goal-dims", "all"], "excludes the velocity dims"),
    (["--env", "Hopper", "--reward", "euclidean", "--goal-scale", "hiro"], "--goal-scale hiro is HIRO's goal ranges"),
    (["--env", "Ant", "--goal-scale", "hiro"], "for --reward euclidean on Ant"),
    (["--lr", "nan"], "--lr must be finite"),
    (["--resume", "missing.pt"], "no checkpoint at missing.pt"),
    (["--resume", "exists/corrupt.pt"], "cannot read checkpoint exists/corrupt.pt"),
    (["--resume", "exists/ibol.pt"], "is a checkpoint of 'ibol', not of 'linearizer_sac'"),
])
def test_bad_input(tmp_path, args, message):
    (tmp_path / "exists").mkdir()
    (tmp_path / "exists" / "corrupt.pt").write_bytes(b"\x80\x02 definitely not a checkpoint")
    torch.save({"algo": "ibol", "args": {}, "model": {}}, tmp_path / "exists" / "ibol.pt")
    proc = run("linearizer_sac.py", *TINY_LIN, *args, cwd=tmp_path, check=False)
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr


def test_runs_when_copied_alone(tmp_path):
    for f in ("linearizer_sac.py", "pointenv.py", "metrics.py", "runs.py"):
        shutil.copy(REPO / f, tmp_path / f)
    run("linearizer_sac.py", "--env", "Hopper", *TINY_LIN, cwd=tmp_path)
    (run_dir,) = (tmp_path / "runs").iterdir()
    assert (run_dir / "linearizer.pt2").exists() and (run_dir / "metrics.json").exists()


def test_collect_keeps_the_initial_state_and_moves():
    """The rollout's first state is the reset observation (not overwritten by the in-place stepping)."""
    import linearizer_sac as L

    envs = [pointenv.make_mujoco("Ant") for _ in range(2)]
    inputs = L.Inputs(torch.zeros(29), torch.ones(29), (0, 1))
    actor = L.Actor(inputs, 29, 29, 8, 16, envs[0].action_space.low, envs[0].action_space.high)
    torch.manual_seed(0)
    states, actions, alive = L.collect(envs, actor, torch.zeros(2, 29), [3, 4], horizon=20)
    reset = np.stack([pointenv.make_mujoco("Ant").reset(seed=s)[0] for s in (3, 4)])
    np.testing.assert_allclose(states[:, 0].numpy(), reset, rtol=1e-6)
    assert states.shape == (2, 21, 29) and actions.shape == (2, 20, 8) and bool(alive.all())
    assert float((states[:, -1] - states[:, 0]).abs().max()) > 1e-3


def test_ibol_on_the_tiny_linearizer(tiny_linearizer, tmp_path):
    lin = str(tiny_linearizer / "linearizer.pt2")
    run("ibol.py", "--env", "Ant", "--linearizer", lin, "--epochs", "2", "--num-trajectories", "4",
        "--num-u-samples", "8", "--num-z-samples", "2", "--eval-trajectories", "8", "--threads", "1",
        "--run-dir", "r", cwd=tmp_path)
    r = tmp_path / "r"
    m = json.loads((r / "metrics.json").read_text())
    assert m["env"] == "Ant" and m["paper"]["n"] == 8 and m["low_bias_ranges"] == "min-max of S_T"
    ckpt = torch.load(r / "checkpoint.pt", weights_only=True)
    steps = [int(s["step"]) for s in ckpt["optimizer"]["state"].values()]
    assert len(steps) == sum(len(ckpt["model"][k]) for k in ("pi_s", "pi_z", "encoder")) and set(steps) == {8}
    assert ckpt["args"]["hidden"] == 64 and ckpt["args"]["obs_norm"] == "ema"  # the small MuJoCo preset
    assert float(ckpt["model"]["obs_norm"]["std"].min()) != 1.0  # the EMA moved and is in the checkpoint
    with np.load(r / "eval_samples.npz") as f:
        assert f["s"].shape == (8, 2)
    # the exported skill policy (downstream.py's) gives pi_z's mode mapped onto the goal box, as the evaluation
    policy, meta = pointenv.load_skill_policy(str(r / "skill_policy.pt2"), "Ant", lin)
    assert (meta["method"], meta["epoch"], meta["goal_dim"], meta["obs_dim"]) == ("IBOL", 2, 29, 29)
    pi_z = ibol.BetaPolicy(29, 2, 29, 64, init="torch")
    pi_z.load_state_dict(ckpt["model"]["pi_z"])
    norm = ibol.ObsNormalizer(ckpt["model"]["obs_norm"]["mean"], ckpt["model"]["obs_norm"]["std"])
    obs, z = torch.randn(5, 29) * 3, torch.randn(5, 2)
    with torch.no_grad():
        assert torch.allclose(policy(obs, z), -1 + 2 * pi_z.mode(norm(obs), z), atol=1e-6)
    written = (r / "skill_policy.pt2").read_bytes()  # --export-skills rewrites it from the checkpoint alone
    (r / "skill_policy.pt2").unlink()
    run("ibol.py", "--resume", "r/checkpoint.pt", "--export-skills", cwd=tmp_path)
    assert (r / "skill_policy.pt2").read_bytes() == written
    # --obs-norm ema-step (the authors' per-worker normalizer): its statistics travel in the checkpoint and resume
    run("ibol.py", "--env", "Ant", "--linearizer", lin, "--epochs", "1", "--num-trajectories", "4", "--num-u-samples",
        "8", "--num-z-samples", "2", "--eval-trajectories", "8", "--threads", "1", "--obs-norm", "ema-step",
        "--norm-workers", "3", "--run-dir", "s", cwd=tmp_path)
    run("ibol.py", "--resume", "s/checkpoint.pt", "--epochs", "2", cwd=tmp_path)
    norm = torch.load(tmp_path / "s" / "checkpoint.pt", weights_only=True)["model"]["obs_norm"]
    assert norm["worker_mean"].shape == (3, 29) and torch.allclose(norm["mean"], norm["worker_mean"].mean(0))
    assert float(norm["worker_var"].min()) != 1.0
    proc = run("ibol.py", "--env", "HalfCheetah", "--linearizer", lin, "--epochs", "2", cwd=tmp_path, check=False)
    assert proc.returncode != 0 and "is a linearizer for 'Ant', not for 'HalfCheetah'" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_record_video_renders_each_skill_side_by_side(tiny_linearizer, tmp_path):
    from PIL import Image

    lin = str(tiny_linearizer / "linearizer.pt2")
    asked = []

    def skill(sign):
        def goal(obs):
            asked.append((sign, obs.shape))
            return np.full(29, sign, np.float32)
        return goal

    n = pointenv.record_video("Ant", lin, [skill(1.0), skill(-1.0)], str(tmp_path / "v.gif"), steps=20,
                              every=5, size=48)
    assert n == 4  # frames at inner steps 0, 5, 10, 15
    # a new goal every macro step (l = 10): inner steps 0 and 10, for each skill, from the raw 29-d state
    assert asked == [(1.0, (29,)), (-1.0, (29,))] * 2
    im = Image.open(tmp_path / "v.gif")
    assert im.size == (2 * 48, 48) and 1 <= im.n_frames <= 4  # PIL merges identical frames
    assert [p.name for p in tmp_path.iterdir()] == ["v.gif"]  # written atomically, no temporary left


def test_ibol_capture_video_asks_8_skills_for_goals(tiny_linearizer, tmp_path, monkeypatch):
    import ibol

    seen = {}

    def fake_record(name, checkpoint, goal_fns, path, **kw):  # the rendering itself is tested above
        obs = np.zeros(29, np.float32)
        seen.update(name=name, goals=np.stack([fn(obs) for fn in goal_fns]), path=path)
        return 1

    monkeypatch.setattr(pointenv, "record_video", fake_record)
    args = ibol.resolve_args(ibol.Args(env="Ant", linearizer=str(tiny_linearizer / "linearizer.pt2")))
    env = pointenv.make_batch_env("Ant", 1, args.linearizer, 1)
    nets = ibol.make_nets(args, env)
    env.close()
    low, high = -torch.ones(29), torch.ones(29)
    path = ibol.capture_video(args, nets, low, high, str(tmp_path))
    assert seen["name"] == "Ant" and path == seen["path"] == str(tmp_path / "skills.gif")
    g = seen["goals"]
    assert g.shape == (8, 29) and np.all(np.abs(g) <= 1)
    assert len({tuple(np.round(r, 6)) for r in g}) == 8  # 8 different skills z give 8 different goals


# The benchmark scripts are not timed here; these keep them runnable as the scripts they import change, each on
# its smallest setting, one test per script so that the two test processes share them.
def test_benchmark_mujoco_steps_prints_every_rate(tmp_path):
    out = run("benchmarks/mujoco_steps.py", "--env", "Ant", "--steps", "200", "--sac-seconds", "0.05",
              cwd=tmp_path).stdout
    rates = [float(line.split(":")[-1].split()[0]) for line in out.splitlines() if "steps/s" in line]
    assert len(rates) == 9 and all(r > 0 for r in rates), out  # (a), (a'), (b), (b'), (c), 4 SAC rates


def test_benchmark_paper_costs_prints_the_projection_beside_a_copy(tmp_path):
    """--beside: two copies of each command at once (its own seed and directory each), the row their mean and
    the projection to the paper's epochs; alone is the same loop with one copy."""
    out = run("benchmarks/paper_costs.py", "--only", "PointEnv", "--threads", "1", "--out", "pc", "--beside",
              cwd=tmp_path).stdout
    (row,) = [line for line in out.splitlines() if line.startswith("| `ibol.py --env PointEnv --paper`")]
    sec, hours = float(row.split("|")[2]), float(row.split("|")[5].split(" h")[0])
    copies = [float(x) for x in row.split("copies ")[1].split(" s / epoch")[0].split(" and ")]
    assert "beside a copy of itself" in out and len(copies) == 2 and all(c > 0 for c in copies), out
    assert abs(sec - sum(copies) / 2) <= 0.01 and "5,000" in row, row  # the copies' mean, the paper's epochs
    assert abs(hours - sec * 5000 / 3600) <= 0.06, row  # the projection
    assert json.loads((tmp_path / "pc" / "ibol_PointEnv_beside" / "args.json").read_text())["seed"] == 2
    assert (tmp_path / "pc" / "ibol_PointEnv" / "metrics.json").exists()


def test_benchmark_paper_epoch_splits_each_methods_epoch_into_parts_that_add_up(tmp_path):
    out = run("benchmarks/paper_epoch.py", "--methods", "ibol", "valor", "--epochs", "1", "--trajectories", "2",
              "--threads", "1", "--workers", "1", cwd=tmp_path).stdout
    tables = out.split("\n\n")[1:]
    assert [t.split(":")[0] for t in tables] == ["ibol", "valor"] and "2 trajectories, width 512" in tables[0], out
    for t in tables:
        rows = {r.split("|")[1].strip(): r.split("|")[2:4] for r in t.splitlines() if r.startswith("| ")}
        total = float(rows["**the epoch**"][0].strip("* "))
        parts = ("in a worker", "the pipes", "forward", "backward", "Adam", "**", "part")  # the sub-rows, the header
        top = [float(v[0]) for k, v in rows.items() if not k.startswith(parts)]
        assert total > 0 and abs(sum(top) - total) <= 0.002 + 0.01 * total, t  # the top-level parts add up
        assert float(rows["in a worker: the physics (mj_step)"][0]) > 0, t
    assert "L-sample marginal" in tables[0] and "`gradient_steps` x 1" in tables[1]


def test_benchmark_ibol_epoch_prints_every_share_against_another_checkout(tmp_path):
    out = run("benchmarks/ibol_epoch.py", "--threads", "1", "--epochs", "1", "--against", REPO, cwd=tmp_path).stdout
    rows = [line for line in out.splitlines() if line.strip().startswith("1 ")]
    assert f"{ibol.PRESETS['PointEnv']['epochs']} ep." in out and len(rows) == 4, out  # 3 cases + the other checkout
    assert any(f"{REPO.name}: defaults" in r for r in rows) and all(r.count("%)") == 5 for r in rows), out


def test_benchmark_startup_times_imports_runs_and_tests(tmp_path):
    out = run("benchmarks/startup.py", "--rounds", "1", "--only", "metrics.py", "pointenv.py", "--against", REPO,
              cwd=tmp_path).stdout
    rows = {line.split()[0]: [float(x) for x in line.split()[1:]] for line in out.splitlines()[2:]}
    assert set(rows) == {"metrics.py", "pointenv.py"} and all(len(r) == 3 and r[0] > 0 for r in rows.values()), out
    one_test = "tests:test_metrics.py::test_coverage"  # a whole file runs the same way, only longer
    out = run("benchmarks/startup.py", "--rounds", "1", "--only", "run:ibol", one_test, "--workers", "1",
              cwd=tmp_path).stdout
    rows = [line.split() for line in out.splitlines()[2:]]
    assert [r[0] for r in rows] == ["run:ibol", one_test] and all(float(r[1]) > 0 for r in rows), out
