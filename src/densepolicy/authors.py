"""The settings the authors state for simulation, each with where it comes from.

The paper profile (params-paper.yaml) must hold every value here (tests/params/test_params.py), and the
README's table of them is generated from this list (`python -m densepolicy.authors`). The recipe rows
say which training each Dense variant gets in simulation: DP3's workspace (the authors' statement) for
`dense-pointcloud` and the rest of the Dense family, their real-robot code's for `dense_real_robot`.
"""

from __future__ import annotations

ISSUES = "the authors' answers, DensePolicy GitHub issues #1 and #2"
DP3 = "DP3's dp3.yaml (YanjieZe/3D-Diffusion-Policy)"
RUNNER = "DP3's runner executes action_pred[:, To-1 : To-1+Ta]: with T = 4, n_action_steps 4 executes 3"
WRAPPER = "DP3's MetaWorld wrapper (diffusion_policy_3d/env/metaworld/metaworld_wrapper.py)"
DP3_DEMOS = (
    "DP3's MetaWorld demo script (third_party/Metaworld/gen_demonstration_expert.py): an episode runs until its "
    "wrapper's done at episode_length, and is kept if ep_success_times >= 5"
)
TASK_YAML = "DP3's MetaWorld task yamls (config/task/metaworld_*.yaml): shape_meta"
ACT = "the ACT paper (Zhao et al. 2023), its hyperparameter table"
BERT = "BertConfig(hidden_size=256, num_attention_heads=8, intermediate_size=1024, num_hidden_layers=4)"
# Dense in simulation trains as DP3's workspace trains DP3 (its `optimizer:` and `training:` sections).
IN_DP3 = (
    "the authors: simulation 'built on top of the DP3 implementation to ensure a fair comparison' (DensePolicy "
    f"issue #3), 'the same configuration in simulation as used in DP3' (issue #2), so {DP3}"
)
PUBLIC_CODE = "the authors' public code, real-robot only (Selen-Suyue/DensePolicy)"
MASK = (
    "the paper, section 3.2 (masks the end-effector pose in training); the authors' public code: "
    "random_mask_qpos(mask_ratio=0.3) in policy/dense_policy.py, which also runs at inference (not taken: the paper "
    "says training)"
)

# (key path in params-paper.yaml, value, source)
SETTINGS: tuple[tuple[str, object, str], ...] = (
    ("policy.horizon", 4, f"{ISSUES}; {DP3}"),
    ("policy.n_obs_steps", 2, f"{ISSUES}; {DP3}"),
    ("policy.n_action_steps", 3, RUNNER),
    ("policy.d_model", 256, f"{ISSUES}: {BERT}"),
    ("policy.condition", "flattened", f"{ISSUES}: DP3's 128-d per-step feature flattened over To, (B, 1, 256)"),
    ("policy.proprio_hidden", [64, 64], f"{DP3}: state_mlp_size (64, 64)"),
    ("train.epochs", 3000, f"{ISSUES}; {DP3}: num_epochs 3000"),
    ("train.batch_size", 128, f"{ISSUES}; {DP3}"),
    ("train.eval_every", 200, f"{DP3}: rollout_every 200"),
    ("train.seeds", [0, 1, 2], "the paper, Table 1: seeds 0, 1, 2"),
    ("evaluate.episodes", 20, "the paper, section 4.1 (DP3's protocol: 20 episodes per test point)"),
    ("evaluate.episode_length", 200, f"{DP3}: max_steps 200"),
    ("demos.n_demos", 10, "the paper, section 4.1: 10 demonstrations per task"),
    ("demos.episode_length", 200, f"{WRAPPER}: episode_length 200"),
    ("demos.stop_at_success", False, DP3_DEMOS),
    ("demos.success_steps", 5, DP3_DEMOS),
    ("demos.camera", "corner2", f"{WRAPPER}: cam_names ['corner2']"),
    ("demos.camera_pos", [0.6, 0.295, 0.8], f"{WRAPPER}: cam_pos[2] = [0.6, 0.295, 0.8]"),
    ("demos.depth_clip", [0.1, 1.5], f"{WRAPPER}: vis.map znear 0.1, zfar 1.5"),
    ("demos.depth_size", 128, f"{WRAPPER}: image_size 128"),
    ("demos.cloud_frame", "camera", "DP3's PointCloudGenerator: the extrinsics of camera 0, identity at the origin"),
    ("demos.cloud_rotation", [61.4, -7.0, 0.0], f"{WRAPPER}: pc_transform Rx(61.4) . Ry(-7), p @ R.T"),
    ("demos.pixel_centres", False, "DP3's PointCloudGenerator: Open3D's pinhole, pixel (u, v) at u, v, centre W / 2"),
    ("demos.crop_box", [[-0.5, -1.5, -0.795], [1.0, -0.4, 100.0]], f"{WRAPPER}: TASK_BOUDNS default"),
    ("demos.n_points", 512, f"{TASK_YAML} point_cloud [512, 3] (its demo script's default: 1024)"),
    ("demos.proprio", "hand_fingers", f"{WRAPPER}: get_robot_state, hand + 2 finger xyz; {TASK_YAML} agent_pos [9]"),
    ("variants.dense-pointcloud.head.n_layers", 4, BERT),
    ("variants.dense-pointcloud.head.n_heads", 8, BERT),
    ("variants.dense-pointcloud.head.ffn_dim", 1024, BERT),
    ("variants.dense-pointcloud.encoder.point_dims", [64, 128, 256], f"{DP3}: the DP3 encoder, 64-128-256"),
    ("variants.dense-pointcloud.encoder.out_dim", 64, f"{DP3}: encoder_output_dim 64"),
    ("variants.diffusion-pointcloud.head.down_dims", [512, 1024, 2048], f"{DP3}: down_dims"),
    ("variants.diffusion-pointcloud.head.kernel_size", 5, f"{DP3}: kernel_size 5"),
    ("variants.diffusion-pointcloud.head.n_groups", 8, f"{DP3}: n_groups 8"),
    ("variants.diffusion-pointcloud.head.step_embed_dim", 128, f"{DP3}: diffusion_step_embed_dim 128"),
    ("variants.diffusion-pointcloud.head.train_steps", 100, f"{DP3}: num_train_timesteps 100"),
    ("variants.diffusion-pointcloud.head.inference_steps", 10, f"{DP3}: num_inference_steps 10"),
    ("variants.diffusion-pointcloud.head.prediction_type", "sample", f"{DP3}: prediction_type sample"),
    ("variants.diffusion-pointcloud.head.beta_schedule", "squaredcos_cap_v2", f"{DP3}: beta_schedule"),
    ("variants.diffusion-pointcloud.optim.lr", 1e-4, f"{DP3}: AdamW lr 1e-4"),
    ("variants.diffusion-pointcloud.optim.betas", [0.95, 0.999], f"{DP3}: betas (0.95, 0.999)"),
    ("variants.diffusion-pointcloud.optim.weight_decay", 1e-6, f"{DP3}: weight_decay 1e-6"),
    ("variants.diffusion-pointcloud.optim.warmup_steps", 500, f"{DP3}: lr_warmup_steps 500, cosine"),
    ("variants.diffusion-pointcloud.optim.ema", True, f"{DP3}: use_ema (power 0.75, max 0.9999: train.py)"),
    ("variants.diffusion-pointcloud.encoder.out_dim", 64, f"{DP3}: encoder_output_dim 64"),
    ("policy.proprio_mask_prob", 0.0, f"{IN_DP3}: DP3's encoder (DP3Encoder) masks nothing"),
    ("variants.dense-pointcloud.optim.lr", 1e-4, f"{IN_DP3}: AdamW lr 1e-4"),
    ("variants.dense-pointcloud.optim.betas", [0.95, 0.999], f"{IN_DP3}: betas (0.95, 0.999)"),
    ("variants.dense-pointcloud.optim.weight_decay", 1e-6, f"{IN_DP3}: weight_decay 1e-6"),
    ("variants.dense-pointcloud.optim.warmup_steps", 500, f"{IN_DP3}: lr_warmup_steps 500, cosine"),
    ("variants.dense-pointcloud.optim.ema", True, f"{IN_DP3}: use_ema, the EMA model rolled out"),
    ("variants.dense_real_robot-pointcloud.optim.lr", 3e-4, f"{PUBLIC_CODE}: train.py, lr 3e-4"),
    ("variants.dense_real_robot-pointcloud.optim.warmup_steps", 2000, f"{PUBLIC_CODE}: train.py, 2000 warm-up steps"),
    ("variants.dense_real_robot-pointcloud.optim.ema", False, f"{PUBLIC_CODE}: train.py, no EMA"),
    ("variants.dense_real_robot-pointcloud.policy.proprio_mask_prob", 0.3, MASK),
    ("variants.act-image.policy.horizon", 100, f"{ACT}: chunk size 100"),
    ("variants.act-image.policy.n_obs_steps", 1, f"{ACT}: the current observation"),
    ("variants.act-image.policy.d_model", 512, f"{ACT}: hidden dimension 512"),
    ("variants.act-image.head.n_encoder_layers", 4, f"{ACT}: 4 encoder layers"),
    ("variants.act-image.head.n_decoder_layers", 1, f"{ACT}: 7 decoder layers, of which its code uses the first"),
    ("variants.act-image.head.n_heads", 8, f"{ACT}: 8 heads"),
    ("variants.act-image.head.ffn_dim", 3200, f"{ACT}: feedforward dimension 3200"),
    ("variants.act-image.head.latent_dim", 32, f"{ACT}: latent 32"),
    ("variants.act-image.head.kl_weight", 10.0, f"{ACT}: beta 10"),
    ("variants.act-image.optim.lr", 1e-5, f"{ACT}: learning rate 1e-5"),
)  # fmt: skip


def lookup(params: dict, path: str):
    """The value at a dotted key path (variant names contain dashes, never dots)."""
    value = params
    for key in path.split("."):
        value = value[key]
    return value


def markdown() -> str:
    lines = ["| params-paper.yaml | value | source |", "|---|---|---|"]
    lines += [f"| `{path}` | `{value}` | {source} |" for path, value, source in SETTINGS]
    return "\n".join(lines)


if __name__ == "__main__":
    print(markdown())
