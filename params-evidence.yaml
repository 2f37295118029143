# yaml-language-server: $schema=params.schema.json
# The CPU evidence profile (`make repro PROFILE=evidence`, issue 29): the paper profile, params-paper.yaml,
# with one training recipe for both heads (DP3's workspace, as the authors ran Dense in simulation), DP3's
# top-5 protocol over 10 test points, and a budget where the budget pilot (params-cpu-pilot.yaml) found that
# both heads have stopped rising. What 2 CPU cores cannot afford is cut, each such key marked `CPU budget:`.
extends: params-paper.yaml
scale: evidence

demos:
  # Four of the paper's tasks where its margin over DP3 is large (Table 1: Hammer 100 vs 76, Shelf Place
  # 77 vs 17, Box Close 69 vs 42, Disassemble 98 vs 69), then Table 1's other three MetaWorld columns (issue 43:
  # Bin Picking 47 vs 34, Peg Insert Side 82 vs 69, Reach 31 vs 24).
  tasks: [hammer-v3, shelf-place-v3, box-close-v3, disassemble-v3, bin-picking-v3, peg-insert-side-v3, reach-v3]
  # The demos every CPU profile trained on: each ends at its first success (DP3's run 200 steps and need 5 in
  # success, params-paper.yaml), so a run sees 5-8% of DP3's samples.
  stop_at_success: true
  success_steps: 1
adroit:
  # CPU budget: none (the 100-epoch cpu profile put both heads near 0 on Door).
  tasks: []

heads:
  # CPU budget: DP3-small, UNet 64-128-256 (DP3: 512-1024-2048); 5.4M parameters with the encoder, 3D Dense 3.2M.
  dp3: {down_dims: [64, 128, 256]}
encoders:
  # CPU budget: two point layers (DP3: 64-128-256): 11 ms per training sample instead of 22 on one thread.
  pointcloud: {point_dims: [64, 128]}

train:
  # 3D Dense against DP3-small on Table 1's seven MetaWorld columns, 3 seeds, both in DP3's workspace. DP3-small
  # stands in for DP3: Simple DP3 (DP3's own lighter UNet) was within its spread on Hammer (params-evidence-dp3.yaml).
  variants: [dense-pointcloud, diffusion-pointcloud]
  tasks: [hammer-v3, shelf-place-v3, box-close-v3, disassemble-v3, bin-picking-v3, peg-insert-side-v3, reach-v3]
  # CPU budget: 400 of 3000 epochs (13%; on Hammer 4400 optimizer steps, about 10% of DP3's 45000), from the budget
  # pilot (results/cpu-pilot, 600 epochs): 3D Dense's success stopped rising by epoch 225, DP3-small's by 325.
  epochs: 400
  # 10 test points, the top-5 mean over them (DP3: 15 points, every 200 of 3000 epochs).
  eval_every: 40
  # CPU budget: 64 (DP3: 128). An epoch costs the same at any batch size; 64 gives it twice the updates.
  batch_size: 64
  # Torch threads per run: one run per core.
  threads: 1
  # The paper's ablation (section 4.3), generation order beside Dense, on three of its four ablation tasks
  # (Door, its fourth, is Adroit: params-evidence-adroit.yaml first asks whether either head learns it here).
  extra_variants: [next_token-pointcloud, next_chunk-pointcloud]
  extra_tasks: [box-close-v3, shelf-place-v3, bin-picking-v3]

evaluate:
  # One worker per run: the sweep puts one run on each core.
  workers: 1
