"""Stages `demos` and `adroit_demos`: roll out a task's expert, keep the successful episodes, store them as zarr.

    python -m densepolicy.demos --task bin-picking-v3            settings from params.yaml's `demos`
    python -m densepolicy.demos --task adroit-door               `demos` with its suite section's keys on top
    python -m densepolicy.demos --task bin-picking-v3 --figure   RGB frame next to its point cloud

The store (`densepolicy.store`) follows Diffusion Policy's replay buffer, with a manifest of its
arrays' hashes that every read verifies.

Each suite brings its expert (`envs.SUITES`): MetaWorld's scripted policies, and the Adroit planning
experts (densepolicy.experts), whose episodes run their full length and count if they succeed at the
last step (DP3's Adroit protocol). A MetaWorld episode ends at its first success (`demos.stop_at_success`),
or runs its full length and counts with at least `demos.success_steps` steps in success, as DP3's demo
script keeps them. Only successful episodes are kept.
"""

from __future__ import annotations

import argparse
import json
import time
from importlib.metadata import version
from pathlib import Path

import numpy as np
from tqdm import tqdm

from . import runtime
from .atomic import check_writable, write_text
from .envs import Suite, make_env, suite_of
from .layout import Layout
from .params.settings import DemoSettings, load_settings
from .store import read_arrays, recorded_settings, write_store
from .writer_lock import demos_lock, exclusive


def rollout(env, expert, k: int, settings: DemoSettings, suite: Suite) -> tuple[dict[str, np.ndarray], bool]:
    """Demo episode k: (arrays over steps, whether it is a demo: `kept`)."""
    obs, _ = env.reset(k, split="demo")
    expert.reset()
    steps, outcomes = [], []
    while True:
        action = expert()
        steps.append({**obs, "action": action})
        obs, _, terminated, truncated, info = env.step(action)
        outcomes.append(bool(info["success"]))
        if _episode_over(terminated, truncated, outcomes[-1], settings):
            break
    return {key: np.stack([step[key] for step in steps]) for key in steps[0]}, kept(suite, outcomes, settings)


def replay(env, k: int, actions: np.ndarray, settings: DemoSettings, suite: Suite) -> bool:
    """Demo episode k's actions executed open-loop from its start: whether it counts as a success again."""
    env.reset(k, split="demo")
    outcomes = []
    for action in actions:
        _, _, terminated, truncated, info = env.step(action, observe=False)
        outcomes.append(bool(info["success"]))
        if _episode_over(terminated, truncated, outcomes[-1], settings):
            break
    return kept(suite, outcomes, settings)


def _episode_over(terminated: bool, truncated: bool, success: bool, settings: DemoSettings) -> bool:
    # A MetaWorld episode terminates at a success, which ends a demo only if it stops at its first success.
    return truncated or (terminated and (settings.stop_at_success or not success))


def kept(suite: Suite, outcomes: list[bool], settings: DemoSettings) -> bool:
    """Whether an episode with these per-step successes is a demo: its last step's success where the suite
    scores episodes there (Adroit), else at least `success_steps` steps in success (MetaWorld)."""
    if suite.scored_at_last_step:
        return outcomes[-1]
    return sum(outcomes) >= settings.success_steps


def collect(task: str, settings: DemoSettings, progress: bool = True) -> tuple[list[dict], list[int], dict, float]:
    """The first n_demos successful demo episodes of `task`, their indices, a summary and the seconds it
    took; fails after max_attempts episodes."""
    n_demos, max_attempts, suite = settings.n_demos, settings.max_attempts, suite_of(task)
    episodes, kept, replayed, start = [], [], 0, time.perf_counter()
    with make_env(task, **settings.env_settings()) as env, tqdm(total=n_demos, desc=task, disable=not progress) as bar:
        demonstrator = suite.make_expert(env, settings.expert)
        for k in range(max_attempts):
            episode, success = rollout(env, demonstrator, k, settings, suite)
            bar.set_postfix(attempts=k + 1)
            if success:
                episodes.append(episode)
                kept.append(k)
                replayed += replay(env, k, episode["action"], settings, suite)
                bar.update()
                if len(episodes) == n_demos:
                    break
    attempts = kept[-1] + 1 if len(episodes) == n_demos else max_attempts
    if len(episodes) < n_demos:
        raise ValueError(
            f"{suite.section}.max_attempts: the {task} expert succeeded in {len(episodes)} of {max_attempts} episodes, "
            f"fewer than n_demos={n_demos}; raise max_attempts or lower n_demos"
        )
    summary = {
        "task": task,
        "n_demos": n_demos,
        "attempts": attempts,
        "expert_success_rate": round(n_demos / attempts, 4),
        "mean_length": round(float(np.mean([len(e["action"]) for e in episodes])), 1),
        # Kept demos whose recorded actions, replayed open-loop from the same start, succeed again.
        "replays_succeeding": replayed,
    }
    return episodes, kept, summary, time.perf_counter() - start


def start_stats(task: str, kept: list[int], settings: DemoSettings, eval_episodes: int = 100) -> dict:
    """How hard the kept demos' starts are against the failed attempts' and the evaluation split's.

    Keeping only the expert's successes biases the demos towards easy starts (for Pen: smaller
    rotations to the target); this puts a number on it. Resets only, no rollouts.
    """
    attempts = range(kept[-1] + 1)
    with make_env(task, **settings.env_settings(), obs_keys=("state",)) as env:

        def measure(split, episodes):
            values = []
            for k in episodes:
                env.reset(k, split)
                values.append(env.start_difficulty())
            return values

        demo, evaluation = measure("demo", attempts), measure("eval", range(eval_episodes))

    def stats(values):
        values = np.asarray(values)
        if not len(values):
            return {"n": 0}
        return {
            "n": len(values),
            "mean": round(float(values.mean()), 4),
            "std": round(float(values.std()), 4),
            "min": round(float(values.min()), 4),
            "max": round(float(values.max()), 4),
        }

    return {
        "measure": suite_of(task).start_difficulty[task],
        "kept": stats([demo[k] for k in kept]),
        "failed": stats([demo[k] for k in attempts if k not in kept]),
        "eval": stats(evaluation),
    }


def generate(task: str, settings: DemoSettings, layout: Layout = Layout(), progress: bool = True) -> dict:
    """settings: `Settings.demo_settings(task)`."""
    check_writable({layout.demo_store(task): "the demo store", layout.demo_summary(task): "the demo summary",
                    layout.demo_timing(task): "the demo timings"})  # fmt: skip
    episodes, kept, summary, seconds = collect(task, settings, progress)
    if task in suite_of(task).start_difficulty:
        summary["start_stats"] = start_stats(task, kept, settings)
    packages = ("metaworld", "gymnasium-robotics", "mujoco", "fpsample", "numpy", "zarr")
    attrs = {
        "task": task,
        **recorded_settings(settings),
        "split": "demo",
        "episodes": kept,
        "versions": {name: version(name) for name in packages},
    }
    write_store(layout.demo_store(task), episodes, attrs)
    # The wall time goes to the timings file, apart from the summary: a rerun that reproduces the demos
    # leaves the summary unchanged.
    timing = {"task": task, "seconds": round(seconds, 1)}
    write_text(layout.demo_summary(task), json.dumps(summary, indent=2) + "\n")
    write_text(layout.demo_timing(task), json.dumps(timing) + "\n")
    return summary


def figure(task: str, layout: Layout = Layout(), step: int = 0) -> Path:
    from .plots import rgb_and_point_cloud

    arrays = read_arrays(layout.demo_store(task), ("image", "point_cloud"))
    path = layout.figures / f"{task}_rgb_pointcloud.png"
    title = f"{task}, demo 0, step {step}"
    return rgb_and_point_cloud(arrays["image"][step], arrays["point_cloud"][step], path, title=title)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", required=True)
    parser.add_argument("--params", type=Path, default=Path("params.yaml"))
    parser.add_argument("--figure", action="store_true", help="plot the stored demos instead of generating them")
    args = parser.parse_args(argv)
    with runtime.one_line_errors():
        settings = load_settings(args.params)
        layout = Layout.of(settings)
        demo_settings = settings.demo_settings(args.task)  # before the lock: its file is named after the task
        # The figure too: it reads the store, which a demos run replaces.
        with exclusive(demos_lock(layout, args.task), f"the {args.task} demo store"):
            if args.figure:
                runtime.setup(plots=True)
                print(figure(args.task, layout))
                return
            runtime.setup(gl=True)
            print(json.dumps(generate(args.task, demo_settings, layout)))


if __name__ == "__main__":
    main()
