"""Dense Policy (Su et al., ICCV 2025) and the baselines it is compared against, behind one policy interface.

Importing the package changes nothing global (environment, GL, plotting backend, threads): entry
points do that through `densepolicy.runtime.setup`.
"""

from .config import METHODS, MODALITIES, PolicyConfig

__all__ = ["METHODS", "MODALITIES", "Policy", "PolicyConfig", "load_policy"]


def __getattr__(name: str):
    # torch loads on first use, not on `import densepolicy`: the notebooks and the settings import
    # the package without needing a model.
    if name in ("Policy", "load_policy"):
        from . import policy

        return getattr(policy, name)
    raise AttributeError(f"module 'densepolicy' has no attribute {name!r}")
