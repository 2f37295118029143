"""The heads the `latency` stage can time: the entries of the paper's inference figure, then every other
registered method at its defaults. Torch-free, so that settings check `latency.heads` up front."""

from __future__ import annotations

from dataclasses import dataclass

from ..config import METHOD_SPECS
from ..fields import fail


@dataclass(frozen=True)
class TimedHead:
    name: str
    method: str
    head: dict
    uses_proprio: bool = True
    times_training: bool = True  # False where another entry trains the same network


HEADS = (
    TimedHead("dense", "dense", {"expansion": "paper"}),
    # Diffusion is conditioned on the observation token alone, as the paper's 19.58M implies.
    TimedHead("dp_small_10", "diffusion", {"down_dims": (256, 512), "inference_steps": 10}, uses_proprio=False),
    TimedHead(
        "dp_small_20",
        "diffusion",
        {"down_dims": (256, 512), "inference_steps": 20},
        uses_proprio=False,
        times_training=False,
    ),
    TimedHead("dp3_10", "diffusion", {"down_dims": (512, 1024, 2048), "inference_steps": 10}, uses_proprio=False),
    TimedHead("act", "act", {}),
    TimedHead("next_token", "next_token", {}),
    TimedHead("next_chunk", "next_chunk", {"chunk_size": 2}),
)

# The heads the paper's ratios compare; every profile run includes them.
RATIO_HEADS = ("dense", "dp_small_20", "act", "next_token")


def timed_heads() -> dict[str, TimedHead]:
    """The paper's figure's entries, then every other registered method at its defaults."""
    entries = {spec.name: spec for spec in HEADS}
    return entries | {method: TimedHead(method, method, {}) for method in METHOD_SPECS if method not in entries}


def selected_heads(names) -> list[TimedHead]:
    known = timed_heads()
    unknown = [name for name in names if name not in known]
    if unknown:
        fail("latency.heads", f"unknown head {unknown[0]!r}; expected some of {', '.join(known)}")
    missing = [name for name in RATIO_HEADS if name not in names]
    if missing:
        fail("latency.heads", f"{missing[0]!r} is needed for the paper's ratios; keep {', '.join(RATIO_HEADS)}")
    return [spec for name, spec in known.items() if name in names]


__all__ = ["HEADS", "RATIO_HEADS", "TimedHead", "timed_heads", "selected_heads"]
