"""Speed benchmarks on this machine, and what a point cloud holds.

    python -m densepolicy.cost.bench obs [--task bin-picking-v3] [--steps 200]
    python -m densepolicy.cost.bench train --params params-paper.yaml --variant dense-pointcloud [--steps 3]
    python -m densepolicy.cost.bench cloud --params params-paper.yaml [--task hammer-v3] [--steps 200]
    python -m densepolicy.cost.bench evaluate --params params-paper.yaml --variant dense-pointcloud \
        --task hammer-v3 [--episodes 6] [--workers 2]
    python -m densepolicy.cost.bench render --params params-evidence.yaml [--task hammer-v3] [--steps 200] \
        [--repeats 3]
    python -m densepolicy.cost.bench step --params params-evidence.yaml \
        --variants dense-pointcloud diffusion-pointcloud [--task hammer-v3] [--steps 5] [--repeats 3]
    python -m densepolicy.cost.bench image-size --params params-evidence-2d.yaml \
        --variants dense-image diffusion-image --task hammer-v3 [--sizes 84/76 64/58 48/44] [--steps 3] \
        [--repeats 2] [--steps-per-epoch 11]

`obs` times an environment step and each part of its observations along a scripted-expert rollout.
`cloud` follows a scripted-expert rollout of a MetaWorld task and counts, per step, the depth pixels
that survive the crop and how many of them, and of the sampled points, lie on the table top (world
z within 5 mm of 0), whichever frame the crop is in.
`train` times training steps of a variant on a synthetic MetaWorld-sized store (10 demos of 200
steps), the per-sample loop (one `dataset[i]` and `default_collate` per sample, a host sync per step)
against the batched one (`dataset.batch`, sums on the device), side by side in one run, and the save
of the full training state, which the old loop did after every epoch and the new one at test points
and every `train.save_every_min` minutes.
`step` times one training step of each variant against its floor (its FLOPs at this core's measured
matmul peak) and against the committed runs' own steps (the `--params` profile's seed-0 timings),
under three settings side by side, each in a fresh process, interleaved `--repeats` times: glibc's
default allocator with `exact` kernels (what every committed run had), freed memory kept
(`runtime.keep_freed_memory`, the default since issue 42) with `exact`, and kept with `fast`. It prints
the allocator's page faults per step too, so that a regression of either shows.
`image-size` times a training step and an inference call of each image variant at each `--sizes` image/crop
(84/76 is Diffusion Policy's and DP3's), each size a fresh process, interleaved `--repeats` times, and prices a
run's training at the profile's budget at each size: what a cheaper image would save, before a pilot at it says
what it costs in success.
`render` times the point-cloud observation (depth frame, unprojection, crop, sampling) and its depth
frame along expert rollouts, with llvmpipe's rasteriser threads at Mesa's default (one per core) and
with none (`runtime.rasterise_in_calling_thread`, the default), each in a fresh process, interleaved
`--repeats` times, and checks that both give every observation's bytes the same (one SHA-256 over them).
`evaluate` times evaluation episodes of a variant's untrained policy (sized from the synthetic store)
on the real task, serially as the stage evaluates a test point without its video, then on
`--workers` processes as it evaluates its last test point (the video's episode rendered beside them
in the stage's process), checks that both give the same outcomes, and scales the
seconds per episode to a run's evaluation in the profile (the paper's: 15 test points of 20
episodes). An untrained policy never succeeds, so every episode runs its full length: the
protocol's most expensive case.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from .. import runtime
from ..config import KERNELS
from ..params.settings import load_settings


def bench_obs(task: str, steps: int, env_settings: dict) -> dict[str, float]:
    """Median milliseconds per step of the simulation, each observation part, and the whole step."""
    from ..envs.metaworld import MetaWorldEnv
    from ..envs.observations import sample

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


TABLE_TOP_Z = 0.005  # metres: MetaWorld's table top is the plane z = 0


def cloud_contents(task: str, steps: int, env_settings: dict) -> dict[str, dict[str, float]]:
    """Per-step counts along an expert rollout (median, min, max): pixels in the crop, table pixels in it,
    table points among the sampled ones."""
    from ..envs.metaworld import MetaWorldEnv
    from ..envs.observations import pixel_rays, sample, unproject

    counts = defaultdict(list)
    with MetaWorldEnv(task, obs_keys=("point_cloud",), **env_settings) as env:
        env.reset(0)
        cloud, data = env.cameras["point_cloud"], env.env.data
        # Where each pixel's surface really is: rays through pixel centres, whatever the cloud's convention.
        rays = pixel_rays(env.env.model.cam_fovy[cloud.camera_id], cloud.size)
        for _ in range(steps):
            depth = cloud.render_depth(data)
            world = unproject(depth, rays, data.cam_xpos[cloud.camera_id], data.cam_xmat[cloud.camera_id].reshape(3, 3))
            in_box = cloud.in_box(cloud.frame_points(depth, data))
            on_table = np.abs(world[:, 2]) < TABLE_TOP_Z
            # The observation's points: FPS picks by distances, which a rigid change of frame keeps (the
            # half-pixel difference of the rays aside).
            sampled = sample(world[in_box], cloud.n_points)
            counts["pixels in crop"].append(int(in_box.sum()))
            counts["table pixels in crop"].append(int((in_box & on_table).sum()))
            counts[f"table points of {cloud.n_points} sampled"].append(int((np.abs(sampled[:, 2]) < TABLE_TOP_Z).sum()))
            counts["pixels"].append(depth.size)
            if env.step(env.expert_action(), observe=False)[3]:
                break
    return {name: {"median": float(np.median(v)), "min": min(v), "max": max(v)} for name, v in counts.items()}


def untrained_policy(settings, variant: str, task: str, root: Path):
    """A variant's new policy, its normalizer fitted on a synthetic store of the task's sizes (the
    paper's 10 demos of 200 steps), and the store's windows, on the CPU."""
    import torch

    from ..store import array_shapes, synthetic_store
    from ..train import fitted_policy

    store = synthetic_store(root / "bench.zarr", settings.task_shapes(task), task)
    return fitted_policy(settings.policy_config(variant, array_shapes(store)), store, torch.device("cpu"))


def training_step(policy, sample, precision: str = "fp32"):
    """One training step as the `train` stage takes it (loss on the batch `sample()` gives, gradients, fused
    AdamW), for every benchmark that times one (this module's, gpucheck's): (step, its optimizer). The step
    returns the loss, detached; reading it (`float`) waits for the device."""
    import torch

    optimizer = torch.optim.AdamW(policy.parameters(), lr=1e-4, fused=True)
    device_type = next(policy.parameters()).device.type
    autocast = {"device_type": device_type, "dtype": torch.bfloat16, "enabled": precision == "bf16"}

    def step(batch=None):
        with torch.autocast(**autocast):
            loss, _ = policy.compute_loss(sample() if batch is None else batch)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        return loss.detach()

    return step, optimizer


def bench_train(settings, variant: str, task: str, steps: int, root: Path) -> dict[str, float]:
    """Median seconds per training step, per-sample loop and batched loop, alternating step by step."""
    import torch

    policy, dataset = untrained_policy(settings, variant, task, root)
    batch_size, state_file = settings.train.batch_size, Path(tempfile.mkdtemp(dir=root)) / "state.pt"
    step, optimizer = training_step(policy, lambda: dataset.batch(torch.randperm(len(dataset))[:batch_size]))

    def per_sample():
        indices = torch.randperm(len(dataset))[:batch_size].tolist()
        float(step(torch.utils.data.default_collate([dataset[i] for i in indices])))  # the old loop's host sync

    def batched():
        step()

    def gather_per_sample():
        torch.utils.data.default_collate([dataset[i] for i in torch.randperm(len(dataset))[:batch_size].tolist()])

    def gather_batched():
        dataset.batch(torch.randperm(len(dataset))[:batch_size])

    policy.train()
    per_sample(), batched()  # warm-up: AdamW's moments, allocator
    seconds = {name: [] for name in ("per-sample step", "batched step", "per-sample data", "batched data")}
    for _ in range(steps):
        for name, fn in zip(seconds, (per_sample, batched, gather_per_sample, gather_batched)):
            start = time.perf_counter()
            fn()
            seconds[name].append(time.perf_counter() - start)
    medians = {name: float(np.median(values)) for name, values in seconds.items()}
    start = time.perf_counter()
    torch.save({"policy": policy.state_dict(), "optimizer": optimizer.state_dict()}, state_file)
    medians["state save"] = time.perf_counter() - start
    medians["state file MB"] = state_file.stat().st_size / 1e6
    medians["steps per epoch"] = -(-len(dataset) // batch_size)
    return medians


# The settings `step` compares: (name, GLIBC_TUNABLES for the child, train.kernels). glibc's own
# mmap_max (65536) as a tunable stands for its defaults: `keep_freed_memory` leaves a set one alone.
STEP_SETTINGS = (
    ("glibc defaults, exact", "glibc.malloc.mmap_max=65536", "exact"),
    ("memory kept, exact", runtime.KEEP_FREED_MEMORY, "exact"),
    ("memory kept, fast", runtime.KEEP_FREED_MEMORY, "fast"),
)


# The settings `render` compares: (name, LP_NUM_THREADS for the child; None: one per core, Mesa's default).
RENDER_SETTINGS = (("rasteriser threads: one per core", None), ("rasteriser threads: none", runtime.RASTERISER_THREADS))


def time_observations(task: str, steps: int, env_settings: dict) -> dict:
    """Milliseconds of each point-cloud observation and of its depth frame along expert rollouts of `task`
    (episodes 0, 1, ... until `steps` observations), and one SHA-256 over every observation's bytes."""
    import hashlib

    from ..envs import make_env

    observe_ms, depth_ms, digest = [], [], hashlib.sha256()
    with make_env(task, obs_keys=("point_cloud", "agent_pos"), **env_settings) as env:
        camera, episode = env.cameras["point_cloud"], 0
        env.reset(episode)
        while len(observe_ms) < steps:
            _, _, success, truncated, _ = env.step(env.expert_action(), observe=False)
            start = time.perf_counter()
            obs = env.observe()
            observe_ms.append(1e3 * (time.perf_counter() - start))
            depth_ms.append(1e3 * _seconds(lambda: camera.render_depth(env.data)))
            for key in sorted(obs):
                digest.update(obs[key].tobytes())
            if success or truncated:
                episode += 1
                env.reset(episode)
    return {"observe_ms": observe_ms, "depth_ms": depth_ms, "sha256": digest.hexdigest()}


def _child(what: str, arguments: list[str], env: dict[str, str], label: str) -> dict:
    """`python -m densepolicy.cost.bench <what> <arguments>` in a fresh process on one thread, with `env` over this
    one's: the JSON of its last line; a RuntimeError naming `label` and the child's last error line if it fails."""
    import json
    import subprocess
    import sys

    command = [sys.executable, "-m", "densepolicy.cost.bench", what, *arguments]
    done = subprocess.run(command, env={**os.environ, "OMP_NUM_THREADS": "1", **env}, capture_output=True, text=True)
    if done.returncode:
        raise RuntimeError(f"{label}: {done.stderr.strip().splitlines()[-1]}")
    return json.loads(done.stdout.splitlines()[-1])


def bench_render(params: Path, task: str, steps: int, repeats: int) -> list[dict]:
    """`time_observations` under every RENDER_SETTINGS, each a child process, `repeats` rounds."""
    measured = {name: {"observe_ms": [], "depth_ms": [], "sha256": set()} for name, _ in RENDER_SETTINGS}
    for _ in range(repeats):
        for name, threads in RENDER_SETTINGS:
            child = _child("render-child", ["--params", str(params), "--task", task, "--steps", str(steps)],
                           {"LP_NUM_THREADS": threads or str(os.cpu_count())}, name)  # fmt: skip
            for key in ("observe_ms", "depth_ms"):
                measured[name][key] += child[key]
            measured[name]["sha256"].add(child["sha256"])
    return [
        {"setting": name, "observe_ms": float(np.median(m["observe_ms"])), "depth_ms": float(np.median(m["depth_ms"])),
         "sha256": sorted(m["sha256"])}
        for name, m in measured.items()
    ]  # fmt: skip


def matmul_peak(size: int = 1024, repeats: int = 5) -> float:
    """This core's fp32 FLOP/s on one thread: the best of `repeats` size-cubed matrix products."""
    import torch

    a, b = torch.randn(size, size), torch.randn(size, size)
    a @ b
    best = min(_seconds(lambda: a @ b) for _ in range(repeats))
    return 2 * size**3 / best


def _seconds(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def time_steps(settings, variant: str, task: str, steps: int, kernels: str, root: Path) -> dict:
    """One process's seconds per training step of `variant` (each of `steps` after 2 warm-ups), its
    minor page faults per step, and the step's FLOPs (torch's counter, forward and backward)."""
    import resource

    import torch
    from torch.utils.flop_counter import FlopCounterMode

    policy, dataset = untrained_policy(settings, variant, task, root)
    policy.use_kernels(kernels)
    policy.train()
    batch_size = settings.train.batch_size
    step, _ = training_step(policy, lambda: dataset.batch(torch.randperm(len(dataset))[:batch_size]))
    step(), step()  # warm-up: AdamW's moments, the allocator's pools
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    seconds = [_seconds(step) for _ in range(steps)]
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults
    with FlopCounterMode(display=False) as counter:
        step()
    return {"seconds": seconds, "faults_per_step": faults / steps, "flops": counter.get_total_flops()}


def committed_step_seconds(settings, variant: str, task: str, layout=None) -> float | None:
    """Seconds per step of the profile's committed seed-0 run of `variant` on `task` (its median epoch over
    its steps per epoch), under `layout` (default: this checkout's), None where it has none."""
    import json

    from ..layout import Layout, Run

    run = Run(variant, task, 0, layout or Layout.of(settings))
    if not (run.train_timing.is_file() and run.train_log.is_file()):
        return None
    epochs = [json.loads(line)["seconds"] for line in run.train_timing.read_text().splitlines()]
    first = json.loads(run.train_log.read_text().splitlines()[0])
    return float(np.median(epochs)) / first["step"]


def bench_step(params: Path, variants: list[str], task: str, steps: int, repeats: int) -> list[dict]:
    """`time_steps` of every variant under every STEP_SETTINGS, each a child process, `repeats` rounds."""
    rows = {(variant, name): [] for variant in variants for name, _, _ in STEP_SETTINGS}
    faults, flops = {}, {}
    for _ in range(repeats):
        for variant in variants:
            for name, tunables, kernels in STEP_SETTINGS:
                arguments = ["--params", str(params), "--variant", variant, "--task", task, "--steps", str(steps),
                             "--kernels", kernels]  # fmt: skip
                measured = _child("step-child", arguments, {"GLIBC_TUNABLES": tunables}, f"{variant} ({name})")
                rows[variant, name] += measured["seconds"]
                faults.setdefault((variant, name), []).append(measured["faults_per_step"])
                flops[variant] = measured["flops"]
    settings, peak = load_settings(params), matmul_peak()
    out = []
    for (variant, name), seconds in rows.items():
        floor = flops[variant] / peak
        committed = committed_step_seconds(settings, variant, task)
        out.append({
            "variant": variant, "setting": name, "median_s": float(np.median(seconds)), "min_s": min(seconds),
            "floor_s": floor, "gflop": flops[variant] / 1e9, "peak_gflops": peak / 1e9,
            "faults_per_step": float(np.median(faults[variant, name])), "committed_s": committed,
        })  # fmt: skip
    return out


def at_image_size(settings, image: int, crop: int):
    """The profile with every task's images `image` pixels square and every image variant's crop `crop`."""
    from dataclasses import replace

    suites = {name: replace(section, shared=section.shared | {"image_size": image},
                            per_task={task: own | {"image_size": image} if "image_size" in own else own
                                      for task, own in section.per_task.items()})
              for name, section in settings.suites.items()}  # fmt: skip
    variants = {name: replace(variant, encoder=variant.encoder | {"crop_size": crop}) if variant.modality == "image"
                else variant for name, variant in settings.variants.items()}  # fmt: skip
    return replace(settings, demos=replace(settings.demos, image_size=image), suites=suites, variants=variants)


def time_image_size(settings, variants: list[str], task: str, steps: int, root: Path) -> dict:
    """One process's seconds per training step (`time_steps`, the profile's kernels) and per inference call (one
    observation window, `steps` calls after one warm-up) of each variant."""
    from functools import partial

    import torch

    out = {}
    for variant in variants:
        measured = time_steps(settings, variant, task, steps, settings.train.kernels, root / variant)
        policy, dataset = untrained_policy(settings, variant, task, root / f"{variant}-inference")
        policy.eval()
        obs = dataset.batch(torch.tensor([0]))["obs"]
        infer = partial(policy.predict_action, obs)
        infer()
        out[variant] = {"step_s": measured["seconds"], "inference_s": [_seconds(infer) for _ in range(steps)]}
    return out


def bench_image_size(params: Path, variants: list[str], task: str, sizes: list[tuple[int, int]], steps: int,
                     repeats: int) -> list[dict]:  # fmt: skip
    """`time_image_size` at every size, each a child process with the allocator the stages run with, `repeats`
    rounds, sizes interleaved: a row per variant and size with its medians."""
    settings = load_settings(params)
    for variant in variants:
        if settings.variant(variant).modality != "image":
            raise ValueError(f"--variants: {variant} is not an image variant")
    samples = {(variant, size): {"step_s": [], "inference_s": []} for variant in variants for size in sizes}
    for _ in range(repeats):
        for image, crop in sizes:
            arguments = ["--params", str(params), "--variants", *variants, "--task", task, "--steps", str(steps),
                         "--sizes", f"{image}/{crop}"]  # fmt: skip
            child = _child(
                "image-size-child", arguments, {"GLIBC_TUNABLES": runtime.KEEP_FREED_MEMORY}, f"{image}/{crop}"
            )
            for variant, measured in child.items():
                for key, seconds in measured.items():
                    samples[variant, (image, crop)][key] += seconds
    return [{"variant": variant, "image": image, "crop": crop, "step_s": float(np.median(measured["step_s"])),
             "inference_s": float(np.median(measured["inference_s"]))}
            for (variant, (image, crop)), measured in samples.items()]  # fmt: skip


def image_size(text: str) -> tuple[int, int]:
    """`84/76` -> (84, 76): an image size and its crop, the crop no larger than the image."""
    image, slash, crop = text.partition("/")
    if not (slash and image.isdigit() and crop.isdigit() and 0 < int(crop) <= int(image)):
        raise argparse.ArgumentTypeError(f"expected IMAGE/CROP, 0 < CROP <= IMAGE (for example 84/76), got {text!r}")
    return int(image), int(crop)


def bench_evaluate(settings, variant: str, task: str, episodes: int, workers: int, root: Path,
                   checkpoint: Path | None = None) -> dict[str, float]:  # fmt: skip
    """Seconds per evaluation episode, serial and on `workers` processes (their start-up included, as
    the stage pays it once per run), and the outcomes of both; with `evaluate.batch_episodes` > 1 also
    the episodes in lockstep batches, and how many outcomes the batch changed. The policy is untrained
    unless a `checkpoint` is given (a trained one succeeds, so its outcomes can change)."""
    from ..evaluate import evaluate_in_parallel, evaluate_policy
    from ..policy import load_policy

    path = checkpoint or root / "policy.safetensors"
    if checkpoint is None:
        untrained_policy(settings, variant, task, root)[0].save(path)
    env_settings = settings.env_settings(task)
    start = time.perf_counter()
    serial = evaluate_policy(load_policy(path), task, episodes, env_settings, progress=False)
    serial_seconds = time.perf_counter() - start
    start = time.perf_counter()
    (parallel,) = evaluate_in_parallel([path], task, episodes, env_settings, workers, [], progress=False)
    parallel_seconds = time.perf_counter() - start
    if (serial["successes"], serial["env_steps"]) != (parallel["successes"], parallel["env_steps"]):
        raise RuntimeError(f"{workers} workers gave other outcomes than a serial evaluation: {parallel} != {serial}")
    result = {
        "serial s/episode": serial_seconds / episodes,
        f"{workers} workers s/episode": parallel_seconds / episodes,
        "env steps/episode": serial["env_steps"] / episodes,
        "successes": sum(serial["successes"]),
    }
    batch = settings.evaluate.batch_episodes
    if batch > 1:
        start = time.perf_counter()
        batched = evaluate_policy(load_policy(path), task, episodes, env_settings, batch, progress=False)
        result[f"batch {batch} s/episode"] = (time.perf_counter() - start) / episodes
        result["batched successes"] = sum(batched["successes"])
        result["outcomes the batch changed"] = sum(a != b for a, b in zip(serial["successes"], batched["successes"]))
    return result


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "what", choices=["obs", "train", "cloud", "evaluate", "step", "step-child", "render", "render-child",
                 "image-size", "image-size-child"],
    )  # fmt: skip
    parser.add_argument("--variant", default="dense-pointcloud")
    parser.add_argument("--variants", nargs="+", default=["dense-pointcloud", "diffusion-pointcloud"],
                        help="step: the variants to time")  # fmt: skip
    parser.add_argument("--repeats", type=int, default=3, help="step, render: rounds of every setting")
    parser.add_argument("--kernels", default="exact", choices=KERNELS, help="step-child: train.kernels")
    parser.add_argument("--task", default="bin-picking-v3")
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--params", type=Path, default=Path("params.yaml"))
    parser.add_argument("--episodes", type=int, default=6, help="evaluate: episodes per timing")
    parser.add_argument("--workers", type=int, default=2, help="evaluate: worker processes beside the serial run")
    parser.add_argument("--checkpoint", type=Path, help="evaluate: a saved policy of the variant (default: untrained)")
    parser.add_argument("--sizes", nargs="+", type=image_size, default=[(84, 76), (64, 58), (48, 44)],
                        help="image-size: IMAGE/CROP pairs, the first the others are priced against")  # fmt: skip
    parser.add_argument("--steps-per-epoch", type=int, default=11,
                        help="image-size: steps of an epoch, to price a run (Hammer's at batch 64: 11)")  # fmt: skip
    args = parser.parse_args(argv)
    for flag in ("steps", "episodes", "workers", "repeats", "steps_per_epoch"):
        if getattr(args, flag) < 1:
            parser.error(f"--{flag.replace('_', '-')}: expected an integer >= 1, got {getattr(args, flag)}")
    with runtime.one_line_errors():
        run_bench(args)


def run_bench(args: argparse.Namespace) -> None:
    if args.what == "step-child":  # one setting of `step`, in the process `bench_step` started for it
        import json

        runtime.setup(threads=1)
        with tempfile.TemporaryDirectory() as root:
            measured = time_steps(load_settings(args.params), args.variant, args.task, args.steps, args.kernels,
                                  Path(root))  # fmt: skip
        print(json.dumps(measured))
        return
    if args.what == "image-size-child":  # one size of `image-size`, in the process `bench_image_size` started
        import json

        runtime.setup(threads=1)
        ((image, crop),) = args.sizes
        settings = at_image_size(load_settings(args.params), image, crop)
        with tempfile.TemporaryDirectory() as root:
            print(json.dumps(time_image_size(settings, args.variants, args.task, args.steps, Path(root))))
        return
    if args.what == "image-size":
        rows = bench_image_size(args.params, args.variants, args.task, args.sizes, args.steps, args.repeats)
        print_image_size_table(rows, load_settings(args.params), args)
        return
    if args.what == "render-child":  # one setting of `render`, in the process `bench_render` started for it
        import json

        runtime.setup(gl=True, threads=1)
        env_settings = load_settings(args.params).demo_settings(args.task).env_settings()
        print(json.dumps(time_observations(args.task, args.steps, env_settings)))
        return
    if args.what == "render":
        print_render_table(bench_render(args.params, args.task, args.steps, args.repeats), args)
        return
    if args.what == "step":
        print_step_table(bench_step(args.params, args.variants, args.task, args.steps, args.repeats), args)
        return
    if args.what == "train":
        runtime.setup(threads=1)
        with tempfile.TemporaryDirectory() as root:
            medians = bench_train(load_settings(args.params), args.variant, args.task, args.steps, Path(root))
        print(f"{args.variant} ({args.params}): median over {args.steps} steps, 1 torch thread")
        for name, value in medians.items():
            print(f"  {name:<16} {value:8.3f}")
        print(f"  per-sample / batched: step {medians['per-sample step'] / medians['batched step']:.2f}x, "
              f"data {medians['per-sample data'] / medians['batched data']:.1f}x")  # fmt: skip
        return
    if args.what == "evaluate":
        runtime.setup(gl=True, threads=1)  # inference on one thread, as the evaluate stage runs it
        settings = load_settings(args.params)
        with tempfile.TemporaryDirectory() as root:
            result = bench_evaluate(
                settings, args.variant, args.task, args.episodes, args.workers, Path(root), args.checkpoint
            )
        policy = f"of {args.checkpoint}" if args.checkpoint else "of an untrained policy"
        print(f"{args.variant} on {args.task} ({args.params}): {args.episodes} episodes {policy}")
        for name, value in result.items():
            print(f"  {name:<22} {value:8.2f}")
        serial, parallel = result["serial s/episode"], result[f"{args.workers} workers s/episode"]
        budget = settings.budget(extra=False)
        points = len(budget.test_points)
        hours = points * budget.episodes / 3600
        print(f"  serial / {args.workers} workers: {serial / parallel:.2f}x")
        batch = settings.evaluate.batch_episodes
        if batch > 1:
            print(f"  serial / batch {batch}: {serial / result[f'batch {batch} s/episode']:.2f}x")
        print(f"  a run's evaluation ({points} test points of {budget.episodes} episodes): "
              f"{hours * serial:.2f} h serial, {hours * parallel:.2f} h on {args.workers} workers")  # fmt: skip
        return
    runtime.setup(gl=True)
    if args.what == "cloud":
        env_settings = load_settings(args.params).demo_settings(args.task).env_settings()
        print(f"{args.task} ({args.params}): per step of an expert rollout, median [min, max]")
        for name, stats in cloud_contents(args.task, args.steps, env_settings).items():
            print(f"  {name:<24} {stats['median']:7.0f} [{stats['min']}, {stats['max']}]")
        return
    medians = bench_obs(args.task, args.steps, load_settings(args.params).demo_settings(args.task).env_settings())
    print(f"{args.task}: median ms per step over {args.steps} steps")
    for name, ms in medians.items():
        print(f"  {name:<16} {ms:6.2f}")


def print_render_table(rows: list[dict], args: argparse.Namespace) -> None:
    print(
        f"point-cloud observation, {args.params}, {args.task}: median ms over {args.repeats} rounds of "
        f"{args.steps} observations of expert rollouts, each setting in a fresh process, on {os.cpu_count()} cores"
    )
    print(f"  {'setting':<34} {'observation ms':>14} {'depth frame ms':>14}")
    for row in rows:
        print(f"  {row['setting']:<34} {row['observe_ms']:14.2f} {row['depth_ms']:14.2f}")
    base, new = rows
    digests = {digest for row in rows for digest in row["sha256"]}
    print(
        f"  {new['setting']} against {base['setting']}: observation {base['observe_ms'] / new['observe_ms']:.2f}x, "
        f"depth frame {base['depth_ms'] / new['depth_ms']:.2f}x; observations' bytes "
        + ("the same in every process" if len(digests) == 1 else f"DIFFER ({len(digests)} digests)")
    )


def print_image_size_table(rows: list[dict], settings, args: argparse.Namespace) -> None:
    epochs = settings.budget(extra=False).epochs
    print(f"image size, {args.params}, {args.task}, 1 thread: median over {args.repeats} rounds of {args.steps} "
          f"training steps and of {args.steps} inference calls on one observation, each size a fresh process; "
          f"a run trains {epochs} epochs of {args.steps_per_epoch} steps")  # fmt: skip
    print(f"  {'variant':<18} {'image/crop':>10} {'step s':>7} {'epoch s':>8} {'training CPU-h':>14} {'vs first':>8} "
          f"{'inference s':>11}")  # fmt: skip
    first = {}
    for row in rows:
        hours = epochs * args.steps_per_epoch * row["step_s"] / 3600
        first.setdefault(row["variant"], hours)
        print(f"  {row['variant']:<18} {row['image']:>6}/{row['crop']:<3} {row['step_s']:7.3f} "
              f"{args.steps_per_epoch * row['step_s']:8.1f} {hours:14.2f} {first[row['variant']] / hours:7.2f}x "
              f"{row['inference_s']:11.3f}")  # fmt: skip


def print_step_table(rows: list[dict], args: argparse.Namespace) -> None:
    first = rows[0]
    print(f"training step, {args.params}, {args.task}, 1 thread: median and min over {args.repeats} rounds of "
          f"{args.steps} steps; floor = FLOPs at {first['peak_gflops']:.0f} GFLOP/s (1024^3 matmul here)")  # fmt: skip
    print(f"  {'variant':<24} {'setting':<24} {'median s':>9} {'min s':>7} {'floor s':>8} {'x floor':>8} "
          f"{'committed s':>11} {'vs committed':>12} {'faults/step':>11}")  # fmt: skip
    for row in rows:
        committed = row["committed_s"]
        versus = f"{committed / row['median_s']:.2f}x" if committed else "none"
        print(f"  {row['variant']:<24} {row['setting']:<24} {row['median_s']:9.3f} {row['min_s']:7.3f} "
              f"{row['floor_s']:8.3f} {row['median_s'] / row['floor_s']:7.2f}x "
              f"{committed or float('nan'):11.3f} {versus:>12} {row['faults_per_step']:11.0f}")  # fmt: skip
    by = {(row["variant"], row["setting"]): row["median_s"] for row in rows}
    for variant in dict.fromkeys(row["variant"] for row in rows):
        base = by[variant, STEP_SETTINGS[0][0]]
        gains = ", ".join(f"{name} {base / by[variant, name]:.2f}x" for name, _, _ in STEP_SETTINGS[1:])
        print(f"  {variant}: against {STEP_SETTINGS[0][0]}: {gains}")


if __name__ == "__main__":
    main()
