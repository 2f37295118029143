"""The demo store: Diffusion Policy's zarr replay buffer, with a manifest that every read verifies.

    data/{action, state, agent_pos, point_cloud, image}   all steps of all episodes, concatenated
    meta/episode_ends                                      each episode's end index

`write_store` records in the store's attributes, under `manifest`, each array's shape, dtype and
SHA-256 of its bytes, and the episode count. `read_arrays` checks what it reads against it, so a
deleted chunk (which zarr reads back as zeros), a truncated one or a changed value stops the run
with one line naming the store and the array, instead of training on corrupt data. The stores are
tens of MB: hashing them costs well under a second.

A hash proves the bytes are the ones written, not that they make a store: both the writer and the
reader also check its invariants (`check_invariants`): float values finite, `meta/episode_ends`
strictly increasing from 0 to the row count that every data array holds; the writer also checks that
every episode holds the same arrays with the same per-step shapes. The finite check costs 0.1 ms on
the CPU profile's Hammer store (4.4 MB of floats, 18.9 MB in all; images are integers).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import zarr
from zarr.storage import MemoryStore

from .atomic import replacing
from .fields import fail

if TYPE_CHECKING:
    from .params.settings import DemoSettings, Settings


def _digest(values: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(values).tobytes()).hexdigest()


def write_store(path: str | Path, episodes: list[dict], attrs: dict) -> Path:
    """Write the replay buffer and its manifest to `path` (replaced in one swap, never half-written)."""
    _check_episodes(Path(path), episodes)
    arrays = {f"data/{key}": np.concatenate([episode[key] for episode in episodes]) for key in episodes[0]}
    arrays["meta/episode_ends"] = np.cumsum([len(episode["action"]) for episode in episodes]).astype(np.int64)
    check_invariants(Path(path), arrays)  # before any file: a store that breaks them is never written
    manifest = {
        "episodes": len(episodes),
        "arrays": {
            name: {"shape": list(values.shape), "dtype": str(values.dtype), "sha256": _digest(values)}
            for name, values in arrays.items()
        },
    }
    # zarr writes a store's files as concurrent tasks, and those go on after one of them fails: a full disk
    # left files in the temporary store after it was deleted (one test run in three). So zarr encodes the
    # store in memory, and its files are written here one by one: the same files, byte for byte.
    files = {}
    # zarr format 2 keeps the store readable by Diffusion Policy's and DP3's own (zarr 2) loaders.
    root = zarr.open_group(MemoryStore(files), mode="w", zarr_format=2)
    for name, values in arrays.items():
        chunks = {"chunks": (min(len(values), 100), *values.shape[1:])} if name.startswith("data/") else {}
        root.create_array(name, shape=values.shape, dtype=values.dtype, **chunks)[...] = values
    root.attrs.update({**attrs, "manifest": manifest})
    with replacing(path, "the demo store") as tmp:
        for key, content in sorted(files.items()):
            (tmp / key).parent.mkdir(parents=True, exist_ok=True)
            (tmp / key).write_bytes(content.to_bytes())
    return Path(path)


def _check_episodes(path: Path, episodes: list[dict]) -> None:
    """Every episode holds the first one's arrays, with its per-step shapes and dtypes, all of one length."""
    if not episodes:
        fail(str(path), "no episodes to store")
    first = episodes[0]
    for k, episode in enumerate(episodes):
        if episode.keys() != first.keys():
            fail(str(path), f"episode {k} holds {', '.join(episode)}, episode 0 {', '.join(first)}")
        for key, values in episode.items():
            if (values.shape[1:], values.dtype) != (first[key].shape[1:], first[key].dtype):
                fail(
                    str(path),
                    f"episode {k}'s {key} holds {values.dtype} steps of shape {values.shape[1:]}, "
                    f"episode 0's {first[key].dtype} steps of shape {first[key].shape[1:]}",
                )
            if len(values) != len(episode["action"]):
                fail(str(path), f"episode {k} holds {len(values)} steps of {key} but {len(episode['action'])} actions")


def check_invariants(path: Path, arrays: dict[str, np.ndarray], hint: str = "") -> None:
    """What a store must hold, whatever its hashes say: `meta/episode_ends` a 1-D integer array that
    strictly increases from 0 to the row count of every data array in `arrays`, and finite floats
    (the first non-finite value named by row and episode). `hint` ends each message."""
    ends, name = arrays["meta/episode_ends"], "meta/episode_ends"
    if ends.ndim != 1 or ends.dtype.kind not in "iu" or not len(ends):
        shape = f"{ends.dtype} values of shape {ends.shape}"
        fail(str(path), f"{name} holds {shape}, not the episodes' ends (1-D integers){hint}")
    lengths = np.diff(ends, prepend=0)
    if (lengths <= 0).any():
        k = int(np.argmax(lengths <= 0))
        after = f"episode {k - 1}'s end, {ends[k - 1]}" if k else "0"
        fail(str(path), f"{name} does not increase strictly: episode {k} ends at {ends[k]}, not after {after}{hint}")
    for array, values in arrays.items():
        rows = values.shape[0] if values.ndim else 0
        if array.startswith("data/") and rows != ends[-1]:
            fail(str(path), f"{name} ends at row {ends[-1]}, but {array} holds {rows} rows{hint}")
    for array, values in arrays.items():
        # np.isfinite(...).all(): 0.1 ms on the 4.2 MB of point clouds of the CPU profile's Hammer store.
        if values.dtype.kind == "f" and not np.isfinite(values).all():
            row = int(np.argmin(np.isfinite(values).reshape(len(values), -1).all(1)))
            step = values[row].reshape(-1)
            k = int(np.searchsorted(ends, row, side="right"))
            value = step[~np.isfinite(step)][0]
            fail(str(path), f"{array} holds a non-finite value ({value}) at row {row} (episode {k}){hint}")


def synthetic_store(path: str | Path, shapes: dict[str, tuple[int, ...]], task: str) -> Path:
    """10 demos of 200 random steps with the given per-step shapes (`Settings.task_shapes`): for
    timing, which needs the sizes, not the skill."""
    rng = np.random.default_rng(0)

    def episode():
        keys = ("action", "agent_pos", "state", "point_cloud")
        arrays = {key: rng.uniform(-1, 1, (200, *shapes[key])).astype(np.float32) for key in keys}
        arrays["image"] = rng.integers(0, 255, (200, *shapes["image"]), dtype=np.uint8)
        return arrays

    return write_store(path, [episode() for _ in range(10)], {"task": task, "synthetic": True})


def _stage_hint(path: Path) -> str:
    return f"run `dvc checkout {path}` or `dvc repro {_stage(path)}`"


def _stage(path: Path) -> str:
    """The stage that makes the store at `path`, data/<scale>/demos/<task>.zarr: the profile's matrix key
    comes first in its name."""
    from .envs import suite_of

    task = path.stem
    try:
        stage = suite_of(task).demos_stage
    except ValueError:
        stage = "demos"
    scale = path.parent.parent.name if path.parent.name == "demos" and path.parent.parent.name != "data" else ""
    return f"{stage}@{f'{scale}-' if scale else ''}{task}"


def manifest(path: str | Path) -> dict:
    """The store's manifest (its arrays' shapes, dtypes and hashes); the store must exist and have one."""
    path = Path(path)
    if not (path / "meta").is_dir():
        fail(str(path), f"no demo store (expected data/ and meta/episode_ends); {_stage_hint(path)}")
    attrs = zarr.open_group(path, mode="r").attrs
    if "manifest" not in attrs:
        fail(str(path), f"the store has no manifest (written by an earlier version); {_stage_hint(path)}")
    return attrs["manifest"]


def store_attrs(path: str | Path) -> dict:
    """The store's attributes (its provenance and the settings it was made with), without the manifest."""
    manifest(path)  # the store exists and is one of ours
    return {key: value for key, value in zarr.open_group(Path(path), mode="r").attrs.items() if key != "manifest"}


def array_shapes(path: str | Path) -> dict[str, tuple[int, ...]]:
    """{key: shape} of the store's data arrays, from its manifest."""
    arrays = manifest(path)["arrays"]
    return {
        name.removeprefix("data/"): tuple(entry["shape"]) for name, entry in arrays.items() if name.startswith("data/")
    }


def read_arrays(path: str | Path, keys) -> dict[str, np.ndarray]:
    """The data arrays `keys` and `episode_ends`, each checked against the manifest, and together
    against the store's invariants (`check_invariants`)."""
    path = Path(path)
    listed = manifest(path)["arrays"]
    root = zarr.open_group(path, mode="r")
    out = {}
    for name in (*(f"data/{key}" for key in keys), "meta/episode_ends"):
        if name not in listed:
            held = sorted(entry.removeprefix("data/") for entry in listed if entry.startswith("data/"))
            fail(str(path), f"no {name}; the store holds {', '.join(held)}")
        try:
            values = root[name][:]
        except Exception as error:  # a damaged chunk fails inside zarr's codecs, with their own error types
            fail(str(path), f"{name} cannot be read ({type(error).__name__}); {_stage_hint(path)}")
        found = {"shape": list(values.shape), "dtype": str(values.dtype), "sha256": _digest(values)}
        if found != listed[name]:
            hint = _stage_hint(path)
            fail(str(path), f"{name} does not match the store's manifest (shape, dtype or content); {hint}")
        out[name] = values
    check_invariants(path, out, f"; {_stage_hint(path)}")
    return {name.rpartition("/")[2]: values for name, values in out.items()}


def check_shapes(path: str | Path, expected: dict[str, tuple[int, ...]], what: str) -> None:
    """Each data array that `expected` names has that per-step shape (`what` says whose spec it is)."""
    shapes = array_shapes(path)
    for key, step_shape in expected.items():
        if key in shapes and shapes[key][1:] != tuple(step_shape):
            fail(
                str(path),
                f"data/{key} holds steps of shape {shapes[key][1:]}, but {what} gives {tuple(step_shape)}; "
                f"{_stage_hint(Path(path))}",
            )


# The episode rule of every store made before `demos.stop_at_success` existed. A store records the rule only
# where it departs from this one, so that those stores, and the ones made like them, keep their bytes.
FIRST_SUCCESS = {"stop_at_success": True, "success_steps": 1}


def recorded_settings(settings: DemoSettings) -> dict:
    """The settings that shape a store's data, as its attrs record them (JSON's lists for tuples)."""
    recorded = {**settings.env_settings(), "expert": settings.expert}
    rule = {key: getattr(settings, key) for key in FIRST_SUCCESS}
    return json.loads(json.dumps(recorded | (rule if rule != FIRST_SUCCESS else {})))


def check_store_made_with(path: Path, task: str, settings: Settings) -> None:
    """The task's demo store was made with the settings the profile gives it now, every key that shapes its
    data: else one line naming the first key that differs. A key an older store does not record is taken
    as it is (nothing to compare it with), except the episode rule, which such stores all share."""
    attrs, demo = store_attrs(path), settings.demo_settings(task)
    made = {**FIRST_SUCCESS, **attrs}
    if "episodes" in attrs:  # the demo episodes it kept, by index
        made["n_demos"] = len(attrs["episodes"])
    for key, value in (recorded_settings(demo) | {"n_demos": demo.n_demos} | {
        key: getattr(demo, key) for key in FIRST_SUCCESS
    }).items():  # fmt: skip
        if key in made and made[key] != value:
            fail(str(path), f"made with {settings.demo_key(task, key)} {made[key]!r}, but the profile gives "
                 f"{value!r}; remake it (`dvc repro {_stage(path)}`)")  # fmt: skip
