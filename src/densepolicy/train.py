"""Stage `train`: one run = variant x task x seed, trained on the task's demos, a policy saved per test point.

    python -m densepolicy.train --variant dense-pointcloud --task reach-v3 --seed 0

AdamW with a cosine schedule after linear warm-up, optional EMA weights
(diffusers' EMAModel, Diffusion Policy's warm-up: power 0.75, max decay 0.9999) which are then the
weights saved and evaluated. After every epoch the full training state (weights, optimizer,
schedule, EMA, RNG, log) is written to the run's scratch directory, so a killed run resumes where
it stopped and ends with the same weights as an uninterrupted one. The run's outputs are replaced
only when it finishes.

A non-finite loss or gradient stops the run in one line naming the epoch and the step
(`_first_non_finite`), before anything of that epoch is saved: the published outputs stay as they
were and the scratch directory keeps the last state saved before it, for inspection.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import os
import random
import shutil
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from tqdm import tqdm

from . import runtime
from .atomic import check_writable, refused_writes, replace_together, replacing
from .data import SequenceDataset
from .layout import Run, check_run, run_of
from .params.settings import Budget, OptimizerSettings, Settings, TrainSettings, load_settings
from .policy import Policy
from .store import array_shapes, check_shapes, check_store_made_with, manifest
from .writer_lock import exclusive, run_lock

if TYPE_CHECKING:
    from diffusers.training_utils import EMAModel

EMA_POWER, EMA_MAX_DECAY = 0.75, 0.9999


def fitted_policy(config, store: Path, device: torch.device, kernels: str = "exact") -> tuple[Policy, SequenceDataset]:
    """A new policy with its normalizer fitted on the store's data, and the store's windows, both on `device`."""
    policy = Policy(config, kernels).to(device)
    dataset = SequenceDataset.for_policy(store, config)
    policy.normalizer.fit(dataset.normalizer_data(policy.normalized_keys))
    policy.to(device)  # again: the fitted statistics are new buffers
    return policy, dataset.to(device)


def warmup_cosine(optimizer, warmup_steps: int, total_steps: int) -> torch.optim.lr_scheduler.LambdaLR:
    """Linear warm-up to the base rate, then a half cosine to zero at the last step (as diffusers' and the authors')."""

    def factor(step: int) -> float:
        if step < warmup_steps:
            return step / warmup_steps
        return 0.5 * (1 + math.cos(math.pi * (step - warmup_steps) / max(1, total_steps - warmup_steps)))

    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)


def make_ema(policy: Policy) -> EMAModel:
    from diffusers.training_utils import EMAModel  # imported here: a second of start-up that only EMA runs need

    return EMAModel(policy.parameters(), decay=EMA_MAX_DECAY, use_ema_warmup=True, power=EMA_POWER)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def epoch_order(n: int, seed: int, epoch: int) -> list[int]:
    """The data order of an epoch depends on (seed, epoch) only, so a resumed run draws the same batches."""
    return torch.randperm(n, generator=torch.Generator().manual_seed(seed * 1_000_003 + epoch)).tolist()


def _atomic_torch_save(obj, path: Path, what: str) -> None:
    with replacing(path, what) as tmp:
        torch.save(obj, tmp)


def _fingerprint(config: dict, schedule: TrainSettings, budget: Budget, optim: OptimizerSettings, store: Path) -> str:
    """What a resumed run must share with the interrupted one: settings that change its trajectory, and the demos."""
    trajectory = {key: getattr(schedule, key) for key in ("batch_size", "precision", "kernels")}
    trajectory |= {"epochs": budget.epochs, "eval_every": budget.eval_every}
    blob = json.dumps([config, trajectory, dataclasses.asdict(optim), manifest(store)], sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


def train(run: Run, settings: Settings, *, progress: bool = True, stop_after_epoch: int | None = None) -> Path | None:
    """Train one run; returns its checkpoint directory. `stop_after_epoch` simulates a kill (tests)."""
    check_run(settings, run)
    schedule, budget, optim = settings.train, settings.budget(run.extra), settings.variant(run.variant).optim
    check_shapes(run.demo_store, settings.task_shapes(run.task), f"the {run.task} environment")
    check_store_made_with(run.demo_store, run.task, settings)
    check_writable(_outputs(run))
    config = settings.policy_config(run.variant, array_shapes(run.demo_store))
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")

    if device.type == "cuda":
        torch.backends.cuda.matmul.allow_tf32 = torch.backends.cudnn.allow_tf32 = schedule.precision == "bf16"

    seed_everything(run.seed)
    policy, dataset = fitted_policy(config, run.demo_store, device, schedule.kernels)
    autocast = {"device_type": device.type, "dtype": torch.bfloat16, "enabled": schedule.precision == "bf16"}
    batch_size = schedule.batch_size
    batches_per_epoch = -(-len(dataset) // batch_size)
    optimizer = torch.optim.AdamW(
        policy.parameters(), lr=optim.lr, betas=optim.betas, weight_decay=optim.weight_decay, fused=True
    )
    lr_schedule = warmup_cosine(optimizer, optim.warmup_steps, budget.epochs * batches_per_epoch)
    ema = make_ema(policy) if optim.ema else None

    scratch, state_path = run.scratch_dir, run.scratch_dir / "state.pt"
    fingerprint = _fingerprint(config.to_dict(), schedule, budget, optim, run.demo_store)
    trainable = {"policy": policy, "optimizer": optimizer, "schedule": lr_schedule, "ema": ema}
    start_epoch, log, timings = _resume(run, state_path, fingerprint, trainable, device)
    saved_epoch = start_epoch
    if start_epoch < budget.epochs:
        with refused_writes(scratch, "the run's scratch directory"):
            (scratch / "checkpoints").mkdir(parents=True, exist_ok=True)
    parameters = [parameter for parameter in policy.parameters() if parameter.requires_grad]

    test_points = set(budget.test_points)
    last_save = time.monotonic()
    bar = tqdm(
        range(start_epoch, budget.epochs),
        desc=run.name,
        initial=start_epoch,
        total=budget.epochs,
        disable=not progress,
    )
    for epoch in bar:
        policy.train()
        started, sums, losses, grad_norms = time.perf_counter(), {}, [], []
        order = torch.tensor(epoch_order(len(dataset), run.seed, epoch), device=device)
        for i in range(0, len(order), batch_size):
            with torch.autocast(**autocast):
                loss, logs = policy.compute_loss(dataset.batch(order[i : i + batch_size]))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            # Kept on the device and checked at the epoch's end (`_first_non_finite`), like the sums below.
            # The L2 norm is one read of the gradients: 0.8 ms of a 670 ms step for DP3-small's 5.4M
            # parameters on one CPU thread (the max norm took 30 ms there).
            losses.append(loss.detach())
            grad_norms.append(torch.nn.utils.get_total_norm([p.grad for p in parameters if p.grad is not None]))
            optimizer.step()
            lr_schedule.step()
            if ema is not None:
                ema.step(policy.parameters())
            # Summed on the device in float64 (Python's float: the same sums as adding them on the
            # host), read once an epoch: no host sync per step.
            for key, value in {"loss": loss.detach(), **logs}.items():
                sums[key] = sums.get(key, 0.0) + value.detach().double()
        bad = _first_non_finite(losses, grad_norms)
        if bad is not None:
            what, step = bad
            kept = f"{state_path} holds epoch {saved_epoch}" if saved_epoch else "no state was saved before it"
            raise ValueError(
                f"{run.name}: non-finite {what} at epoch {epoch + 1}, step {epoch * batches_per_epoch + step + 1} "
                f"(the epoch's step {step + 1} of {batches_per_epoch}); nothing is published, and {kept}"
            )
        means = {key: float(total) / batches_per_epoch for key, total in sums.items()}
        record = {
            "epoch": epoch + 1,
            "step": (epoch + 1) * batches_per_epoch,
            "lr": lr_schedule.get_last_lr()[0],
            **means,
        }
        log.append(record)
        timings.append({"epoch": epoch + 1, "seconds": round(time.perf_counter() - started, 3)})
        bar.set_postfix(loss=f"{record['loss']:.4f}")
        if epoch == start_epoch and (warning := long_run_warning(budget.epochs - epoch - 1, timings[-1]["seconds"])):
            print(f"{run.name}: {warning}", file=sys.stderr, flush=True)
        if epoch + 1 in test_points:
            _save_policy(policy, ema, run.checkpoint(epoch + 1, scratch / "checkpoints"))
        # The full state (at DP3's size about 4 GB with AdamW's moments and EMA) at every test point and
        # every save_every_min minutes; a kill loses at most that much training, never its reproducibility.
        if epoch + 1 in test_points or time.monotonic() - last_save >= 60 * schedule.save_every_min:
            _save_state(state_path, fingerprint, epoch + 1, log, timings, trainable, device)
            last_save, saved_epoch = time.monotonic(), epoch + 1
        if stop_after_epoch is not None and epoch + 1 >= stop_after_epoch:
            return None
    return _publish(run, scratch, log, timings, runtime.machine(schedule.kernels))


def _save_state(
    path: Path, fingerprint: str, epoch: int, log: list[dict], timings: list[dict], trainable: dict, device
) -> None:
    states = {name: part.state_dict() if part is not None else None for name, part in trainable.items()}
    rng = {
        "torch_rng": torch.get_rng_state(),
        "cuda_rng": torch.cuda.get_rng_state_all() if device.type == "cuda" else [],
    }
    saved = {"fingerprint": fingerprint, "epoch": epoch, "log": log, "timings": timings, **states, **rng}
    _atomic_torch_save(saved, path, "the training state")


def _resume(
    run: Run, state_path: Path, fingerprint: str, trainable: dict, device: torch.device
) -> tuple[int, list[dict], list[dict]]:
    """Load an interrupted run's state into `trainable` in place; (epochs done, log and timings so far)."""
    if not state_path.is_file():
        return 0, [], []
    parts = [name for name, part in trainable.items() if part is not None]
    try:
        state = torch.load(state_path, weights_only=True)
        missing = [key for key in ("fingerprint", "epoch", "log", "timings", "torch_rng", *parts) if key not in state]
    except Exception as error:  # torch raises its own types for a truncated or damaged file
        missing, reason = None, f"{type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''}"
    else:
        reason = f"it lacks {', '.join(missing)}" if missing else None
    if reason is not None:
        # The state is a cache of the training so far; nothing was loaded from it yet, so starting over
        # gives the bytes an uninterrupted run gives.
        print(f"{run.name}: {state_path} is damaged ({reason}); starting over")
        shutil.rmtree(state_path.parent)
        return 0, [], []
    if state["fingerprint"] != fingerprint:
        print(f"{run.name}: settings changed since the interrupted run; starting over")
        shutil.rmtree(state_path.parent)
        return 0, [], []
    for name, part in trainable.items():
        if part is not None:
            part.load_state_dict(state[name])
    torch.set_rng_state(state["torch_rng"])
    if device.type == "cuda":
        torch.cuda.set_rng_state_all(state["cuda_rng"])
    print(f"{run.name}: resuming after epoch {state['epoch']}")
    return state["epoch"], state["log"], state["timings"]


# A run longer than this is more likely a typo in train.epochs than a plan: said once, after the first epoch.
LONG_RUN_HOURS = 24 * 30


def long_run_warning(epochs_left: int, epoch_seconds: float) -> str | None:
    """What the rest of a run will take at this epoch's pace, where that is more than LONG_RUN_HOURS."""
    hours = epochs_left * epoch_seconds / 3600
    if hours <= LONG_RUN_HOURS:
        return None
    return (
        f"warning: train.epochs leaves {epochs_left:,} epochs at {epoch_seconds:.1f} s each here, about "
        f"{hours:,.0f} hours; lower train.epochs, or stop it (Ctrl-C: the state is kept every train.save_every_min)"
    )


def _first_non_finite(losses: list[torch.Tensor], grad_norms: list[torch.Tensor]) -> tuple[str, int] | None:
    """("loss" or "gradient", the epoch's step) where the first non-finite value came, or None.

    One host sync an epoch, where the losses are read anyway; a check per step would sync every step.
    So the steps after a bad one still run, on the non-finite weights it left (AdamW turns a NaN or
    infinite gradient into NaN weights), and are discarded: the run stops before that epoch's log,
    checkpoint or state is written. A gradient counts as non-finite when its L2 norm is: a finite one
    gets there only at norms of about 1e19 and more, where float32's squares overflow."""
    finite = torch.stack([torch.isfinite(torch.stack(losses)), torch.isfinite(torch.stack(grad_norms))])
    if bool(finite.all()):
        return None
    step = int(torch.argmin(finite.all(0).int()))
    return ("loss" if not finite[0, step] else "gradient"), step


def _save_policy(policy: Policy, ema: EMAModel | None, path: Path) -> None:
    if ema is None:
        policy.save(path)
        return
    ema.store(policy.parameters())
    ema.copy_to(policy.parameters())
    policy.save(path)
    ema.restore(policy.parameters())


def _outputs(run: Run) -> dict[Path, str]:
    """What a run's training writes, each with its name in words."""
    return {run.checkpoint_dir: "the checkpoints", run.train_log: "the train log", run.train_timing: "the training "
            "timings", run.machine_record: "the run's machine record"}  # fmt: skip


def _publish(run: Run, scratch: Path, log: list[dict], timings: list[dict], machine: dict) -> Path:
    """Replace the run's outputs with the finished ones in one step (`replace_together`): every new file is
    written before any old one is replaced, and only once every destination has been found writable, so a
    refused write leaves the previous run whole.

    A kill among the final renames leaves the scratch state of the finished run, and the next start
    (resuming at the last epoch) publishes it again and only then clears the scratch directory."""
    finished, outputs = scratch / "checkpoints", _outputs(run)
    check_writable(outputs)
    texts = {
        run.train_log: "".join(json.dumps(record) + "\n" for record in log),
        run.train_timing: "".join(json.dumps(record) + "\n" for record in timings),
        run.machine_record: json.dumps(machine, indent=1) + "\n",
    }
    writers = {path: (outputs[path], lambda tmp, text=text: tmp.write_text(text)) for path, text in texts.items()}
    # The checkpoints come last: they leave the scratch folder only once every file is written, so a refused
    # write keeps them there for the next start, and they are the first renamed in.
    if finished.exists():  # else published before a kill: the checkpoints are in place already
        writers[run.checkpoint_dir] = (outputs[run.checkpoint_dir], lambda tmp: os.replace(finished, tmp))
    replace_together(writers)
    shutil.rmtree(scratch)
    return run.checkpoint_dir


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--variant", required=True, help="a key of params.yaml `variants`, e.g. dense-pointcloud")
    parser.add_argument("--task", required=True, help="a MetaWorld v3 or Adroit task, e.g. reach-v3 or adroit-door")
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--params", default="params.yaml")
    args = parser.parse_args(argv)
    with runtime.one_line_errors():
        settings = load_settings(args.params)
        runtime.setup(threads=settings.train.threads)
        run = run_of(settings, args.variant, args.task, args.seed)
        check_run(settings, run)  # before the lock: its file is named after the run
        with exclusive(run_lock(run), f"run {run.name}"):
            train(run, settings)


if __name__ == "__main__":
    main()
