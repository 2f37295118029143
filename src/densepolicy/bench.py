"""Speed benchmarks on this machine.

    python -m densepolicy.bench obs [--task bin-picking-v3] [--steps 200]

`obs` times an environment step and each part of its observations along a scripted-expert rollout.
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from . import runtime
from .settings import load_settings


def bench_obs(task: str, steps: int, env_settings: dict) -> dict[str, float]:
    """Median milliseconds per step of the simulation, each observation part, and the whole step."""
    from .envs.metaworld import MetaWorldEnv
    from .envs.observations import sample

    times = defaultdict(list)

    def timed(name, fn, *args):
        start = time.perf_counter()
        out = fn(*args)
        times[name].append(1e3 * (time.perf_counter() - start))
        return out

    def rollout(env, name):
        env.reset(0)
        for _ in range(steps):
            _, _, _, truncated, _ = timed(name, env.step, env.expert_action())
            if "image" in env.cameras:
                # Each part again on the state just reached, so the parts are timed alone.
                timed("rgb", env.cameras["image"], env.env.data)
                cloud = env.cameras["point_cloud"]
                depth = timed("depth", cloud.render_depth, env.env.data)
                points = timed("unproject + crop", cloud.points_in_box, depth, env.env.data)
                timed("fps", sample, points, cloud.n_points)
            if truncated:
                env.reset(0)

    with MetaWorldEnv(task, obs_keys=("state",), **env_settings) as env:
        rollout(env, "env step")
    with MetaWorldEnv(task, **env_settings) as env:
        rollout(env, "step + all obs")
    medians = {name: float(np.median(values)) for name, values in times.items()}
    medians["point cloud"] = medians["depth"] + medians["unproject + crop"] + medians["fps"]
    return medians


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("what", choices=["obs"])
    parser.add_argument("--task", default="bin-picking-v3")
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--params", type=Path, default=Path("params.yaml"))
    args = parser.parse_args(argv)
    runtime.setup(gl=True)
    medians = bench_obs(args.task, args.steps, load_settings(args.params).demo_settings(args.task).env_settings())
    print(f"{args.task}: median ms per step over {args.steps} steps")
    for name, ms in medians.items():
        print(f"  {name:<16} {ms:6.2f}")


if __name__ == "__main__":
    main()
