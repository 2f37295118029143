"""The small MLP builder the encoders share."""

from torch import nn


def mlp(dims, layer_norm: bool = False, last_activation: bool = True) -> nn.Sequential:
    """Linear layers through `dims`, each followed by [LayerNorm] + ReLU (the last one optionally bare)."""
    layers = []
    for i, (d_in, d_out) in enumerate(zip(dims[:-1], dims[1:])):
        layers.append(nn.Linear(d_in, d_out))
        if last_activation or i < len(dims) - 2:
            layers += [nn.LayerNorm(d_out)] if layer_norm else []
            # In place: no new activation tensor, which for the point encoder's (B, To, 512, 128) is 33.5 MB
            # a layer (1.06-1.09x a training step on one thread, the same bits: issue 42).
            layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)
