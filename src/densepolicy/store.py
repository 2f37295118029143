"""The demo store: Diffusion Policy's zarr replay buffer, with a manifest that every read verifies.

    data/{action, state, agent_pos, point_cloud, image}   all steps of all episodes, concatenated
    meta/episode_ends                                      each episode's end index

`write_store` records in the store's attributes, under `manifest`, each array's shape, dtype and
SHA-256 of its bytes, and the episode count. `read_arrays` checks what it reads against it, so a
deleted chunk (which zarr reads back as zeros), a truncated one or a changed value stops the run
with one line naming the store and the array, instead of training on corrupt data. The stores are
tens of MB: hashing them costs well under a second.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import zarr

from .atomic import replacing
from .schema import fail


def _digest(values: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(values).tobytes()).hexdigest()


def write_store(path: str | Path, episodes: list[dict], attrs: dict) -> Path:
    """Write the replay buffer and its manifest to `path` (replaced in one swap, never half-written)."""
    arrays = {f"data/{key}": np.concatenate([episode[key] for episode in episodes]) for key in episodes[0]}
    arrays["meta/episode_ends"] = np.cumsum([len(episode["action"]) for episode in episodes]).astype(np.int64)
    manifest = {
        "episodes": len(episodes),
        "arrays": {
            name: {"shape": list(values.shape), "dtype": str(values.dtype), "sha256": _digest(values)}
            for name, values in arrays.items()
        },
    }
    with replacing(path) as tmp:
        # zarr format 2 keeps the store readable by Diffusion Policy's and DP3's own (zarr 2) loaders.
        root = zarr.open_group(tmp, mode="w", zarr_format=2)
        for name, values in arrays.items():
            chunks = {"chunks": (min(len(values), 100), *values.shape[1:])} if name.startswith("data/") else {}
            root.create_array(name, data=values, **chunks)
        root.attrs.update({**attrs, "manifest": manifest})
    return Path(path)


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
    from .envs import suite_of

    task = path.stem
    try:
        stage = suite_of(task).demos_stage
    except ValueError:
        stage = "demos"
    # data/<scale>/demos/<task>.zarr: the profile's matrix key comes first in the stage's name.
    scale = path.parent.parent.name if path.parent.name == "demos" and path.parent.parent.name != "data" else ""
    return f"run `dvc checkout {path}` or `dvc repro {stage}@{f'{scale}-' if scale else ''}{task}`"


def manifest(path: str | Path) -> dict:
    """The store's manifest (its arrays' shapes, dtypes and hashes); the store must exist and have one."""
    path = Path(path)
    if not (path / "meta").is_dir():
        fail(str(path), f"no demo store (expected data/ and meta/episode_ends); {_stage_hint(path)}")
    attrs = zarr.open_group(path, mode="r").attrs
    if "manifest" not in attrs:
        fail(str(path), f"the store has no manifest (written by an earlier version); {_stage_hint(path)}")
    return attrs["manifest"]


def array_shapes(path: str | Path) -> dict[str, tuple[int, ...]]:
    """{key: shape} of the store's data arrays, from its manifest."""
    arrays = manifest(path)["arrays"]
    return {
        name.removeprefix("data/"): tuple(entry["shape"]) for name, entry in arrays.items() if name.startswith("data/")
    }


def read_arrays(path: str | Path, keys) -> dict[str, np.ndarray]:
    """The data arrays `keys` and `episode_ends`, each checked against the manifest."""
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
        out[name.rpartition("/")[2]] = values
    return out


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
