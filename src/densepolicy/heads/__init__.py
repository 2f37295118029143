"""Action heads. Each maps condition tokens (B, Nc, d_model) to normalized actions (B, T, Da) and has
`compute_loss(cond, action) -> (loss, logs)` and `sample(cond) -> action`."""

from .act import ACTHead
from .autoregressive import AutoregressiveHead
from .dense import DenseHead
from .diffusion import DiffusionHead

HEADS = {
    "dense": DenseHead,
    "diffusion": DiffusionHead,
    "act": ACTHead,
    "next_token": AutoregressiveHead,
    "next_chunk": AutoregressiveHead,
}
