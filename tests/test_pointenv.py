import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pointenv


def test_check_env_passes():
    check_env(pointenv.PointEnv(), skip_render_check=True)
    check_env(gym.make("PointEnv-v0").unwrapped, skip_render_check=True)


def test_spaces_and_episode():
    env = pointenv.PointEnv()
    assert env.action_space.low.tolist() == pytest.approx([-0.1, -0.1])
    assert env.observation_space.high.tolist() == pytest.approx([5.05, 5.05])
    s, _ = env.reset(seed=3)
    assert np.all(np.abs(s) <= 0.05) and s.dtype == np.float32
    for t in range(50):
        s2, r, term, trunc, _ = env.step(np.array([1.0, -1.0], np.float32))  # clipped to +-0.1
        assert r == 0.0 and not term and trunc == (t == 49)
        np.testing.assert_allclose(s2 - s, [0.1, -0.1], atol=1e-6)
        s = s2
    assert env.observation_space.contains(s)


def test_batched_stepping_matches_gymnasium_env():
    """PointBatch (the training scripts' fast path) must give exactly the gymnasium env's trajectories."""
    n, rng = 5, np.random.default_rng(0)
    batch = pointenv.make_batch_env("PointEnv", seed=0)
    states = batch.reset(n)
    envs = [pointenv.PointEnv() for _ in range(n)]
    for e, s0 in zip(envs, states):
        e.reset(seed=1)
        e._state = s0.copy()  # start the gymnasium envs where the batch starts
    for _ in range(50):
        actions = rng.uniform(-0.3, 0.3, (n, 2)).astype(np.float32)  # also out of range, to test clipping
        states = batch.step(actions)
        singles = np.stack([e.step(a)[0] for e, a in zip(envs, actions)])
        np.testing.assert_array_equal(states, singles)


def test_batch_reset_is_seeded_and_in_range():
    a = pointenv.make_batch_env("PointEnv", seed=7).reset(1000)
    b = pointenv.make_batch_env("PointEnv", seed=7).reset(1000)
    np.testing.assert_array_equal(a, b)
    assert np.all(np.abs(a) <= 0.05) and a.std() > 0.02


def test_unknown_env_raises():
    with pytest.raises(ValueError, match="unknown env"):
        pointenv.make_batch_env("Nope", seed=0)


def test_a_humanoid_that_falls_holds_its_last_state():
    """Humanoid ends when the torso leaves z in [1, 2] (appendix I.2): after the fall LinearizedBatch holds
    the last observation, its trace stays at the last live location (so the metrics read the location at
    the last live step) and it earns no more reward."""
    batch = pointenv.LinearizedBatch("Humanoid", None, seed=0, workers=1, macro_step=10)  # random actions
    try:
        obs, held = batch.reset(3), 0
        for k in range(60):
            before, was_done = obs.copy(), batch.done.copy() if k else np.zeros(3, bool)
            obs = batch.step(np.zeros((3, batch.action_space.shape[0]), np.float32))
            for i in np.flatnonzero(was_done):  # ended before this macro step
                np.testing.assert_array_equal(obs[i], before[i])
                np.testing.assert_array_equal(batch.trace[i], np.repeat(before[i][None, :2], 10, 0))
                assert batch.reward[i] == 0.0 and batch.terminated[i]  # a fall (600 < 1000 steps): terminated
                held += 1
            if held >= 3:
                break
        assert held >= 3  # random inner actions fell within 600 steps, and the holding was checked
    finally:
        batch.close()


def test_progress_prints_a_line_when_stdout_is_not_a_terminal(monkeypatch):
    """Off a terminal the epoch loop prints 'script: epoch n/total (p%)  t min  figures' every `every`
    seconds (here 0: after every epoch), with the last set_postfix, and iterates start..total-1."""
    import io

    out = io.StringIO()
    bar = pointenv.LogProgress("ibol.py", 2, 5, every=0.0, out=out)
    seen = []
    for epoch in bar:
        seen.append(epoch)
        bar.set_postfix(ret="-1.25", sps="900", refresh=False)
    bar.close()
    lines = out.getvalue().splitlines()
    assert seen == [2, 3, 4] and len(lines) == 3
    assert lines[0].startswith("ibol.py: epoch 3/5 (60%)  ") and lines[-1].startswith("ibol.py: epoch 5/5 (100%)")
    assert lines[-1].endswith("ret=-1.25 sps=900")
    quiet = io.StringIO()
    assert list(pointenv.LogProgress("x", 0, 3, every=3600.0, out=quiet)) == [0, 1, 2] and quiet.getvalue() == ""
    monkeypatch.setattr("sys.stdout", io.StringIO())  # not a terminal: the line printer, not tqdm
    assert isinstance(pointenv.progress("ibol.py", 0, 3), pointenv.LogProgress)
