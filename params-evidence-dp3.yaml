# yaml-language-server: $schema=params.schema.json
# The DP3 capacity check of the evidence profile (`make repro PROFILE=evidence-dp3`, issue 43): is DP3-small a
# fair stand-in for DP3? On Hammer, at the evidence budget and recipe (DP3's workspace, 400 epochs, top-5 of 10
# test points), DP3's own lighter configuration and DP3 at full width, set against evidence's DP3-small seeds:
#
#   .venv/bin/python -m densepolicy.comparison --params params-evidence-dp3.yaml --against params-evidence.yaml \
#       --pair simple_dp3-pointcloud=diffusion-pointcloud --pair dp3-pointcloud=diffusion-pointcloud
#
# All three compute with the fast kernels (the UNet's convolutions as GEMMs, issue 42), which evidence's runs did
# not: its DP3-small seed 0 again under `fast` shows what the kernels alone do to a run's success.
extends: params-evidence.yaml
scale: evidence-dp3

demos:
  tasks: [hammer-v3]

variants:
  # DP3's Simple DP3 (its simple_dp3.yaml: UNet 128-256-384, kernel 5, 8 groups, step embedding 128, the same
  # point encoder): here with evidence's two-layer point encoder, as DP3-small has, so only the UNet differs.
  simple_dp3-pointcloud:
    method: diffusion
    modality: pointcloud
    head: {down_dims: [128, 256, 384], kernel_size: 5, n_groups: 8, step_embed_dim: 128, train_steps: 100, inference_steps: 10, prediction_type: sample, beta_schedule: squaredcos_cap_v2}
    encoder: {point_dims: [64, 128], out_dim: 64}
    optim: {lr: 1.0e-4, betas: [0.95, 0.999], weight_decay: 1.0e-6, warmup_steps: 500, ema: true}
  # DP3 as published (dp3.yaml): UNet 512-1024-2048 and the three-layer point encoder 64-128-256.
  dp3-pointcloud:
    method: diffusion
    modality: pointcloud
    head: {down_dims: [512, 1024, 2048], kernel_size: 5, n_groups: 8, step_embed_dim: 128, train_steps: 100, inference_steps: 10, prediction_type: sample, beta_schedule: squaredcos_cap_v2}
    encoder: {point_dims: [64, 128, 256], out_dim: 64}
    optim: {lr: 1.0e-4, betas: [0.95, 0.999], weight_decay: 1.0e-6, warmup_steps: 500, ema: true}

train:
  # DP3-small first (the kernels check, one seed is enough: its seeds 1 and 2 stay "not yet"), then Simple DP3,
  # then DP3 (about 5 CPU-hours a run under `fast`).
  variants: [diffusion-pointcloud, simple_dp3-pointcloud, dp3-pointcloud]
  tasks: [hammer-v3]
  kernels: fast
  extra_variants: []
  extra_tasks: []
