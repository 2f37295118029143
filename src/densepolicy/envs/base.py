"""What every suite's environment shares: seeded episode splits, selectable observations, cameras.

A suite's environment subclasses `MujocoEnv` and provides `reset`, `step`, `data` (the MuJoCo
state its cameras render) and `low_dim_obs()`; cameras, `observe`, `close` and the context
manager come from here. Observations, each optional:

    state        (D,) float32       the suite's own low-dimensional observation
    agent_pos    (P,) float32       proprioception
    image        (H, W, 3) uint8    RGB from `camera`, upright
    point_cloud  (N, 3) float32     xyz from `camera`'s depth, in `cloud_frame` rotated by `cloud_rotation`,
                                    cropped and FPS-sampled (`envs.observations`)
"""

from __future__ import annotations

import mujoco
import numpy as np

from .observations import PointCloudCamera, RGBCamera, camera_id

OBS_KEYS = ("state", "agent_pos", "image", "point_cloud")
SPLITS = ("demo", "eval")


def check_episode(split: str, k: int) -> None:
    if split not in SPLITS:
        raise ValueError(f"split: unknown value {split!r}; expected one of {', '.join(SPLITS)}")
    if k < 0:
        raise ValueError(f"episode: expected an index >= 0, got {k}")


class MujocoEnv:
    """reset(k, split) -> (obs, info); step(action, observe=True) -> (obs, reward, terminated, truncated, info).

    `info["success"]` is the suite's success test at this step; the episode's outcome is its value
    at the last step. With observe=False no camera renders and obs is None.
    """

    def __init__(self, obs_keys) -> None:
        unknown = sorted(set(obs_keys) - set(OBS_KEYS))
        if unknown:
            raise ValueError(f"obs_keys: unknown key {unknown[0]!r}; expected some of {', '.join(OBS_KEYS)}")
        self.obs_keys = tuple(obs_keys)
        self.cameras: dict = {}

    @property
    def data(self) -> mujoco.MjData:
        raise NotImplementedError

    def low_dim_obs(self) -> dict[str, np.ndarray]:
        """{"state": ..., "agent_pos": ...} for the current state."""
        raise NotImplementedError

    def _add_cameras(
        self,
        model: mujoco.MjModel,
        camera: str,
        image_size: int,
        depth_size: int,
        crop_box,
        n_points: int,
        rotate_180: bool = False,
        camera_pos=None,
        depth_clip=None,
        cloud_frame: str = "world",
        cloud_rotation=(0.0, 0.0, 0.0),
        pixel_centres: bool = True,
    ) -> None:
        """Renderers for the camera observations in obs_keys (only those: each costs a GL context).

        camera_pos: a new position of `camera` (metres, in its parent body's frame); depth_clip: (znear,
        zfar) as fractions of the model's extent (MuJoCo's `vis.map`), which also bound the depth frames;
        None keeps the model's own. Both change the model, as DP3's MetaWorld wrapper does.
        """
        if camera_pos is not None:
            model.cam_pos[camera_id(model, camera)] = camera_pos
        if depth_clip is not None:
            model.vis.map.znear, model.vis.map.zfar = depth_clip
        if "image" in self.obs_keys:
            self.cameras["image"] = RGBCamera(model, camera, image_size, rotate_180=rotate_180)
        if "point_cloud" in self.obs_keys:
            self.cameras["point_cloud"] = PointCloudCamera(
                model, camera, depth_size, crop_box, n_points, cloud_frame, cloud_rotation, pixel_centres
            )

    def observe(self) -> dict[str, np.ndarray]:
        obs = self.low_dim_obs()
        obs.update({key: camera(self.data) for key, camera in self.cameras.items()})
        return {key: obs[key] for key in self.obs_keys}

    def _close_simulation(self) -> None:
        """Release the simulator (the suite's own environment object)."""

    def close(self) -> None:
        # Renderers must be freed while their GL context is alive, not at interpreter exit.
        for camera in self.cameras.values():
            camera.close()
        self.cameras = {}
        self._close_simulation()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
