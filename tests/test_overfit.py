"""Every head on every modality memorises a tiny synthetic dataset: the training loss falls >= 100x."""

import pytest
import torch

from densepolicy import METHODS, MODALITIES

from conftest import fitted_policy, tiny_batch, tiny_config

pytestmark = pytest.mark.slow  # `make test-fast` leaves it out: minutes of CPU or many processes


# (steps, peak learning rate). Dense applies its shared encoder once per level, a deeper post-LN
# network than the one-pass heads, whose BERT-scale (0.02) position embeddings must grow before
# copies of a keyframe can be told apart; ACT's decoder must first learn to ignore the sampled
# latent. Both need more steps to memorise.
BUDGET = {"dense": (800, 2e-3), "act": (800, 3e-3)}
DEFAULT_BUDGET = (300, 1e-3)
# The fit is measured on what each head regresses: ACT's KL term alone would fall 100x for free,
# so its reconstruction term is the one checked.
FIT_LOG = {"act": "l1"}


def train(policy, batch, steps, lr):
    opt = torch.optim.AdamW(policy.parameters(), lr=lr, weight_decay=0.0, fused=True)
    schedule = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=steps, pct_start=0.1)
    history = []
    for _ in range(steps):
        loss, logs = policy.compute_loss(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        schedule.step()
        history.append(logs.get(FIT_LOG.get(policy.config.method, ""), loss).item())
    return history


# Every head on state, and every other encoder under Dense: an encoder is the same module under every
# head, so the full 5 x 3 grid repeated the ResNet18 cases (2 minutes each on a loaded 2-core machine)
# without covering more code.
CASES = [(method, "state") for method in METHODS] + [("dense", m) for m in MODALITIES if m != "state"]


@pytest.mark.parametrize(("method", "modality"), CASES)
def test_training_loss_falls_100x_on_a_tiny_dataset(method, modality):
    # DP3's sample prediction; the epsilon objective's floor is the test below.
    head = {"prediction_type": "sample"} if method == "diffusion" else None
    config = tiny_config(method, modality, head=head, proprio_mask_prob=0.0)
    # ResNet18 dominates the cost: two samples keep the image cases within seconds.
    batch = tiny_batch(config, batch_size=2 if modality == "image" else 4)
    policy = fitted_policy(config, batch)
    history = train(policy, batch, *BUDGET.get(method, DEFAULT_BUDGET))
    start, end = sum(history[:5]) / 5, sum(history[-10:]) / 10
    assert end < start / 100, f"loss {start:.4g} -> {end:.4g}"


def test_epsilon_diffusion_denoises_to_the_memorised_actions():
    """Noise prediction has an irreducible training loss at small noise levels; check its samples instead."""
    config = tiny_config("diffusion", "state", head={"prediction_type": "epsilon"})
    batch = tiny_batch(config)
    policy = fitted_policy(config, batch)
    before = (policy.eval().predict_action(batch["obs"])["action_pred"] - batch["action"]).abs().mean()
    train(policy.train(), batch, 600, 1e-3)
    after = (policy.eval().predict_action(batch["obs"])["action_pred"] - batch["action"]).abs().mean()
    assert after < before / 4, f"sample error {before:.3g} -> {after:.3g}"
