"""MetaWorld v3 tasks behind one seeded, gymnasium-style interface with selectable observations.

Episode starts (object and goal positions) are drawn by `metaworld.MT1(task, seed)`, which makes 50
task variations per seed; `env.reset(seed=...)` of metaworld ignores its seed. Episode k of a
split maps to one (MT1 seed, variation) pair through `episode_seed`, so the same (seed, split, k)
always starts from the same state, in any process.

Observations (see `envs.base`):
    state        (39,) float32  MetaWorld's observation: hand xyz, gripper opening, object poses
                                (this and the previous step), goal xyz
    agent_pos    `proprio`, world frame, metres:
                 hand_gripper  (4,)  hand (end-effector body) xyz and gripper opening: finger distance
                                     / 0.1 m clipped to [0, 1] (= state[:4])
                 hand_fingers  (9,)  hand xyz, then the right and the left finger sites' xyz: DP3's
                                     `agent_pos` (its MetaWorld wrapper's `get_robot_state`)
"""

from __future__ import annotations

import functools
import warnings

import metaworld
import numpy as np
from metaworld.policies import ENV_POLICY_MAP

from . import SUITES
from .base import OBS_KEYS, SPLITS, MujocoEnv, check_episode

TASKS = SUITES["metaworld"].tasks
VARIATIONS_PER_SEED = 50  # metaworld's _N_GOALS: MT1 draws this many distinct starts per seed
# The MuJoCo camera `corner2` has an upside-down orientation in MetaWorld's XML.
_ROTATED_CAMERAS = ("corner2",)
PROPRIO = ("hand_gripper", "hand_fingers")


def episode_seed(split: str, k: int, seed: int = 0) -> tuple[int, int]:
    """(MT1 seed, variation index) of episode k of `split`.

    Demo episodes take the even and evaluation episodes the odd slots of one sequence of starts,
    so the two splits are disjoint by construction, for any number of episodes of either.
    """
    check_episode(split, k)
    slot, variation = divmod(2 * k + SPLITS.index(split), VARIATIONS_PER_SEED)
    return seed + slot, variation


@functools.lru_cache(maxsize=4)
def _variations(task: str, seed: int) -> list:
    return metaworld.MT1(task, seed=seed).train_tasks


class MetaWorldEnv(MujocoEnv):
    """One MetaWorld task (the `MujocoEnv` interface).

    `info["success"]` is MetaWorld's success flag; the episode is over (`terminated`) at the first
    success, or `truncated` after `episode_length` steps. Its outcome is `info["success"]` at its last step.
    crop_box: ((x_min, y_min, z_min), (x_max, y_max, z_max)), metres, in the cloud's frame; the other
    camera settings are `MujocoEnv._add_cameras`'s.
    """

    def __init__(
        self,
        task: str,
        *,
        seed: int = 0,
        episode_length: int = 200,
        obs_keys=OBS_KEYS,
        camera: str = "corner2",
        image_size: int = 84,
        depth_size: int = 128,
        crop_box=((-0.6, 0.2, 0.005), (0.6, 1.0, 0.6)),
        n_points: int = 512,
        proprio: str | None = None,
        **cloud,
    ):
        super().__init__(obs_keys)
        if task not in TASKS:
            raise ValueError(f"task: unknown MetaWorld task {task!r}; expected one of {', '.join(TASKS)}")
        if proprio not in (None, *PROPRIO):
            raise ValueError(f"proprio: unknown value {proprio!r}; expected one of {', '.join(PROPRIO)}")
        self.task, self.seed, self.proprio = task, seed, proprio or PROPRIO[0]
        self.env = metaworld.env_dict.ALL_V3_ENVIRONMENTS[task]()
        self.env.max_path_length = episode_length
        rotate_180 = camera in _ROTATED_CAMERAS
        self._add_cameras(self.env.model, camera, image_size, depth_size, crop_box, n_points, rotate_180, **cloud)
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

    @property
    def data(self):
        return self.env.data

    def low_dim_obs(self) -> dict[str, np.ndarray]:
        state = self.state.astype(np.float32)
        if self.proprio == "hand_gripper":
            return {"state": state, "agent_pos": state[:4]}
        env = self.env
        fingers = (env._get_site_pos("rightEndEffector"), env._get_site_pos("leftEndEffector"))
        return {"state": state, "agent_pos": np.concatenate([env.get_endeff_pos(), *fingers]).astype(np.float32)}

    def _close_simulation(self) -> None:
        self.env.close()
