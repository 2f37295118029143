"""Process-wide set-up, done by entry points (each stage's `main()`, the tests' conftest), never by
importing the package: a notebook or another project that imports densepolicy keeps its own
environment variables, GL backend, plotting backend and thread count.

    runtime.setup()                  every stage: OpenMP waits passively, glibc keeps freed memory
    runtime.setup(gl=True)           stages that render: a working MUJOCO_GL, triton before GL, frames
                                     rasterised in the calling thread
    runtime.setup(threads=1)         torch's intra-op threads
    runtime.setup(plots=True)        matplotlib without a display
    with runtime.one_line_errors():  every entry point's bad input: one line naming it, no traceback
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import importlib.util
import os
import platform
import subprocess
import sys
from pathlib import Path

GL_BACKENDS = ("egl", "osmesa", "glfw")
# What bad input raises: a settings or data check (`fields.fail`, ValueError) or a file that is not there.
BAD_INPUT = (ValueError, FileNotFoundError)
# The library each headless backend loads, and the Debian package that gives it (scripts/test-deps.sh).
GL_LIBRARIES = {"egl": ("EGL", "libegl1"), "osmesa": ("OSMesa", "libosmesa6")}


def setup(*, gl: bool = False, threads: int | None = None, plots: bool = False) -> None:
    # Spinning OpenMP waiters turn a busy 2-core machine into a 20x slowdown (measured: 0.39 s ->
    # 7.3 s per training step with 2 threads beside another job); sleeping ones cost nothing
    # measurable when it is idle. OpenMP reads this when torch loads it: set here it reaches the
    # child processes and any torch loaded later; `make` and the sweep also export it, for stages
    # whose module imports torch before main() runs.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    keep_freed_memory()
    if gl:
        _load_triton_first()
        rasterise_in_calling_thread()
        select_gl_backend()
    if threads is not None:
        import torch

        torch.set_num_threads(threads)
    if plots:
        import matplotlib

        matplotlib.use("Agg")


@contextlib.contextmanager
def one_line_errors(*more: type[Exception]):
    """Bad input ends the process with its one-line message (`error: <file or key>: <what was expected>`)
    instead of a traceback; `more` adds an entry point's own kinds (the sweep's DvcException)."""
    try:
        yield
    except (*BAD_INPUT, *more) as error:
        raise SystemExit(f"error: {error}") from None


# glibc's malloc gives an allocation above its mmap threshold (32 MB at most) its own mapping and unmaps
# it when freed. The point encoder's activations are (64, 2, 512, 128) floats, 33.5 MB each, so every
# training step mapped and unmapped about 175 MB: 49-57k page faults, a third of the step (issue 42,
# measured on one thread of an AMD EPYC: 3D Dense 0.457 -> 0.311 s, DP3-small 0.480 -> 0.303 s, the
# checkpoints and log md5-identical, peak memory 1.29 against 1.25 GB). Never mapping, never trimming:
# the freed buffers are reused by the next step. What a computation gives does not depend on where its
# buffers lie, so this changes timings only.
M_TRIM_THRESHOLD, M_MMAP_MAX = -1, -4  # mallopt's parameter numbers (malloc.h)
KEEP_FREED_MEMORY = f"glibc.malloc.mmap_max=0:glibc.malloc.trim_threshold={2**31 - 1}"


def keep_freed_memory() -> None:
    """Make glibc keep freed memory for reuse, in this process (mallopt) and in the children it starts
    (GLIBC_TUNABLES, read when a process starts), unless GLIBC_TUNABLES is set already: that is the
    user's choice, left alone (`allocator` reports which holds)."""
    if not _glibc() or "GLIBC_TUNABLES" in os.environ:
        return
    libc = ctypes.CDLL(None)
    if libc.mallopt(M_MMAP_MAX, 0) and libc.mallopt(M_TRIM_THRESHOLD, 2**31 - 1):
        os.environ["GLIBC_TUNABLES"] = KEEP_FREED_MEMORY


def allocator() -> str:
    """The allocator setting this process runs with, for the record of a run (`machine`)."""
    if not _glibc():
        return "not glibc: the platform's defaults"
    tunables = os.environ.get("GLIBC_TUNABLES")
    return f"GLIBC_TUNABLES={tunables}" if tunables else "glibc's defaults"


def machine(kernels: str | None = None) -> dict:
    """What made a run's bits, for its timings (not its results: the lock must not move with the machine):
    the CPU and the instruction-set flags that choose torch's kernels, torch's own kernel choice, its
    threads, the `train.kernels` setting and the allocator setting. Two runs whose `cpu_capability`,
    torch and threads agree use the same kernels, so the same seed gives the same bits (README,
    "Reproducibility")."""
    import torch

    flags = set()
    model = platform.processor() or platform.machine()
    if Path("/proc/cpuinfo").is_file():
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name":
                model = value.strip()
            elif key.strip() == "flags":
                flags = set(value.split())
                break
    return {
        "cpu": model,
        "cores": os.cpu_count(),
        "isa_flags": sorted(flag for flag in flags if flag.startswith(ISA_FLAG_PREFIXES)),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "kernels": kernels,
        "allocator": allocator(),
    }


def _glibc() -> bool:
    try:
        return os.confstr("CS_GNU_LIBC_VERSION").startswith("glibc")
    except (ValueError, OSError):  # no such name: not glibc
        return False


# The /proc/cpuinfo flags that decide which kernels torch and oneDNN run: vector widths, FMA, and the
# bf16, fp16 and matrix units.
ISA_FLAG_PREFIXES = ("sse4", "avx", "fma", "f16c", "amx")


# Mesa's software rasteriser (llvmpipe, behind both EGL and OSMesa here) gives every context one thread per
# core and splits each frame's tiles between them. A 128-pixel depth frame is too small to pay for the
# hand-off, least of all with the other core busy with another run. With LP_NUM_THREADS=0 (no rasteriser
# threads) Hammer's depth frame took 7.1 ms instead of 13.8 and its whole point-cloud observation 10.3
# instead of 15.8 (1.5x), every observation's bytes the same (`bench render`, 3 rounds of 150, beside two
# training runs on the 2 cores; Box Close, Bin Picking and Reach kept their bytes too).
RASTERISER_THREADS = "0"


def rasterise_in_calling_thread() -> None:
    """Make llvmpipe rasterise in the thread that renders, unless LP_NUM_THREADS is set already (the user's
    choice). Mesa reads it when the first GL context is made, so this comes before any."""
    os.environ.setdefault("LP_NUM_THREADS", RASTERISER_THREADS)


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
        # Without its library, MuJoCo's import fails deep in PyOpenGL, with a traceback of 50-odd lines.
        library = GL_LIBRARIES.get(chosen)
        if library and ctypes.util.find_library(library[0]) is None:
            raise SystemExit(
                f"error: MUJOCO_GL={chosen}: this machine has no lib{library[0]} (Debian: apt install {library[1]}); "
                "install it, or unset MUJOCO_GL to take the backend that works"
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
