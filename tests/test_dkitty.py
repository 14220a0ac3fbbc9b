"""D'Kitty with random dynamics (pointenv.DKitty): the env checker, determinism per seed, the random
dynamics' ranges and their redraw at reset, the action map, the termination rule, a bad model file."""
import shutil
import warnings

import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pointenv


def test_check_env_passes_and_the_model_is_dkittys():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = pointenv.make_mujoco("DKitty")
        check_env(env.unwrapped, skip_render_check=True)
    # the checker warns that a same-seed step differs when anything outlives reset (it did for the masses)
    assert not [w for w in caught if "not equal" in str(w.message)]
    m = env.unwrapped.model
    assert (m.nq, m.nv, m.nu) == (18, 18, 12) and env.observation_space.shape == (43,)
    assert m.opt.timestep == 0.0025 and env.spec.max_episode_steps == 200
    assert m.nbuffer < 1_000_000  # an evaluation holds 1000 models per worker (an 800 px skybox made it 12 MB each)
    assert mujoco.mj_getTotalmass(mujoco.MjModel.from_xml_path(pointenv.DKITTY_XML)) == pytest.approx(1.834)
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs, np.r_[np.zeros(42), 1.0])  # standing, every joint at 0, upright
    env.close()


def test_the_same_seed_gives_the_same_episode_and_another_seed_other_dynamics():
    def episode(seed, n=12):
        env = pointenv.make_mujoco("DKitty")
        env.action_space.seed(7)
        out = [env.reset(seed=seed)[0]] + [env.step(env.action_space.sample())[0] for _ in range(n)]
        m = env.unwrapped.model
        dyn = np.r_[m.dof_damping[6:], m.actuator_gainprm[:, 0], m.geom_friction[0], m.body_mass, m.hfield_data]
        env.close()
        return np.array(out), dyn

    a, da = episode(3)
    b, db = episode(3)
    c, dc = episode(4)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(da, db)
    assert not np.array_equal(da, dc) and not np.array_equal(a, c)


def test_each_random_dynamics_range_is_drawn_within_its_bounds_and_redrawn_at_reset():
    env = pointenv.DKitty()
    m, lo_hi = env.model, pointenv.DKITTY_RANDOM
    file_mass = m.body_mass.copy()
    draws = []
    for k in range(5):
        env.reset(seed=10 + k) if k == 0 else env.reset()  # later resets draw from the same generator
        values = {"damping": m.dof_damping[6:], "frictionloss": m.dof_frictionloss[6:],
                  "kp": m.actuator_gainprm[:, 0], "friction_slide": m.geom_friction[:, 0],
                  "friction_spin": m.geom_friction[:, 1], "friction_roll": m.geom_friction[:, 2],
                  "total_mass": np.array([mujoco.mj_getTotalmass(m)]), "hfield": m.hfield_data}
        for key, v in values.items():
            lo, hi = lo_hi[key]
            assert np.all((v >= lo) & (v <= hi)), key
            if key != "hfield":  # all_same=True: one value for every element of a kind
                assert np.all(v == v[0]), key
        assert np.all(m.dof_damping[:6] == 0) and np.all(m.actuator_biasprm[:, 1] == -m.actuator_gainprm[:, 0])
        assert m.hfield_data.std() > 0.004  # 14400 cells, each its own draw (uniform on [0, 0.02]: std 0.0058)
        np.testing.assert_allclose(m.body_mass / m.body_mass.sum(), file_mass / file_mass.sum())  # one scale
        draws.append(np.r_[[values[k][0] for k in values if k != "hfield"], m.hfield_data[:3]])
    draws = np.array(draws)
    assert np.all(draws.std(0) > 0)  # every kind took another value at every reset


def test_euler_angles_match_mujocos_torso_frame():
    """The torso's rotation from its three hinge joints (rxyz) equals MuJoCo's body frame, and the angles
    come back from it; upright (the last observation) is its [2, 2] entry."""
    env = pointenv.DKitty()
    env.reset(seed=0)
    env.data.qpos[3:6] = [0.3, -0.2, 1.1]
    mujoco.mj_forward(env.model, env.data)
    body = env.data.xmat[mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, "kitty_frame")].reshape(3, 3)
    rot = pointenv.euler_rxyz_matrix(0.3, -0.2, 1.1)
    np.testing.assert_allclose(rot, body, atol=1e-12)
    np.testing.assert_allclose(pointenv.matrix_euler_rxyz(rot), [0.3, -0.2, 1.1], atol=1e-12)
    obs = env._obs()
    np.testing.assert_allclose(obs[3:6], [0.3, -0.2, 1.1], atol=1e-12)
    assert obs[-1] == pytest.approx(np.cos(0.3) * np.cos(-0.2), abs=1e-12)
    # past b = pi/2 the angles are canonicalized as transforms3d does: (a + pi, pi - b, c + pi)
    np.testing.assert_allclose(pointenv.matrix_euler_rxyz(pointenv.euler_rxyz_matrix(0.1, 2.0, 0.2)),
                               [0.1 - np.pi, np.pi - 2.0, 0.2 - np.pi], atol=1e-12)


def test_the_action_maps_onto_joint_targets_at_most_pi_tenths_from_the_joints():
    env = pointenv.DKitty()
    env.reset(seed=0)
    a = np.zeros(12)
    a[[0, 1, 2]] = [-1.0, 1.0, 0.8]  # hip to -0.5, knee to pi/2 (each cut to 0.1 pi from 0), foot to -0.2
    env.step(a)
    lo, hi = pointenv.DKITTY_JOINT_RANGE.T
    np.testing.assert_allclose(env.data.ctrl[:3], [-0.1 * np.pi, 0.1 * np.pi, -0.2], atol=1e-12)
    np.testing.assert_allclose(env._last_action[:3], [-1.0, 1.0, 0.8])
    env.reset(seed=0)
    env.step(np.full(12, 5.0))  # clipped to 1: the top of each range, or 0.1 pi from 0
    np.testing.assert_allclose(env.data.ctrl, np.minimum(hi, 0.1 * np.pi), atol=1e-12)
    assert np.all(env._last_action == 1.0)


def test_a_tipped_torso_or_a_diverged_step_terminates_and_the_standing_pose_runs_to_the_time_limit():
    env = pointenv.make_mujoco("DKitty")
    env.reset(seed=1)
    hold = -pointenv.DKITTY_JOINT_RANGE.mean(1) / np.ptp(pointenv.DKITTY_JOINT_RANGE, 1) * 2  # targets 0
    steps, ret, y0 = 0, 0.0, env.unwrapped.data.qpos[1]
    while True:
        obs, r, term, trunc, _ = env.step(hold.astype(np.float32))
        steps, ret = steps + 1, ret + r
        assert obs[-1] > 0.99
        if term or trunc:
            break
    assert steps == 200 and trunc and not term
    assert ret == pytest.approx(obs[1] - y0, abs=1e-12) and abs(ret) < 0.05  # the reward: +y progress, here none
    env.reset(seed=1)
    env.unwrapped.data.qvel[3] = 30.0  # spun about x: it rolls over within a step
    obs, _, term, trunc, _ = env.step(hold.astype(np.float32))
    assert term and not trunc and obs[-1] < pointenv.DKITTY_UPRIGHT
    env.reset(seed=1)
    env.unwrapped.data.qvel[1] = 2.0  # slid along +y at 2 m/s: the reward is the step's +y progress
    obs, r, _, _, _ = env.step(hold.astype(np.float32))
    assert r == pytest.approx(obs[1]) and 0.02 < r < 0.2
    env.reset(seed=1)
    env.unwrapped.data.qvel[8] = 1e12  # diverges: MuJoCo resets the simulation, and the episode ends
    obs, r, term, _, info = env.step(hold.astype(np.float32))
    assert term and info["unstable"] and obs[-1] > 0.99 and r == 0.0  # standing again: the reset state, not the robot's
    env.close()


def test_a_missing_or_corrupt_model_file_is_one_clear_error(tmp_path):
    with pytest.raises(ValueError, match="cannot load D'Kitty's model") as e:
        pointenv.DKitty(xml=str(tmp_path / "missing.xml"))
    assert "\n" not in str(e.value)
    folder = tmp_path / "dkitty"
    shutil.copytree(pointenv.os.path.dirname(pointenv.DKITTY_XML), folder)
    main = folder / "dkitty_walk-v0.xml"
    main.write_text(main.read_text()[:900])  # cut off mid-file
    with pytest.raises(ValueError, match="cannot load D'Kitty's model") as e:
        pointenv.DKitty(xml=str(main))
    assert "\n" not in str(e.value)
    shutil.copy(pointenv.DKITTY_XML, main)  # whole again, but a mesh the model needs is gone
    (folder / "meshes" / "bulkhead_low_poly3.stl").unlink()
    with pytest.raises(ValueError, match="cannot load D'Kitty's model.*bulkhead_low_poly3") as e:
        pointenv.DKitty(xml=str(main))
    assert "\n" not in str(e.value)
