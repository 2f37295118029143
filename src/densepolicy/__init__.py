"""Dense Policy (Su et al., ICCV 2025) and the baselines it is compared against, behind one policy interface."""

from .config import METHODS, MODALITIES, PolicyConfig
from .policy import Policy, load_policy

__all__ = ["METHODS", "MODALITIES", "Policy", "PolicyConfig", "load_policy"]
