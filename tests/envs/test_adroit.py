"""Adroit Door and Pen in DP3's setting, and their planning experts, at tiny budgets."""

from pathlib import Path

import mujoco
import numpy as np
import pytest
import yaml

from densepolicy.demos import replay, rollout, start_stats
from densepolicy.envs import SUITES, make_env
from densepolicy.envs.adroit import AdroitEnv, door_success, orientation_similarity, pen_success, reset_seed
from densepolicy.experts.mppi import MPPI, MPPIConfig
from densepolicy.params.settings import load_settings, parse_settings

PARAMS = Path(__file__).parents[2] / "params.yaml"
SETTINGS = load_settings(PARAMS)
make_expert = SUITES["adroit"].make_expert
TINY_PLANNER = {"samples": 8, "horizon": 6, "knot_every": 3, "noise": 0.3, "temperature": 0.3, "threads": 1}


def settings(task, **overrides):
    return {**SETTINGS.demo_settings(task).env_settings(), **overrides}


def expert_settings(task):
    return {**SETTINGS.demo_settings(task).expert, "planner": TINY_PLANNER}


@pytest.mark.parametrize(
    "task, camera, camera_pos, near",
    [
        ("adroit-door", "top", (0.0, 0.0, 1.5), "S_handle"),
        ("adroit-pen", "vil_camera", (0.0, -0.8, 0.8), "object_top"),
    ],
)
def test_dp3_camera_renders_a_world_frame_cloud_of_the_scene(task, camera, camera_pos, near):
    with AdroitEnv(task, **settings(task)) as env:
        obs, _ = env.reset(0)
        camera_id = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        np.testing.assert_allclose(env.model.cam_pos[camera_id], camera_pos)
        cloud = obs["point_cloud"]
        low, high = np.asarray(settings(task)["crop_box"])
        assert cloud.shape == (512, 3) and len(np.unique(cloud, axis=0)) == 512
        assert np.all((cloud >= low) & (cloud <= high))
        # World frame: the handle (Door) or the pen (Pen) is where the simulator puts it, to 3 cm.
        site = env.data.site_xpos[mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_SITE, near)]
        assert np.linalg.norm(cloud - site, axis=1).min() < 0.03
        assert obs["image"].shape == (SETTINGS.demos.image_size,) * 2 + (3,) and obs["image"].std() > 10


@pytest.mark.parametrize("task, state_dim, action_dim", [("adroit-door", 39, 28), ("adroit-pen", 45, 24)])
def test_observations_and_actions_have_dp3s_layout(task, state_dim, action_dim):
    with AdroitEnv(task, obs_keys=("state", "agent_pos")) as env:
        obs, _ = env.reset(0)
        hand = env.data.qpos[4:-2] if task == "adroit-door" else env.data.qpos[:-6]
        assert obs["state"].shape == (state_dim,) and env.model.nu == action_dim
        np.testing.assert_array_equal(obs["agent_pos"], hand.astype(np.float32))
        assert obs["agent_pos"].shape == (24,)


def test_door_success_is_dp3s_hinge_threshold_on_constructed_states():
    assert not door_success(1.4) and door_success(1.4001)
    with AdroitEnv("adroit-door", obs_keys=("state",)) as env:
        env.reset(0)
        for hinge, expected in ((1.37, False), (1.41, True)):  # 1.37 passes gymnasium-robotics' own test (>= 1.35)
            env.data.qpos[env.env.door_hinge_addrs] = hinge
            mujoco.mj_forward(env.model, env.data)
            assert env.success() == (expected, False)


def _rotated(quat, degrees, axis=(1.0, 0.0, 0.0)):
    turn, out = np.zeros(4), np.zeros(4)
    mujoco.mju_axisAngle2Quat(turn, np.asarray(axis), np.deg2rad(degrees))
    mujoco.mju_mulQuat(out, quat, turn)
    return out


def test_pen_success_is_orientation_only_and_a_dropped_pen_ends_the_episode():
    assert pen_success(0.951) and not pen_success(0.95)
    with AdroitEnv("adroit-pen", obs_keys=("state",)) as env:
        env.reset(0)
        model, data, target = env.model, env.data, env.env.target_obj_body_id
        mujoco.mj_forward(model, data)
        aligned = data.xquat[env.env.obj_body_id].copy()
        # cos 17 deg = 0.956 passes, cos 20 deg = 0.940 fails; the pen is far from the target position
        # (gymnasium-robotics would also need it within 0.075 m, DP3 does not).
        for degrees, expected in ((0.0, True), (17.0, True), (20.0, False)):
            model.body_quat[target] = _rotated(aligned, degrees)
            mujoco.mj_forward(model, data)
            assert env.success() == (expected, False), degrees
        # Lower the pen 1 m along whichever of its slide joints points along world z.
        slides = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name) for name in ("OBJTx", "OBJTy", "OBJTz")]
        vertical = max(slides, key=lambda joint: abs(data.xaxis[joint][2]))
        data.qpos[model.jnt_qposadr[vertical]] -= np.sign(data.xaxis[vertical][2])
        mujoco.mj_forward(model, data)
        assert data.xpos[env.env.obj_body_id][2] < 0.075 and env.success() == (False, True)


def test_orientation_similarity_is_the_cosine_of_the_axes():
    assert orientation_similarity([0, 0, 2], [0, 1, 1]) == pytest.approx(np.cos(np.pi / 4))


def test_episode_starts_are_seeded_and_the_splits_are_disjoint():
    demo = {reset_seed("demo", k) for k in range(200)}
    evaluation = {reset_seed("eval", k) for k in range(200)}
    assert len(demo) == len(evaluation) == 200 and not demo & evaluation
    assert reset_seed("demo", 3, seed=1) != reset_seed("demo", 3) == reset_seed("demo", 3)
    with AdroitEnv("adroit-pen", obs_keys=("state",)) as a, AdroitEnv("adroit-pen", obs_keys=("state",)) as b:
        np.testing.assert_array_equal(a.reset(5)[0]["state"], b.reset(5)[0]["state"])
        assert not np.array_equal(a.reset(5, "eval")[0]["state"], b.reset(5)[0]["state"])


@pytest.mark.parametrize("task", ["adroit-door", "adroit-pen"])
def test_rollout_predictions_equal_what_env_step_does(task):
    with AdroitEnv(task, obs_keys=("state",)) as env:
        env.reset(1)
        for _ in range(3):  # a state with contacts and a warm-started solver
            env.step(np.zeros(env.model.nu), observe=False)
        planner = MPPI(
            env.model,
            lambda *args: np.zeros(1),
            env.action_to_ctrl,
            env.frame_skip,
            MPPIConfig(),
            np.random.default_rng(0),
        )
        actions = np.random.default_rng(1).uniform(-1, 1, (1, 5, env.model.nu))
        sensordata, qpos = planner.rollout(env.data, actions)
        for t, action in enumerate(actions[0]):
            env.step(action, observe=False)
            # Both expert costs read only these two: each must be the step's, bit for bit.
            np.testing.assert_array_equal(qpos[0, t], env.data.qpos)
            np.testing.assert_array_equal(sensordata[0, t], env.data.sensordata)


def _executed_cost(expert, env, policy, steps):
    sensordata, qpos, actions = [], [], []
    for _ in range(steps):
        action = policy()
        env.step(action, observe=False)
        sensordata.append(env.data.sensordata.copy())
        qpos.append(env.data.qpos.copy())
        actions.append(action)
    return float(expert.cost(np.stack(sensordata)[None], np.stack(qpos)[None], np.stack(actions)[None])[0])


def test_the_pen_planner_lowers_its_cost_below_holding_the_start_pose():
    with AdroitEnv("adroit-pen", obs_keys=("state",)) as env:
        expert = make_expert(env, {"planner": {**TINY_PLANNER, "samples": 16, "horizon": 10}})
        env.reset(1)
        expert.reset()
        planned = _executed_cost(expert, env, expert, steps=8)
        env.reset(1)
        expert.reset()  # the target axis the cost reads is the episode's
        # The fair baseline: the hand holds its start pose, each position actuator aimed at its joint's
        # angle now (random actions drop the pen, which is easy to beat).
        joints = env.model.jnt_qposadr[env.model.actuator_trnid[:, 0]]
        hold = env.ctrl_to_action(env.data.qpos[joints].copy()).astype(np.float32)
        held = _executed_cost(expert, env, lambda: hold, steps=8)
        assert planned < held


def test_the_door_approach_brings_the_palm_to_the_handle():
    with AdroitEnv("adroit-door", obs_keys=("state",)) as env:
        expert = make_expert(env, expert_settings("adroit-door"))
        env.reset(0)
        expert.reset()
        start = env.start_difficulty()
        for _ in range(expert.approach_steps):
            env.step(expert(), observe=False)
        # Measured on starts 0-3: 0.14-0.15 m from the handle, 0.11-0.12 m short of the pre-grasp target, with
        # ARTz and ARRx still 0.1 behind their set points. 50 or 60 approach steps, or set points that also
        # cancel gravity (mj_inverse), ended within 1-3 cm of that; the planner closes the rest (5-8 cm by step 50).
        assert env.start_difficulty() < 0.17 and start > 0.3


@pytest.mark.parametrize("task", ["adroit-door", "adroit-pen"])
def test_the_expert_is_deterministic_and_its_demo_replays_open_loop(task):
    def demo():
        with make_env(task, **settings(task, episode_length=12, obs_keys=("agent_pos",))) as env:
            demo_settings = SETTINGS.demo_settings(task)
            episode, success = rollout(env, make_expert(env, expert_settings(task)), 0, demo_settings, SUITES["adroit"])
            final = env.data.qpos.copy()
            replayed = replay(env, 0, episode["action"], demo_settings, SUITES["adroit"])
            return episode, success, final, replayed, env.data.qpos.copy()

    episode, success, final, replayed, replay_final = demo()
    again, *_ = demo()
    assert episode["action"].shape == (12, 28 if task == "adroit-door" else 24)
    np.testing.assert_array_equal(episode["action"], again["action"])
    np.testing.assert_array_equal(final, replay_final)
    assert replayed == success


def test_start_stats_compare_kept_failed_and_evaluation_starts():
    stats = start_stats("adroit-pen", [0, 2], SETTINGS.demo_settings("adroit-pen"), eval_episodes=5)
    assert "degrees" in stats["measure"]
    assert (stats["kept"]["n"], stats["failed"]["n"], stats["eval"]["n"]) == (2, 1, 5)
    assert 0 <= stats["eval"]["min"] <= stats["eval"]["mean"] <= stats["eval"]["max"] <= 180


def test_bad_settings_fail_with_a_message_naming_the_key():
    with pytest.raises(ValueError, match=r"^task: unknown task 'adroit-hammer'"):
        make_env("adroit-hammer")
    with AdroitEnv("adroit-pen", obs_keys=("state",)) as env:
        with pytest.raises(
            ValueError, match=r"^adroit.adroit-pen.expert.planner.horizn: unknown key; expected one of samples, horizon"
        ):
            make_expert(env, {"planner": {"horizn": 3}})
        with pytest.raises(ValueError, match=r"^adroit.adroit-pen.expert.plan: unknown key; expected one of planner"):
            make_expert(env, {"plan": {}})
        with pytest.raises(ValueError, match=r"^adroit.adroit-pen.expert.planner.samples: expected an integer >= 1"):
            make_expert(env, {"planner": {**TINY_PLANNER, "samples": 0}})
        with pytest.raises(
            ValueError, match=r"^adroit.adroit-pen.expert.planner: missing; expected a mapping of samples"
        ):
            make_expert(env, None)
    params = yaml.safe_load(PARAMS.read_text())
    params["adroit"] = {"tasks": ["adroit-door"]}
    with pytest.raises(ValueError, match=r"^adroit.adroit-door: missing section"):
        parse_settings(params)


def test_adroit_settings_layer_over_the_demo_settings():
    door = SETTINGS.demo_settings("adroit-door")
    assert door.camera == "top" and door.depth_size == 84 and door.episode_length == 200
    assert door.n_points == SETTINGS.demos.n_points and door.expert["approach_steps"] == 35
    assert SETTINGS.demo_settings("reach-v3") == SETTINGS.demos
    assert SETTINGS.env_settings("adroit-door")["episode_length"] == 200, "scored at the last step: its own length"
    assert SETTINGS.env_settings("reach-v3")["episode_length"] == SETTINGS.evaluate.episode_length
