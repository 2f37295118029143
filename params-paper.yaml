# yaml-language-server: $schema=params.schema.json
demos:
  # The paper's seven MetaWorld tasks (MetaWorld v3; the paper used v2).
  tasks: [bin-picking-v3, box-close-v3, hammer-v3, peg-insert-side-v3, disassemble-v3, shelf-place-v3, reach-v3]
  n_demos: 10
  max_attempts: 50
  episode_length: 200
  # DP3's demo script (authors.DP3_DEMOS): every episode runs its 200 steps, the frames after success
  # kept, and counts with at least 5 steps in success. MetaWorld only: Adroit's are scored at the last step.
  stop_at_success: false
  success_steps: 5
  seed: 0
  # DP3's MetaWorld observations (its metaworld_wrapper.py and task yamls): corner2 moved to (0.6, 0.295,
  # 0.8), znear 0.1 / zfar 1.5 of the model's extent, 128 x 128 depth, the cloud in the frame its generator
  # returns (corner2's camera axes, envs/observations.py) rotated by Rx(61.4) . Ry(-7), cropped there,
  # farthest-point-sampled to 512 (the task yamls' shape; its demo script's default is 1024), and 9-d
  # agent_pos (hand xyz, right and left finger xyz). On the paper's tasks 2600-5200 of the 16384 pixels
  # survive the crop, and the table with them only at its edges (README, "Observations").
  camera: corner2
  camera_pos: [0.6, 0.295, 0.8]
  depth_clip: [0.1, 1.5]
  image_size: 84
  depth_size: 128
  n_points: 512
  cloud_frame: camera
  cloud_rotation: [61.4, -7.0, 0.0]
  pixel_centres: false
  crop_box: [[-0.5, -1.5, -0.795], [1.0, -0.4, 100.0]]
  proprio: hand_fingers

# Adroit Door and Pen (gymnasium-robotics) in DP3's setting. Their demos come from the planning experts
# in densepolicy/experts (inverse kinematics + MPPI on the simulator's state), not from the paper's VRL3
# agents, whose checkpoints are downloads. Keys here and under each task override `demos` for them.
adroit:
  tasks: [adroit-door, adroit-pen]
  # DP3: 200-step episodes scored at the last step (`evaluate.episode_length` leaves them alone),
  # 84 x 84 depth frames.
  episode_length: 200
  depth_size: 84
  max_attempts: 30
  # Our world-frame clouds from the model's cameras and Adroit's only agent_pos, the hand's joint angles:
  # DP3's Adroit transform (Rx(45), +1 m in z) is not replicated, so DP3's MetaWorld settings are reset here.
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
  # Heads to time: every head of the paper's figure and of Figure 2b.
  heads: [dense, dp_small_10, dp_small_20, dp3_10, act, next_token, next_chunk]
  # Inference latency: untimed warm-up calls, then timed repeats at T = 16 (median and p90).
  repeats: 50
  warmup: 10
  # Horizon sweep (paper Figure 2b), per horizon: fewer, as DP3-size sampling takes seconds on a CPU.
  sweep_repeats: 10
  sweep_warmup: 2
  horizons: [4, 8, 16, 32, 64, 128]
  # Training cost: batch size and timed steps per head.
  train_batch: 64
  train_steps: 3
  # Intra-op threads; null: torch's default (one per core). On a CPU shared with other jobs use 1: there
  # each pass waits for every thread, and one descheduled thread stalls it (measured: Dense 1354 ms at
  # 2 threads against 42 ms at 1, at load average 3.6 on 2 cores). Batch-1 passes are memory-bound anyway.
  threads: null

# Which profile these settings are: `paper` (this file: the paper's protocol, as DP3 ran it on MetaWorld).
# Every result file records it. The other profiles extend this file (their `extends:` key) and hold only what
# they change; `make repro PROFILE=paper` writes it, materialised, over params.yaml.
scale: paper

# PolicyConfig fields shared by every run (T = horizon, To = n_obs_steps, Ta = n_action_steps).
# The authors' simulation settings (their answers in DensePolicy GitHub issues #1 and #2: DP3's config),
# with DP3's dp3.yaml; src/densepolicy/authors.py lists each value with its source, and a test checks
# this file against it. The `latency` section times the paper's *profiling* configuration instead
# (d_model 512, T = 16, one 512-d feature): a different setting, for the inference figure only.
policy:
  horizon: 4            # DP3 horizon 4
  n_obs_steps: 2        # DP3 n_obs_steps 2
  # DP3's runner executes action_pred[:, To-1 : To-1+Ta]; with T = 4 its n_action_steps 4 executes the 3
  # actions there are (DP3's MetaWorld config says 3), so 3 is written here.
  n_action_steps: 3
  d_model: 256          # BertConfig(hidden_size=256)
  condition: flattened  # one token: DP3's 128-d per-step feature (64 points + 64 proprio) flattened over To
  proprio_hidden: [64, 64]  # DP3 state_mlp_size (64, 64)
  # No proprio mask: the authors ran Dense in DP3's workspace, whose encoder masks nothing (the paper's mask,
  # section 3.2, is their real-robot recipe: the dense_real_robot variant below).
  proprio_mask_prob: 0.0

# Settings each variant below refers to by YAML anchor (*name); edit them here.
heads:
  # BertConfig(hidden_size=256, num_attention_heads=8, intermediate_size=1024, num_hidden_layers=4); BERT's dropout 0.1.
  dense: &dense_head {n_layers: 4, n_heads: 8, ffn_dim: 1024, dropout: 0.1, expansion: paper, conditioning: concat}
  autoregressive: &autoregressive_head {n_layers: 4, n_heads: 8, ffn_dim: 1024, dropout: 0.1}
  # DP3's UNet and noise prediction for the 3-D baseline, Diffusion Policy's for the 2-D one.
  # dp3.yaml: down_dims 512-1024-2048, kernel 5, 8 groups, diffusion_step_embed_dim 128, DDIM 100 training /
  # 10 inference steps, squaredcos_cap_v2, clip_sample (always on here), prediction_type sample.
  dp3: &dp3_head {down_dims: [512, 1024, 2048], kernel_size: 5, n_groups: 8, step_embed_dim: 128, train_steps: 100, inference_steps: 10, prediction_type: sample, beta_schedule: squaredcos_cap_v2}
  dp: &dp_head {down_dims: [256, 512, 1024], step_embed_dim: 256, train_steps: 100, inference_steps: 10, prediction_type: epsilon}
  act: &act_head {n_encoder_layers: 4, n_decoder_layers: 1, n_vae_layers: 4, n_heads: 8, ffn_dim: 3200, latent_dim: 32, kl_weight: 10.0}
encoders:
  image: &image_encoder {cameras: [image], crop_size: 76}
  pointcloud: &pointcloud_encoder {point_dims: [64, 128, 256], out_dim: 64}
  state: &state_encoder {hidden: [256, 256]}
# Training recipes: AdamW; cosine schedule after `warmup_steps` of linear warm-up; `ema`: evaluate (and save)
# EMA weights. With the proprio mask (`policy.proprio_mask_prob`) they are a variant's whole recipe.
optimizers:
  # The Dense family's: DP3's workspace (dp3.yaml `optimizer:` and `training:`), as the authors ran Dense in
  # simulation ("built on top of the DP3 implementation", DensePolicy issue #3). The same values as DP3's own
  # below, kept apart so that a profile can change one family's recipe in one place.
  dense: &dense_optim {lr: 1.0e-4, betas: [0.95, 0.999], weight_decay: 1.0e-6, warmup_steps: 500, ema: true}
  diffusion: &diffusion_optim {lr: 1.0e-4, betas: [0.95, 0.999], weight_decay: 1.0e-6, warmup_steps: 500, ema: true}
  # The authors' real-robot training (their public code: lr 3e-4, 2000 warm-up steps, no EMA).
  real_robot: &real_robot_optim {lr: 3.0e-4, betas: [0.95, 0.999], weight_decay: 1.0e-6, warmup_steps: 2000, ema: false}
  act: &act_optim {lr: 1.0e-5, betas: [0.9, 0.999], weight_decay: 1.0e-4, warmup_steps: 0, ema: false}

# A variant = method x modality with its head, encoder and optimizer; runs are variant x task x seed.
variants:
  dense-pointcloud: {method: dense, modality: pointcloud, head: *dense_head, encoder: *pointcloud_encoder, optim: *dense_optim}
  diffusion-pointcloud: {method: diffusion, modality: pointcloud, head: *dp3_head, encoder: *pointcloud_encoder, optim: *diffusion_optim}
  dense-image: {method: dense, modality: image, head: *dense_head, encoder: *image_encoder, optim: *dense_optim}
  diffusion-image: {method: diffusion, modality: image, head: *dp_head, encoder: *image_encoder, optim: *diffusion_optim}
  # ACT as the ACT paper runs it (Zhao et al. 2023, its hyperparameter table): chunk 100 from the current
  # observation, executed whole (no temporal ensembling here), hidden 512, its own tokens; not in Table 1.
  act-image: {method: act, modality: image, head: *act_head, encoder: *image_encoder, optim: *act_optim, policy: {horizon: 100, n_obs_steps: 1, n_action_steps: 100, d_model: 512, condition: per_step}}
  dense-state: {method: dense, modality: state, head: *dense_head, encoder: *state_encoder, optim: *dense_optim}
  diffusion-state: {method: diffusion, modality: state, head: *dp_head, encoder: *state_encoder, optim: *diffusion_optim}
  # The paper's ablation (section 4.3): generation order, on the Dense encoder's width and depth.
  next_token-pointcloud: {method: next_token, modality: pointcloud, head: *autoregressive_head, encoder: *pointcloud_encoder, optim: *dense_optim}
  next_chunk-pointcloud: {method: next_chunk, modality: pointcloud, head: {<<: *autoregressive_head, chunk_size: 2}, encoder: *pointcloud_encoder, optim: *dense_optim}
  # Beyond the paper: the expansion rule and the conditioning of the Dense head.
  dense_linear-pointcloud: {method: dense, modality: pointcloud, head: {<<: *dense_head, expansion: linear}, encoder: *pointcloud_encoder, optim: *dense_optim}
  dense_cross-pointcloud: {method: dense, modality: pointcloud, head: {<<: *dense_head, conditioning: cross}, encoder: *pointcloud_encoder, optim: *dense_optim}
  # The condition form: one d_model token per step and key instead of the authors' one flattened token.
  dense_per_step-pointcloud: {method: dense, modality: pointcloud, head: *dense_head, encoder: *pointcloud_encoder, optim: *dense_optim, policy: {condition: per_step}}
  # The recipe: 3D Dense trained as the authors' public (real-robot) code trains it, with the paper's proprio
  # mask (section 3.2: 30% of agent_pos elements zeroed, in training only; their code's random_mask_qpos also
  # masks at inference, which the paper does not describe, so evaluation here sees agent_pos whole).
  dense_real_robot-pointcloud: {method: dense, modality: pointcloud, head: *dense_head, encoder: *pointcloud_encoder, optim: *real_robot_optim, policy: {proprio_mask_prob: 0.3}}

train:
  # Table 1: the four methods on the paper's nine simulated tasks (DexArt's assets are not public).
  variants: [dense-pointcloud, diffusion-pointcloud, dense-image, diffusion-image]
  tasks: [adroit-door, adroit-pen, bin-picking-v3, box-close-v3, hammer-v3, peg-insert-side-v3, disassemble-v3, shelf-place-v3, reach-v3]
  seeds: [0, 1, 2]
  epochs: 3000
  eval_every: 200
  batch_size: 128
  # fp32 | bf16 (autocast for forward and loss; TF32 matmuls on CUDA). fp32 on CPUs.
  precision: fp32
  # exact: torch's own kernels, the bits of every committed run; fast: the UNet's convolutions as GEMMs
  # (DP3's training step 4.7x faster on one CPU thread), other bits. Training and evaluation use it.
  kernels: exact
  # Minutes between full-state saves besides every test point (resume after a kill); not tracked by DVC.
  save_every_min: 10
  # Torch threads per run (null: one per core); a CPU run's last bits depend on it.
  threads: null
  # The ablation (section 4.3) on the paper's four ablation tasks: generation order (next-token, next-chunk),
  # and beyond the paper the expansion rule, the conditioning and the condition form; ACT (not in Table 1) too.
  extra_variants: [act-image, next_token-pointcloud, next_chunk-pointcloud, dense_linear-pointcloud, dense_cross-pointcloud, dense_per_step-pointcloud]
  extra_tasks: [adroit-door, bin-picking-v3, shelf-place-v3, box-close-v3]
  # The extra grid's own epochs and test-point spacing; null: as the main grid's.
  extra_epochs: null
  extra_eval_every: null

evaluate:
  # Seeded episodes of the `eval` split per test point (paper: 20), each at most episode_length steps (DP3: 200).
  episodes: 20
  # Episodes per test point of the extra grid's runs; null: `episodes`.
  extra_episodes: null
  episode_length: 200
  # Episodes run in lockstep, one batched policy call for all: a test point's 20 in one batch, as Diffusion
  # Policy's vectorised runners step their environments (1: one at a time). Tracked by DVC: a batch changes the
  # policy's arithmetic in its last bits.
  batch_episodes: 20
  # Processes running the episodes in parallel (results identical for any number); not tracked by DVC.
  workers: 8

# `python -m densepolicy.sweep --backend slurm` (make repro SWEEP='--backend slurm'): each run is one task of
# a submitit job array with these resources; its flags override them, null leaves one to the cluster's default.
sweep:
  partition: null
  timeout_min: 720
  cpus_per_task: 8
  gpus_per_node: 1
  mem_gb: 32
  # slurm_array_parallelism: the most runs of an array on the cluster at once.
  array_parallelism: 64
