# yaml-language-server: $schema=params.schema.json
# The Adroit pilot (issue 43 item 4, `make repro PROFILE=evidence-adroit`): Door and Pen, 3D Dense against
# DP3-small, seed 0, at the evidence budget and recipe. The 100-epoch cpu profile put both heads near 0 on Door;
# this says whether either learns in 400 epochs before 3 seeds are spent on them.
extends: params-evidence.yaml
scale: evidence-adroit

demos:
  # Table 1's Adroit columns only (the MetaWorld stores are the evidence profile's).
  tasks: [hammer-v3]
adroit:
  # The planning experts' demos: Door about 15 minutes, Pen longer (it succeeds on about 4 starts in 10).
  tasks: [adroit-door, adroit-pen]

train:
  tasks: [adroit-door, adroit-pen]
  seeds: [0]
  extra_variants: []
  extra_tasks: []
