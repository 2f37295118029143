# yaml-language-server: $schema=params.schema.json
# The quick profile (the default `make repro`, minutes on 2 cores): one comparison that learns, Dense
# against Diffusion Policy on Hammer's low-dimensional state for 100 epochs, and every other variant (3-D,
# 2-D, ACT, the ablation) as a 2-epoch smoke run beside it. params-cpu.yaml is the CPU evidence.
demos:
  # Hammer only (the paper's seven MetaWorld tasks: params-paper.yaml); 10 demos in about 25 s.
  tasks: [hammer-v3]
  n_demos: 10
  max_attempts: 50
  episode_length: 200
  # A demo ends at its first success (params-paper.yaml: DP3's full 200 steps, 5 of them in success).
  stop_at_success: true
  success_steps: 1
  seed: 0
  camera: corner2
  # The model's own corner2 pose and clipping planes (params-paper.yaml: DP3's).
  camera_pos: null
  depth_clip: null
  image_size: 48
  depth_size: 128
  n_points: 512
  # World-frame workspace (metres): objects, gripper and arm above the table top (z = 0). With the
  # table in, its surface takes most of the 512 points and a 4 cm object gets one or two.
  cloud_frame: world
  cloud_rotation: [0.0, 0.0, 0.0]
  pixel_centres: true
  crop_box: [[-0.6, 0.2, 0.005], [0.6, 1.0, 0.6]]
  # agent_pos: null is each suite's first form, for MetaWorld hand_gripper (hand xyz + gripper opening,
  # 4-d); hand_fingers is DP3's hand + right and left finger xyz (9-d). The adroit section inherits it.
  proprio: null

# Adroit Door and Pen (gymnasium-robotics) in DP3's setting. Their demos come from the planning experts
# in densepolicy/experts (inverse kinematics + MPPI on the simulator's state), not from the paper's VRL3
# agents, whose checkpoints are downloads. Keys here and under each task override `demos` for them.
adroit:
  # None in this profile: the planner's Door demos take about 15 minutes (params-cpu.yaml trains on Door).
  tasks: []
  # DP3: 200-step episodes scored at the last step (`evaluate.episode_length` leaves them alone),
  # 84 x 84 depth frames.
  episode_length: 200
  depth_size: 84
  max_attempts: 30
  # Our world-frame clouds from the model's cameras, whatever `demos` says for MetaWorld (DP3's Adroit
  # transform is not replicated), and Adroit's only agent_pos, the hand's joint angles (hand_joints).
  cloud_frame: world
  cloud_rotation: [0.0, 0.0, 0.0]
  pixel_centres: true
  camera_pos: null
  depth_clip: null
  proprio: null
  # planner: MPPI rollouts per step, horizon and knot spacing in env steps, knot noise (normalised
  # actions), softmax temperature (costs scaled best = 0, median = 1), mujoco.rollout threads.
  adroit-door:
    camera: top
    crop_box: [[-0.6, -0.7, 0.005], [0.6, 0.7, 1.0]]
    # approach_steps of servoing to the inverse-kinematics pre-grasp (palm at handle + palm_offset, m).
    expert: {approach_steps: 35, palm_offset: [0.0, -0.04, 0.0], planner: {samples: 40, horizon: 30, knot_every: 6, noise: 0.3, temperature: 0.3, threads: 1}}
  adroit-pen:
    # The Pen planner succeeds on about 4 in 10 starts (Door: nearly all), so it gets more attempts.
    max_attempts: 40
    camera: vil_camera
    crop_box: [[-0.4, -0.6, 0.005], [0.4, 0.2, 0.6]]
    expert: {planner: {samples: 40, horizon: 30, knot_every: 6, noise: 0.3, temperature: 0.3, threads: 1}}

latency:
  # Heads to time. The DP3-size UNet (266M parameters, about 4 s a call on 1 CPU thread) alone would take
  # 13 minutes of the CPU profile's budget, so only the paper profile times it.
  heads: [dense, dp_small_10, dp_small_20, act, next_token, next_chunk]
  # Inference latency: untimed warm-up calls, then timed repeats at T = 16 (median and p90).
  repeats: 50
  warmup: 10
  # Horizon sweep (paper Figure 2b), per horizon: fewer, as DP3-size sampling takes seconds on a CPU.
  sweep_repeats: 3
  sweep_warmup: 1
  horizons: [4, 8, 16, 32, 64, 128]
  # Training cost: batch size and timed steps per head.
  train_batch: 64
  train_steps: 2
  # Intra-op threads; null: torch's default (one per core). On a CPU shared with other jobs use 1: there
  # each pass waits for every thread, and one descheduled thread stalls it (measured: Dense 1354 ms at
  # 2 threads against 42 ms at 1, at load average 3.6 on 2 cores). Batch-1 passes are memory-bound anyway.
  threads: 1

# Which profile these settings are: `quick` (this file, the default, minutes on 2 cores), `cpu`
# (params-cpu.yaml, the CPU evidence) or `paper` (params-paper.yaml, the paper's protocol). It names the
# folders of the profile's files (data/quick/, runs/quick/, results/quick/); every result file records it.
scale: quick

# PolicyConfig fields shared by every run (T = horizon, To = n_obs_steps, Ta = n_action_steps).
policy:
  horizon: 16
  n_obs_steps: 2
  n_action_steps: 8
  d_model: 128
  # per_step: one d_model token per step and key; the paper profile's `flattened` is the authors' one token.
  condition: per_step
  proprio_hidden: [64, 64]

# Settings each variant below refers to by YAML anchor (*name); edit them here.
heads:
  dense: &dense_head {n_layers: 2, n_heads: 4, ffn_dim: 512, dropout: 0.1, expansion: paper, conditioning: concat}
  autoregressive: &autoregressive_head {n_layers: 2, n_heads: 4, ffn_dim: 512, dropout: 0.1}
  # DP3's noise setting (prediction_type sample, squaredcos_cap_v2). Measured on Hammer's state, seed 0, 100
  # epochs: 45/95/90/95% at epochs 25-100; with epsilon prediction, 0% at every test point.
  diffusion: &diffusion_head {down_dims: [64, 128], step_embed_dim: 64, train_steps: 100, inference_steps: 10, prediction_type: sample, beta_schedule: squaredcos_cap_v2}
  act: &act_head {n_encoder_layers: 2, n_decoder_layers: 1, n_vae_layers: 2, n_heads: 4, ffn_dim: 512, latent_dim: 32, kl_weight: 10.0}
encoders:
  image: &image_encoder {cameras: [image], crop_size: 44}
  pointcloud: &pointcloud_encoder {point_dims: [32, 64, 128], out_dim: 64}
  state: &state_encoder {hidden: [256, 256]}
# AdamW; cosine schedule after `warmup_steps` of linear warm-up; `ema`: evaluate EMA weights.
optimizers:
  dense: &dense_optim {lr: 3.0e-4, betas: [0.95, 0.999], weight_decay: 1.0e-6, warmup_steps: 50, ema: false}
  diffusion: &diffusion_optim {lr: 1.0e-4, betas: [0.95, 0.999], weight_decay: 1.0e-6, warmup_steps: 50, ema: true}
  act: &act_optim {lr: 1.0e-5, betas: [0.9, 0.999], weight_decay: 1.0e-4, warmup_steps: 0, ema: false}

# A variant = method x modality with its head, encoder and optimizer; runs are variant x task x seed.
variants:
  dense-pointcloud: {method: dense, modality: pointcloud, head: *dense_head, encoder: *pointcloud_encoder, optim: *dense_optim}
  diffusion-pointcloud: {method: diffusion, modality: pointcloud, head: *diffusion_head, encoder: *pointcloud_encoder, optim: *diffusion_optim}
  dense-image: {method: dense, modality: image, head: *dense_head, encoder: *image_encoder, optim: *dense_optim}
  diffusion-image: {method: diffusion, modality: image, head: *diffusion_head, encoder: *image_encoder, optim: *diffusion_optim}
  act-image: {method: act, modality: image, head: *act_head, encoder: *image_encoder, optim: *act_optim}
  dense-state: {method: dense, modality: state, head: *dense_head, encoder: *state_encoder, optim: *dense_optim}
  diffusion-state: {method: diffusion, modality: state, head: *diffusion_head, encoder: *state_encoder, optim: *diffusion_optim}
  # The paper's ablation (section 4.3): generation order, on the Dense encoder's width and depth.
  next_token-pointcloud: {method: next_token, modality: pointcloud, head: *autoregressive_head, encoder: *pointcloud_encoder, optim: *dense_optim}
  next_chunk-pointcloud: {method: next_chunk, modality: pointcloud, head: {<<: *autoregressive_head, chunk_size: 2}, encoder: *pointcloud_encoder, optim: *dense_optim}
  # Beyond the paper: the expansion rule and the conditioning of the Dense head.
  dense_linear-pointcloud: {method: dense, modality: pointcloud, head: {<<: *dense_head, expansion: linear}, encoder: *pointcloud_encoder, optim: *dense_optim}
  dense_cross-pointcloud: {method: dense, modality: pointcloud, head: {<<: *dense_head, conditioning: cross}, encoder: *pointcloud_encoder, optim: *dense_optim}
  # The condition form: the authors' one flattened token (To x (64 + 64) = 256, projected to d_model 128) instead of per-step tokens.
  dense_flattened-pointcloud: {method: dense, modality: pointcloud, head: *dense_head, encoder: *pointcloud_encoder, optim: *dense_optim, policy: {condition: flattened}}

train:
  # The comparison that learns: Dense and Diffusion Policy on the state of Hammer, 100 epochs each.
  variants: [dense-state, diffusion-state]
  tasks: [hammer-v3]
  seeds: [0]
  epochs: 100
  eval_every: 25
  batch_size: 64
  # fp32 | bf16 (autocast for forward and loss; TF32 matmuls on CUDA). fp32 on CPUs.
  precision: fp32
  # exact: torch's own kernels, the bits of every committed run; fast: the UNet's convolutions as GEMMs
  # (DP3's training step 4.7x faster on one CPU thread), other bits. Training and evaluation use it.
  kernels: exact
  # Minutes between full-state saves besides every test point (resume after a kill); not tracked by DVC.
  save_every_min: 10
  # Torch threads per run: one run per core.
  threads: 1
  # A second grid, extra_variants x extra_tasks x seeds (stages train_extra@, evaluate_extra@), for
  # variants not run on every task, with its own budget (null: the main grid's): here every other variant
  # as a smoke run, 2 epochs and 2 episodes per test point, which shows the stages work, not the methods.
  extra_variants: [dense-pointcloud, diffusion-pointcloud, dense-image, diffusion-image, act-image, next_token-pointcloud, next_chunk-pointcloud, dense_linear-pointcloud, dense_cross-pointcloud, dense_flattened-pointcloud]
  extra_tasks: [hammer-v3]
  extra_epochs: 2
  extra_eval_every: 1

evaluate:
  # Seeded episodes of the `eval` split per test point (paper: 20), each at most episode_length steps (DP3: 200).
  episodes: 20
  extra_episodes: 2
  episode_length: 200
  # Episodes run in lockstep, one batched policy call for all (1: one at a time); tracked by DVC.
  batch_episodes: 1
  # Processes running the episodes in parallel (results identical for any number); not tracked by DVC.
  workers: 1

# `python -m densepolicy.sweep --backend slurm` (make repro SWEEP='--backend slurm'): each run is one task of
# a submitit job array with these resources; its flags override them, null leaves one to the cluster's default.
sweep:
  partition: null
  timeout_min: 60
  cpus_per_task: 4
  gpus_per_node: 0
  mem_gb: 8
  # slurm_array_parallelism: the most runs of an array on the cluster at once.
  array_parallelism: 32
