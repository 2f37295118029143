"""MetaWorld wrapper: seeded episode starts, observation shapes, world-frame point clouds, clear errors."""

import subprocess
import sys

import numpy as np
import pytest

from densepolicy.envs import METAWORLD_TASKS
from densepolicy.envs.metaworld import SPLITS, TASKS, MetaWorldEnv, episode_seed
from densepolicy.envs.observations import pixel_rays, sample, unproject


@pytest.fixture(scope="module")
def env():
    with MetaWorldEnv("bin-picking-v3") as env:
        yield env


def test_all_fifty_tasks_are_available_by_name_and_the_static_list_is_metaworlds():
    import metaworld

    assert len(TASKS) == 50 and "peg-insert-side-v3" in TASKS
    assert METAWORLD_TASKS == TASKS == tuple(metaworld.env_dict.ALL_V3_ENVIRONMENTS)


def test_unknown_task_is_a_one_line_error_listing_the_valid_names():
    with pytest.raises(ValueError) as error:
        MetaWorldEnv("bin-picking-v2")
    message = str(error.value)
    assert "\n" not in message and "'bin-picking-v2'" in message
    assert all(task in message for task in TASKS)


def test_demo_and_eval_episodes_never_share_a_start():
    demo = {episode_seed("demo", k) for k in range(500)}
    evaluation = {episode_seed("eval", k) for k in range(500)}
    assert len(demo) == len(evaluation) == 500 and not demo & evaluation
    with pytest.raises(ValueError, match="split: unknown value 'test'"):
        episode_seed("test", 0)
    assert SPLITS == ("demo", "eval")


def test_an_episode_always_starts_from_the_same_state(env):
    first, _ = env.reset(3)
    other, _ = env.reset(4)
    again, _ = env.reset(3)
    assert np.array_equal(first["state"], again["state"]) and np.array_equal(first["point_cloud"], again["point_cloud"])
    assert not np.allclose(first["state"][4:7], other["state"][4:7])  # the object moved
    eval_start, _ = env.reset(3, split="eval")
    assert not np.allclose(first["state"][4:7], eval_start["state"][4:7])


def test_observation_shapes_and_agent_pos(env):
    obs, _ = env.reset(0)
    assert obs["state"].shape == (39,) and obs["state"].dtype == np.float32
    assert np.array_equal(obs["agent_pos"], obs["state"][:4])
    assert np.allclose(obs["agent_pos"][:3], env.env.get_endeff_pos(), atol=1e-6)
    assert obs["image"].shape == (84, 84, 3) and obs["image"].dtype == np.uint8 and obs["image"].std() > 10
    assert obs["point_cloud"].shape == (512, 3) and obs["point_cloud"].dtype == np.float32
    obs, reward, terminated, truncated, info = env.step(env.expert_action())
    assert set(obs) == {"state", "agent_pos", "image", "point_cloud"}
    # One step from the start: no success yet, and the episode goes on.
    assert not info["success"] and not terminated and not truncated


def test_an_expert_episode_terminates_at_the_first_success_and_a_zero_action_one_is_truncated():
    def steps_until_the_end(env, action) -> tuple[int, bool, bool, dict]:
        env.reset(0)
        for step in range(1, 61):
            _, _, terminated, truncated, info = env.step(action())
            if terminated or truncated:
                return step, terminated, truncated, info
        raise AssertionError("the episode did not end after episode_length steps")

    with MetaWorldEnv("reach-v3", episode_length=60, obs_keys=("state",)) as env:
        step, terminated, truncated, info = steps_until_the_end(env, env.expert_action)
        assert terminated and info["success"] and not truncated and step < 60
        step, terminated, truncated, info = steps_until_the_end(env, lambda: np.zeros(4, dtype=np.float32))
        assert truncated and not terminated and not info["success"] and step == 60


def test_point_cloud_is_in_the_world_frame_next_to_the_hand_and_the_object(env):
    obs, _ = env.reset(0)
    cloud, hand, obj = obs["point_cloud"], obs["agent_pos"][:3], obs["state"][4:7]
    low, high = np.asarray(env.cameras["point_cloud"].box_low), np.asarray(env.cameras["point_cloud"].box_high)
    assert np.all(cloud >= low - 1e-6) and np.all(cloud <= high + 1e-6)
    assert np.linalg.norm(cloud - hand, axis=1).min() < 0.06  # the gripper's fingers hang ~4.5 cm below the hand body
    assert np.linalg.norm(cloud - obj, axis=1).min() < 0.03


def test_selected_keys_only():
    with MetaWorldEnv("reach-v3", obs_keys=("agent_pos",)) as env:
        obs, _ = env.reset(0)
        assert set(obs) == {"agent_pos"} and not env.cameras


def test_unprojection_inverts_a_pinhole_camera():
    rays = pixel_rays(fovy_degrees=60.0, size=4)
    rotation = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    points = unproject(np.full((4, 4), 2.0), rays, np.array([1.0, 2.0, 3.0]), rotation)
    camera_frame = (points - [1.0, 2.0, 3.0]) @ rotation
    assert np.allclose(camera_frame[:, 2], -2.0)  # MuJoCo cameras look down -z
    top_left, bottom_right = camera_frame[0], camera_frame[-1]
    assert top_left[0] < 0 < top_left[1] and bottom_right[0] > 0 > bottom_right[1]
    half_width = 2.0 * np.tan(np.deg2rad(30)) * 3 / 4  # pixel centres of a 4-pixel row: +-3/8 of the width
    assert np.isclose(bottom_right[0], half_width)


def test_sampling_gives_a_fixed_size_spread_out_subset():
    rng = np.random.default_rng(0)
    points = rng.uniform(size=(2000, 3))
    picked = sample(points, 64)
    assert picked.shape == (64, 3) and picked.dtype == np.float32
    assert len(np.unique(picked, axis=0)) == 64

    def spacing(p):
        return np.sort(np.linalg.norm(p[:, None] - p[None], axis=-1), 1)[:, 1].min()

    assert spacing(picked) > 2 * spacing(points[:64].astype(np.float32))
    assert sample(points[:10], 64).shape == (64, 3)


@pytest.mark.parametrize("crop_box", [((0, 0, 0), (0, 1, 1)), ((0, 0, 0.5), (1, 1, 0.4))])
def test_a_degenerate_crop_box_is_rejected(crop_box):
    with pytest.raises(ValueError, match="^crop_box: expected"):
        MetaWorldEnv("reach-v3", obs_keys=("point_cloud",), crop_box=crop_box)


def test_a_crop_box_that_holds_no_point_is_an_error():
    box = ((5, 5, 5), (6, 6, 6))
    with (
        MetaWorldEnv("reach-v3", obs_keys=("point_cloud",), crop_box=box) as env,
        pytest.raises(ValueError, match="^crop_box: no depth point"),
    ):
        env.reset(0)


def test_unknown_camera_lists_the_model_cameras():
    with pytest.raises(ValueError, match="camera: unknown name 'corner9'.*corner2"):
        MetaWorldEnv("reach-v3", obs_keys=("image",), camera="corner9")


@pytest.mark.slow
def test_torch_compiler_stack_can_load_after_the_first_rendered_frame():
    """torchvision and diffusers import torch._dynamo -> triton lazily; after a GL context that used to segfault."""
    script = (
        "from densepolicy import runtime\n"
        "runtime.setup(gl=True)\n"
        "from densepolicy.envs.metaworld import MetaWorldEnv\n"
        "with MetaWorldEnv('reach-v3', obs_keys=('image',), image_size=16) as env:\n"
        "    env.reset(0)\n"
        "import torchvision, diffusers  # noqa\n"
        "print('ok')\n"
    )
    try:
        # Measured: about 10 s on an idle core; the limit is for a machine that other jobs keep busy.
        done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    except subprocess.TimeoutExpired as timeout:
        pytest.fail(
            "the import after a rendered frame took over 120 s: a hang (the old segfault shows as a crash, not a "
            f"hang) or a machine too busy for this test; its stderr so far: {(timeout.stderr or b'')[-2000:]!r}"
        )
    assert done.returncode == 0 and done.stdout.strip().endswith("ok"), done.stderr[-2000:]


def test_corner2_is_mounted_upside_down_and_its_frames_come_out_upright():
    """MetaWorld's corner2 looks down at the table with its up axis towards the floor, so MuJoCo's own frame has
    the far background (depth at the far plane) in its bottom rows. The observation is that frame turned 180
    degrees: table below, background above, as a person holding the camera would see it."""
    import mujoco

    size = 32
    with MetaWorldEnv("hammer-v3", obs_keys=("image",), camera="corner2", image_size=size) as env:
        frame = env.reset(0)[0]["image"]
        model, data = env.env.model, env.data
        camera = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "corner2")
        assert data.cam_xmat[camera].reshape(3, 3)[2, 1] < -0.5  # the camera's up axis, in world z
        renderer = mujoco.Renderer(model, size, size)
        try:
            renderer.update_scene(data, camera=camera)
            native_rgb = renderer.render()
            renderer.enable_depth_rendering()
            renderer.update_scene(data, camera=camera)
            native_depth = renderer.render()
        finally:
            renderer.close()
    beyond_the_table = native_depth >= 0.99 * native_depth.max()
    assert beyond_the_table[-3:].mean() > 0.5 and not beyond_the_table[:3].any()  # MuJoCo's frame: upside down
    # Not bit-equal: the observation's renderer also turns shadows off (measured: 0.04 grey levels apart on
    # average, against 60 for the frame not turned).
    assert np.abs(frame.astype(int) - native_rgb[::-1, ::-1].astype(int)).mean() < 1


# DP3's MetaWorld observations (params-paper.yaml, demos): its wrapper's camera, clipping and crop.
DP3_OBSERVATIONS = {
    "camera": "corner2", "camera_pos": (0.6, 0.295, 0.8), "depth_clip": (0.1, 1.5), "depth_size": 128,
    "cloud_frame": "camera", "cloud_rotation": (61.4, -7.0, 0.0), "pixel_centres": False,
    "crop_box": ((-0.5, -1.5, -0.795), (1.0, -0.4, 100.0)), "n_points": 512, "proprio": "hand_fingers",
}  # fmt: skip


def dp3_generator_points(model, depth: np.ndarray) -> np.ndarray:
    """DP3's `PointCloudGenerator.generateCroppedPointCloud` + `MetaWorldEnv.get_point_cloud` crop, written
    out from their source: Open3D's pinhole (u, v at integer pixels, centre W / 2) on a top-first depth frame,
    then the transform it builds from camera index 0 of the model (cam_mat0[0], body_pos[cam_bodyid[0]])
    times a 180-degree turn about x, then rows times Rx(61.4) . Ry(-7), then the strict crop."""
    size = depth.shape[0]
    f = size / (2 * np.tan(np.deg2rad(model.cam_fovy[2]) / 2))
    v, u = np.mgrid[:size, :size]
    camera = np.stack([(u - size / 2) * depth / f, (v - size / 2) * depth / f, depth], -1).reshape(-1, 3)
    c2w = model.cam_mat0[0].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
    points = camera @ c2w.T + model.body_pos[model.cam_bodyid[0]]
    a, b = np.deg2rad(61.4), np.deg2rad(-7.0)
    rx = np.array([[1, 0, 0], [0, np.cos(a), np.sin(a)], [0, -np.sin(a), np.cos(a)]])
    ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    points = points @ (rx @ ry).T
    keep = np.all(points > [-0.5, -1.5, -0.795], axis=1) & np.all(points < [1.0, -0.4, 100.0], axis=1)
    return points[keep]


def test_dp3_observations_are_dp3s_generator_cloud_and_nine_d_agent_pos():
    with MetaWorldEnv("hammer-v3", **DP3_OBSERVATIONS) as env:
        obs, _ = env.reset(0)
        model, data, cloud = env.env.model, env.env.data, env.cameras["point_cloud"]
        assert np.allclose(data.cam_xpos[cloud.camera_id], (0.6, 0.295, 0.8))
        assert np.isclose(model.vis.map.znear, 0.1) and np.isclose(model.vis.map.zfar, 1.5)
        depth = cloud.render_depth(data)
        ours, theirs = cloud.points_in_box(depth, data), dp3_generator_points(model, depth)
        assert 2000 < len(ours) == len(theirs) and np.allclose(ours, theirs, atol=1e-9)
        assert obs["point_cloud"].shape == (512, 3) and np.isin(obs["point_cloud"], ours.astype(np.float32)).all()
        fingers = [env.env._get_site_pos(site) for site in ("rightEndEffector", "leftEndEffector")]
        assert np.allclose(obs["agent_pos"], np.concatenate([env.env.get_endeff_pos(), *fingers]), atol=1e-6)
        assert obs["agent_pos"].shape == (9,) and obs["agent_pos"].dtype == np.float32
        # DP3's crop plane lies at the table top: it drops most of the table, not all (a strip stays).
        rays = pixel_rays(model.cam_fovy[cloud.camera_id], 128)  # where the pixels' surfaces are
        world = unproject(depth, rays, data.cam_xpos[cloud.camera_id], data.cam_xmat[cloud.camera_id].reshape(3, 3))
        on_table = np.abs(world[:, 2]) < 0.005
        kept = cloud.in_box(cloud.frame_points(depth, data))
        assert on_table.sum() > 3000 and (on_table & kept).sum() < 0.15 * on_table.sum()


def test_rotation_is_dp3s_row_convention_and_unknown_frames_and_proprio_are_errors():
    from densepolicy.envs.observations import rotation_xyz

    assert np.allclose(rotation_xyz((90, 0, 0)) @ [0, 1, 0], [0, 0, -1])  # DP3's Rx: (0, 1, 0) @ R.T -> (0, 0, -1)
    assert np.allclose(rotation_xyz((30, -20, 10)) @ rotation_xyz((30, -20, 10)).T, np.eye(3))
    with pytest.raises(ValueError, match="^cloud_frame: unknown value 'robot'"):
        MetaWorldEnv("reach-v3", obs_keys=("point_cloud",), cloud_frame="robot")
    with pytest.raises(
        ValueError, match="^proprio: unknown value 'joints'; expected one of hand_gripper, hand_fingers"
    ):
        MetaWorldEnv("reach-v3", obs_keys=("agent_pos",), proprio="joints")


def test_pixel_corners_shift_every_ray_by_half_a_pixel():
    centres, corners = pixel_rays(60.0, 4), pixel_rays(60.0, 4, pixel_centres=False)
    focal = 2 / np.tan(np.deg2rad(30))
    assert np.allclose(centres[:, 0] - corners[:, 0], 0.5 / focal) and np.allclose(
        corners[0, :2], [-2 / focal, 2 / focal]
    )
