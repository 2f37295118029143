"""docs/extending.md's recipes for extending the package, each done here with a toy: a head, a modality, a suite
and a figure. Each toy is registered exactly as docs/extending.md says and then runs through the real pipeline
code (settings, demos, training, evaluation, profiling)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch
import yaml
from torch import nn

from densepolicy import Policy
from densepolicy.config import METHOD_SPECS, MODALITY_SPECS, MethodSpec, ModalitySpec, ObsKey
from densepolicy.cost.latency import count_evaluations
from densepolicy.demos import generate
from densepolicy.envs import SUITES, Suite, make_env
from densepolicy.envs.base import OBS_KEYS, MujocoEnv, check_episode
from densepolicy.evaluate import evaluate_run
from densepolicy.fields import at_least, check_fields
from densepolicy.layout import Layout, Run
from densepolicy.params.settings import parse_settings
from densepolicy.train import train

from conftest import TASK, tiny_config, tiny_params

REPO = Path(__file__).resolve().parents[1]

# ----------------------------------------------------------------------------------- a toy head


@dataclass
class MLPHeadConfig:
    """A toy head: one MLP from the mean condition token to the whole action window."""

    hidden: int = field(default=32, metadata=at_least(1))
    """Hidden width."""

    def validate(self, d_model: int, horizon: int) -> None:
        check_fields(self, "head.")


class MLPHead(nn.Module):
    def __init__(self, config):
        super().__init__()
        self.shape = (config.horizon, config.action_dim)
        self.net = nn.Sequential(
            nn.Linear(config.d_model, config.head.hidden), nn.ReLU(), nn.Linear(config.head.hidden, np.prod(self.shape))
        )

    def forward(self, cond: torch.Tensor) -> torch.Tensor:
        return self.net(cond.mean(1)).unflatten(-1, self.shape)

    def compute_loss(self, cond, action):
        loss = nn.functional.mse_loss(self(cond), action)
        return loss, {"mse": loss.detach()}

    def sample(self, cond, generators=None):  # deterministic: no noise to draw
        return self(cond)


# ------------------------------------------------------------------------------- a toy modality


@dataclass
class StateLastConfig:
    """A toy modality: the newest `keep` entries of the state vector, through one Linear."""

    state_dim: int = field(default=39, metadata=at_least(1))
    """Set from the demo store (`sized_from_store`)."""
    keep: int = field(default=3, metadata=at_least(1))
    """How many of the last state entries the encoder reads."""

    def validate(self) -> None:
        check_fields(self, "encoder.")

    def obs_spec(self) -> tuple[ObsKey, ...]:
        return (ObsKey("state", "vector", self.state_dim),)


class StateLastEncoder(nn.Module):
    def __init__(self, config: StateLastConfig, d_model: int):
        super().__init__()
        self.keep, self.proj = config.keep, nn.Linear(config.keep, d_model)

    def forward(self, obs):
        return self.proj(obs["state"][..., -self.keep :])


@pytest.fixture
def toy_registry(monkeypatch):
    monkeypatch.setitem(
        METHOD_SPECS, "mlp", MethodSpec(MLPHeadConfig, f"{__name__}:MLPHead", False, "net", lambda c: 1, {"hidden": 8})
    )
    monkeypatch.setitem(
        MODALITY_SPECS,
        "state_last",
        ModalitySpec(StateLastConfig, f"{__name__}:StateLastEncoder", {"state_dim": "state"}, {"keep": 2}),
    )


def toy_variant_params(method: str, modality: str) -> dict:
    params = tiny_params(epochs=2, variants=["toy"])
    optim = params["variants"]["dense-state"]["optim"]
    head = METHOD_SPECS[method].tiny
    params["variants"] = {"toy": {"method": method, "modality": modality, "head": dict(head), "optim": optim}}
    return params


@pytest.mark.slow
@pytest.mark.parametrize("method, modality", [("mlp", "state"), ("dense", "state_last"), ("mlp", "state_last")])
def test_a_registered_head_or_modality_trains_evaluates_and_profiles(toy_registry, workdir, method, modality):
    settings = parse_settings(toy_variant_params(method, modality))
    run = Run("toy", TASK, 0, workdir)
    train(run, settings, progress=False)
    losses = [json.loads(line)["loss"] for line in run.train_log.read_text().splitlines()]
    assert len(losses) == 2 and losses[1] < losses[0]
    metrics = evaluate_run(run, settings, progress=False)
    assert [point["epoch"] for point in metrics["test_points"]] == [1, 2]
    config = tiny_config(method, modality, encoder={"state_dim": 6} if modality == "state_last" else None)
    head = Policy(config).head.eval()
    with torch.inference_mode():
        passes, _ = count_evaluations(head, method, torch.randn(1, config.n_cond_tokens, config.d_model))
    assert passes == config.spec.passes(config)


def test_an_unregistered_head_is_named_with_the_registered_ones():
    with pytest.raises(ValueError, match=r"^variants\.toy\.method: unknown value 'mlp'; expected one of dense, "):
        parse_settings(
            toy_variant_params("dense", "state") | {"variants": {"toy": {"method": "mlp", "modality": "state"}}}
        )


# ---------------------------------------------------------------------------------- a toy suite

TOY_XML = """
<mujoco>
  <option timestep="0.02"/>
  <worldbody>
    <light pos="0 0 2"/>
    <camera name="above" pos="0 0 1.2"/>
    <geom type="plane" size="0.6 0.6 0.01" rgba="0.8 0.8 0.8 1"/>
    <body name="puck" pos="0 0 0.04">
      <joint name="x" type="slide" axis="1 0 0" damping="2"/>
      <joint name="y" type="slide" axis="0 1 0" damping="2"/>
      <geom type="sphere" size="0.04" mass="0.1" rgba="0.9 0.2 0.2 1"/>
    </body>
  </worldbody>
  <actuator>
    <position joint="x" kp="5" ctrlrange="-0.5 0.5"/>
    <position joint="y" kp="5" ctrlrange="-0.5 0.5"/>
  </actuator>
</mujoco>
"""


class PuckEnv(MujocoEnv):
    """A puck pushed to a goal drawn per episode; success within 3 cm. Stops at the first success."""

    def __init__(self, task, *, seed=0, episode_length=30, obs_keys=OBS_KEYS, camera="above", image_size=16,
                 depth_size=16, crop_box=((-1, -1, -1), (1, 1, 1)), n_points=32, proprio=None, **cloud):  # fmt: skip
        super().__init__(obs_keys)
        self.seed, self.episode_length = seed, episode_length
        self.model = mujoco.MjModel.from_xml_string(TOY_XML)
        self._data = mujoco.MjData(self.model)
        self._add_cameras(self.model, camera, image_size, depth_size, crop_box, n_points, **cloud)
        self.goal, self.steps = np.zeros(2), 0

    @property
    def data(self):
        return self._data

    def reset(self, k, split="demo"):
        check_episode(split, k)
        rng = np.random.default_rng([self.seed, ("demo", "eval").index(split), k])
        mujoco.mj_resetData(self.model, self._data)
        self.goal, self.steps = rng.uniform(-0.3, 0.3, 2), 0
        mujoco.mj_forward(self.model, self._data)
        return self.observe(), {}

    def step(self, action, observe=True):
        self._data.ctrl[:] = 0.5 * np.clip(action, -1, 1)
        for _ in range(5):
            mujoco.mj_step(self.model, self._data)
        self.steps += 1
        success = bool(np.linalg.norm(self._data.qpos[:2] - self.goal) < 0.03)
        obs = self.observe() if observe else None
        return obs, float(success), success, self.steps >= self.episode_length, {"success": success}

    def low_dim_obs(self):
        puck = self._data.qpos[:2].astype(np.float32)
        return {"state": np.concatenate([puck, self.goal]).astype(np.float32), "agent_pos": puck}


class PuckExpert:
    def __init__(self, env):
        self.env = env

    def reset(self):
        pass

    def __call__(self):
        return np.clip(2 * self.env.goal, -1, 1).astype(np.float32)  # the servo's set point: the goal


def puck_expert(env, settings):
    return PuckExpert(env)


@pytest.fixture
def toy_suite(monkeypatch):
    env, expert, dims = (
        f"{__name__}:PuckEnv",
        f"{__name__}:puck_expert",
        {"*": {"action": 2, "agent_pos": {"puck_xy": 2}, "state": 4}},
    )
    suite = Suite("toy", ("toy-puck",), "toy", env, expert, scored_at_last_step=False, dims=dims)
    monkeypatch.setitem(SUITES, "toy", suite)
    return suite


def toy_suite_params() -> dict:
    params = tiny_params(epochs=2, variants=["dense-state"], tasks=["toy-puck"], seeds=[0])
    params["toy"] = {"tasks": ["toy-puck"], "episode_length": 30, "n_points": 32, "depth_size": 16, "image_size": 16,
                     "toy-puck": {"camera": "above", "crop_box": [[-1, -1, -0.1], [1, 1, 1]]}}  # fmt: skip
    params["evaluate"]["episode_length"] = 30
    params["demos"]["n_demos"] = 2
    return params


def test_a_registered_suite_makes_demos_trains_and_evaluates(toy_suite, tmp_path):
    settings = parse_settings(toy_suite_params())
    demo = settings.demo_settings("toy-puck")
    assert (demo.camera, demo.n_points, demo.n_demos) == ("above", 32, 2)
    layout = Layout(tmp_path)
    summary = generate("toy-puck", demo, layout, progress=False)
    assert summary["n_demos"] == 2 and summary["replays_succeeding"] == 2
    with make_env("toy-puck", **demo.env_settings()) as env:
        obs, _ = env.reset(0)
        assert obs["point_cloud"].shape == (32, 3) and obs["image"].shape == (16, 16, 3)
    run = Run("dense-state", "toy-puck", 0, layout)
    train(run, settings, progress=False)
    metrics = evaluate_run(run, settings, progress=False)
    assert metrics["task"] == "toy-puck" and len(metrics["test_points"]) == 2


def test_a_suite_task_outside_its_section_is_named(toy_suite):
    params = toy_suite_params()
    params["toy"]["tasks"] = ["reach-v3"]
    with pytest.raises(ValueError, match=r"^toy\.tasks: 'reach-v3' is not a task of the toy suite \(toy-puck\)$"):
        parse_settings(params)
    del params["toy"]
    with pytest.raises(ValueError, match=r"^train\.tasks: 'toy-puck' has no demos stage; add it to `toy.tasks`$"):
        parse_settings(params)


# --------------------------------------------------------------------------------- a new figure


def test_every_notebook_is_a_stage_and_every_stage_a_notebook():
    """Adding a figure: a notebook in notebooks/ (with a `parameters` cell), its name in dvc.yaml's
    `notebooks` matrix, and its PNGs in tests/test_notebooks.py's FIGURES (which runs it on fixtures)."""
    from test_notebooks import FIGURES

    stages = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]["notebooks"]["matrix"]["notebook"]
    assert sorted(stages) == sorted(p.stem for p in (REPO / "notebooks").glob("*.ipynb")) == sorted(FIGURES)
