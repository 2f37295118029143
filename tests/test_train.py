"""Training runs: resume after a kill equals an uninterrupted run, seeds are reproducible, bad input stops early."""

import errno
import json
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from diffusers.training_utils import EMAModel
from safetensors.torch import load_file

from densepolicy import Policy, runtime
from densepolicy.config import KERNELS
from densepolicy.layout import Layout, Run, run_of
from densepolicy.params.settings import Budget, parse_settings
from densepolicy.store import recorded_settings, write_store
from densepolicy.train import _save_policy, train, warmup_cosine

from conftest import TASK, project_with_demos, synthetic_episode, tiny_config, tiny_params, tiny_settings


def checkpoint_tensors(run: Run) -> dict[str, dict]:
    return {path.name: load_file(path) for path in sorted(run.checkpoint_dir.iterdir())}


def same_tensors(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(
        x.keys() == y.keys() and all(torch.equal(x[k], y[k]) for k in x) for x, y in zip(a.values(), b.values())
    )


def losses(run: Run) -> list[float]:
    return [json.loads(line)["loss"] for line in run.train_log.read_text().splitlines()]


@pytest.mark.parametrize("variant", ["dense-state", "diffusion-state"])
def test_resuming_a_killed_run_gives_the_same_weights_as_an_uninterrupted_one(workdir, variant):
    params = tiny_settings()
    killed = Run(variant, TASK, 0, workdir)
    train(killed, params, progress=False)
    reference, reference_losses = checkpoint_tensors(killed), losses(killed)
    reference_bytes = {path.name: path.read_bytes() for path in killed.checkpoint_dir.iterdir()}
    for path in list(killed.checkpoint_dir.iterdir()):
        path.unlink()
    assert train(killed, params, progress=False, stop_after_epoch=1) is None
    assert (killed.scratch_dir / "state.pt").is_file() and not any(killed.checkpoint_dir.iterdir())
    train(killed, params, progress=False)
    assert same_tensors(checkpoint_tensors(killed), reference)
    assert {path.name: path.read_bytes() for path in killed.checkpoint_dir.iterdir()} == reference_bytes
    assert losses(killed) == reference_losses
    assert not killed.scratch_dir.exists()


def test_a_kill_among_the_final_renames_is_finished_by_the_next_start(workdir, monkeypatch):
    params = tiny_settings(epochs=2)
    run = Run("dense-state", TASK, 0, workdir)
    train(run, params, progress=False)
    reference = ({p.name: p.read_bytes() for p in run.checkpoint_dir.iterdir()}, losses(run))
    run.train_log.unlink()
    shutil.rmtree(run.checkpoint_dir)  # so only the killed training's own checkpoints can be there after it
    from densepolicy import atomic

    rename = os.replace

    def killed_at_the_log(source, destination):
        if Path(destination) == run.train_log:
            raise KeyboardInterrupt("killed after the timings were renamed in")
        rename(source, destination)

    with monkeypatch.context() as patch:
        patch.setattr(atomic.os, "replace", killed_at_the_log)
        with pytest.raises(KeyboardInterrupt):
            train(run, params, progress=False)
    assert not run.train_log.exists() and run.scratch_dir.exists()
    train(run, params, progress=False)
    assert ({p.name: p.read_bytes() for p in run.checkpoint_dir.iterdir()}, losses(run)) == reference
    assert not run.scratch_dir.exists()


def test_a_write_refused_while_publishing_leaves_the_previous_run_whole(workdir, monkeypatch):
    run = Run("dense-state", TASK, 0, workdir)
    train(run, tiny_settings(epochs=2), progress=False)
    previous = {path: path.read_bytes() for path in (run.train_log, run.train_timing, *run.checkpoint_dir.iterdir())}
    write = Path.write_text
    from densepolicy import atomic

    def disk_full_at_the_timings(path, text, *args, **kwargs):
        if path == atomic._siblings(run.train_timing)[0]:
            raise OSError(errno.ENOSPC, "No space left on device")
        return write(path, text, *args, **kwargs)

    with monkeypatch.context() as patch:
        patch.setattr(Path, "write_text", disk_full_at_the_timings)
        with pytest.raises(ValueError, match=f"^{re.escape(str(run.train_timing))}: no space left on device while "
                                             "writing the training timings$"):  # fmt: skip
            train(run, tiny_settings(epochs=3), progress=False)
    assert {path: path.read_bytes() for path in previous} == previous
    assert sorted(run.checkpoint_dir.iterdir()) == sorted(p for p in previous if p.parent == run.checkpoint_dir)
    assert any((run.scratch_dir / "checkpoints").iterdir()), "the finished checkpoints wait in the scratch folder"


@pytest.mark.parametrize("damage", ["truncated", "not a state"])
def test_a_damaged_training_state_is_named_and_the_run_starts_over_to_the_bytes_of_a_fresh_one(workdir, damage, capsys):
    settings = tiny_settings(epochs=2)
    fresh = Run("dense-state", TASK, 0, workdir)
    train(fresh, settings, progress=False)
    expected = (fresh.checkpoint(2).read_bytes(), fresh.train_log.read_text())
    state = fresh.scratch_dir / "state.pt"
    state.parent.mkdir(parents=True, exist_ok=True)
    if damage == "truncated":
        torch.save({"fingerprint": "x", "epoch": 1, "weights": torch.zeros(1000)}, state)
        state.write_bytes(state.read_bytes()[:300])
    else:
        torch.save({"epoch": 1}, state)
    train(fresh, settings, progress=False)
    assert f"{state} is damaged (" in capsys.readouterr().out
    assert (fresh.checkpoint(2).read_bytes(), fresh.train_log.read_text()) == expected


@pytest.mark.slow
@pytest.mark.parametrize(
    "key, value",
    [("crop_box", [[-0.5, 0.2, 0.01], [0.6, 1.0, 0.6]]), ("camera_pos", [0.6, 0.295, 0.8]), ("n_points", 256),
     ("n_demos", 3), ("stop_at_success", False)],
)  # fmt: skip
def test_a_store_made_with_other_demo_settings_is_refused_naming_the_key(tmp_path, key, value):
    params = tiny_params(epochs=1)
    made_with = parse_settings(params).demo_settings(TASK)
    layout = Layout(tmp_path)
    rng = np.random.default_rng(0)
    episodes = [synthetic_episode(rng, 20) for _ in range(made_with.n_demos)]
    attrs = {"task": TASK, **recorded_settings(made_with), "episodes": list(range(made_with.n_demos))}
    write_store(layout.demo_store(TASK), episodes, attrs)
    params["demos"][key] = value
    run = Run("dense-state", TASK, 0, layout)
    train(run, parse_settings(params | {"demos": {**params["demos"], key: made_with.__dict__[key]}}), progress=False)
    with pytest.raises(
        ValueError, match=rf"reach-v3\.zarr: made with demos\.{key} .*, but the profile gives "
    ) as error:
        train(run, parse_settings(params), progress=False)
    assert "\n" not in str(error.value)


def test_a_run_whose_results_cannot_be_written_stops_before_training_and_keeps_the_previous_run(workdir):
    run = Run("dense-state", TASK, 0, workdir)
    train(run, tiny_settings(epochs=1), progress=False)
    before = {path.name: path.read_bytes() for path in run.checkpoint_dir.iterdir()}
    shutil.rmtree(run.train_log.parent)
    run.train_log.parent.write_text("a file where the run's results folder goes\n")
    with pytest.raises(ValueError, match=r"train_log\.jsonl: a file stands where a folder of the path should be while "
                       r"writing the train log$"):  # fmt: skip
        train(run, tiny_settings(epochs=2), progress=False)
    assert {path.name: path.read_bytes() for path in run.checkpoint_dir.iterdir()} == before
    assert not run.scratch_dir.exists()


def test_same_seed_same_results_and_another_seed_differs(workdir):
    params = tiny_settings(epochs=2)
    a, b = Run("dense-state", TASK, 0, workdir), Run("dense-state", TASK, 1, workdir)
    train(a, params, progress=False)
    first = (checkpoint_tensors(a), losses(a))
    train(a, params, progress=False)
    train(b, params, progress=False)
    assert same_tensors(checkpoint_tensors(a), first[0]) and losses(a) == first[1]
    assert losses(b) != first[1]


def test_a_checkpoint_is_saved_at_every_test_point_and_at_the_end(workdir):
    assert Budget(6, 2, 1).test_points == [2, 4, 6] and Budget(5, 2, 1).test_points == [2, 4, 5]
    run = Run("dense-state", TASK, 0, workdir)
    train(run, tiny_settings(epochs=3, eval_every=2), progress=False)
    assert sorted(p.name for p in run.checkpoint_dir.iterdir()) == [
        "epoch_00002.safetensors",
        "epoch_00003.safetensors",
    ]
    log = [json.loads(line) for line in run.train_log.read_text().splitlines()]
    assert [r["epoch"] for r in log] == [1, 2, 3] and set(log[0]) == {"epoch", "step", "lr", "loss", "mse"}
    # Wall-clock seconds per epoch live apart from the log, which a rerun reproduces.
    timings = [json.loads(line) for line in run.train_timing.read_text().splitlines()]
    assert [t["epoch"] for t in timings] == [1, 2, 3] and all(t["seconds"] > 0 for t in timings)


def test_ema_weights_are_the_ones_saved_and_training_weights_are_restored(tmp_path):
    policy = Policy(tiny_config("dense", "state"))
    policy.normalizer.fit({"action": torch.randn(10, 3), "agent_pos": torch.randn(10, 2), "state": torch.randn(10, 6)})
    ema = EMAModel(policy.parameters(), decay=0.9, use_ema_warmup=True, power=0.75)
    live = [p.detach().clone() for p in policy.parameters()]
    for _ in range(2):  # the first EMA step copies the weights (warm-up decay 0), the second averages
        with torch.no_grad():
            for p in policy.parameters():
                p.add_(1.0)
        ema.step(policy.parameters())
    _save_policy(policy, ema, tmp_path / "ema.safetensors")
    saved = load_file(tmp_path / "ema.safetensors")
    names = [name for name, _ in policy.named_parameters()]
    assert all(torch.allclose(saved[n], s) for n, s in zip(names, ema.shadow_params))
    assert all(torch.allclose(p, old + 2.0) for p, old in zip(policy.parameters(), live))
    assert not torch.allclose(saved[names[0]], policy.get_parameter(names[0]))


@pytest.mark.parametrize(
    "change, message",
    [
        (
            lambda p, run: (p, Run("transformer-state", TASK, 0, run.layout)),
            r"^variant: unknown value 'transformer-state'; expected one of dense-state, diffusion-state$",
        ),
        (
            lambda p, run: (p, Run("dense-state", "reach-v9", 0, run.layout)),
            r"^task: unknown task 'reach-v9'; expected a task of one of the suites",
        ),
        (
            lambda p, run: (p | {"train": p["train"] | {"epochs": 0}}, run),
            r"^train\.epochs: expected an integer >= 1, got 0$",
        ),
        (
            lambda p, run: (p | {"train": p["train"] | {"eval_every": 5}}, run),
            r"^train\.eval_every: 5 is larger than train\.epochs=3",
        ),
        (
            lambda p, run: (p | {"policy": p["policy"] | {"horizon": 4, "n_action_steps": 6}}, run),
            r"^policy\.n_action_steps: 6 exceeds horizon - n_obs_steps \+ 1 = 3$",
        ),
        (
            lambda p, run: (
                {**p, "variants": {"dense-state": {**p["variants"]["dense-state"], "modality": "lidar"}}},
                run,
            ),
            r"^variants\.dense-state\.modality: unknown value 'lidar'; expected one of image, pointcloud, state$",
        ),
    ],
)
def test_bad_input_stops_before_compute_and_keeps_existing_outputs(workdir, change, message):
    run = Run("dense-state", TASK, 0, workdir)
    run.checkpoint_dir.mkdir(parents=True)
    (run.checkpoint_dir / "epoch_00001.safetensors").write_text("an earlier result")
    params, bad_run = change(tiny_params(), run)
    with pytest.raises(ValueError, match=message):
        train(bad_run, parse_settings(params), progress=False)
    assert (run.checkpoint_dir / "epoch_00001.safetensors").read_text() == "an earlier result"
    assert not (workdir.root / ".scratch").exists()


def test_missing_demo_store_names_the_stage_to_run(workdir):
    with pytest.raises(
        ValueError,
        match=r"data/demos/hammer-v3\.zarr: no demo store \(expected data/ and meta/episode_ends\); run `dvc checkout .*hammer-v3\.zarr` or `dvc repro demos@hammer-v3`$",
    ):
        train(Run("dense-state", "hammer-v3", 0, workdir), tiny_settings(), progress=False)
    # A profile's store: its stage is keyed by the profile first (dvc.yaml's matrix).
    with pytest.raises(
        ValueError, match=r"data/cpu/demos/hammer-v3\.zarr: no demo store .* `dvc repro demos@cpu-hammer-v3`$"
    ):
        train(Run("dense-state", "hammer-v3", 0, Layout(workdir.root, "cpu")), tiny_settings(), progress=False)


def test_a_run_killed_between_saves_resumes_from_the_last_to_the_same_end(workdir):
    # Test points at epochs 3 and 4 only, and no timed save within the run: a kill after epoch 2
    # leaves no state, after epoch 3 the state of epoch 3; both end bit-identical to an uninterrupted run.
    params = tiny_settings(epochs=4, eval_every=3, save_every_min=1000)
    run = Run("dense-state", TASK, 0, workdir)
    train(run, params, progress=False)
    reference = {path.name: path.read_bytes() for path in run.checkpoint_dir.iterdir()}, losses(run)
    for kill_after, saved_epoch in ((2, None), (3, 3)):
        train(run, params, progress=False, stop_after_epoch=kill_after)
        state = run.scratch_dir / "state.pt"
        assert (torch.load(state, weights_only=True)["epoch"] if state.is_file() else None) == saved_epoch
        train(run, params, progress=False)
        assert ({path.name: path.read_bytes() for path in run.checkpoint_dir.iterdir()}, losses(run)) == reference


def test_bf16_autocast_trains_on_the_cpu(workdir):
    run = Run("dense-state", TASK, 0, workdir)
    train(run, tiny_settings(epochs=2, precision="bf16"), progress=False)
    assert all(np.isfinite(loss) for loss in losses(run)) and len(losses(run)) == 2


def test_the_learning_rate_warms_up_then_falls_along_a_half_cosine_and_the_log_records_it(workdir):
    parameter = torch.nn.Parameter(torch.zeros(1))
    optimizer = torch.optim.SGD([parameter], lr=2.0)
    schedule = warmup_cosine(optimizer, warmup_steps=4, total_steps=24)
    rates = [schedule.get_last_lr()[0]]
    for _ in range(24):
        optimizer.step()
        schedule.step()
        rates.append(schedule.get_last_lr()[0])
    assert rates[0] == 0.0 and rates[2] == pytest.approx(1.0) and rates[4] == pytest.approx(2.0)
    assert rates[14] == pytest.approx(1.0) and rates[24] == pytest.approx(0.0, abs=1e-12)  # halfway, the end
    # A run logs the rate after each epoch's last step.
    run = Run("dense-state", TASK, 0, workdir)
    train(run, tiny_settings(epochs=3), progress=False)
    log = [json.loads(line) for line in run.train_log.read_text().splitlines()]
    steps, total, warmup = log[0]["step"], log[-1]["step"], 2  # tiny_params: warmup_steps 2
    expected = [0.5 * (1 + math.cos(math.pi * (r["step"] - warmup) / (total - warmup))) * 1e-3 for r in log]
    assert [r["lr"] for r in log] == pytest.approx(expected) and steps * 3 == total


def test_a_run_resumed_with_changed_settings_starts_over_and_equals_a_fresh_run(workdir, tmp_path, capsys):
    old = tiny_settings(epochs=3, eval_every=3, save_every_min=0)
    new = tiny_settings(epochs=3, eval_every=3, batch_size=4)
    run = Run("dense-state", TASK, 0, workdir)
    train(run, old, progress=False, stop_after_epoch=1)
    assert (run.scratch_dir / "state.pt").is_file()
    train(run, new, progress=False)
    assert "settings changed since the interrupted run; starting over" in capsys.readouterr().out
    assert not run.scratch_dir.exists()
    # The same run trained from nothing with the new settings, in another project root.
    fresh = Run("dense-state", TASK, 0, Layout(tmp_path / "fresh"))
    shutil.copytree(run.demo_store, fresh.demo_store)
    train(fresh, new, progress=False)
    assert losses(run) == losses(fresh) and len(losses(run)) == 3
    assert same_tensors(checkpoint_tensors(run), checkpoint_tensors(fresh))


@pytest.mark.slow
def test_runs_in_separate_processes_under_different_thread_and_allocator_environments_are_byte_identical(tmp_path):
    # train.threads (1 here) sets torch's threads whatever OMP_NUM_THREADS says, so the environment of
    # the shell does not leak into the result. (Two different train.threads values do change the last
    # bits of a diffusion run: measured, which is why DVC tracks the key.) Where the allocator puts the
    # buffers changes timings only: glibc's defaults (mmap_max at its default 65536) give the same bytes as
    # runtime.setup's setting, which each run records beside its timings.
    outputs = []
    params = tiny_params(epochs=2, eval_every=1, threads=1)
    for threads, tunables in (("1", "glibc.malloc.mmap_max=65536"), ("2", None)):
        root = tmp_path / f"omp{threads}"
        run = run_of(parse_settings(params), "diffusion-state", TASK, 0, root)
        shutil.copytree(project_with_demos(tmp_path / f"demos{threads}").demo_store(TASK), run.demo_store)
        (root / "params.yaml").write_text(json.dumps(params))
        env = {key: value for key, value in os.environ.items() if key != "GLIBC_TUNABLES"}
        env |= {"OMP_NUM_THREADS": threads, "MKL_NUM_THREADS": threads} | (
            {"GLIBC_TUNABLES": tunables} if tunables else {}
        )
        command = [sys.executable, "-m", "densepolicy.train", "--variant", "diffusion-state", "--task", TASK]
        done = subprocess.run([*command, "--seed", "0"], cwd=root, env=env, capture_output=True, text=True)
        assert done.returncode == 0, done.stderr[-2000:]
        outputs.append({path.name: path.read_bytes() for path in (*run.checkpoint_dir.iterdir(), run.train_log)})
        assert len(outputs[-1]) == 3
        machine = json.loads(run.machine_record.read_text())
        assert machine["allocator"] == f"GLIBC_TUNABLES={tunables or runtime.KEEP_FREED_MEMORY}"
        assert machine["threads"] == 1 and machine["kernels"] == "exact" and machine["torch"] == torch.__version__
        assert machine["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert outputs[0] == outputs[1]


def test_fast_kernels_train_within_rounding_of_exact_ones_and_the_run_records_them(tmp_path):
    runs = {}
    for kernels in KERNELS:
        run = Run("diffusion-state", TASK, 0, project_with_demos(tmp_path / kernels))
        train(run, tiny_settings(epochs=2, eval_every=1, kernels=kernels), progress=False)
        runs[kernels] = run
    assert losses(runs["fast"]) == pytest.approx(losses(runs["exact"]), rel=1e-4)
    assert json.loads(runs["fast"].machine_record.read_text())["kernels"] == "fast"


def test_fast_kernels_leave_every_bit_of_a_dense_run_as_exact_ones_make_it(tmp_path):
    """`fast` swaps only the UNet's convolutions, which Dense has none of: its checkpoints and log are the same
    bytes under both (what lets a Dense run's lock entry be restamped across a profile's change of kernels)."""
    outputs = []
    for kernels in KERNELS:
        run = Run("dense-state", TASK, 0, project_with_demos(tmp_path / kernels))
        train(run, tiny_settings(epochs=2, eval_every=1, kernels=kernels), progress=False)
        outputs.append({path.name: path.read_bytes() for path in (*run.checkpoint_dir.iterdir(), run.train_log)})
    assert outputs[0] == outputs[1] and len(outputs[0]) >= 3


def test_a_run_that_would_take_months_says_so_with_its_estimate_after_its_first_epoch():
    from densepolicy.train import long_run_warning

    assert long_run_warning(399, 4.3) is None
    assert long_run_warning(999_999_999, 4.3) == (
        "warning: train.epochs leaves 999,999,999 epochs at 4.3 s each here, about 1,194,444 hours; lower "
        "train.epochs, or stop it (Ctrl-C: the state is kept every train.save_every_min)"
    )
