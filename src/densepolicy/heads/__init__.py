"""Action heads. Each maps condition tokens (B, Nc, d_model) to normalized actions (B, T, Da) and has
`compute_loss(cond, action) -> (loss, logs)` and `sample(cond) -> action`.

Which class serves which method is `config.METHOD_SPECS[method].module`.
"""

import importlib

from torch import nn

from ..config import METHOD_SPECS, PolicyConfig


def build_head(config: PolicyConfig) -> nn.Module:
    module, name = METHOD_SPECS[config.method].module.split(":")
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)(config)
