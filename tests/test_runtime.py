"""Importing the package changes nothing global; entry points set up the process; settings load no simulator."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from densepolicy.layout import Layout
from densepolicy.store import write_store

from conftest import REPO, TASK, synthetic_episode, tiny_params

SIMULATORS = ("mujoco", "metaworld", "gymnasium_robotics", "dm_control", "triton", "OpenGL")

IMPORT_EVERYTHING = """
import json, os, sys
import matplotlib, torch
def state():
    backend = dict.__getitem__(matplotlib.rcParams, "backend")
    return {"env": dict(os.environ), "backend": backend, "threads": torch.get_num_threads()}
before = state()
import densepolicy, densepolicy.params.settings, densepolicy.layout, densepolicy.envs, densepolicy.plots, densepolicy.policy
import densepolicy.train, densepolicy.evaluate, densepolicy.demos, densepolicy.aggregate, densepolicy.cost.latency
import densepolicy.sweep
densepolicy.params.settings.load_settings("params.yaml")
print(json.dumps({"same": before == state(), "loaded": [m for m in %r if m in sys.modules]}))
"""


def run_python(code: str, env: dict | None = None, cwd: Path = REPO) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=cwd, env=env, timeout=300)


@pytest.mark.slow
def test_importing_every_module_and_parsing_settings_changes_nothing_and_loads_no_simulator():
    env = {key: value for key, value in os.environ.items() if key not in ("MUJOCO_GL", "OMP_WAIT_POLICY")}
    done = run_python(IMPORT_EVERYTHING % (SIMULATORS,), env)
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result == {"same": True, "loaded": []}


@pytest.mark.slow
def test_a_bad_gl_backend_is_one_line_from_a_rendering_stage_and_training_needs_none(tmp_path):
    env = {**os.environ, "MUJOCO_GL": "nonsense"}
    done = subprocess.run([sys.executable, "-m", "densepolicy.demos", "--task", TASK], capture_output=True, text=True,
                          cwd=REPO, env=env, timeout=300)  # fmt: skip
    assert done.returncode != 0
    assert done.stderr.strip() == (
        "error: MUJOCO_GL: unknown value 'nonsense'; expected egl or osmesa (headless), or glfw (with a display)"
    )
    # Training renders nothing: it runs with the same environment.
    rng = np.random.default_rng(0)
    episodes = [synthetic_episode(rng, 20), synthetic_episode(rng, 15)]
    params = tiny_params(epochs=1)
    layout = Layout(tmp_path, params["scale"])
    write_store(layout.demo_store(TASK), episodes, {"task": TASK})
    (tmp_path / "params.yaml").write_text(json.dumps(params))
    args = ["--variant", "dense-state", "--task", TASK, "--seed", "0"]
    done = subprocess.run([sys.executable, "-m", "densepolicy.train", *args], capture_output=True, text=True,
                          cwd=tmp_path, env=env, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    assert (layout.results / "runs/dense-state" / TASK / "seed0/train_log.jsonl").is_file()


def test_a_rendering_stage_rasterises_in_its_own_thread_unless_the_user_chose_otherwise():
    code = "import os; from densepolicy import runtime; runtime.setup(gl=True); print(os.environ['LP_NUM_THREADS'])"
    env = {key: value for key, value in os.environ.items() if key != "LP_NUM_THREADS"}
    assert run_python(code, env).stdout.split() == ["0"]
    assert run_python(code, {**env, "LP_NUM_THREADS": "3"}).stdout.split() == ["3"]


def test_a_chosen_gl_backend_without_its_library_is_one_line_naming_the_package(monkeypatch):
    import ctypes.util

    import pytest

    from densepolicy import runtime

    monkeypatch.setenv("MUJOCO_GL", "egl")
    monkeypatch.setattr(ctypes.util, "find_library", lambda name: None)
    with pytest.raises(
        SystemExit, match=r"^error: MUJOCO_GL=egl: this machine has no libEGL \(Debian: apt install libegl1\)"
    ):
        runtime.select_gl_backend()
