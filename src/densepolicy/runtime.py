"""Process-wide set-up, done by entry points (each stage's `main()`, the tests' conftest), never by
importing the package: a notebook or another project that imports densepolicy keeps its own
environment variables, GL backend, plotting backend and thread count.

    runtime.setup()                  every stage: OpenMP waits passively
    runtime.setup(gl=True)           stages that render: a working MUJOCO_GL, triton before GL
    runtime.setup(threads=1)         torch's intra-op threads
    runtime.setup(plots=True)        matplotlib without a display
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys

GL_BACKENDS = ("egl", "osmesa", "glfw")


def setup(*, gl: bool = False, threads: int | None = None, plots: bool = False) -> None:
    # Spinning OpenMP waiters turn a busy 2-core machine into a 20x slowdown (measured: 0.39 s ->
    # 7.3 s per training step with 2 threads beside another job); sleeping ones cost nothing
    # measurable when it is idle. OpenMP reads this when torch loads it: set here it reaches the
    # child processes and any torch loaded later; `make` and the sweep also export it, for stages
    # whose module imports torch before main() runs.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    if gl:
        _load_triton_first()
        select_gl_backend()
    if threads is not None:
        import torch

        torch.set_num_threads(threads)
    if plots:
        import matplotlib

        matplotlib.use("Agg")


def select_gl_backend() -> str:
    """MUJOCO_GL as set (checked), else EGL when it can open a context, else OSMesa.

    MuJoCo and PyOpenGL bind their backend at import time, so EGL is probed in a child process:
    a failed probe in this one would leave it unable to switch.
    """
    chosen = os.environ.get("MUJOCO_GL")
    if chosen is not None:
        if chosen not in GL_BACKENDS:
            raise SystemExit(
                f"error: MUJOCO_GL: unknown value {chosen!r}; expected egl or osmesa (headless), "
                "or glfw (with a display)"
            )
        return chosen
    probe = "from mujoco.egl import GLContext; GLContext(1, 1).free()"
    egl_works = (
        subprocess.run(
            [sys.executable, "-c", probe], env={**os.environ, "MUJOCO_GL": "egl"}, capture_output=True
        ).returncode
        == 0
    )
    os.environ["MUJOCO_GL"] = "egl" if egl_works else "osmesa"
    return os.environ["MUJOCO_GL"]


def _load_triton_first() -> None:
    """Mesa's software renderer (llvmpipe) and triton each carry their own LLVM; loading triton
    after a GL context exists segfaults (seen here: torchvision or diffusers importing
    torch._dynamo, which imports triton, after the first rendered frame; and dm_control's GL
    loaded before triton). Loaded first, both work."""
    if importlib.util.find_spec("triton") is not None:
        import triton  # noqa: F401
