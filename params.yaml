demos:
  # The paper's seven MetaWorld tasks (MetaWorld v3; the paper used v2).
  tasks: [bin-picking-v3, box-close-v3, hammer-v3, peg-insert-side-v3, disassemble-v3, shelf-place-v3, reach-v3]
  n_demos: 10
  max_attempts: 50
  episode_length: 200
  seed: 0
  camera: corner2
  image_size: 84
  depth_size: 128
  n_points: 512
  # World-frame workspace (metres): objects, gripper and arm above the table top (z = 0). With the
  # table in, its surface takes most of the 512 points and a 4 cm object gets one or two.
  crop_box: [[-0.6, 0.2, 0.005], [0.6, 1.0, 0.6]]

profile:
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
  threads: 1
