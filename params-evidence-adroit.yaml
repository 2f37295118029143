# yaml-language-server: $schema=params.schema.json
# Table 1's Adroit columns (issue 43 item 4, `make repro PROFILE=evidence-adroit`): Door and Pen, 3D Dense
# against DP3-small, at the evidence budget and recipe. Seed 0 was the pilot: neither head learns Pen and 3D
# Dense barely learns Door (docs/results.md), and seeds 1 and 2 give both cells the spread of every other.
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
  seeds: [0, 1, 2]
  extra_variants: []
  extra_tasks: []
