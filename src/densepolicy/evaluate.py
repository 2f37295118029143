"""Stage `evaluate`: every saved test point of a run on seeded evaluation episodes, DP3's protocol.

    python -m densepolicy.evaluate --variant dense-pointcloud --task reach-v3 --seed 0     a pipeline run
    python -m densepolicy.evaluate --checkpoint PATH --task reach-v3 --episodes 20        any saved policy

Evaluation episodes come from the `eval` split of the task's starts, disjoint from the demos by
construction. The policy sees the latest To observations (the first one repeated at the start)
and executes Ta actions per inference; `evaluate.batch_episodes` episodes run in lockstep with one
batched policy call, and each draws its sampling noise from a generator seeded with its index, so
sampling policies draw the same noise on every rerun. An episode's outcome is the environment's
success test at its last step: MetaWorld episodes stop at the first success, Adroit episodes run
their 200 steps (DP3's protocol; a dropped pen stops early, as a failure). The paper's metric is
the mean of the top-5 test-point success rates.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing
import time
from collections import deque
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import torch
from tqdm import tqdm

from . import runtime
from .atomic import check_writable, replacing, write_text
from .config import PolicyConfig
from .encoders import policy_layout
from .envs import make_env
from .layout import Run, check_run, run_of
from .metrics import top_k_mean
from .params.settings import Settings, load_settings
from .policy import Policy, check_saved, load_policy, saved_config
from .recorded import Lock
from .writer_lock import exclusive, run_lock


def policy_input(histories, policy: Policy) -> dict[str, torch.Tensor]:
    """Each episode's last To env observations -> the policy's obs dict (B, To, ...), in the policy's layout."""
    spec = policy.config.obs_spec()
    arrays = {obs.key: np.stack([[step[obs.key] for step in history] for history in histories]) for obs in spec}
    return policy_layout(spec, arrays)


Outcome = tuple[bool, list[float], int]  # (success, milliseconds per inference, env steps)


def run_episodes(policy: Policy, envs: list, ks: list[int], frames: list | None = None) -> list[Outcome]:
    """Episodes `ks` of the eval split in lockstep, episode ks[j] on envs[j]: one batched policy call
    for the episodes still running (Diffusion Policy's runners step a vector of environments so). With
    `frames`, the first episode's RGB frames are appended to it.

    Episode k draws its sampling noise (diffusion) from a generator of its own seeded with k, the
    same noise at every test point and in every process; with one episode this is the serial
    evaluation, bit for bit. In a batch, an episode's outcome depends on which episodes share it only
    through the last bits of the batched arithmetic, so `evaluate.batch_episodes` is a tracked setting."""
    cfg = policy.config
    generators = [torch.Generator().manual_seed(k) for k in ks]
    histories, outcomes = [], [None] * len(ks)
    timings, steps = [[] for _ in ks], [0] * len(ks)
    for j, (env, k) in enumerate(zip(envs, ks)):
        obs, _ = env.reset(k, split="eval")
        if frames is not None and j == 0:
            frames.append(obs["image"])
        histories.append(deque([obs] * cfg.n_obs_steps, maxlen=cfg.n_obs_steps))
    running = list(range(len(ks)))
    while running:
        started = time.perf_counter()
        inputs = policy_input([histories[j] for j in running], policy)
        actions = policy.predict_action(inputs, [generators[j] for j in running])["action"].cpu().numpy()
        ms = 1e3 * (time.perf_counter() - started)
        for row, j in enumerate(running):
            timings[j].append(ms)
            record = frames if frames is not None and j == 0 else None
            taken, success = _execute(envs[j], actions[row], histories[j], cfg.n_obs_steps, record)
            steps[j] += taken
            if success is not None:
                outcomes[j] = (success, timings[j], steps[j])
        running = [j for j in running if outcomes[j] is None]
    return outcomes


def _execute(
    env, actions: np.ndarray, history: deque, n_obs_steps: int, frames: list | None
) -> tuple[int, bool | None]:
    """An episode's Ta actions: (env steps taken, its success if it ended, else None)."""
    for i, action in enumerate(actions):
        # Only the observations the next inference will read are rendered.
        observe = frames is not None or i >= len(actions) - n_obs_steps
        obs, _, terminated, truncated, info = env.step(action, observe=observe)
        if observe:
            history.append(obs)
            if frames is not None:
                frames.append(obs["image"])
        if terminated or truncated:
            return i + 1, bool(info["success"])
    return len(actions), None


def batches(episodes: int, batch: int) -> list[list[int]]:
    """The episodes of a test point in lockstep groups, fixed by their indices: [0..B-1], [B..2B-1], ..."""
    return [list(range(first, min(first + batch, episodes))) for first in range(0, episodes, batch)]


@contextlib.contextmanager
def environments(task: str, keys: tuple[str, ...], env_settings: dict, n: int, record: bool = False):
    """`n` environments of the task, built once and reset per episode; the first also renders RGB when
    `record` (the video's episode, episode 0, runs on it)."""
    with contextlib.ExitStack() as stack:
        with_image = tuple(dict.fromkeys((*keys, "image")))
        yield [
            stack.enter_context(make_env(task, obs_keys=with_image if record and i == 0 else keys, **env_settings))
            for i in range(n)
        ]


def evaluate_on(policy: Policy, envs: list, episodes: int, batch: int, frames: list | None = None,
                progress: bool = True) -> dict:  # fmt: skip
    """Success over `episodes` evaluation episodes on `envs`, `batch` at a time in lockstep; with
    `frames`, episode 0's RGB frames are appended to it."""
    policy.eval()
    outcomes = []
    for group in tqdm(batches(episodes, batch), desc="eval", leave=False, disable=not progress):
        outcomes += run_episodes(policy, envs[: len(group)], group, frames if group[0] == 0 else None)
    return _test_point(outcomes)


def evaluate_policy(policy: Policy, task: str, episodes: int, env_settings: dict, batch: int = 1,
                    frames: list | None = None, progress: bool = True) -> dict:  # fmt: skip
    """`evaluate_on` a policy, on environments of its own."""
    n = len(batches(episodes, batch)[0])
    with environments(task, policy.obs_keys, env_settings, n, record=frames is not None) as envs:
        return evaluate_on(policy, envs, episodes, batch, frames, progress)


# A worker process's simulators and the policy it last loaded (evaluate.workers > 1).
_WORKER: dict = {}


def _start_worker(task: str, env_settings: dict, kernels: str) -> None:
    runtime.setup(gl=True, threads=1)
    _WORKER.update(task=task, env_settings=env_settings, kernels=kernels, envs=[])


def _batch_in_worker(path: str, ks: list[int]) -> list[Outcome]:
    if _WORKER.get("path") != path:
        policy = load_policy(path, kernels=_WORKER["kernels"])
        if _WORKER.get("keys") != policy.obs_keys:
            for env in _WORKER["envs"]:
                env.close()
            _WORKER["envs"] = []
        _WORKER.update(path=path, policy=policy, keys=policy.obs_keys)
    envs = _WORKER["envs"]
    while len(envs) < len(ks):
        envs.append(make_env(_WORKER["task"], obs_keys=_WORKER["keys"], **_WORKER["env_settings"]))
    return run_episodes(_WORKER["policy"], envs[: len(ks)], ks)


def _test_point(outcomes: list[Outcome]) -> dict:
    successes = [success for success, _, _ in outcomes]
    timings = [ms for _, times, _ in outcomes for ms in times]
    return {
        "success_rate": float(np.mean(successes)),
        "successes": successes,
        "env_steps": sum(steps for _, _, steps in outcomes),
        "inference_ms": float(np.mean(timings)),
    }


def evaluate_in_parallel(checkpoints: list[Path], task: str, episodes: int, env_settings: dict, workers: int,
                         frames: list, batch: int = 1, progress: bool = True,
                         kernels: str = "exact") -> list[dict]:  # fmt: skip
    """Every (checkpoint, batch of episodes) on `workers` spawned processes; the video's batch (the last
    checkpoint's first, with episode 0) here meanwhile. The batches are fixed by the episode indices and
    each episode seeds its own sampling noise, so the outcomes are those of a serial evaluation."""
    context = multiprocessing.get_context("spawn")  # each worker opens its own GL context
    groups = batches(episodes, batch)
    jobs = [(path, i) for path in checkpoints for i in range(len(groups))]
    recorded = (checkpoints[-1], 0)
    with ProcessPoolExecutor(
        workers, mp_context=context, initializer=_start_worker, initargs=(task, env_settings, kernels)
    ) as pool:
        futures = {
            pool.submit(_batch_in_worker, str(path), groups[i]): (path, i) for path, i in jobs if (path, i) != recorded
        }
        policy = load_policy(recorded[0], kernels=kernels)
        with environments(task, policy.obs_keys, env_settings, len(groups[0]), record=True) as envs:
            outcomes = {recorded: run_episodes(policy, envs, groups[0], frames)}
        for future in tqdm(as_completed(futures), total=len(futures), desc=f"{task} eval", disable=not progress):
            outcomes[futures[future]] = future.result()
    return [_test_point([o for i in range(len(groups)) for o in outcomes[path, i]]) for path in checkpoints]


def write_video(frames: list, path: Path, fps: int = 20) -> None:
    with replacing(path) as tmp:
        iio.imwrite(tmp, np.stack(frames), fps=fps, codec="libx264", macro_block_size=4)


def check_fits_task(config: PolicyConfig, task: str, settings: Settings, where: str) -> None:
    """A policy's action, proprio and state sizes are the task's, before any environment exists."""
    expected = settings.task_shapes(task)
    for array, size in config.store_sizes().items():
        if size != (0,) and size != expected[array]:
            raise ValueError(f"{where}: a policy for {array} of size {size[0]}, but {task} has {expected[array][0]}")


def check_is_variant(config: PolicyConfig, run: Run, settings: Settings, where: str) -> None:
    """A run's checkpoint was saved with its variant's current settings (sizes aside, which the store sets)."""
    expected = settings.policy_config(run.variant, config.store_sizes()).to_dict()
    for key, value in config.to_dict().items():
        if value != expected[key]:
            raise ValueError(
                f"{where}: saved with {key}={value!r}, but variant {run.variant} has {key}={expected[key]!r}; "
                f"retrain it (`dvc repro {run.train_stage}`)"
            )


def evaluate_run(run: Run, settings: Settings, progress: bool = True) -> dict:
    check_run(settings, run)
    episodes = settings.budget(run.extra).episodes
    checkpoints = sorted(run.checkpoint_dir.glob("epoch_*.safetensors"))
    if not checkpoints:
        raise FileNotFoundError(
            f"{run.checkpoint_dir}: no checkpoints; train the run first (`dvc repro {run.train_stage}`)"
        )
    # A training publishes one checkpoint per test point, all at once: anything else in the folder is
    # another run's or damage, named before any episode runs.
    expected = [run.checkpoint(epoch) for epoch in settings.budget(run.extra).test_points]
    if unexplained := sorted({path.name for path in run.checkpoint_dir.iterdir()} - {path.name for path in expected}):
        raise ValueError(f"{run.checkpoint_dir}: holds {', '.join(unexplained)}, which no test point of the run "
                         f"explains (expected {expected[0].name} ... {expected[-1].name}); remove it or retrain the "
                         f"run (`dvc repro {run.train_stage}`)")  # fmt: skip
    if missing := [path.name for path in expected if not path.is_file()]:
        raise FileNotFoundError(f"{run.checkpoint_dir}: lacks {', '.join(missing)}; retrain the run "
                                f"(`dvc repro {run.train_stage}`)")  # fmt: skip
    checkpoints = expected
    # Every checkpoint, before any environment exists: readable, its weights and normalizer statistics
    # finite and the ones its header makes (read again when it is evaluated), the variant's, the task's.
    for path in checkpoints:
        try:
            config = check_saved(path)
        except ValueError as error:
            raise ValueError(f"{error}; retrain the run (`dvc repro {run.train_stage}`)") from None
        check_is_variant(config, run, settings, str(path))
        check_fits_task(config, run.task, settings, str(path))
    Lock.of(run.layout.root).check_checkpoints(run)  # damaged bytes that still read as finite weights
    check_writable(
        {run.evaluation: "the evaluation", run.eval_timing: "the evaluation timings", run.video: "the video"}
    )
    env_settings, frames, workers = settings.env_settings(run.task), [], settings.evaluate.workers
    batch, kernels = settings.evaluate.batch_episodes, settings.train.kernels
    started = time.perf_counter()
    if workers > 1:
        results = evaluate_in_parallel(
            checkpoints, run.task, episodes, env_settings, workers, frames, batch, progress=progress, kernels=kernels
        )
    else:
        # The video is the final test point's first episode, recorded while it is evaluated. The
        # environments serve every test point: building one costs seconds (3 s for Hammer, measured here).
        results, keys = [], load_policy(checkpoints[0]).obs_keys
        with environments(run.task, keys, env_settings, len(batches(episodes, batch)[0]), record=True) as envs:
            for path in tqdm(checkpoints, desc=run.name, disable=not progress):
                record = frames if path == checkpoints[-1] else None
                results.append(evaluate_on(load_policy(path, kernels=kernels), envs, episodes, batch, record, progress))
    points = [{"epoch": int(path.stem.split("_")[1]), **result} for path, result in zip(checkpoints, results)]
    write_video(frames, run.video)
    rates = [point["success_rate"] for point in points]
    seconds = time.perf_counter() - started
    # Milliseconds per inference and the wall time go to their own file: the results stay the same on a
    # rerun, timings do not.
    timings = [{"epoch": point["epoch"], "inference_ms": round(point.pop("inference_ms"), 3)} for point in points]
    metrics = {
        "variant": run.variant, "task": run.task, "seed": run.seed, "scale": settings.scale,
        "episodes": episodes, "top5_success": top_k_mean(rates), "final_success": rates[-1],
        "video_success": points[-1]["successes"][0],
        "test_points": points,
    }  # fmt: skip
    write_text(run.evaluation, json.dumps(metrics, indent=1))
    timing = {"run": run.name, "seconds": round(seconds, 1), "workers": workers, "batch_episodes": batch}
    timing["machine"] = runtime.machine(kernels)
    timing["test_points"] = timings
    write_text(run.eval_timing, json.dumps(timing, indent=1))
    return metrics


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--variant", help="a key of params.yaml `variants` (pipeline runs)")
    parser.add_argument("--seed", type=int)
    parser.add_argument("--task", required=True)
    parser.add_argument("--checkpoint", type=Path, help="evaluate one saved policy instead of a pipeline run")
    parser.add_argument(
        "--episodes", type=int, help="with --checkpoint: number of evaluation episodes (default: evaluate.episodes)"
    )
    parser.add_argument("--params", default="params.yaml")
    args = parser.parse_args(argv)
    # Inference at these batch sizes gains nothing from a second thread, and on a busy machine OpenMP's hand-off
    # between two threads was measured here to cost 40x (23 ms -> 1 s per call).
    runtime.setup(gl=True, threads=1)
    with runtime.one_line_errors():
        settings = load_settings(args.params)
        if args.checkpoint:
            if args.episodes is not None and args.episodes < 1:
                raise ValueError(f"--episodes: expected an integer >= 1, got {args.episodes}")
            episodes = args.episodes or settings.evaluate.episodes
            check_fits_task(saved_config(args.checkpoint), args.task, settings, str(args.checkpoint))
            policy = load_policy(args.checkpoint, kernels=settings.train.kernels)
            env_settings = settings.env_settings(args.task)
            result = evaluate_policy(policy, args.task, episodes, env_settings, settings.evaluate.batch_episodes)
            print(
                json.dumps(
                    {"checkpoint": str(args.checkpoint), "task": args.task, "episodes": episodes, **result}, indent=1
                )
            )
        elif args.variant is None or args.seed is None:
            parser.error("give --variant and --seed (a pipeline run) or --checkpoint")
        else:
            run = run_of(settings, args.variant, args.task, args.seed)
            check_run(settings, run)  # before the lock: its file is named after the run
            # The run's lock, as its training holds it: no evaluation of checkpoints being replaced.
            with exclusive(run_lock(run), f"run {run.name}"):
                metrics = evaluate_run(run, settings)
            top5, final = metrics["top5_success"], metrics["final_success"]
            print(f"{args.variant}/{args.task}/seed{args.seed}: top-5 success {top5:.2f}, final {final:.2f}")


if __name__ == "__main__":
    main()
