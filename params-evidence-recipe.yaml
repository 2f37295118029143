# yaml-language-server: $schema=params.schema.json
# The recipe ablation of the evidence profile (`make repro PROFILE=evidence-recipe`, issue 29): 3D Dense on Hammer,
# 3 seeds, trained with the authors' real-robot recipe (lr 3e-4, no EMA, the paper's proprio mask in training)
# instead of DP3's workspace; compare with params-evidence.yaml's Hammer cell.
extends: params-evidence.yaml
scale: evidence-recipe

demos:
  tasks: [hammer-v3]

optimizers:
  # 500 warm-up steps, as the evidence profile's recipe (the authors' real-robot code: 2000, a fifth of this
  # budget's steps): the two recipes then differ in the learning rate, EMA and the mask only.
  real_robot: {warmup_steps: 500}

train:
  variants: [dense_real_robot-pointcloud]
  tasks: [hammer-v3]
  extra_variants: []
  extra_tasks: []
