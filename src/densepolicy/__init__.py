"""Dense Policy (Su et al., ICCV 2025) and the baselines it is compared against, behind one policy interface."""

import os

# OpenMP threads that spin while waiting turn a busy 2-core machine into a 20x slowdown (measured:
# 0.39 s -> 7.3 s per training step with 2 threads beside another job); sleeping waiters cost
# nothing measurable when the machine is idle. Read when torch loads its OpenMP runtime, so it
# must be set before torch is imported.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from .config import METHODS, MODALITIES, PolicyConfig

__all__ = ["METHODS", "MODALITIES", "Policy", "PolicyConfig", "load_policy"]


def __getattr__(name: str):
    # torch loads on first use, not on `import densepolicy`: the notebooks and the GL probe of
    # `densepolicy.envs` import the package without needing a model.
    if name in ("Policy", "load_policy"):
        from . import policy

        return getattr(policy, name)
    raise AttributeError(f"module 'densepolicy' has no attribute {name!r}")
