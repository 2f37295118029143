"""Tiny, fast policy configurations and synthetic batches shared by the model tests; and the suite's own
plumbing: skips that name a missing system package, pytest-xdist's grouping and order, a seeded start."""

import os
from pathlib import Path
from typing import NoReturn

import numpy as np
import pytest
import torch
import yaml

from densepolicy import Policy, PolicyConfig, runtime
from densepolicy.config import METHOD_SPECS, MODALITY_SPECS
from densepolicy.layout import Layout
from densepolicy.params.settings import Settings, parse_settings
from densepolicy.store import write_store

# What the package's entry points do first; the package itself changes nothing global on import.
runtime.setup(gl=True, plots=True)

TINY_HEADS = {method: dict(spec.tiny) for method, spec in METHOD_SPECS.items()}
TINY_ENCODERS = {modality: dict(spec.tiny) for modality, spec in MODALITY_SPECS.items()}
IMAGE_SIZE, N_POINTS = 16, 32
REPO = Path(__file__).resolve().parents[1]
TASK = "reach-v3"


def tiny_config(method="dense", modality="state", head=None, encoder=None, **overrides) -> PolicyConfig:
    fields = dict(
        action_dim=3, proprio_dim=2, horizon=8, n_obs_steps=2, n_action_steps=4, d_model=32, proprio_hidden=(16,)
    )
    fields.update(overrides)
    return PolicyConfig(
        method=method,
        modality=modality,
        head={**METHOD_SPECS[method].tiny, **(head or {})},
        encoder={**MODALITY_SPECS[modality].tiny, **(encoder or {})},
        **fields,
    )


def tiny_batch(config: PolicyConfig, batch_size=4, seed=1) -> dict:
    """Observations for every modality (extra keys are ignored) and a smooth random action window."""
    g = torch.Generator().manual_seed(seed)
    steps = config.n_obs_steps
    obs = {
        "agent_pos": torch.randn(batch_size, steps, config.proprio_dim, generator=g),
        "state": torch.randn(batch_size, steps, TINY_ENCODERS["state"]["state_dim"], generator=g),
        "point_cloud": torch.randn(batch_size, steps, N_POINTS, 3, generator=g),
        "image": torch.randint(0, 256, (batch_size, steps, 3, IMAGE_SIZE, IMAGE_SIZE), generator=g, dtype=torch.uint8),
    }
    action = torch.randn(batch_size, config.horizon, config.action_dim, generator=g).cumsum(1)
    return {"obs": obs, "action": action}


def fitted_policy(config: PolicyConfig, batch: dict) -> Policy:
    torch.manual_seed(0)
    policy = Policy(config)
    data = {"action": batch["action"], **{k: v for k, v in batch["obs"].items() if k in policy.normalized_keys}}
    policy.normalizer.fit(data)
    return policy


def missing_system(what: str, install: str) -> NoReturn:
    """A test this machine lacks a system package for: skipped, naming what is missing and the command that
    installs it (pytest's -ra summary lists the reason, the closing line counts the skip). Under CI, whose
    .ci/run installs everything first, it fails instead."""
    reason = f"{what}; install it with `{'' if os.geteuid() == 0 else 'sudo '}{install}`"
    if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
        pytest.fail(f"{reason} (CI installs every test dependency, so nothing may be skipped for one)")
    pytest.skip(reason)


# Under pytest-xdist (`make test`), the tests that take longest start first, so that none starts last and
# leaves the other workers idle: the local Slurm's (minutes, mostly waiting on it), then those marked slow
# (`@pytest.mark.slow`, the ones `make test-fast` leaves out; `slow(seconds=...)` the longest first), then the
# rest, each group in file order. A module's xdist_group (below) runs where its first test is placed.
FIRST_MARKERS = ("slurm", "slow")


def pytest_collection_modifyitems(config, items):
    """For pytest-xdist's --dist loadgroup: every test that uses a module-scoped fixture joins its module's
    xdist_group, so that one worker builds the fixture once and runs them in the serial order (a test with
    an xdist_group of its own keeps it). Shared out among workers, such tests also rebuild the fixture each
    time a worker comes back to the module from another one (measured: test_profiles' and
    test_bad_input_trial's, 2 minutes more CPU). Under xdist, the slowest start first (FIRST_MARKERS)."""
    for item in items:
        fixtures = getattr(item, "_fixtureinfo", None)
        if fixtures is None or item.get_closest_marker("xdist_group"):
            continue
        if any(defs[-1].scope in ("module", "package") for defs in fixtures.name2fixturedefs.values()):
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))
    if os.environ.get("PYTEST_XDIST_WORKER"):
        items.sort(key=first_rank)


def first_rank(item) -> tuple[int, float]:
    """(the first of FIRST_MARKERS it carries, minus the seconds a slow marker states it takes): the longest first."""
    rank = next((rank for rank, name in enumerate(FIRST_MARKERS) if item.get_closest_marker(name)), len(FIRST_MARKERS))
    slow = item.get_closest_marker("slow")
    return rank, -(slow.kwargs.get("seconds", 0) if slow else 0)


@pytest.fixture(autouse=True)
def _single_thread():
    # Two cores are shared with the test runner; one intra-op thread keeps timings stable.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(autouse=True)
def _seeded():
    # Every test starts from the same state of torch's global generator, whatever ran before it in this
    # process: under pytest-xdist that depends on how the tests were shared out (a test initialising a
    # policy unseeded passed in the serial order and failed in another).
    torch.manual_seed(0)


def synthetic_episode(rng, length):
    return {
        "action": rng.uniform(-1, 1, (length, 4)).astype(np.float32),
        "agent_pos": rng.normal(size=(length, 4)).astype(np.float32),
        "state": rng.normal(size=(length, 39)).astype(np.float32),
    }


def changed_params(change) -> dict:
    """params.yaml as committed, read afresh, with `change(params)` applied."""
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    change(params)
    return params


def tiny_params(**train) -> dict:
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    optim = {"lr": 1e-3, "betas": [0.95, 0.999], "weight_decay": 1e-6, "warmup_steps": 2, "ema": False}
    params["policy"] = {"horizon": 8, "n_obs_steps": 2, "n_action_steps": 4, "d_model": 32}
    params["variants"] = {
        "dense-state": {
            "method": "dense",
            "modality": "state",
            "head": TINY_HEADS["dense"] | {"dropout": 0.1},
            "encoder": {"hidden": [32]},
            "optim": optim,
        },
        "diffusion-state": {
            "method": "diffusion",
            "modality": "state",
            "head": TINY_HEADS["diffusion"],
            "encoder": {"hidden": [32]},
            "optim": optim | {"ema": True},
        },
    }
    # params.yaml's other train keys (precision, threads, ...: dvc.yaml tracks them), without its extra grid.
    params["train"] = (
        {key: value for key, value in params["train"].items() if not key.startswith("extra_")}
        | {
            "variants": ["dense-state", "diffusion-state"],
            "tasks": [TASK],
            "seeds": [0, 1],
            "epochs": 3,
            "eval_every": 1,
            "batch_size": 8,
        }
        | train
    )
    params["evaluate"] = {"episodes": 1, "episode_length": 12, "batch_episodes": 1}
    params["demos"] |= {"tasks": [TASK], "episode_length": 12}
    return params


def tiny_settings(**train) -> Settings:
    return parse_settings(tiny_params(**train))


def project_with_demos(root: Path) -> Layout:
    """A scratch project root holding one synthetic demo store for TASK (state, proprio, actions)."""
    layout = Layout(root)
    rng = np.random.default_rng(0)
    write_store(layout.demo_store(TASK), [synthetic_episode(rng, 20), synthetic_episode(rng, 15)], {"task": TASK})
    return layout


@pytest.fixture
def workdir(tmp_path) -> Layout:
    return project_with_demos(tmp_path)
