"""Simulated environments. Importing this package picks a headless GL backend before MuJoCo loads."""

import importlib.util
import os
import subprocess
import sys


def _select_gl_backend() -> None:
    """Use EGL when it can open a context, else OSMesa; an explicit MUJOCO_GL always wins.

    MuJoCo and PyOpenGL bind their backend at import time, so EGL is probed in a child process:
    a failed probe in this one would leave it unable to switch.
    """
    if "MUJOCO_GL" in os.environ:
        return
    probe = "from mujoco.egl import GLContext; GLContext(1, 1).free()"
    egl_works = subprocess.run([sys.executable, "-c", probe], env={**os.environ, "MUJOCO_GL": "egl"}, capture_output=True).returncode == 0
    os.environ["MUJOCO_GL"] = "egl" if egl_works else "osmesa"


def _load_triton_first() -> None:
    """Mesa's software renderer (llvmpipe) and triton each carry their own LLVM; loading triton
    after a GL context exists segfaults (seen here: torchvision or diffusers importing
    torch._dynamo, which imports triton, after the first rendered frame). Loaded first, both work."""
    if importlib.util.find_spec("triton") is not None:
        import triton  # noqa: F401


_load_triton_first()
_select_gl_backend()

from . import adroit, metaworld  # noqa: E402
from .adroit import AdroitEnv  # noqa: E402
from .metaworld import OBS_KEYS, MetaWorldEnv, episode_seed  # noqa: E402

TASKS = (*metaworld.TASKS, *adroit.TASKS)


def check_task(task: str) -> str:
    if task not in TASKS:
        raise ValueError(f"task: unknown task {task!r}; expected a MetaWorld v3 task (e.g. reach-v3) or one of {', '.join(adroit.TASKS)}")
    return task


def make_env(task: str, **settings) -> MetaWorldEnv | AdroitEnv:
    """The environment of any task; both kinds share reset/step/observe/close and the settings' names."""
    return (AdroitEnv if check_task(task) in adroit.TASKS else MetaWorldEnv)(task, **settings)


__all__ = ["OBS_KEYS", "TASKS", "AdroitEnv", "MetaWorldEnv", "check_task", "episode_seed", "make_env"]
