"""Figure helpers shared by the pipeline and the notebooks."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def rgb_and_point_cloud(image: np.ndarray, points: np.ndarray, path: str | Path, title: str = "") -> Path:
    """An RGB frame (H, W, 3) next to the world-frame point cloud (N, 3) of the same step, coloured by height."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = plt.figure(figsize=(9, 4.2))
    ax = fig.add_subplot(1, 2, 1)
    ax.imshow(image)
    ax.set_title(f"RGB {image.shape[1]}x{image.shape[0]}")
    ax.axis("off")
    ax = fig.add_subplot(1, 2, 2, projection="3d")
    dots = ax.scatter(*points.T, c=points[:, 2], cmap="viridis", s=4)
    # Equal axis scales, so that the geometry is not stretched; the view roughly matches the camera's.
    ax.set_box_aspect(np.ptp(points, axis=0))
    ax.view_init(elev=35, azim=-35)
    ax.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)", title=f"point cloud, {len(points)} points")
    fig.colorbar(dots, ax=ax, shrink=0.6, pad=0.12, label="height z (m)")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
