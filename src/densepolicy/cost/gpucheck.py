"""The device check: what the paper profile costs on a GPU, measured in one short run (`make gpu-check`).

    python -m densepolicy.cost.gpucheck                        on CUDA, the paper profile (~8 minutes on an H100)
    python -m densepolicy.cost.gpucheck --device cpu --smoke   seconds: tiny heads, a few steps (the tests)

1. The `latency` stage's measurements on the device (batch-1 latency of every head, the horizon
   sweep, parameter counts): results/<scale>/latency/<device>.json, which the inference notebook reads.
2. For every Table 1 variant at the paper settings, on one task's demos (made here if the store is
   missing; a synthetic store of the same sizes where the simulator cannot run): `--steps` training
   steps in fp32 and in bf16, giving steps per second and peak GPU memory; then the wall time of one
   evaluation test point, measured on `--episodes` episodes and scaled to `evaluate.episodes`.
3. GPU-hours for the whole paper profile (tasks x seeds x variants, all epochs and test points) and
   for one Table 1 column, extrapolated from those.

Writes results/<scale>/latency/<device>-check.json and prints a summary.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from .. import runtime
from ..layout import Layout
from ..params.settings import Settings, load_settings
from ..store import array_shapes, synthetic_store
from ..train import fitted_policy
from . import latency
from .bench import training_step

TABLE_1_VARIANTS = ("dense-pointcloud", "diffusion-pointcloud", "dense-image", "diffusion-image")
SMOKE = {"steps": 2, "episodes": 1, "episode_length": 10}


def demo_store(settings: Settings, task: str, layout: Layout, scratch: Path, smoke: bool) -> tuple[Path, str]:
    """(the task's store, where it came from): the project's, made here, or synthetic (always in smoke runs)."""
    if smoke:
        return synthetic_store(scratch / "synthetic.zarr", settings.task_shapes(task), task), "synthetic"
    if layout.demo_store(task).is_dir():
        return layout.demo_store(task), "project"
    try:
        from ..demos import generate

        runtime.setup(gl=True)
        generate(task, settings.demo_settings(task), Layout(scratch), progress=False)
        return Layout(scratch).demo_store(task), "made here"
    except Exception as error:  # no GL on the device machine, or no expert success: time on random data
        reason = f"{type(error).__name__}: {error}"
        print(f"  demos for {task} could not be made here ({reason}); timing on a synthetic store")
        return synthetic_store(scratch / "synthetic.zarr", settings.task_shapes(task), task), "synthetic"


def time_training(settings: Settings, variant: str, store: Path, steps: int, precision: str, device) -> dict:
    torch.manual_seed(0)
    policy, dataset = fitted_policy(settings.policy_config(variant, array_shapes(store)), store, device)
    policy.train()
    batch = settings.train.batch_size
    step, _ = training_step(
        policy, lambda: dataset.batch(torch.randint(0, len(dataset), (batch,), device=device)), precision
    )
    step()  # warm-up: kernels, AdamW's moments
    sync = torch.cuda.synchronize if device.type == "cuda" else lambda: None
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    sync()
    start = time.perf_counter()
    for _ in range(steps):
        step()
    sync()
    seconds = time.perf_counter() - start
    peak = torch.cuda.max_memory_allocated(device) / 2**30 if device.type == "cuda" else None
    parameters = sum(p.numel() for p in policy.parameters())
    return {"steps": steps, "steps_per_s": steps / seconds, "peak_memory_gib": peak,
            "steps_per_epoch": -(-len(dataset) // batch), "parameters": parameters}  # fmt: skip


def time_evaluation(settings: Settings, variant: str, store: Path, task: str, episodes: int, device) -> dict:
    """One test point's episodes with an untrained policy (the cost is the same), scaled to evaluate.episodes."""
    from ..evaluate import evaluate_policy

    policy, _ = fitted_policy(settings.policy_config(variant, array_shapes(store)), store, device)
    policy.eval()
    start = time.perf_counter()
    evaluate_policy(policy, task, episodes, settings.env_settings(task), progress=False)
    seconds = time.perf_counter() - start
    return {"episodes": episodes, "seconds": seconds, "test_point_s": seconds / episodes * settings.evaluate.episodes}


def budget(settings: Settings, variants: dict) -> dict:
    """GPU-hours at the measured rates: per variant and task-seed run, the whole profile, one Table 1 column."""
    train = settings.train
    test_points = len(settings.budget(extra=False).test_points)
    per_run = {}
    for name, measured in variants.items():
        if "evaluation" not in measured:
            continue
        fastest = max(measured["fp32"]["steps_per_s"], measured["bf16"]["steps_per_s"])
        training_h = measured["fp32"]["steps_per_epoch"] * train.epochs / fastest / 3600
        per_run[name] = training_h + test_points * measured["evaluation"]["test_point_s"] / 3600
    runs_per_variant = len(train.tasks) * len(train.seeds)
    mean = float(np.mean(list(per_run.values()))) if per_run else None
    return {
        "gpu_hours_per_run": per_run, "test_points_per_run": test_points,
        "paper_profile_gpu_hours": mean * runs_per_variant * len(train.variants) if mean else None,
        "table_1_column_gpu_hours": sum(per_run.values()) * len(train.seeds),
        "assumes": "each run at the faster of fp32 and bf16; variants not measured at the measured variants' mean",
    }  # fmt: skip


def check(settings: Settings, device: torch.device, smoke: bool, steps: int, episodes: int, out: Path) -> dict:
    layout, task = Layout.of(settings), settings.train.tasks[0]
    print(f"gpucheck on {latency.device_name(device)}: latency stage", flush=True)
    latency_settings = dataclasses.replace(settings.latency, **latency.SMOKE_SETTINGS) if smoke else settings.latency
    result = latency.report(latency_settings, device, smoke)
    slug = re.sub(r"[^a-z0-9]+", "-", result["device_name"].lower()).strip("-") + ("-smoke" if smoke else "")
    latency.write_json(out / f"{slug}.json", result)
    variants = {}
    with tempfile.TemporaryDirectory() as scratch:
        store, origin = demo_store(settings, task, layout, Path(scratch), smoke)
        trained = settings.train.variants
        for name in [variant for variant in TABLE_1_VARIANTS if variant in trained] or trained:
            measured = {}
            for precision in ("fp32", "bf16"):
                measured[precision] = time_training(settings, name, store, steps, precision, device)
                print(f"  {name} {precision}: {measured[precision]['steps_per_s']:.2f} steps/s", flush=True)
            try:
                measured["evaluation"] = time_evaluation(settings, name, store, task, episodes, device)
            except Exception as error:  # the simulator may not render on the device machine
                measured["evaluation_error"] = f"{type(error).__name__}: {error}"
            variants[name] = measured
    check_result = {
        "device": device.type, "device_name": result["device_name"], "smoke": smoke, "task": task, "demos": origin,
        "torch_version": torch.__version__, "batch_size": settings.train.batch_size, "variants": variants,
        "budget": budget(settings, variants), "latency_file": f"{slug}.json",
    }  # fmt: skip
    latency.write_json(out / f"{slug}-check.json", check_result)
    return check_result


def main(argv=None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--smoke", action="store_true", help="tiny heads, a few steps: seconds, for tests")
    parser.add_argument("--params", type=Path, default=Path("params-paper.yaml"))
    parser.add_argument("--steps", type=int, default=200, help="timed training steps per variant and precision")
    parser.add_argument("--episodes", type=int, default=4, help="evaluation episodes timed per variant")
    parser.add_argument("--out", type=Path, help="default: the profile's results/<scale>/latency")
    args = parser.parse_args(argv)
    runtime.setup()
    with runtime.one_line_errors():
        settings = load_settings(args.params)
    out = args.out or Layout.of(settings).latency
    steps, episodes = (SMOKE["steps"], SMOKE["episodes"]) if args.smoke else (args.steps, args.episodes)
    if args.smoke:
        evaluate = dataclasses.replace(settings.evaluate, episode_length=SMOKE["episode_length"])
        settings = dataclasses.replace(settings, evaluate=evaluate)
    result = check(settings, torch.device(args.device), args.smoke, steps, episodes, out)
    print(json.dumps(result["budget"], indent=1))
    return out / f"{result['latency_file'].removesuffix('.json')}-check.json"


if __name__ == "__main__":
    main()
