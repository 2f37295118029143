# yaml-language-server: $schema=params.schema.json
# The observation ablation of the first CPU profile (`make repro PROFILE=cpu-ourobs`): params-cpu.yaml with our
# observation pipeline instead of DP3's (world-frame crop above the table, 4-d hand + gripper agent_pos), for
# 3D Dense on Hammer; compare with params-cpu.yaml's Hammer cell.
extends: params-cpu.yaml
scale: cpu-ourobs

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
adroit:
  # None: this profile trains on Hammer only.
  tasks: []

train:
  # 3D Dense on Hammer, 3 seeds, with our observations.
  variants: [dense-pointcloud]
  tasks: [hammer-v3]
  # No second grid here.
  extra_variants: []
  extra_tasks: []
