"""MetaWorld v3 tasks behind one seeded, gymnasium-style interface with selectable observations.

Episode starts (object and goal positions) are drawn by `metaworld.MT1(task, seed)`, which makes 50
task variations per seed; `env.reset(seed=...)` of metaworld ignores its seed. Episode k of a
split maps to one (MT1 seed, variation) pair through `episode_seed`, so the same (seed, split, k)
always starts from the same state, in any process.

Observations, each optional:
    state        (39,) float32  MetaWorld's observation: hand xyz, gripper opening, object poses
                                (this and the previous step), goal xyz
    agent_pos    (4,)  float32  hand (end-effector body) xyz in metres, world frame, and gripper
                                opening: finger distance / 0.1 m clipped to [0, 1] (= state[:4])
    image        (H, W, 3) uint8  RGB from `camera`, upright
    point_cloud  (N, 3) float32   world-frame xyz from `camera`'s depth, cropped and FPS-sampled
"""

from __future__ import annotations

import functools
import warnings

import metaworld
import numpy as np
from metaworld.policies import ENV_POLICY_MAP

from .observations import PointCloudCamera, RGBCamera

TASKS = tuple(metaworld.env_dict.ALL_V3_ENVIRONMENTS)
OBS_KEYS = ("state", "agent_pos", "image", "point_cloud")
SPLITS = ("demo", "eval")
VARIATIONS_PER_SEED = 50  # metaworld's _N_GOALS: MT1 draws this many distinct starts per seed
# The MuJoCo camera `corner2` has an upside-down orientation in MetaWorld's XML.
_ROTATED_CAMERAS = ("corner2",)


def episode_seed(split: str, k: int, seed: int = 0) -> tuple[int, int]:
    """(MT1 seed, variation index) of episode k of `split`.

    Demo episodes take the even and evaluation episodes the odd slots of one sequence of starts,
    so the two splits are disjoint by construction, for any number of episodes of either.
    """
    if split not in SPLITS:
        raise ValueError(f"split: unknown value {split!r}; expected one of {', '.join(SPLITS)}")
    if k < 0:
        raise ValueError(f"episode: expected an index >= 0, got {k}")
    slot, variation = divmod(2 * k + SPLITS.index(split), VARIATIONS_PER_SEED)
    return seed + slot, variation


def check_task(task: str) -> str:
    if task not in TASKS:
        raise ValueError(f"task: unknown MetaWorld task {task!r}; expected one of {', '.join(TASKS)}")
    return task


@functools.lru_cache(maxsize=4)
def _variations(task: str, seed: int) -> list:
    return metaworld.MT1(task, seed=seed).train_tasks


class MetaWorldEnv:
    """One MetaWorld task. reset(k, split) -> (obs, info); step(action) -> (obs, reward, terminated, truncated, info).

    `info["success"]` is MetaWorld's success flag; the episode is over (`terminated`) at the first
    success, or `truncated` after `episode_length` steps. Its outcome is `info["success"]` at its last step.
    crop_box: ((x_min, y_min, z_min), (x_max, y_max, z_max)), world frame, metres.
    """

    def __init__(self, task: str, *, seed: int = 0, episode_length: int = 200, obs_keys=OBS_KEYS, camera: str = "corner2",
                 image_size: int = 84, depth_size: int = 128, crop_box=((-0.6, 0.2, 0.005), (0.6, 1.0, 0.6)), n_points: int = 512):
        self.task, self.seed = check_task(task), seed
        unknown = sorted(set(obs_keys) - set(OBS_KEYS))
        if unknown:
            raise ValueError(f"obs_keys: unknown key {unknown[0]!r}; expected some of {', '.join(OBS_KEYS)}")
        self.obs_keys = tuple(obs_keys)
        self.env = metaworld.env_dict.ALL_V3_ENVIRONMENTS[task]()
        self.env.max_path_length = episode_length
        model = self.env.model
        self.cameras = {}
        if "image" in self.obs_keys:
            self.cameras["image"] = RGBCamera(model, camera, image_size, rotate_180=camera in _ROTATED_CAMERAS)
        if "point_cloud" in self.obs_keys:
            self.cameras["point_cloud"] = PointCloudCamera(model, camera, depth_size, crop_box, n_points)
        self.expert = ENV_POLICY_MAP[task]()
        self.state = None

    def reset(self, k: int, split: str = "demo") -> tuple[dict, dict]:
        mt1_seed, variation = episode_seed(split, k, self.seed)
        self.env.set_task(_variations(self.task, mt1_seed)[variation])
        self.state, info = self.env.reset()
        return self.observe(), info

    def step(self, action, observe: bool = True) -> tuple[dict | None, float, bool, bool, dict]:
        """With observe=False no camera renders and obs is None: for steps whose observation no one reads."""
        self.state, reward, _, truncated, info = self.env.step(np.asarray(action, dtype=np.float64))
        return self.observe() if observe else None, float(reward), bool(info["success"]), truncated, info

    def expert_action(self) -> np.ndarray:
        """MetaWorld's scripted policy for the current state, clipped to the action box [-1, 1]^4."""
        with warnings.catch_warnings():
            # The experts warn on every step whose action they know will be clipped.
            warnings.simplefilter("ignore", UserWarning)
            action = self.expert.get_action(self.state)
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    def observe(self) -> dict[str, np.ndarray]:
        state = self.state.astype(np.float32)
        obs = {"state": state, "agent_pos": state[:4]}
        obs.update({key: camera(self.env.data) for key, camera in self.cameras.items()})
        return {key: obs[key] for key in self.obs_keys}

    def close(self) -> None:
        # Renderers must be freed while their GL context is alive, not at interpreter exit.
        for camera in self.cameras.values():
            camera.close()
        self.cameras = {}
        self.env.close()

    def __enter__(self) -> "MetaWorldEnv":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
