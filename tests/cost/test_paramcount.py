"""Parameter counts in the paper's profiling configuration, and the README table generated from them."""

from pathlib import Path

from densepolicy import Policy
from densepolicy.cost.paramcount import bert_equivalent, head_parameters, profiling_config

README = Path(__file__).resolve().parents[2] / "README.md"


def test_dense_as_a_bert_model_has_the_papers_28_77M():
    dense = Policy(profiling_config("dense"))
    total = head_parameters(dense) + sum(bert_equivalent(dense).values())
    assert round(total / 1e6, 2) == 28.77
    assert round((total - 15_627_264 - 262_656) / 1e6, 2) == 12.88  # the part that does work


def test_small_unet_on_the_observation_feature_has_the_papers_19_58M():
    diffusion = Policy(profiling_config("diffusion", {"down_dims": (256, 512)}, uses_proprio=False))
    assert round(head_parameters(diffusion) / 1e6, 2) == 19.58


def test_the_dense_head_is_smaller_than_act():
    dense, act = (head_parameters(Policy(profiling_config(m))) for m in ("dense", "act"))
    assert dense < act / 2
