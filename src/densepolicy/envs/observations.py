"""Camera observations from any MuJoCo model: fast RGB frames and DP3-style point clouds.

A point cloud is a depth frame unprojected through the camera's pinhole model (intrinsics from
its vertical field of view), expressed in one of two frames, optionally rotated, cropped to a box
and farthest-point-sampled to a fixed size, as DP3 does:

    world   the simulation's frame (the camera's extrinsics applied): a crop box is a workspace;
    camera  the camera's own axes (x right, y up, z backwards, origin at the camera). DP3's
            `PointCloudGenerator` returns this frame in MetaWorld: it reads the extrinsics of model
            camera 0 (`topview`: identity rotation, attached to the world body at the origin), not
            of the camera it renders, so its cloud is corner2's camera frame, which
            `cloud_rotation` (61.4, -7, 0) then tilts roughly level.
"""

from __future__ import annotations

import fpsample
import mujoco
import numpy as np

from . import CLOUD_FRAMES


def _fast_renderer(model: mujoco.MjModel, size: int) -> mujoco.Renderer:
    # Multisampling and the shadow map dominate CPU (llvmpipe) render time and add nothing at
    # 84 pixels; both are read when the GL context is created, so they must be off before that.
    model.vis.quality.offsamples = 0
    model.vis.quality.shadowsize = 0
    return mujoco.Renderer(model, size, size)


def camera_id(model: mujoco.MjModel, camera: str) -> int:
    camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    if camera_id < 0:
        names = [model.camera(i).name for i in range(model.ncam)]
        raise ValueError(f"camera: unknown name {camera!r}; expected one of {', '.join(names)}")
    return camera_id


class RGBCamera:
    """Square uint8 RGB frames (H, W, 3), upright."""

    def __init__(self, model: mujoco.MjModel, camera: str, size: int, rotate_180: bool = False):
        self.camera_id = camera_id(model, camera)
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


def rotation_xyz(degrees) -> np.ndarray:
    """R = Rx(a) . Ry(b) . Rz(c) for (a, b, c) in degrees, in DP3's sign convention (its `pc_transform`):
    points are rows, transformed as `points @ R.T`."""
    a, b, c = np.deg2rad(np.asarray(degrees, dtype=np.float64))
    rx = np.array([[1, 0, 0], [0, np.cos(a), np.sin(a)], [0, -np.sin(a), np.cos(a)]])
    ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    rz = np.array([[np.cos(c), np.sin(c), 0], [-np.sin(c), np.cos(c), 0], [0, 0, 1]])
    return rx @ ry @ rz


class PointCloudCamera:
    """(n_points, 3) float32 points seen by one camera inside `crop_box`.

    crop_box: ((x_min, y_min, z_min), (x_max, y_max, z_max)) in metres, in `frame` after `rotation`
    (degrees about x, y, z, `rotation_xyz`). pixel_centres: see `pixel_rays`.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        camera: str,
        size: int,
        crop_box,
        n_points: int,
        frame: str = "world",
        rotation=(0.0, 0.0, 0.0),
        pixel_centres: bool = True,
    ):
        if frame not in CLOUD_FRAMES:
            raise ValueError(f"cloud_frame: unknown value {frame!r}; expected one of {', '.join(CLOUD_FRAMES)}")
        self.camera_id = camera_id(model, camera)
        self.frame = frame
        self.rotation = None if not np.any(rotation) else rotation_xyz(rotation)
        self.box_low, self.box_high = np.asarray(crop_box, dtype=np.float64).reshape(2, 3)
        if not np.all(self.box_low < self.box_high):
            raise ValueError(
                "crop_box: expected (min xyz, max xyz) with min < max on every axis, "
                f"got {np.asarray(crop_box).tolist()}"
            )
        self.n_points, self.size = n_points, size
        self.renderer = _fast_renderer(model, size)
        self.renderer.enable_depth_rendering()
        self.rays = pixel_rays(model.cam_fovy[self.camera_id], size, pixel_centres)

    def __call__(self, data: mujoco.MjData) -> np.ndarray:
        return sample(self.points_in_box(self.render_depth(data), data), self.n_points)

    def render_depth(self, data: mujoco.MjData) -> np.ndarray:
        self.renderer.update_scene(data, camera=self.camera_id)
        return self.renderer.render()

    def points_in_box(self, depth: np.ndarray, data: mujoco.MjData) -> np.ndarray:
        points = self.frame_points(depth, data)
        return points[self.in_box(points)]

    def frame_points(self, depth: np.ndarray, data: mujoco.MjData) -> np.ndarray:
        """(H * W, 3): every pixel's point in the cloud's frame, rotated, before the crop."""
        if self.frame == "world":
            pose = data.cam_xpos[self.camera_id], data.cam_xmat[self.camera_id].reshape(3, 3)
            points = unproject(depth, self.rays, *pose)
        else:
            points = self.rays * depth.reshape(-1, 1)
        return points if self.rotation is None else points @ self.rotation.T

    def in_box(self, points: np.ndarray) -> np.ndarray:
        return np.all((points >= self.box_low) & (points <= self.box_high), axis=1)

    def close(self) -> None:
        self.renderer.close()


def pixel_rays(fovy_degrees: float, size: int, pixel_centres: bool = True) -> np.ndarray:
    """(size * size, 3) camera-frame directions with unit depth, row-major from the top-left pixel.

    MuJoCo cameras look down their -z axis with +y up, and `Renderer` returns row 0 at the top.
    pixel_centres=False puts pixel (u, v) at (u, v) with the principal point at size / 2, as Open3D's
    unprojection in DP3's generator does: half a pixel off the rays MuJoCo rendered. It matters for
    DP3's MetaWorld crop, whose plane lies within millimetres of the table top: at 128 pixels half a
    pixel moves about 3000 table pixels across it (measured on Hammer, `bench cloud`).
    """
    focal = size / 2 / np.tan(np.deg2rad(fovy_degrees) / 2)
    offsets = (np.arange(size) + (0.5 if pixel_centres else 0.0) - size / 2) / focal
    x, y = np.meshgrid(offsets, -offsets)
    return np.stack([x, y, -np.ones_like(x)], -1).reshape(-1, 3)


def unproject(depth: np.ndarray, rays: np.ndarray, cam_pos: np.ndarray, cam_rot: np.ndarray) -> np.ndarray:
    """Depth (H, W) in metres along the optical axis -> (H * W, 3) world points."""
    return (rays * depth.reshape(-1, 1)) @ cam_rot.T + cam_pos


def sample(points: np.ndarray, n_points: int) -> np.ndarray:
    """Farthest-point sampling to exactly n_points; a sparser view repeats points so every cloud has one shape."""
    if not len(points):
        raise ValueError("crop_box: no depth point falls inside the crop box; check it against the scene")
    if len(points) <= n_points:
        return points[np.arange(n_points) % len(points)].astype(np.float32)
    # The bucket (kd-tree) variant is exact FPS and the fastest of fpsample's on ~10^4 points.
    index = fpsample.bucket_fps_kdline_sampling(points, n_points, h=5, start_idx=0)
    return points[index].astype(np.float32)
