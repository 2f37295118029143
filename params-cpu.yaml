# yaml-language-server: $schema=params.schema.json
# The first CPU profile (`make repro PROFILE=cpu`), kept with its 48 committed runs: the evidence profile's
# CPU budget (params-evidence.yaml) at 100 epochs and 4 test points, with the Dense family on the authors'
# real-robot recipe (lr 3e-4, no EMA, the proprio mask in training) and 40 warm-up steps for every head.
# It is not like for like, which is why params-evidence.yaml exists (issue 29).
extends: params-evidence.yaml
scale: cpu

demos:
  # The four MetaWorld tasks it ran (the evidence profile has since added Table 1's other three).
  tasks: [hammer-v3, shelf-place-v3, box-close-v3, disassemble-v3]
adroit:
  # Adroit Door in DP3's setting, its demos from the planning expert.
  tasks: [adroit-door]

policy:
  # The paper's mask (section 3.2) for the methods that mask proprioception (`MethodSpec.masks_proprio`).
  proprio_mask_prob: !unset

# CPU budget: 40 warm-up steps (DP3: 500, 3% of its 15000 steps at 3000 epochs; here 3% of the about 1100
# to 2000 steps of a run; 500 would be half of a Hammer run, measured: 3D Dense then reached 10% at epoch 100).
optimizers:
  # The authors' real-robot learning rate and no EMA, for every Dense-family variant.
  dense: {lr: 3.0e-4, warmup_steps: 40, ema: false}
  diffusion: {warmup_steps: 40}

variants:
  # ACT's chunk of 100 is the paper profile's; here ACT runs at the policy section's horizon.
  act-image:
    policy:
      horizon: !unset
      n_obs_steps: !unset
      n_action_steps: !unset

train:
  # 3D Dense against DP3-small on the four MetaWorld tasks and Adroit Door (the planning expert's demos),
  # 3 seeds.
  tasks: [hammer-v3, shelf-place-v3, box-close-v3, disassemble-v3, adroit-door]
  # CPU budget: 100 of the paper's 3000 epochs (3.3%), both methods alike.
  epochs: 100
  # CPU budget: 4 test points (DP3: every 200 epochs, 15 points); the top-5 mean is over all 4.
  eval_every: 25
  # The second grid: 2-D Dense against Diffusion Policy, and the ablation (generation order, expansion
  # rule, condition form) beside 3D Dense of the main grid, on Hammer, 3 seeds.
  extra_variants: [dense-image, diffusion-image, next_token-pointcloud, next_chunk-pointcloud, dense_linear-pointcloud, dense_per_step-pointcloud]
  extra_tasks: [hammer-v3]

evaluate:
  # One episode at a time, as its runs were evaluated.
  batch_episodes: 1
