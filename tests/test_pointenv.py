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


def test_the_workers_step_the_envs_as_gymnasium_does_to_the_time_limit():
    """LinearizedBatch's workers: the observations, rewards, done and terminated of every macro step equal a
    gymnasium env stepped by hand with the same seeds and random actions, and every env ends at the horizon's
    last inner step, truncated, not fallen."""
    from gymnasium.utils import seeding

    batch = pointenv.LinearizedBatch("HalfCheetah", None, seed=5, workers=1, macro_step=10)  # random actions
    try:
        batch.reset(2)
        got = [(batch.step(np.zeros((2, 18), np.float32)), batch.reward.copy(), batch.done.copy(),
                batch.terminated.copy()) for _ in range(20)]  # 200 inner steps: HalfCheetah's horizon
    finally:
        batch.close()
    seeds = seeding.np_random(5)[0].integers(0, 2**31 - 1, 2)  # the seeds the batch drew
    for i in range(2):
        env = pointenv.make_mujoco("HalfCheetah")
        env.action_space.seed(int(seeds[i]))
        env.reset(seed=int(seeds[i]))
        for k in range(20):
            total = 0.0
            for _ in range(10):
                obs, r, term, trunc, _ = env.step(env.action_space.sample())
                total += r
            np.testing.assert_array_equal(got[k][0][i], obs.astype(np.float32))
            assert got[k][1][i] == total and got[k][2][i] == (term or trunc) and got[k][3][i] == term
        assert trunc and not term and got[-1][2][i] and not got[-2][2][i]
        env.close()


def test_rollout_gives_every_step_of_a_designed_policy_in_chunks():
    """pointenv.rollout (every script's evaluation rollouts): act(s, z) = 0.1 z moves each agent by 0.1 z a
    step, so the path is s_0 + 0.1 t z at every t, in chunks of any size; PointEnv's return is 0."""
    batch = pointenv.make_batch_env("PointEnv", seed=0)
    z = np.array([[1.0, 0.0], [0.0, -1.0], [-1.0, 1.0]], np.float32)
    rng = np.random.default_rng(5)
    paths, returns = pointenv.rollout(batch, lambda s, zc: 0.1 * zc, z, rng, chunk=2)
    s0 = np.random.default_rng(5).uniform(-0.05, 0.05, (2, 2)).astype(np.float32)  # the first chunk's resets
    assert paths.shape == (3, 51, 2) and returns.tolist() == [0.0, 0.0, 0.0]
    expected = s0[:, None] + 0.1 * np.arange(51)[None, :, None] * z[:2, None]
    np.testing.assert_allclose(paths[:2], expected, atol=1e-5)
    np.testing.assert_allclose(paths[2, -1] - paths[2, 0], 5.0 * z[2], atol=1e-5)
