"""Action heads. Each maps condition tokens (B, Nc, d_model) to normalized actions (B, T, Da) and has
`compute_loss(cond, action) -> (loss, logs)` and `sample(cond, generators=None) -> action`; a head that draws
noise to sample draws row i's from generators[i] when given, so that each evaluation episode of a batch
is reproducible on its own.

Which class serves which method is `config.METHOD_SPECS[method].module`.
"""

from torch import nn

from ..config import METHOD_SPECS, PolicyConfig
from ..fields import resolve


def build_head(config: PolicyConfig) -> nn.Module:
    return resolve(METHOD_SPECS[config.method].module)(config)
