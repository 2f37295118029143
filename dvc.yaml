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
  profile:
    cmd: python -m densepolicy.profile
    # Timings belong to the machine that ran them: rerun every time, never restore them from a cache.
    always_changed: true
    deps:
      - src/densepolicy/profile.py
      - src/densepolicy/paramcount.py
      - src/densepolicy/config.py
      - src/densepolicy/policy.py
      - src/densepolicy/normalizer.py
      - src/densepolicy/heads
      - src/densepolicy/encoders
    params:
      - profile
    outs:
      # One <device>.json per machine; persist keeps the other machines' files.
      - results/profile:
          cache: false
          persist: true
