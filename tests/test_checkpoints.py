"""The shipped linearizers and IBOL skill policies (checkpoints/): small, loadable through pointenv.py alone,
and they move the agent the way their goal (or skill) says."""

import shutil

import pytest

from conftest import REPO, run

SHIPPED = {"Ant": "ant_linearizer.pt2", "HalfCheetah": "halfcheetah_linearizer.pt2", "Hopper": "hopper_linearizer.pt2",
           "DKitty": "dkitty_linearizer.pt2"}
HELD = {"Ant": 5, "HalfCheetah": 5, "Hopper": 10, "DKitty": 10}  # macro steps each goal is held in the probe
# (Hopper starts slower; D'Kitty first has to stand)

# Run in a folder holding only pointenv.py and the checkpoint: linearizer_sac.py cannot be imported there.
PROBE = """
import sys, numpy as np, pointenv

if __name__ == "__main__":  # the workers are spawned: they import this file
    policy, meta = pointenv.load_linearizer(sys.argv[2], sys.argv[1])
    assert "linearizer_sac" not in sys.modules
    batch = pointenv.LinearizedBatch(sys.argv[1], sys.argv[2], seed=0, workers=1)
    start = batch.reset(4)[:, 0].copy()
    goals = np.zeros((4, batch.action_space.shape[0]), np.float32)
    goals[:, 0] = [1, 1, -1, -1]  # +x twice, -x twice, held for sys.argv[3] macro steps
    for _ in range(int(sys.argv[3])):
        obs = batch.step(goals)
    batch.close()
    print(meta["env"], meta["macro_step"], ",".join(map(str, meta["goal_dims"])), *(obs[:, 0] - start).round(3))
"""


@pytest.mark.parametrize("env", list(SHIPPED))
def test_shipped_linearizer_loads_without_its_script_and_moves_along_its_goal(tmp_path, env):
    path = REPO / "checkpoints" / SHIPPED[env]
    assert path.stat().st_size < 2_000_000
    shutil.copy(REPO / "pointenv.py", tmp_path / "pointenv.py")
    shutil.copy(path, tmp_path / SHIPPED[env])
    if env == "DKitty":  # its model files, which a copy of pointenv.py needs for D'Kitty
        shutil.copytree(REPO / "assets", tmp_path / "assets")
    (tmp_path / "probe.py").write_text(PROBE)
    proc = run("probe.py", env, SHIPPED[env], str(HELD[env]), cwd=tmp_path, check=False)
    assert proc.returncode == 0, proc.stderr
    name, macro_step, goal_dims, *dx = proc.stdout.split()
    assert name == env and macro_step == "10"
    dx = [float(v) for v in dx]
    if env == "DKitty":  # it walks towards +x but not -x (docs/dkitty.md): opposite goals end over 1 m apart
        assert min(dx[:2]) > 1.5 and max(dx[2:]) < min(dx[:2]) - 1.0, dx
    else:
        assert min(dx[:2]) > 0.5 and max(dx[2:]) < -0.5, dx  # x moves with the sign of the goal within 50 (100) steps


def test_the_external_return_is_the_sum_of_the_env_rewards_stepped_by_hand():
    """LinearizedBatch.reward (appendix G) against the same goals stepped by hand in one gymnasium env."""
    import numpy as np
    import torch
    from gymnasium.utils import seeding

    import pointenv

    path = str(REPO / "checkpoints" / SHIPPED["Ant"])
    goals = np.array([[1.0, 0.0], [-0.5, 0.8]], np.float32)
    batch = pointenv.LinearizedBatch("Ant", path, seed=3, workers=2)  # one env per worker: batches of 1
    batch.reset(2)
    summed = [batch.step(goals) is not None and batch.reward.copy() for _ in range(3)]
    batch.close()
    policy, meta = pointenv.load_linearizer(path, "Ant")
    seeds = seeding.np_random(3)[0].integers(0, 2**31 - 1, 2)  # the seeds the batch drew
    for i in range(2):
        env = pointenv.make_mujoco("Ant")
        obs = env.reset(seed=int(seeds[i]))[0].astype(np.float32)
        for k in range(3):
            total = 0.0
            for _ in range(meta["macro_step"]):
                with torch.no_grad():
                    a = policy(torch.as_tensor(obs)[None], torch.as_tensor(goals[i])[None])[0].numpy()
                obs, r, *_ = env.step(a)
                obs, total = obs.astype(np.float32), total + r
            assert summed[k][i] == pytest.approx(total, abs=1e-9), (i, k)
        env.close()


SKILLS = {"Ant": "ant_ibol_skill_policy.pt2", "HalfCheetah": "halfcheetah_ibol_skill_policy.pt2"}

# The shipped IBOL skill policies (downstream.py's defaults), in a folder with pointenv.py and the two files only.
SKILL_PROBE = """
import sys, numpy as np, torch, pointenv

if __name__ == "__main__":
    skills, meta = pointenv.load_skill_policy(sys.argv[2], sys.argv[1], sys.argv[3])  # checked against the linearizer
    assert "ibol" not in sys.modules and "downstream" not in sys.modules
    batch = pointenv.LinearizedBatch(sys.argv[1], sys.argv[3], seed=0, workers=1)
    angle = np.arange(8) * np.pi / 4
    z = torch.as_tensor(np.stack([np.cos(angle), np.sin(angle)], 1) * 1.5, dtype=torch.float32)  # 8 directions
    obs = batch.reset(8)
    for _ in range(batch.horizon):  # one episode, each skill held throughout
        with torch.no_grad():
            g = skills(torch.as_tensor(obs, dtype=torch.float32), z).numpy()
        obs = batch.step(g)
    batch.close()
    loc = obs[:, list(pointenv.MUJOCO[sys.argv[1]]["loc_dims"])]
    spread = np.linalg.norm(loc[:, None] - loc[None], axis=-1).max()
    print(meta["env"], meta["method"], meta["dim_z"], round(float(spread), 2))
"""


@pytest.mark.parametrize("env", list(SKILLS))
def test_shipped_skill_policy_loads_without_its_script_and_its_skills_go_apart(tmp_path, env):
    for f in (SKILLS[env], SHIPPED[env]):
        assert (REPO / "checkpoints" / f).stat().st_size < 2_000_000
        shutil.copy(REPO / "checkpoints" / f, tmp_path / f)
    shutil.copy(REPO / "pointenv.py", tmp_path / "pointenv.py")
    (tmp_path / "probe.py").write_text(SKILL_PROBE)
    proc = run("probe.py", env, SKILLS[env], SHIPPED[env], cwd=tmp_path, check=False)
    assert proc.returncode == 0, proc.stderr
    name, method, dim_z, spread = proc.stdout.split()
    assert (name, method, dim_z) == (env, "IBOL", "2")
    assert float(spread) > 10.0, spread  # 8 skills end more than 10 m apart after one 200-step episode
