"""The experts' settings, apart from their simulators so that params.yaml is checked without MuJoCo."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..fields import at_least, positive


@dataclass(frozen=True)
class MPPIConfig:
    samples: int = field(default=40, metadata=at_least(1))
    """Rollouts per planning step (the first one is always the unperturbed plan)."""
    horizon: int = field(default=30, metadata=at_least(1))
    """Plan length in environment steps."""
    knot_every: int = field(default=6, metadata=at_least(1))
    """Environment steps between two noise knots."""
    noise: float = field(default=0.3, metadata=positive())
    """Standard deviation of a knot's perturbation, in normalised action units."""
    temperature: float = field(default=0.1, metadata=positive())
    """Softmax temperature on costs rescaled so that the batch's best is 0 and its median 1."""
    threads: int = field(default=1, metadata=at_least(1))
    """Threads mujoco.rollout spreads the samples over."""


@dataclass(frozen=True)
class AdroitExpertSettings:
    """params.yaml `adroit.<task>.expert`."""

    planner: MPPIConfig
    """MPPI's settings."""
    approach_steps: int = field(default=35, metadata=at_least(1))
    """Door: environment steps of servoing to the inverse-kinematics pre-grasp before MPPI takes over."""
    palm_offset: tuple[float, float, float] = (0.0, -0.04, 0.0)
    """Door: pre-grasp palm position relative to the handle (m)."""
