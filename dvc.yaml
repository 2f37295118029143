stages:
  demos:
    foreach: ${demos.tasks}
    do:
      cmd: python -m densepolicy.demos --task ${item}
      deps:
        - src/densepolicy/demos.py
        - src/densepolicy/envs/__init__.py
        - src/densepolicy/envs/metaworld.py
        - src/densepolicy/envs/observations.py
      params:
        - demos.n_demos
        - demos.max_attempts
        - demos.episode_length
        - demos.seed
        - demos.camera
        - demos.image_size
        - demos.depth_size
        - demos.n_points
        - demos.crop_box
      outs:
        - data/demos/${item}.zarr
      metrics:
        - results/demos/${item}.json:
            cache: false
