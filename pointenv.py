"""The shared environment module: PointEnv (appendix J) and the batched stepping the scripts use.

PointEnv is the synthetic 2-d navigation task of the IBOL appendix J: the state is the agent's x-y
position, the action a in [-0.1, 0.1]^2 is added to it, the initial state is uniform on [-0.05, 0.05]^2
and an episode lasts 50 steps (a truncation, not a termination). The reward is always 0: skill discovery
ignores it. The env is "already linearized", so IBOL and the baselines act on it directly.

`PointBatch` steps n point agents as one numpy array with the same `point_step` function the gymnasium
env uses, so a training script can roll out 64 trajectories without 64 Python env objects; a test checks
that both give identical trajectories for the same actions.

The MuJoCo part (appendix I.2): `make_mujoco` builds gymnasium's v5 Ant, HalfCheetah, Hopper and
Humanoid with the observations of the authors' code, and `DKitty`, ROBEL's D'Kitty with random dynamics
(its model files are in assets/dkitty, which a copy of this module needs for DKitty only);
`load_linearizer` reads a linearizer checkpoint written by linearizer_sac.py (a torch.export program with
its normalization inside, plus its metadata) without importing linearizer_sac.py; `export_skill_policy`
and `load_skill_policy` do the same for the skill policies (pi_z's mode) that the skill-discovery
scripts hand to downstream.py. `LinearizedBatch` steps n linearized envs in worker processes (appendix
H); a worker that dies raises `WorkerDied` with one line. `rollout` runs a skill policy in either batch
(the evaluation's rollouts); `record_video` renders skills headless (optional).

The module is kept small because it is copied along with any single script (with metrics.py and runs.py).
"""

from __future__ import annotations

import json
import logging
import os
import signal
import sys

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding

# appendix I.2: horizon T, the location dims S^loc (also hidden from the linearizer's inputs)
MUJOCO = {
    "Ant": dict(id="Ant-v5", horizon=200, loc_dims=(0, 1), kwargs=dict(
        exclude_current_positions_from_observation=False, include_cfrc_ext_in_observation=False,
        terminate_when_unhealthy=False)),
    "HalfCheetah": dict(id="HalfCheetah-v5", horizon=200, loc_dims=(0,), kwargs=dict(
        exclude_current_positions_from_observation=False)),
    "Hopper": dict(id="Hopper-v5", horizon=500, loc_dims=(0,), kwargs=dict(
        exclude_current_positions_from_observation=False, terminate_when_unhealthy=False)),
    "Humanoid": dict(id="Humanoid-v5", horizon=1000, loc_dims=(0, 1), kwargs=dict(  # keeps fall termination
        exclude_current_positions_from_observation=False, include_cinert_in_observation=False,
        include_cvel_in_observation=False, include_qfrc_actuator_in_observation=False,
        include_cfrc_ext_in_observation=False)),
    "DKitty": dict(id="DKitty-v0", horizon=200, loc_dims=(0, 1), kwargs={}, camera="trackingY"),  # falls end it
}
ENV_NAMES = ("PointEnv", *MUJOCO)  # names accepted by the scripts' --env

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
    low-bias metric (the reachable square), one (low, high) pair per location dim. After `step`, `trace`
    (n, 1, 2) is the location reached (the same interface as `LinearizedBatch`, whose macro steps have
    several inner steps).
    """

    name = "PointEnv"
    macro_step = 1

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
        self.trace, self.done = self.state[:, None].copy(), np.zeros(len(self.state), bool)
        self.terminated = self.done  # PointEnv never ends
        self.reward = np.zeros(len(self.state))  # PointEnv's reward is always 0
        return self.state.copy()

    def close(self):
        pass


def random_state_stats(env, n: int, seed: int):
    """Per-dim mean and std of every state of n uniform-random-action trajectories of a batched env
    (appendix I.4: the fixed normalization statistics, 10000 trajectories of length 50 on PointEnv)."""
    rng = np.random.default_rng(seed)
    low, high = env.action_space.low, env.action_space.high
    states = [env.reset(n, rng)]
    for _ in range(env.horizon):
        states.append(env.step(rng.uniform(low, high, (n, len(low))).astype(np.float32)))
    states = np.concatenate(states)
    return states.mean(0), states.std(0) + 1e-8


def make_batch_env(name: str, seed: int, linearizer: str | None = None, workers: int = 2):
    """The batched env a training script rolls out in: PointEnv, or a MuJoCo env on a linearizer.

    Raises ValueError for an unknown name, a MuJoCo env without a linearizer (or with one made for another
    env), and a linearizer on PointEnv.
    """
    if name == "PointEnv":
        if linearizer:
            raise ValueError("PointEnv is already linearized (appendix J): drop --linearizer")
        return PointBatch(seed)
    if name in MUJOCO:
        if not linearizer:
            raise ValueError(f"{name} runs on a linearizer: pass --linearizer PATH "
                             "(linearizer_sac.py's linearizer.pt2)")
        return LinearizedBatch(name, linearizer, seed, workers)
    raise ValueError(f"unknown env {name!r}; known: {', '.join(ENV_NAMES)}")


def rollout(env, act, z: np.ndarray, rng: np.random.Generator | None = None, chunk: int = 256):
    """Roll out a skill policy act(obs (M, D), z (M, d)) -> actions (M, A) in a batched env, once from each
    row of z (n, d), `chunk` rows at a time -> the location path (n, 1 + T * l, loc) of every inner step
    (l = 1 on PointEnv) and the external return (n,) (appendix G: the env's reward over every inner step).
    rng: PointEnv's reset generator (None: the batch's own). The evaluation of every skill script."""
    paths, returns = [], []
    for i in range(0, len(z), chunk):
        zc = z[i:i + chunk]
        s = env.reset(len(zc)) if rng is None else env.reset(len(zc), rng)
        path, ret = [s[:, None, list(env.loc_dims)]], np.zeros(len(zc))
        for _ in range(env.horizon):
            s = env.step(act(s, zc))
            path.append(env.trace)  # (chunk, l, loc)
            ret += env.reward
        paths.append(np.concatenate(path, 1))
        returns.append(ret)
    return np.concatenate(paths), np.concatenate(returns)


# ----------------------------------------------------------------------------------------------------
# MuJoCo (appendix I.2) and the linearizer checkpoint (appendix H)
def make_mujoco(name: str, horizon: int | None = None) -> gym.Env:
    """gymnasium's v5 env, or DKitty, with the authors' observations (obs dims 29/18/12/47/43) and horizon T."""
    if name not in MUJOCO:
        raise ValueError(f"unknown MuJoCo env {name!r}; known: {', '.join(MUJOCO)}")
    spec = MUJOCO[name]
    return gym.make(spec["id"], max_episode_steps=horizon or spec["horizon"], **spec["kwargs"])


# D'Kitty with random dynamics (appendix I.2: ROBEL's robot "with the setups provided by Sharma et al.
# (2020a)"): the env of [code] envs/robel/dkitty_redesign.py (the same file as google-research/dads'
# envs/dkitty_redesign.py) on its ROBEL base classes, rebuilt on the mujoco bindings. ROBEL's model files are
# in assets/dkitty (Apache-2.0; the folder's NOTICE names the source, the commit and the changes).
DKITTY_XML = os.path.join(os.path.dirname(os.path.abspath(__file__)), "assets", "dkitty", "dkitty_walk-v0.xml")
DKITTY_FRAME_SKIP = 40  # 0.0025 s x 40 = 0.1 s an env step
# each leg joint's target range, onto which the action in [-1, 1] maps linearly (ROBEL base_env.py qpos_range:
# hip, then knee-like, then foot joint; front right, front left, back left, back right)
DKITTY_JOINT_RANGE = np.array([(-0.5, 0.279), (0.0, np.pi / 2), (-2.0, 0.0), (-0.279, 0.5), (0.0, np.pi / 2),
                               (-2.0, 0.0), (-0.279, 0.5), (0.0, np.pi / 2), (-2.0, 0.0), (-0.5, 0.279),
                               (0.0, np.pi / 2), (-2.0, 0.0)])
DKITTY_MAX_JOINT_SPEED = np.pi  # rad/s: a target moves at most this far from the joint per second (qvel_range)
DKITTY_UPRIGHT = 0.95  # the episode ends when the torso's z axis has cosine < 0.95 with the world's
# the random dynamics, one value per kind drawn uniformly at every reset (dkitty_redesign.py's _reset, with
# dads' randomize_hfield=0.02): the 12 leg joints' damping and frictionloss, the 12 actuators' kp, every
# geom's sliding/torsional/rolling friction, the total mass, and every cell of the 120x120 height field
DKITTY_RANDOM = dict(damping=(0.1, 0.2), frictionloss=(0.001, 0.005), kp=(2.8, 3.2), friction_slide=(0.8, 1.2),
                     friction_spin=(0.003, 0.007), friction_roll=(5e-5, 1.5e-4), total_mass=(1.6, 2.0),
                     hfield=(0.0, 0.02))


def euler_rxyz_matrix(a: float, b: float, c: float) -> np.ndarray:
    """R = Rx(a) Ry(b) Rz(c): the torso's three hinge joints Rx, Ry, Rz in a chain (rotating axes)."""
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    return np.array([[cb * cc, -cb * sc, sb],
                     [ca * sc + sa * sb * cc, ca * cc - sa * sb * sc, -sa * cb],
                     [sa * sc - ca * sb * cc, sa * cc + ca * sb * sc, ca * cb]])


def matrix_euler_rxyz(m: np.ndarray) -> np.ndarray:
    """The rxyz Euler angles of a rotation matrix, b in [-pi/2, pi/2] (transforms3d's mat2euler(m, 'rxyz'),
    through which ROBEL's tracker reports the torso's angles: the joints' angles, canonicalized)."""
    cy = np.hypot(m[2, 2], m[1, 2])
    if cy > 4 * np.finfo(float).eps:
        return np.array([np.arctan2(-m[1, 2], m[2, 2]), np.arctan2(m[0, 2], cy), np.arctan2(-m[0, 1], m[0, 0])])
    return np.array([0.0, np.arctan2(m[0, 2], cy), np.arctan2(m[1, 0], m[1, 1])])


class DKitty(gym.Env):
    """D'Kitty walking on uneven ground with random dynamics (registered `DKitty-v0`).

    Observation (43): the torso's position (3, the slide joints Tx Ty Tz: x-y are the location dims) and
    rxyz Euler angles (3), the 12 leg joints' positions and velocities, the last action (12) and the upright
    value (the torso z axis' cosine with the world's). Action (12) in [-1, 1]: joint targets of position
    actuators, within DKITTY_JOINT_RANGE and at most DKITTY_MAX_JOINT_SPEED x 0.1 s from the joint. Reset
    redraws DKITTY_RANDOM from the env's seeded generator, then stands the robot 0.3 m up with every joint
    at 0; the episode terminates when upright < DKITTY_UPRIGHT. Two departures from [code]: its reset keeps
    the previous episode's last action in the first observation, here 0 (an episode's observations depend on
    its seed alone); and a step whose simulation diverged (MuJoCo then resets it) terminates here.
    The reward is the torso's progress along +y in metres (ROBEL's walking direction, the torso's y axis at
    reset), for appendix G's external returns only; [code] returns none, and no script trains on it.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, render_mode: str | None = None, camera_name: str = "trackingY", width: int = 160,
                 height: int = 160, xml: str = DKITTY_XML):
        import mujoco

        try:
            self.model = mujoco.MjModel.from_xml_path(xml)
        except ValueError as e:  # a missing or corrupt file: mujoco's error, first line
            raise ValueError(f"cannot load D'Kitty's model {xml}: {str(e).splitlines()[0]}") from None
        if (self.model.nq, self.model.nu) != (18, 12):
            raise ValueError(f"{xml} is not D'Kitty's model (nq {self.model.nq}, nu {self.model.nu}; want 18, 12)")
        self._mj = mujoco
        self.data = mujoco.MjData(self.model)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (43,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (12,), np.float32)
        self.render_mode, self._camera, self._size, self._renderer = render_mode, camera_name, (height, width), None
        self._center = DKITTY_JOINT_RANGE.mean(1)
        self._half = (DKITTY_JOINT_RANGE[:, 1] - DKITTY_JOINT_RANGE[:, 0]) / 2
        self._dt = self.model.opt.timestep * DKITTY_FRAME_SKIP
        self._hfield = self.model.hfield_adr[0], self.model.hfield_nrow[0] * self.model.hfield_ncol[0]
        self._mass = self.model.body_mass.copy(), self.model.body_inertia.copy()
        self._last_action = np.zeros(12)

    def _randomize(self):
        """DKITTY_RANDOM, in dkitty_redesign.py's order; all_same=True there: one value per kind."""
        m, u = self.model, lambda k, size=None: self.np_random.uniform(*DKITTY_RANDOM[k], size)
        m.dof_damping[6:] = u("damping")
        m.dof_frictionloss[6:] = u("frictionloss")
        kp = u("kp")
        m.actuator_gainprm[:, 0], m.actuator_biasprm[:, 1] = kp, -kp
        for i, k in enumerate(("friction_slide", "friction_spin", "friction_roll")):
            m.geom_friction[:, i] = u(k)
        m.body_mass[:], m.body_inertia[:] = self._mass  # from the file's, so that a seed alone sets the masses
        self._mj.mj_setTotalmass(m, u("total_mass"))  # scales every body's mass and inertia
        adr, n = self._hfield
        m.hfield_data[adr:adr + n] = u("hfield", n)

    def _diverged(self) -> int:
        """How often MuJoCo found a bad position, velocity or acceleration (and reset the simulation)."""
        w = self._mj.mjtWarning
        return sum(self.data.warning[k].number for k in (w.mjWARN_BADQPOS, w.mjWARN_BADQVEL, w.mjWARN_BADQACC))

    def _obs(self) -> np.ndarray:
        q, v = self.data.qpos, self.data.qvel
        rot = euler_rxyz_matrix(*q[3:6])
        return np.concatenate([q[:3], matrix_euler_rxyz(rot), q[6:], v[6:], self._last_action, [rot[2, 2]]])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._mj.mj_resetData(self.model, self.data)  # qpos = qvel = 0: standing, torso 0.3 m up
        self._randomize()
        self._mj.mj_forward(self.model, self.data)
        self._last_action = np.zeros(12)
        return self._obs(), {}

    def step(self, action):
        a = np.clip(np.asarray(action, np.float64), -1.0, 1.0)
        joints = self.data.qpos[6:]
        target = self._center + a * self._half
        # ROBEL's _apply_action_bounds: the target at most max speed x step duration away from the joint
        step = np.clip((target - joints) / self._dt, -DKITTY_MAX_JOINT_SPEED, DKITTY_MAX_JOINT_SPEED)
        self.data.ctrl[:] = joints + step * self._dt
        unstable, y = self._diverged(), self.data.qpos[1]
        self._mj.mj_step(self.model, self.data, DKITTY_FRAME_SKIP)
        # MuJoCo resets a diverged simulation to the model's initial state (with a warning): seen only after
        # falls, with random actions (docs/dkitty.md); the episode ends there, as the reset state is not
        # where the robot went
        unstable = self._diverged() > unstable
        self._last_action = a
        obs = self._obs()
        progress = 0.0 if unstable else float(self.data.qpos[1] - y)  # a reset state went nowhere
        return obs, progress, bool(obs[-1] < DKITTY_UPRIGHT or unstable), False, {"unstable": unstable}

    def render(self):
        if self._renderer is None:  # the robot's visible body is its collision geoms (group 4)
            self._renderer = self._mj.Renderer(self.model, *self._size)
            self._scene_option = self._mj.MjvOption()
            self._scene_option.geomgroup[4] = 1
        self._renderer.update_scene(self.data, self._camera, self._scene_option)
        return self._renderer.render()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


gym.register(id="DKitty-v0", entry_point=DKitty, max_episode_steps=None)


def load_linearizer(path: str, env_name: str | None = None):
    """(policy, meta) from a linearizer_sac.py checkpoint; refuses one made for another env.

    policy(obs (B, D) raw, goal (B, G) in [-1, 1]) -> deterministic action (B, A) in the env's units;
    meta: env, macro_step, loc_dims, obs_dim, act_dim, goal_dims (the state dims g spans; goal (B, G)).
    """
    if not os.path.isfile(path):
        raise ValueError(f"{path} is not a linearizer checkpoint (no such file)")
    st = os.stat(path)
    key = (os.path.realpath(path), st.st_ino, st.st_mtime_ns, st.st_size)  # a rewritten file is read again
    if key not in _LINEARIZERS:  # torch.export.load takes seconds; a script asks for the same file 2-3 times
        _LINEARIZERS[key] = _load_linearizer(path)
    policy, meta = _LINEARIZERS[key]
    if env_name is not None and meta.get("env") != env_name:
        raise ValueError(f"{path} is a linearizer for {meta.get('env')!r}, not for {env_name!r}")
    return policy, dict(meta)


_LINEARIZERS = {}  # (real path, inode, mtime, size) -> (policy, meta): each file is deserialized once per process


def _load_linearizer(path: str):
    import torch

    extra = {"meta.json": ""}
    log = logging.getLogger("torch.export")  # it logs a traceback before falling back to another format
    level = log.level
    log.setLevel(logging.CRITICAL)
    try:
        policy = torch.export.load(path, extra_files=extra).module()
        meta = json.loads(extra["meta.json"])
    except Exception as e:  # a truncated or foreign file
        raise ValueError(f"{path} is not a linearizer checkpoint ({type(e).__name__})") from None
    finally:
        log.setLevel(level)
    return policy, meta


def linearizer_id(policy) -> str:
    """A fingerprint of a linearizer's weights: sha256 over its parameters and buffers in order, 16 hex
    digits. The same weights give the same id whatever the file's bytes or name."""
    import hashlib

    h = hashlib.sha256()
    for k, v in policy.state_dict().items():
        h.update(k.encode())
        h.update(v.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


# ----------------------------------------------------------------------------------------------------
# skill policies (appendix I.5): what ibol.py and the baselines export beside checkpoint.pt for downstream.py
SKILL_POLICY = "skill_policy"  # meta.json's "kind"


def export_skill_policy(pi, norm, keep, low, high, meta: dict, path: str):
    """Save the frozen skill policy (obs (B, D) raw, z (B, d)) -> goal (B, G): the state normalization
    `norm`, the dims `keep` the policy sees (all but the location dims under --xyo), pi.mode(s, z) in
    (0, 1)^G and its map to the linearizer's goal box [low, high] (appendix I.5: the meta-controller runs
    the mode of the skill policy). A torch.export program with meta.json (env, method, dim_z, obs_dim,
    goal_dim, linearizer, epoch, seed, plus the linearizer's linearizer_id), written atomically and through
    memory, so the same weights give the same bytes."""
    import copy
    import io

    import torch

    class SkillPolicy(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.pi, self.norm = copy.deepcopy(pi).cpu().eval(), copy.deepcopy(norm).cpu().eval()  # --device
            self.register_buffer("keep", torch.as_tensor(list(keep), dtype=torch.long))
            self.register_buffer("low", torch.as_tensor(low, dtype=torch.float32).cpu().clone())
            self.register_buffer("high", torch.as_tensor(high, dtype=torch.float32).cpu().clone())

        def forward(self, obs, z):
            s = self.norm(obs).index_select(-1, self.keep)
            return self.low + (self.high - self.low) * self.pi.mode(s, z)

    meta = {"kind": SKILL_POLICY, **meta, "linearizer_id": linearizer_id(load_linearizer(meta["linearizer"])[0])}
    batch = torch.export.Dim("batch", min=1)
    program = torch.export.export(SkillPolicy(), (torch.zeros(2, meta["obs_dim"]), torch.zeros(2, meta["dim_z"])),
                                  dynamic_shapes=({0: batch}, {0: batch}))
    buf = io.BytesIO()
    torch.export.save(program, buf, extra_files={"meta.json": json.dumps(meta)})
    tmp = os.path.join(os.path.dirname(path), f".tmp{os.getpid()}.{os.path.basename(path)}")
    with open(tmp, "wb") as f:
        f.write(buf.getvalue())
    os.replace(tmp, path)


def load_skill_policy(path: str, env_name: str | None = None, linearizer: str | None = None):
    """(policy, meta) from a skill_policy.pt2; ValueError (one line) for a file that is not one, or one
    trained for another env or on another linearizer (compared by linearizer_id: the weights)."""
    import torch

    extra = {"meta.json": ""}
    log = logging.getLogger("torch.export")
    level = log.level
    log.setLevel(logging.CRITICAL)
    try:
        if not os.path.isfile(path):
            raise ValueError(f"{path} is not a skill policy (no such file)")
        try:
            policy = torch.export.load(path, extra_files=extra).module()
            meta = json.loads(extra["meta.json"])
        except Exception as e:
            raise ValueError(f"{path} is not a skill policy ({type(e).__name__})") from None
    finally:
        log.setLevel(level)
    if not isinstance(meta, dict) or meta.get("kind") != SKILL_POLICY:
        raise ValueError(f"{path} is not a skill policy (a linearizer or another export?)")
    if env_name is not None and meta.get("env") != env_name:
        raise ValueError(f"{path} is a skill policy for {meta.get('env')!r}, not for {env_name!r}")
    if linearizer is not None and meta.get("linearizer_id") != linearizer_id(load_linearizer(linearizer)[0]):
        raise ValueError(f"{path} was trained on the linearizer {meta.get('linearizer')!r} "
                         f"(id {meta.get('linearizer_id')}), not on {linearizer}")
    return policy, meta


def record_video(name: str, checkpoint: str, goal_fns, path: str, steps: int | None = None, every: int = 2,
                 size: int = 160, fps: int = 25) -> int:
    """An animated GIF of skills side by side on the rendered MuJoCo env under the frozen linearizer.

    Optional (--capture-video in the scripts); nothing else depends on it. goal_fns[k](obs (D,) raw) -> the
    goal (G,) in [-1, 1] of skill k, asked every macro step; `steps` inner steps (default: the horizon), a
    frame every `every` of them. Rendering is headless: MUJOCO_GL=egl unless already set (software, about
    80 ms a frame on two cores). Returns the number of frames written.
    """
    import torch
    from PIL import Image

    if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        os.environ.setdefault("MUJOCO_GL", "egl")  # read when the first renderer is made
    policy, meta = load_linearizer(checkpoint, name)
    spec = MUJOCO[name]
    envs = [gym.make(spec["id"], max_episode_steps=spec["horizon"], render_mode="rgb_array",
                     camera_name=spec.get("camera", "track"), width=size, height=size, **spec["kwargs"])
            for _ in goal_fns]
    obs = [e.reset(seed=k)[0].astype(np.float32) for k, e in enumerate(envs)]
    done, frames, goals = [False] * len(envs), [], None
    for t in range(steps or spec["horizon"]):
        if t % meta["macro_step"] == 0:  # a new goal every macro step, as in LinearizedBatch
            goals = [np.asarray(fn(o), np.float32) for fn, o in zip(goal_fns, obs)]
        for k, e in enumerate(envs):
            if not done[k]:  # an env that ended holds its last frame
                with torch.no_grad():
                    a = policy(torch.as_tensor(obs[k])[None], torch.as_tensor(goals[k])[None])[0].numpy()
                o, _, term, trunc, _ = e.step(a)
                obs[k], done[k] = o.astype(np.float32), term or trunc
        if t % every == 0:
            frames.append(Image.fromarray(np.concatenate([e.render() for e in envs], 1)))
    for e in envs:
        e.close()
    tmp = os.path.join(os.path.dirname(os.path.abspath(path)), f".tmp{os.getpid()}.gif")
    frames[0].save(tmp, save_all=True, append_images=frames[1:], duration=1000 // fps, loop=0)
    os.replace(tmp, path)  # atomic, like every file a run writes
    return len(frames)


def _linearized_worker(conn, name: str, checkpoint: str | None, macro_step: int):
    """A worker process: steps a batch of MuJoCo envs under the frozen linearizer (or random actions).

    Every reply is ("ok", payload) or ("error", one line); Ctrl-C is left to the main process (a terminal
    sends it to the whole process group), and a closed pipe (the main process gone) ends the worker quietly.
    """
    import torch

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    torch.set_num_threads(1)
    try:
        policy = load_linearizer(checkpoint, name)[0] if checkpoint else None
        loc = list(MUJOCO[name]["loc_dims"])
        envs, obs, done, fell = [], None, None, None
        while True:
            cmd, data = conn.recv()
            if cmd == "reset":  # data: one seed per env
                while len(envs) < len(data):
                    envs.append(make_mujoco(name))
                for e, s in zip(envs, data):
                    e.action_space.seed(int(s))  # the random-action baseline is seeded too
                obs = np.stack([e.reset(seed=int(s))[0] for e, s in zip(envs, data)]).astype(np.float32)
                done, fell = np.zeros(len(data), bool), np.zeros(len(data), bool)  # fell: terminated, not truncated
                conn.send(("ok", obs))
            elif cmd == "step":  # data: goals (n, D); returns obs, the location at every inner step, done,
                goals = torch.as_tensor(data, dtype=torch.float32)  # and the env's reward summed over the steps
                trace = np.repeat(obs[:, None, loc], macro_step, 1)
                reward = np.zeros(len(obs))
                for k in range(macro_step):
                    live = np.flatnonzero(~done)
                    if len(live) == 0:
                        break
                    if policy is None:
                        actions = [envs[i].action_space.sample() for i in live]
                    else:
                        with torch.no_grad():
                            actions = policy(torch.as_tensor(obs[live]), goals[live]).numpy()
                    for i, a in zip(live, actions):
                        o, r, term, trunc, _ = envs[i].step(a)
                        obs[i], done[i], fell[i] = o, term or trunc, term
                        reward[i] += r
                    trace[:, k:] = obs[:, None, loc]
                conn.send(("ok", (obs.copy(), trace, done.copy(), fell.copy(), reward)))
            elif cmd == "act":  # data: raw env actions (n, A), one env step of each live env (no linearizer)
                for i in np.flatnonzero(~done):
                    o, _, term, trunc, _ = envs[i].step(data[i])
                    obs[i], done[i], fell[i] = o, term or trunc, term
                conn.send(("ok", (obs.copy(), done.copy(), fell.copy())))
            elif cmd == "close":
                conn.close()
                return
    except (EOFError, OSError, KeyboardInterrupt):  # the main process is gone or going
        return
    except Exception as e:  # reported by the main process as one line
        conn.send(("error", f"{type(e).__name__}: {str(e).splitlines()[0][:200] if str(e) else ''}"))
        sys.exit(1)


class WorkerDied(RuntimeError):
    """A LinearizedBatch worker process ended or failed; the message is one line naming it."""


class LinearizedBatch:
    """n linearized MuJoCo envs stepped by worker processes (appendix H: the linearized environment).

    The action is a goal g in [-1, 1]^G (G = the checkpoint's goal dims) held for `macro_step` inner steps
    of the frozen deterministic linearizer (checkpoint=None: uniform random inner actions, the coverage
    baseline); an env that terminates holds its last observation. After `step`, `trace`
    (n, macro_step, len(loc_dims)) holds the location at every inner step, `done` (n,) which envs have
    ended (a fall or the time limit at the horizon's last inner step), `terminated` (n,) which of them fell
    (gymnasium's terminated: no value after it, where the time limit has one), and `reward` (n,) the env's
    own reward (gymnasium's v5 reward with the settings of MUJOCO) summed over the inner steps of the macro
    step: the external return of appendix G. Each worker steps a
    whole batch per message: one process per env pays a pipe round trip per step, slower on two cores.
    `act` steps the raw envs once with given actions instead (linearizer_sac.py's own rollouts, --workers).
    """

    def __init__(self, name: str, checkpoint: str | None, seed: int, workers: int = 2,
                 macro_step: int | None = None):
        import multiprocessing as mp

        self.meta = load_linearizer(checkpoint, name)[1] if checkpoint else {}
        self.macro_step = macro_step or self.meta.get("macro_step", 1)
        horizon = MUJOCO[name]["horizon"]
        if horizon % self.macro_step:
            raise ValueError(f"macro step {self.macro_step} does not divide {name}'s horizon {horizon}")
        self.name, self.horizon = name, horizon // self.macro_step
        env = make_mujoco(name)
        dim = env.observation_space.shape[0]
        self.observation_space = env.observation_space
        # the goal spans the checkpoint's goal dims (all D dims in the paper; linearizer_sac.py --goal-dims)
        goal_dim = len(self.meta.get("goal_dims", range(dim)))
        self.action_space = gym.spaces.Box(-1.0, 1.0, (goal_dim,), np.float32)
        self.loc_dims = MUJOCO[name]["loc_dims"]
        self.loc_range = None  # no fixed range on MuJoCo: the metrics fall back to min-max
        env.close()
        self.np_random, _ = seeding.np_random(seed)
        # The workers are forked by a forkserver where the platform has one: the server imports the main
        # script once, and every worker of every batch is a fork of it. Under "spawn" each worker of each
        # batch imported the script again (torch, matplotlib, ...: seconds; benchmarks/startup.py run:). No
        # plain fork of this process: torch's thread pools do not survive it, and the server has run no op.
        method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
        ctx = mp.get_context(method)
        if method == "forkserver":  # read when the server starts, once per process
            ctx.set_forkserver_preload(["__main__", __name__, "torch"])
        self._conns, self._procs = [], []
        for _ in range(workers):
            parent, child = ctx.Pipe()
            p = ctx.Process(target=_linearized_worker, args=(child, name, checkpoint, self.macro_step),
                            daemon=True)
            p.start()
            child.close()  # only the worker holds its end now, so its death reads as end-of-file here
            self._conns.append(parent)
            self._procs.append(p)
        self._split = None

    def _died(self, i: int, why: str = "") -> WorkerDied:
        """The one-line error for worker i, with its exit code once the process is gone (negative: the
        signal that killed it); the other workers are stopped."""
        p, n = self._procs[i], len(self._procs)
        p.join(timeout=2)
        code = p.exitcode
        how = ("still running" if code is None else
               f"exit code {code}, killed by signal {-code}" if code < 0 else f"exit code {code}")
        self.close(force=True)
        return WorkerDied(f"{self.name} worker {i + 1} of {n} (pid {p.pid}) died ({how})"
                          + (f": {why}" if why else ""))

    def _send(self, i: int, msg):
        try:
            self._conns[i].send(msg)
        except OSError:  # BrokenPipeError: the worker is gone
            raise self._died(i) from None

    def _recv(self, i: int):
        try:
            status, payload = self._conns[i].recv()
        except (EOFError, OSError):  # the worker died while we waited: end of file at once
            raise self._died(i) from None
        if status == "error":
            raise self._died(i, payload)
        return payload

    def reset(self, n: int, seeds: np.ndarray | None = None) -> np.ndarray:
        """n envs reset with the given seeds (default: drawn from this batch's generator) -> obs (n, D)."""
        seeds = self.np_random.integers(0, 2**31 - 1, n) if seeds is None else np.asarray(seeds)
        self._split = np.array_split(np.arange(n), len(self._conns))
        for i, idx in enumerate(self._split):
            self._send(i, ("reset", seeds[idx]))
        return np.concatenate([self._recv(i) for i in range(len(self._conns))])

    def step(self, goals: np.ndarray) -> np.ndarray:
        for i, idx in enumerate(self._split):
            self._send(i, ("step", np.asarray(goals, np.float32)[idx]))
        obs, trace, done, fell, reward = zip(*[self._recv(i) for i in range(len(self._conns))])
        self.trace, self.done, self.reward = np.concatenate(trace), np.concatenate(done), np.concatenate(reward)
        self.terminated = np.concatenate(fell)
        return np.concatenate(obs)

    def act(self, actions: np.ndarray) -> np.ndarray:
        """One raw env step of every live env with its action (n, A) -> obs (n, D); `done` and `terminated`
        as after `step`."""
        for i, idx in enumerate(self._split):
            self._send(i, ("act", np.asarray(actions, np.float32)[idx]))
        obs, done, fell = zip(*[self._recv(i) for i in range(len(self._conns))])
        self.done, self.terminated = np.concatenate(done), np.concatenate(fell)
        return np.concatenate(obs)

    def close(self, force: bool = False):
        """Stop the workers (force: kill them without asking, after one has died)."""
        for c, p in zip(self._conns, self._procs):
            if not force and p.is_alive():
                try:
                    c.send(("close", None))
                    p.join(timeout=5)
                except OSError:
                    pass
            if p.is_alive():
                p.kill()
                p.join(timeout=2)
            c.close()
        self._conns, self._procs = [], []
