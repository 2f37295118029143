"""Stage `demos`: roll out MetaWorld's scripted expert, keep the successful episodes, store them as zarr.

    python -m densepolicy.demos --task bin-picking-v3            settings from params.yaml's `demos`
    python -m densepolicy.demos --task bin-picking-v3 --figure   RGB frame next to its point cloud

The store follows Diffusion Policy's replay buffer: data/{action, state, agent_pos, point_cloud,
image} concatenate all steps of all episodes, meta/episode_ends holds each episode's end index.
An episode ends at the expert's first success or after `episode_length` steps; only successes are kept.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from importlib.metadata import version
from pathlib import Path

import numpy as np
import yaml
import zarr
from tqdm import tqdm

from .envs import MetaWorldEnv

DEMO_DIR, RESULTS_DIR, FIGURE_DIR = Path("data/demos"), Path("results/demos"), Path("results/figures")
ENV_SETTINGS = ("seed", "episode_length", "camera", "image_size", "depth_size", "crop_box", "n_points")


def rollout(env: MetaWorldEnv, k: int) -> tuple[dict[str, np.ndarray], bool]:
    """Demo episode k: (arrays over steps, whether the expert succeeded)."""
    obs, _ = env.reset(k, split="demo")
    steps, success = [], False
    while not success:
        action = env.expert_action()
        steps.append({**obs, "action": action})
        obs, _, _, truncated, info = env.step(action)
        success = bool(info["success"])
        if truncated:
            break
    return {key: np.stack([step[key] for step in steps]) for key in steps[0]}, success


def collect(task: str, n_demos: int, max_attempts: int, progress: bool = True, **env_settings) -> tuple[list[dict], list[int], dict]:
    """The first n_demos successful demo episodes of `task`, their indices and a summary; fails after max_attempts episodes."""
    episodes, kept, start = [], [], time.perf_counter()
    with MetaWorldEnv(task, **env_settings) as env, tqdm(total=n_demos, desc=task, disable=not progress) as bar:
        for k in range(max_attempts):
            episode, success = rollout(env, k)
            bar.set_postfix(attempts=k + 1)
            if success:
                episodes.append(episode)
                kept.append(k)
                bar.update()
                if len(episodes) == n_demos:
                    break
    attempts = kept[-1] + 1 if len(episodes) == n_demos else max_attempts
    if len(episodes) < n_demos:
        raise ValueError(f"demos.max_attempts: the {task} expert succeeded in {len(episodes)} of {max_attempts} episodes, "
                         f"fewer than n_demos={n_demos}; raise max_attempts or lower n_demos")
    summary = {
        "task": task,
        "n_demos": n_demos,
        "attempts": attempts,
        "expert_success_rate": round(n_demos / attempts, 4),
        "mean_length": round(float(np.mean([len(e["action"]) for e in episodes])), 1),
        "seconds": round(time.perf_counter() - start, 1),
    }
    return episodes, kept, summary


def write_zarr(path: Path, episodes: list[dict], attrs: dict) -> Path:
    """Write the replay buffer to a temporary sibling, then rename it into place, so `path` is never half-written."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    # zarr format 2 keeps the store readable by Diffusion Policy's and DP3's own (zarr 2) loaders.
    root = zarr.open_group(tmp, mode="w", zarr_format=2)
    for key in episodes[0]:
        values = np.concatenate([episode[key] for episode in episodes])
        root.create_array(f"data/{key}", data=values, chunks=(min(len(values), 100), *values.shape[1:]))
    ends = np.cumsum([len(episode["action"]) for episode in episodes])
    root.create_array("meta/episode_ends", data=ends.astype(np.int64))
    root.attrs.update(attrs)
    shutil.rmtree(path, ignore_errors=True)
    tmp.rename(path)
    return path


def generate(task: str, settings: dict, out_dir: Path = DEMO_DIR, results_dir: Path = RESULTS_DIR, progress: bool = True) -> dict:
    env_settings = {key: settings[key] for key in ENV_SETTINGS}
    episodes, kept, summary = collect(task, settings["n_demos"], settings["max_attempts"], progress, **env_settings)
    versions = {name: version(name) for name in ("metaworld", "mujoco", "fpsample", "numpy", "zarr")}
    attrs = {"task": task, **env_settings, "split": "demo", "episodes": kept, "versions": versions}
    out_dir.mkdir(parents=True, exist_ok=True)
    write_zarr(out_dir / f"{task}.zarr", episodes, attrs)
    results_dir.mkdir(parents=True, exist_ok=True)
    (results_dir / f"{task}.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def figure(task: str, out_dir: Path = DEMO_DIR, step: int = 0) -> Path:
    from .plots import rgb_and_point_cloud

    root = zarr.open_group(out_dir / f"{task}.zarr", mode="r")
    path = FIGURE_DIR / f"{task}_rgb_pointcloud.png"
    return rgb_and_point_cloud(root["data/image"][step], root["data/point_cloud"][step], path, title=f"{task}, demo 0, step {step}")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", required=True)
    parser.add_argument("--params", type=Path, default=Path("params.yaml"))
    parser.add_argument("--figure", action="store_true", help="plot the stored demos instead of generating them")
    args = parser.parse_args(argv)
    if args.figure:
        print(figure(args.task))
        return
    print(json.dumps(generate(args.task, yaml.safe_load(args.params.read_text())["demos"])))


if __name__ == "__main__":
    main()
