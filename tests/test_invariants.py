"""Bad input that a hash cannot see (issue 31): a store that breaks its invariants stops its entry point
with one line naming the invariant, a non-zero exit, and every output's md5 unchanged."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import zarr
from test_reliability import digest_tree

from densepolicy.evaluate import evaluate_run
from densepolicy.runs import Run, run_of
from densepolicy.settings import parse_settings
from densepolicy.store import _digest, write_store
from densepolicy.train import main as train_main
from densepolicy.train import train

from conftest import TASK, synthetic_episode, tiny_params

TRAIN = ["--variant", "dense-state", "--task", TASK, "--seed", "0"]


def run_in(root: Path, params: dict) -> Run:
    return run_of(parse_settings(params), "dense-state", TASK, 0, root)


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """A project root as the entry points read it: params.yaml, a demo store of two episodes (20 and
    15 steps) and a dense-state run trained for 2 epochs and evaluated."""
    root = tmp_path_factory.mktemp("trained")
    params = tiny_params(epochs=2)
    (root / "params.yaml").write_text(json.dumps(params))
    run = run_in(root, params)
    rng = np.random.default_rng(0)
    write_store(run.demo_store, [synthetic_episode(rng, 20), synthetic_episode(rng, 15)], {"task": TASK})
    train(run, parse_settings(params), progress=False)
    evaluate_run(run, parse_settings(params), progress=False)
    return root


@pytest.fixture
def project(trained, tmp_path, monkeypatch) -> Path:
    """A copy of the trained project, the working directory of the entry points run in this process."""
    root = tmp_path / "project"
    shutil.copytree(trained, root)
    monkeypatch.chdir(root)
    return root


def outputs(root: Path) -> dict[str, str]:
    return digest_tree(root / "runs") | digest_tree(root / "results") | digest_tree(root / "data")


def exit_of(main, args) -> tuple[int, str]:
    """An entry point's exit status and message, as the interpreter would give them for its SystemExit."""
    with pytest.raises(SystemExit) as stopped:
        main(args)
    code = stopped.value.code
    return (1 if isinstance(code, str) else code), str(code)


def check_refused(main, args, root: Path, message: str) -> None:
    before = outputs(root)
    status, text = exit_of(main, args)
    assert status != 0 and "\n" not in text
    assert re.fullmatch(f"error: {message}", text), text
    assert outputs(root) == before


# --- Stores: each case rewrites the store and its manifest consistently, as an old writer or an edit would.


def rewrite(root: Path, name: str, change) -> None:
    """Replace array `name` of the project's store by change(its values), its manifest entry to match."""
    store = run_in(root, tiny_params()).demo_store
    group = zarr.open_group(store, mode="r+")
    values = change(group[name][:])
    del group[name]
    group.create_array(name, data=values)
    manifest = group.attrs["manifest"]
    manifest["arrays"][name] = {"shape": list(values.shape), "dtype": str(values.dtype), "sha256": _digest(values)}
    group.attrs["manifest"] = manifest


def set_value(row, column, value):
    def change(values):
        values[row, column] = value
        return values

    return change


STORE = r"data/quick/demos/reach-v3\.zarr: "
HINT = r"; run `dvc checkout data/quick/demos/reach-v3\.zarr` or `dvc repro demos@quick-reach-v3`"
STORE_CASES = {
    "a NaN action": ("data/action", set_value(23, 1, np.nan), STORE + r"data/action holds a non-finite value \(nan\) at row 23 \(episode 1\)" + HINT),
    "an infinite state": ("data/state", set_value(5, 0, -np.inf), STORE + r"data/state holds a non-finite value \(-inf\) at row 5 \(episode 0\)" + HINT),
    "episode ends that fall": ("meta/episode_ends", lambda _: np.array([20, 12, 35]), STORE + r"meta/episode_ends does not increase strictly: episode 1 ends at 12, not after episode 0's end, 20" + HINT),
    "an empty episode": ("meta/episode_ends", lambda _: np.array([20, 20, 35]), STORE + r"meta/episode_ends does not increase strictly: episode 1 ends at 20, not after episode 0's end, 20" + HINT),
    "a first episode of no steps": ("meta/episode_ends", lambda _: np.array([0, 35]), STORE + r"meta/episode_ends does not increase strictly: episode 0 ends at 0, not after 0" + HINT),
    "episode ends past the rows": ("meta/episode_ends", lambda _: np.array([20, 40]), STORE + r"meta/episode_ends ends at row 40, but data/action holds 35 rows" + HINT),
    "a data array of fewer rows": ("data/state", lambda values: values[:30], STORE + r"meta/episode_ends ends at row 35, but data/state holds 30 rows" + HINT),
    "episode ends as floats": ("meta/episode_ends", lambda ends: ends.astype(np.float64), STORE + r"meta/episode_ends holds float64 values of shape \(2,\), not the episodes' ends \(1-D integers\)" + HINT),
    # horizon 8, n_obs_steps 2, n_action_steps 4: a window takes 8 - 1 - 3 = 4 steps of its episode.
    "an episode shorter than a window": ("meta/episode_ends", lambda _: np.array([20, 23, 35]), STORE + r"episode 1 has 3 steps, fewer than the 4 of the shortest training window \(horizon 8 - n_obs_steps 2 - n_action_steps 4 \+ 2\)"),
}  # fmt: skip


@pytest.mark.parametrize("case", STORE_CASES)
def test_a_store_that_breaks_an_invariant_stops_training_in_one_line(project, case):
    name, change, message = STORE_CASES[case]
    rewrite(project, name, change)
    check_refused(train_main, TRAIN, project, message)
    assert not run_in(project, tiny_params()).scratch_dir.exists()  # stopped before anything was trained


def episodes(n: int = 2) -> list[dict]:
    rng = np.random.default_rng(1)
    return [
        synthetic_episode(rng, 20) | {"point_cloud": rng.normal(size=(20, 8, 3)).astype(np.float32)} for _ in range(n)
    ]


def with_value(k, key, index, value):
    def change(episodes):
        episodes[k][key][index] = value
        return episodes

    return change


def with_array(k, key, values):
    """Episode k's array `key` replaced by `values` (None: removed)."""

    def change(episodes):
        episodes[k] = {name: array for name, array in (episodes[k] | {key: values}).items() if array is not None}
        return episodes

    return change


WRITE_CASES = {
    "a NaN point": (with_value(1, "point_cloud", (7, 2, 0), np.nan), r"data/point_cloud holds a non-finite value \(nan\) at row 27 \(episode 1\)"),
    "an infinite action": (with_value(0, "action", (0, 3), np.inf), r"data/action holds a non-finite value \(inf\) at row 0 \(episode 0\)"),
    "an episode of no steps": (lambda episodes: [episodes[0], {key: values[:0] for key, values in episodes[1].items()}], r"meta/episode_ends does not increase strictly: episode 1 ends at 20, not after episode 0's end, 20"),
    "steps of another shape": (with_array(1, "state", np.zeros((20, 38), np.float32)), r"episode 1's state holds float32 steps of shape \(38,\), episode 0's float32 steps of shape \(39,\)"),
    "steps of another dtype": (with_array(1, "state", np.zeros((20, 39), np.float64)), r"episode 1's state holds float64 steps of shape \(39,\), episode 0's float32 steps of shape \(39,\)"),
    "an array missing": (with_array(1, "point_cloud", None), r"episode 1 holds action, agent_pos, state, episode 0 action, agent_pos, state, point_cloud"),
    "an array of other length": (with_array(1, "state", np.zeros((19, 39), np.float32)), r"episode 1 holds 19 steps of state but 20 actions"),
    "no episodes": (lambda episodes: [], r"no episodes to store"),
}  # fmt: skip


@pytest.mark.parametrize("case", WRITE_CASES)
def test_the_writer_refuses_a_store_that_would_break_an_invariant_and_keeps_the_old_one(tmp_path, case):
    change, message = WRITE_CASES[case]
    path = write_store(tmp_path / "task.zarr", episodes(), {"task": TASK})
    before = digest_tree(tmp_path)
    with pytest.raises(ValueError, match=f"^{re.escape(str(path))}: {message}$"):
        write_store(path, change(episodes()), {"task": TASK})
    assert digest_tree(tmp_path) == before
