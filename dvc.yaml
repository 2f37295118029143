stages:
  demos:
    foreach: ${demos.tasks}
    do:
      cmd: python -m densepolicy.demos --task ${item}
      deps:
        - src/densepolicy/demos.py
        - src/densepolicy/store.py
        - src/densepolicy/atomic.py
        - src/densepolicy/runs.py
        - src/densepolicy/runtime.py
        - src/densepolicy/schema.py
        - src/densepolicy/settings.py
        - src/densepolicy/envs/__init__.py
        - src/densepolicy/envs/base.py
        - src/densepolicy/envs/metaworld.py
        - src/densepolicy/envs/observations.py
        - src/densepolicy/experts/__init__.py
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
  adroit_demos:
    foreach: ${adroit.tasks}
    do:
      cmd: python -m densepolicy.demos --task ${item}
      deps:
        - src/densepolicy/demos.py
        - src/densepolicy/store.py
        - src/densepolicy/atomic.py
        - src/densepolicy/runs.py
        - src/densepolicy/runtime.py
        - src/densepolicy/schema.py
        - src/densepolicy/settings.py
        - src/densepolicy/envs/__init__.py
        - src/densepolicy/envs/base.py
        - src/densepolicy/envs/adroit.py
        - src/densepolicy/envs/observations.py
        - src/densepolicy/experts
      params:
        - demos.n_demos
        - demos.seed
        - demos.image_size
        - demos.n_points
        - adroit.episode_length
        - adroit.depth_size
        - adroit.max_attempts
        - adroit.${item}
      outs:
        - data/demos/${item}.zarr
      metrics:
        - results/demos/${item}.json:
            cache: false
  profile:
    cmd: python -m densepolicy.profile
    # Timings belong to the machine that ran them: the stage depends on .machine, the name of the device
    # it profiles (written by `make repro`), so it reruns on another machine and is up to date on this one;
    # the output is never cached, so no machine's timings are restored on another.
    deps:
      - .machine
      - src/densepolicy/profile.py
      - src/densepolicy/profiled.py
      - src/densepolicy/atomic.py
      - src/densepolicy/runtime.py
      - src/densepolicy/schema.py
      - src/densepolicy/settings.py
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
  train:
    matrix:
      variant: ${train.variants}
      task: ${train.tasks}
      seed: ${train.seeds}
    cmd: python -m densepolicy.train --variant ${item.variant} --task ${item.task} --seed ${item.seed}
    deps:
      - data/demos/${item.task}.zarr
      - src/densepolicy/train.py
      - src/densepolicy/atomic.py
      - src/densepolicy/runs.py
      - src/densepolicy/runtime.py
      - src/densepolicy/schema.py
      - src/densepolicy/settings.py
      - src/densepolicy/data.py
      - src/densepolicy/store.py
      - src/densepolicy/policy.py
      - src/densepolicy/config.py
      - src/densepolicy/normalizer.py
      - src/densepolicy/heads
      - src/densepolicy/encoders
    params:
      - scale
      - policy
      - variants.${item.variant}
      - train.epochs
      - train.eval_every
      - train.batch_size
      - train.precision
    # persist: a run replaces its outputs itself, only once it has finished (a failed or killed
    # run leaves the previous ones in place and resumes from .scratch/).
    outs:
      - runs/${item.variant}/${item.task}/seed${item.seed}/checkpoints:
          persist: true
      - results/runs/${item.variant}/${item.task}/seed${item.seed}/train_log.jsonl:
          cache: false
          persist: true
  evaluate:
    matrix:
      variant: ${train.variants}
      task: ${train.tasks}
      seed: ${train.seeds}
    cmd: python -m densepolicy.evaluate --variant ${item.variant} --task ${item.task} --seed ${item.seed}
    deps:
      - runs/${item.variant}/${item.task}/seed${item.seed}/checkpoints
      - src/densepolicy/evaluate.py
      - src/densepolicy/metrics.py
      - src/densepolicy/atomic.py
      - src/densepolicy/runs.py
      - src/densepolicy/runtime.py
      - src/densepolicy/schema.py
      - src/densepolicy/settings.py
      - src/densepolicy/policy.py
      - src/densepolicy/config.py
      - src/densepolicy/normalizer.py
      - src/densepolicy/heads
      - src/densepolicy/encoders
      - src/densepolicy/envs
    params:
      - scale
      - evaluate.episodes
      - evaluate.episode_length
      - adroit
      - demos.seed
      - demos.camera
      - demos.image_size
      - demos.depth_size
      - demos.crop_box
      - demos.n_points
    outs:
      - runs/${item.variant}/${item.task}/seed${item.seed}/rollout.mp4:
          persist: true
    metrics:
      - results/runs/${item.variant}/${item.task}/seed${item.seed}/eval.json:
          cache: false
          persist: true
  aggregate:
    cmd: python -m densepolicy.aggregate
    deps:
      - results/runs
      - src/densepolicy/aggregate.py
      - src/densepolicy/metrics.py
      - src/densepolicy/atomic.py
      - src/densepolicy/runs.py
      - src/densepolicy/schema.py
      - src/densepolicy/settings.py
    params:
      - scale
      - train.variants
      - train.tasks
      - train.seeds
    outs:
      - results/table_sim.csv:
          cache: false
      - results/curves.csv:
          cache: false

  notebooks:
    foreach: [table_sim, fig_ablation, fig_inference, fig_training_efficiency, table_real, demos]
    do:
      # densepolicy.render checks the notebook's inputs, runs it with papermill (ipykernel's python3
      # kernelspec: .venv's python under `make repro`; kernel started in notebooks/, as JupyterLab does),
      # renders it to HTML and swaps results/figures/${item}/ in whole.
      cmd: python -m densepolicy.render ${item}
      deps:
        - notebooks/${item}.ipynb
        - src/densepolicy/render.py
        - src/densepolicy/atomic.py
        - src/densepolicy/plots.py
        - src/densepolicy/paper.py
        - results/table_sim.csv
        - results/curves.csv
        - results/profile
        - results/demos
      outs:
        # PNGs and the executed notebook as HTML, committed to git. persist: DVC leaves the committed
        # figures in place until the render has succeeded and swapped the new ones in.
        - results/figures/${item}:
            cache: false
            persist: true

plots:
  - running_top5_by_test_point:
      template: linear
      x: test_point
      y:
        results/curves.csv: running_top5
