# yaml-language-server: $schema=params.schema.json
# The budget pilot (`make repro PROFILE=cpu-pilot`, issue 29): 3D Dense and DP3-small on Hammer, seed 0, under the
# evidence profile's one recipe (DP3's workspace: AdamW 1e-4, 500 warm-up steps, cosine, EMA weights evaluated,
# no proprio mask), 600 epochs with a test point every 25, to find where both stop rising before the evidence
# profile's epochs are chosen.
extends: params-evidence.yaml
scale: cpu-pilot

demos:
  tasks: [hammer-v3]

# The pilot was started with the mask written on the variant (the same PolicyConfig as the evidence profile's).
policy:
  proprio_mask_prob: !unset
variants:
  dense-pointcloud: {policy: {proprio_mask_prob: 0.0}}

train:
  tasks: [hammer-v3]
  seeds: [0]
  # 600 of the paper's 3000 epochs (20%), both methods alike.
  epochs: 600
  # 24 test points: the curve.
  eval_every: 25
  extra_variants: []
  extra_tasks: []
