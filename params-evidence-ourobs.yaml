# yaml-language-server: $schema=params.schema.json
# The observation ablation of the evidence profile (`make repro PROFILE=evidence-ourobs`, issue 29): both heads on
# Hammer, 3 seeds, with our observation pipeline instead of DP3's (world-frame crop above the table, 4-d hand +
# gripper agent_pos); whether DP3-small gains with it too tells whether the pipeline favours one head.
extends: params-evidence.yaml
scale: evidence-ourobs

demos:
  tasks: [hammer-v3]
  # Ours, not DP3's: the model's own corner2 pose and clipping, world-frame crop above the table top, 4-d
  # agent_pos (docs/observations-and-demos.md).
  camera_pos: null
  depth_clip: null
  cloud_frame: world
  cloud_rotation: [0.0, 0.0, 0.0]
  pixel_centres: true
  crop_box: [[-0.6, 0.2, 0.005], [0.6, 1.0, 0.6]]
  proprio: hand_gripper

train:
  tasks: [hammer-v3]
  extra_variants: []
  extra_tasks: []
