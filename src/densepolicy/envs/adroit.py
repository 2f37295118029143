"""Adroit Door and Pen (gymnasium-robotics) in DP3's setting, behind the interface of `MetaWorldEnv`.

The simulation is gymnasium-robotics' own (its XML assets, actuator gains, action scaling and
resets); this wrapper changes what DP3 changed for its benchmark:

    cameras    Door gets a `top` camera (pos 0 0 1.5, euler 0 0 3.14), added through MjSpec so the
               package's XML stays untouched; Pen's `vil_camera` moves to (0, -0.8, 0.8).
    success    Door: hinge angle > 1.4 rad (gymnasium-robotics: >= 1.35). Pen: orientation
               similarity > 0.95 (gymnasium-robotics also needs the pen within 0.075 m of the
               target); a dropped pen (z < 0.075) ends the episode as a failure.
    score      an episode succeeds if it is successful at its last step (DP3's Adroit protocol),
               not at any step as MetaWorld's episodes do; so `terminated` is only the pen drop.

Observations (see `envs.base`; images and point clouds from the task's camera):
    state        Door (39,) / Pen (45,) float32  gymnasium-robotics' observation vector
    agent_pos    (24,) float32  the hand's joint angles: Door qpos[4:-2] (no arm joints, door
                                hinge or latch), Pen qpos[:-6] (no pen pose)

Actions are gymnasium-robotics' normalised controls in [-1, 1]: Door 28 (4 arm + 24 hand), Pen 24.
Episode k of a split starts from `reset(seed=...)` with a seed drawn from (seed, split, k), so the
demo and evaluation starts are distinct streams and the same triple always gives the same start.
"""

from __future__ import annotations

import contextlib
import importlib
import io
from dataclasses import dataclass

import mujoco
import numpy as np

from .base import OBS_KEYS, SPLITS, MujocoEnv, check_episode

DOOR_OPEN_RAD = 1.4
PEN_ALIGNED_COS = 0.95
PEN_DROP_Z = 0.075
PROPRIO = "hand_joints"  # the only agent_pos form (SUITES["adroit"].dims)


@dataclass(frozen=True)
class AdroitTask:
    env_class: str
    camera: str
    agent_pos: slice
    # Sites whose world positions the planning expert reads from mujoco.rollout (added as sensors).
    tracked_sites: tuple[str, ...]


TASKS = {
    "adroit-door": AdroitTask("AdroitHandDoorEnv", "top", slice(4, -2), ("S_grasp", "S_handle")),
    "adroit-pen": AdroitTask(
        "AdroitHandPenEnv", "vil_camera", slice(None, -6), ("object_top", "object_bottom", "eps_ball")
    ),
}


def reset_seed(split: str, k: int, seed: int = 0) -> int:
    """The gymnasium reset seed of episode k of `split`; the splits never share a start."""
    check_episode(split, k)
    return int(np.random.SeedSequence([seed, SPLITS.index(split), k]).generate_state(1)[0])


def door_success(hinge: float) -> bool:
    return bool(hinge > DOOR_OPEN_RAD)


def orientation_similarity(pen_axis, target_axis) -> float:
    """cos of the angle between the pen's axis and the target's (DP3's and gymnasium-robotics' measure)."""
    pen, target = np.asarray(pen_axis), np.asarray(target_axis)
    return float(pen @ target / (np.linalg.norm(pen) * np.linalg.norm(target)))


def pen_success(similarity: float) -> bool:
    return bool(similarity > PEN_ALIGNED_COS)


def pen_dropped(pen_z: float) -> bool:
    return bool(pen_z < PEN_DROP_Z)


def _gymnasium_robotics_env(name: str):
    # Imported on first use: the package prints a notice on import (to stderr) about its dense Adroit
    # rewards, which this wrapper never uses (sparse rewards; success is tested here, DP3's way).
    with contextlib.redirect_stderr(io.StringIO()):
        module = importlib.import_module("gymnasium_robotics.envs.adroit_hand")
    return getattr(module, name)(reward_type="sparse")


def _with_dp3_cameras_and_sensors(task: str, model_path: str) -> mujoco.MjModel:
    spec = mujoco.MjSpec.from_file(model_path)
    if task == "adroit-door":
        quat = np.zeros(4)
        mujoco.mju_euler2Quat(quat, np.array([0.0, 0.0, 3.14]), "xyz")
        spec.worldbody.add_camera(name="top", pos=[0.0, 0.0, 1.5], quat=quat)
    else:
        spec.camera("vil_camera").pos = [0.0, -0.8, 0.8]
    for site in TASKS[task].tracked_sites:
        spec.add_sensor(
            name=site, type=mujoco.mjtSensor.mjSENS_FRAMEPOS, objtype=mujoco.mjtObj.mjOBJ_SITE, objname=site
        )
    return spec.compile()


class AdroitEnv(MujocoEnv):
    """One Adroit task (the `MujocoEnv` interface).

    `info["success"]` is DP3's success test at this step, `terminated` a dropped pen, `truncated` true
    after `episode_length` steps; the episode's outcome is `info["success"]` at its last step. The
    simulator is `self.model` / `self.data` (the planning expert rolls out copies of its state).
    """

    def __init__(
        self,
        task: str,
        *,
        seed: int = 0,
        episode_length: int = 200,
        obs_keys=OBS_KEYS,
        camera: str | None = None,
        image_size: int = 84,
        depth_size: int = 84,
        crop_box=((-1.0, -1.0, 0.0), (1.0, 1.0, 1.0)),
        n_points: int = 512,
        proprio: str | None = None,
        **cloud,
    ):
        super().__init__(obs_keys)
        if task not in TASKS:
            raise ValueError(f"task: unknown Adroit task {task!r}; expected one of {', '.join(TASKS)}")
        if proprio not in (None, PROPRIO):
            raise ValueError(f"proprio: unknown value {proprio!r}; Adroit has only {PROPRIO}")
        self.task, self.seed, self.episode_length, spec = task, seed, episode_length, TASKS[task]
        self.env = _gymnasium_robotics_env(spec.env_class)
        # Same joints, bodies and actuators plus one camera and some sensors: the environment's
        # gain edits and state carry over, and its methods keep working on the new model.
        model = _with_dp3_cameras_and_sensors(task, self.env.fullpath)
        model.actuator_gainprm[:] = self.env.model.actuator_gainprm
        model.actuator_biasprm[:] = self.env.model.actuator_biasprm
        self.env.model, self.env.data = model, mujoco.MjData(model)
        self.sensor = {
            name: slice(model.sensor_adr[i], model.sensor_adr[i] + 3)
            for i, name in (
                (mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name), name) for name in spec.tracked_sites
            )
        }
        self._add_cameras(model, camera or spec.camera, image_size, depth_size, crop_box, n_points, **cloud)
        self.steps, self.state, self.episode_seed = 0, None, None

    @property
    def model(self) -> mujoco.MjModel:
        return self.env.model

    @property
    def data(self) -> mujoco.MjData:
        return self.env.data

    @property
    def frame_skip(self) -> int:
        return self.env.frame_skip

    def action_to_ctrl(self, action: np.ndarray) -> np.ndarray:
        """Normalised actions (..., Da) in [-1, 1] -> MuJoCo controls, as the environment's step maps them."""
        return self.env.act_mean + np.clip(action, -1.0, 1.0) * self.env.act_rng

    def ctrl_to_action(self, ctrl: np.ndarray) -> np.ndarray:
        return np.clip((ctrl - self.env.act_mean) / self.env.act_rng, -1.0, 1.0)

    def reset(self, k: int, split: str = "demo") -> tuple[dict, dict]:
        self.episode_seed = reset_seed(split, k, self.seed)
        self.state, info = self.env.reset(seed=self.episode_seed)
        self.steps = 0
        return self.observe(), info

    def step(self, action, observe: bool = True) -> tuple[dict | None, float, bool, bool, dict]:
        """With observe=False no camera renders and obs is None: for steps whose observation no one reads."""
        self.state, reward, _, _, _ = self.env.step(np.asarray(action, dtype=np.float64))
        self.steps += 1
        success, terminated = self.success()
        info = {"success": success}
        return self.observe() if observe else None, float(reward), terminated, self.steps >= self.episode_length, info

    def success(self) -> tuple[bool, bool]:
        """(DP3's success test, whether the episode is over early) for the current state."""
        data, env = self.data, self.env
        if self.task == "adroit-door":
            return door_success(data.qpos[env.door_hinge_addrs]), False
        if pen_dropped(data.xpos[env.obj_body_id][2]):
            return False, True
        return pen_success(orientation_similarity(*self.pen_axes())), False

    def pen_axes(self) -> tuple[np.ndarray, np.ndarray]:
        """Pen: (the pen's axis, the target's), bottom-to-top site vectors in the world frame."""
        xpos, env = self.data.site_xpos, self.env
        return xpos[env.obj_t_site_id] - xpos[env.obj_b_site_id], xpos[env.tar_t_site_id] - xpos[env.tar_b_site_id]

    def start_difficulty(self) -> float:
        """`SUITES["adroit"].start_difficulty[task]` for the current state (meant right after reset)."""
        data, env = self.data, self.env
        if self.task == "adroit-door":
            return float(np.linalg.norm(data.site_xpos[env.grasp_site_id] - data.site_xpos[env.handle_site_id]))
        return float(np.degrees(np.arccos(np.clip(orientation_similarity(*self.pen_axes()), -1.0, 1.0))))

    def low_dim_obs(self) -> dict[str, np.ndarray]:
        return {
            "state": self.state.astype(np.float32),
            "agent_pos": self.data.qpos[TASKS[self.task].agent_pos].astype(np.float32),
        }

    def _close_simulation(self) -> None:
        self.env.close()
