"""ACT action head (Zhao et al., 2023): a conditional VAE over action chunks with a DETR-style decoder.

Training: a CVAE encoder reads [CLS; proprio; actions] and gives the posterior over a 32-d latent
z; a transformer encoder reads [z; proprio; observation] tokens; T learned queries decode the
whole chunk in one pass. Loss = L1 reconstruction + kl_weight * KL(q(z) || N(0, I)).
Inference: z = 0 (the prior's mean), one encoder and one decoder pass.

Positions are learned embeddings added once at the input, rather than re-added at every layer
as DETR does; the layers are post-LN with ReLU as in ACT.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from ..config import ACTConfig, PolicyConfig
from .transformer import LAYER_NORM_EPS, Stack


class ACTHead(nn.Module):
    """cond (B, Nc, d) + proprio tokens -> normalized actions (B, T, Da) in one decoder pass."""

    def __init__(self, config: PolicyConfig):
        super().__init__()
        cfg: ACTConfig = config.head
        d, self.latent_dim, self.kl_weight = config.d_model, cfg.latent_dim, cfg.kl_weight
        self.n_proprio = config.n_proprio_tokens
        layer = (d, cfg.n_heads, cfg.ffn_dim, cfg.dropout)
        # CVAE encoder (training only)
        self.cls = nn.Parameter(torch.zeros(1, 1, d))
        self.action_in = nn.Linear(config.action_dim, d)
        self.vae_position = nn.Parameter(torch.zeros(1 + self.n_proprio + config.horizon, d))
        self.vae_encoder = Stack(cfg.n_vae_layers, *layer, activation="relu")
        self.to_latent = nn.Linear(d, 2 * cfg.latent_dim)
        # Observation encoder and action decoder
        self.latent_out = nn.Linear(cfg.latent_dim, d)
        self.memory_position = nn.Parameter(torch.zeros(1 + config.n_cond_tokens, d))
        self.encoder = Stack(cfg.n_encoder_layers, *layer, activation="relu")
        self.queries = nn.Parameter(torch.zeros(config.horizon, d))
        self.decoder = Stack(cfg.n_decoder_layers, *layer, activation="relu", cross_attention=True)
        self.decoder_norm = nn.LayerNorm(d, eps=LAYER_NORM_EPS)
        self.to_action = nn.Linear(d, config.action_dim)
        for p in self.parameters():
            if p.dim() > 1:
                nn.init.xavier_uniform_(p)  # DETR's initialization

    def _proprio(self, cond: torch.Tensor) -> torch.Tensor:
        return cond[:, cond.shape[1] - self.n_proprio :]

    def _decode(self, cond: torch.Tensor, latent: torch.Tensor) -> torch.Tensor:
        memory = torch.cat([self.latent_out(latent)[:, None], cond], 1) + self.memory_position
        memory = self.encoder(memory)
        queries = self.queries.expand(cond.shape[0], -1, -1)
        return self.to_action(self.decoder_norm(self.decoder(queries, memory=memory)))

    def compute_loss(self, cond, action):
        tokens = torch.cat([self.cls.expand(action.shape[0], -1, -1), self._proprio(cond), self.action_in(action)], 1)
        mu, logvar = self.to_latent(self.vae_encoder(tokens + self.vae_position)[:, 0]).chunk(2, -1)
        latent = mu + torch.randn_like(mu) * (0.5 * logvar).exp()
        l1 = F.l1_loss(self._decode(cond, latent), action)
        kl = (-0.5 * (1 + logvar - mu.pow(2) - logvar.exp())).sum(-1).mean()
        return l1 + self.kl_weight * kl, {"l1": l1.detach(), "kl": kl.detach()}

    def sample(self, cond, generators=None):  # the prior mean: no noise to draw
        return self._decode(cond, cond.new_zeros(cond.shape[0], self.latent_dim))
