# yaml-language-server: $schema=params.schema.json
# Where success plateaus on the first CPU profile's recipes (`make repro PROFILE=cpu-plateau`): params-cpu.yaml
# trained three times longer, 3D Dense and DP3-small on Hammer, seed 0, a test point every 25 epochs.
extends: params-cpu.yaml
scale: cpu-plateau

demos:
  tasks: [hammer-v3]
adroit:
  # None: this profile trains on Hammer only.
  tasks: []

train:
  # 3D Dense and DP3-small on Hammer, seed 0, until their success stops rising.
  tasks: [hammer-v3]
  seeds: [0]
  # 300 of the paper's 3000 epochs (10%), both methods alike.
  epochs: 300
  # No second grid here.
  extra_variants: []
  extra_tasks: []

evaluate:
  workers: 2
