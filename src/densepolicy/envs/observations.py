"""Camera observations from any MuJoCo model: fast RGB frames and DP3-style point clouds.

A point cloud is a depth frame unprojected through the camera's pinhole model (intrinsics from
its vertical field of view, extrinsics from the simulation) into the world frame, cropped to a
workspace box and farthest-point-sampled to a fixed size, as DP3 does.
"""

from __future__ import annotations

import fpsample
import mujoco
import numpy as np


def _fast_renderer(model: mujoco.MjModel, size: int) -> mujoco.Renderer:
    # Multisampling and the shadow map dominate CPU (llvmpipe) render time and add nothing at
    # 84 pixels; both are read when the GL context is created, so they must be off before that.
    model.vis.quality.offsamples = 0
    model.vis.quality.shadowsize = 0
    return mujoco.Renderer(model, size, size)


def _camera_id(model: mujoco.MjModel, camera: str) -> int:
    camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    if camera_id < 0:
        names = [model.camera(i).name for i in range(model.ncam)]
        raise ValueError(f"camera: unknown name {camera!r}; expected one of {', '.join(names)}")
    return camera_id


class RGBCamera:
    """Square uint8 RGB frames (H, W, 3), upright."""

    def __init__(self, model: mujoco.MjModel, camera: str, size: int, rotate_180: bool = False):
        self.camera_id = _camera_id(model, camera)
        self.renderer = _fast_renderer(model, size)
        self.rotate_180 = rotate_180

    def __call__(self, data: mujoco.MjData) -> np.ndarray:
        self.renderer.update_scene(data, camera=self.camera_id)
        self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        image = self.renderer.render()
        return np.ascontiguousarray(image[::-1, ::-1]) if self.rotate_180 else image

    def close(self) -> None:
        self.renderer.close()


class PointCloudCamera:
    """(n_points, 3) float32 world-frame points seen by one camera inside `crop_box`.

    crop_box: ((x_min, y_min, z_min), (x_max, y_max, z_max)) in metres, world frame.
    """

    def __init__(self, model: mujoco.MjModel, camera: str, size: int, crop_box, n_points: int):
        self.camera_id = _camera_id(model, camera)
        self.box_low, self.box_high = np.asarray(crop_box, dtype=np.float64).reshape(2, 3)
        if not np.all(self.box_low < self.box_high):
            raise ValueError(
                "crop_box: expected (min xyz, max xyz) with min < max on every axis, "
                f"got {np.asarray(crop_box).tolist()}"
            )
        self.n_points = n_points
        self.renderer = _fast_renderer(model, size)
        self.renderer.enable_depth_rendering()
        self.rays = pixel_rays(model.cam_fovy[self.camera_id], size)

    def __call__(self, data: mujoco.MjData) -> np.ndarray:
        return sample(self.points_in_box(self.render_depth(data), data), self.n_points)

    def render_depth(self, data: mujoco.MjData) -> np.ndarray:
        self.renderer.update_scene(data, camera=self.camera_id)
        return self.renderer.render()

    def points_in_box(self, depth: np.ndarray, data: mujoco.MjData) -> np.ndarray:
        points = unproject(depth, self.rays, data.cam_xpos[self.camera_id], data.cam_xmat[self.camera_id].reshape(3, 3))
        return crop(points, self.box_low, self.box_high)

    def close(self) -> None:
        self.renderer.close()


def pixel_rays(fovy_degrees: float, size: int) -> np.ndarray:
    """(size * size, 3) camera-frame directions with unit depth, row-major from the top-left pixel.

    MuJoCo cameras look down their -z axis with +y up, and `Renderer` returns row 0 at the top.
    """
    focal = size / 2 / np.tan(np.deg2rad(fovy_degrees) / 2)
    offsets = (np.arange(size) + 0.5 - size / 2) / focal
    x, y = np.meshgrid(offsets, -offsets)
    return np.stack([x, y, -np.ones_like(x)], -1).reshape(-1, 3)


def unproject(depth: np.ndarray, rays: np.ndarray, cam_pos: np.ndarray, cam_rot: np.ndarray) -> np.ndarray:
    """Depth (H, W) in metres along the optical axis -> (H * W, 3) world points."""
    return (rays * depth.reshape(-1, 1)) @ cam_rot.T + cam_pos


def crop(points: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    return points[np.all((points >= low) & (points <= high), axis=1)]


def sample(points: np.ndarray, n_points: int) -> np.ndarray:
    """Farthest-point sampling to exactly n_points; a sparser view repeats points so every cloud has one shape."""
    if not len(points):
        raise ValueError("crop_box: no depth point falls inside the crop box; check it against the scene")
    if len(points) <= n_points:
        return points[np.arange(n_points) % len(points)].astype(np.float32)
    # The bucket (kd-tree) variant is exact FPS and the fastest of fpsample's on ~10^4 points.
    index = fpsample.bucket_fps_kdline_sampling(points, n_points, h=5, start_idx=0)
    return points[index].astype(np.float32)
