"""The shared environment module: PointEnv (appendix J) and the batched stepping the scripts use.

PointEnv is the synthetic 2-d navigation task of the IBOL appendix J: the state is the agent's x-y
position, the action a in [-0.1, 0.1]^2 is added to it, the initial state is uniform on [-0.05, 0.05]^2
and an episode lasts 50 steps (a truncation, not a termination). The reward is always 0: skill discovery
ignores it. The env is "already linearized", so IBOL and the baselines act on it directly.

`PointBatch` steps n point agents as one numpy array with the same `point_step` function the gymnasium
env uses, so a training script can roll out 64 trajectories without 64 Python env objects; a test checks
that both give identical trajectories for the same actions.

Scripts import only `make_batch_env`, `ENV_NAMES` and the `PointEnv` class from here; the module is kept
small because it is copied along with any single script.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding

ENV_NAMES = ("PointEnv",)  # names accepted by `make_batch_env` and the scripts' --env

MAX_ACTION = 0.1  # appendix J: a in [-0.1, 0.1]^2
INIT_HALF_WIDTH = 0.05  # appendix J: s_0 ~ U[-0.05, 0.05]^2
EPISODE_LENGTH = 50  # appendix J


def point_bound(episode_length: int = EPISODE_LENGTH) -> float:
    """Half-width of the reachable square: 0.05 + 0.1 * T (5.05 for T = 50)."""
    return INIT_HALF_WIDTH + MAX_ACTION * episode_length


def point_step(state: np.ndarray, action: np.ndarray, bound: float) -> np.ndarray:
    """s' = s + clip(a): the dynamics of appendix J, for one state (2,) or a batch (n, 2), in float32.

    The final clip to the reachable square only guards against float32 round-off, so that observations
    always lie inside the declared observation space.
    """
    a = np.clip(np.asarray(action, dtype=np.float32), -MAX_ACTION, MAX_ACTION)
    return np.clip(state + a, -bound, bound).astype(np.float32)


class PointEnv(gym.Env):
    """Appendix J's PointEnv as a gymnasium env (registered as `PointEnv-v0`)."""

    metadata = {"render_modes": []}

    def __init__(self, episode_length: int = EPISODE_LENGTH):
        if episode_length < 1:
            raise ValueError(f"episode_length must be >= 1, got {episode_length}")
        self.episode_length = episode_length
        self.bound = point_bound(episode_length)
        self.observation_space = gym.spaces.Box(-self.bound, self.bound, (2,), np.float32)
        self.action_space = gym.spaces.Box(-MAX_ACTION, MAX_ACTION, (2,), np.float32)
        self._state = np.zeros(2, np.float32)
        self._t = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._state = self.np_random.uniform(-INIT_HALF_WIDTH, INIT_HALF_WIDTH, 2).astype(np.float32)
        self._t = 0
        return self._state.copy(), {}

    def step(self, action):
        self._state = point_step(self._state, action, self.bound)
        self._t += 1
        truncated = self._t >= self.episode_length
        return self._state.copy(), 0.0, False, truncated, {}


gym.register(id="PointEnv-v0", entry_point=PointEnv, max_episode_steps=None)


class PointBatch:
    """n PointEnv agents stepped as one (n, 2) array, with the same dynamics as `PointEnv`.

    The spaces are those of a single env; `loc_range` is the fixed range of the location S_T^loc used by the
    low-bias metric (the reachable square), one (low, high) pair per location dim.
    """

    name = "PointEnv"

    def __init__(self, seed: int, episode_length: int = EPISODE_LENGTH):
        single = PointEnv(episode_length)
        self.observation_space, self.action_space = single.observation_space, single.action_space
        self.horizon = episode_length
        self.bound = single.bound
        self.loc_dims = (0, 1)  # the whole state is the x-y location
        self.loc_range = ((-self.bound, self.bound),) * 2
        self.np_random, _ = seeding.np_random(seed)
        self.state = np.zeros((0, 2), np.float32)

    def reset(self, n: int, rng: np.random.Generator | None = None) -> np.ndarray:
        """Start n new episodes (drawn from `rng`, or the batch's own generator) -> states (n, 2)."""
        rng = self.np_random if rng is None else rng
        self.state = rng.uniform(-INIT_HALF_WIDTH, INIT_HALF_WIDTH, (n, 2)).astype(np.float32)
        return self.state.copy()

    def step(self, action: np.ndarray) -> np.ndarray:
        """Apply actions (n, 2) -> next states (n, 2)."""
        self.state = point_step(self.state, action, self.bound)
        return self.state.copy()


def make_batch_env(name: str, seed: int, **kwargs) -> PointBatch:
    """The batched env a training script rolls out in; raises ValueError for an unknown name."""
    if name == "PointEnv":
        return PointBatch(seed, **kwargs)
    raise ValueError(f"unknown env {name!r}; known: {', '.join(ENV_NAMES)}")
