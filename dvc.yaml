# Every stage is keyed by the profile (params.yaml `scale`) and writes under data/<scale>/, runs/<scale>/
# and results/<scale>/, so each profile's stages have their own entries in dvc.lock and one profile's
# rerun never touches another's results (densepolicy/layout.py). Wall-clock figures (results/<scale>/timings/)
# are written by the stages but are not DVC outputs: dvc.lock holds results only, and a rerun that
# reproduces them leaves it unchanged.
stages:
  demos:
    matrix:
      scale: ["${scale}"]
      task: ${demos.tasks}
    cmd: python -m densepolicy.demos --task ${item.task}
    deps:
      - src/densepolicy/demos.py
      - src/densepolicy/store.py
      - src/densepolicy/atomic.py
      - src/densepolicy/layout.py
      - src/densepolicy/runtime.py
      - src/densepolicy/fields.py
      - src/densepolicy/params/settings.py
      - src/densepolicy/params/files.py
      - src/densepolicy/envs/__init__.py
      - src/densepolicy/envs/base.py
      - src/densepolicy/envs/metaworld.py
      - src/densepolicy/envs/observations.py
      - src/densepolicy/experts/__init__.py
      - src/densepolicy/__init__.py
      - src/densepolicy/config.py
      - src/densepolicy/paper.py
      - src/densepolicy/params/__init__.py
      - src/densepolicy/params/latency_heads.py
      - src/densepolicy/plots.py
      - src/densepolicy/writer_lock.py
    params:
      - demos.n_demos
      - demos.max_attempts
      - demos.episode_length
      - demos.stop_at_success
      - demos.success_steps
      - demos.seed
      - demos.camera
      - demos.camera_pos
      - demos.depth_clip
      - demos.image_size
      - demos.depth_size
      - demos.n_points
      - demos.cloud_frame
      - demos.cloud_rotation
      - demos.pixel_centres
      - demos.crop_box
      - demos.proprio
    outs:
      - data/${item.scale}/demos/${item.task}.zarr
    metrics:
      - results/${item.scale}/demos/${item.task}.json:
          cache: false
  adroit_demos:
    matrix:
      scale: ["${scale}"]
      task: ${adroit.tasks}
    cmd: python -m densepolicy.demos --task ${item.task}
    deps:
      - src/densepolicy/demos.py
      - src/densepolicy/store.py
      - src/densepolicy/atomic.py
      - src/densepolicy/layout.py
      - src/densepolicy/runtime.py
      - src/densepolicy/fields.py
      - src/densepolicy/params/settings.py
      - src/densepolicy/params/files.py
      - src/densepolicy/envs/__init__.py
      - src/densepolicy/envs/base.py
      - src/densepolicy/envs/adroit.py
      - src/densepolicy/envs/observations.py
      - src/densepolicy/experts
      - src/densepolicy/__init__.py
      - src/densepolicy/config.py
      - src/densepolicy/paper.py
      - src/densepolicy/params/__init__.py
      - src/densepolicy/params/latency_heads.py
      - src/densepolicy/plots.py
      - src/densepolicy/writer_lock.py
    params:
      - demos.n_demos
      - demos.seed
      - demos.image_size
      - demos.n_points
      - adroit
    outs:
      - data/${item.scale}/demos/${item.task}.zarr
    metrics:
      - results/${item.scale}/demos/${item.task}.json:
          cache: false
  latency:
    matrix:
      scale: ["${scale}"]
    cmd: python -m densepolicy.cost.latency
    # Timings belong to the machine that ran them: the stage depends on .machine, the name of the device
    # it times (written by `make repro`), so it reruns on another machine and is up to date on this one;
    # the output is never cached, so no machine's timings are restored on another.
    deps:
      - .machine
      - src/densepolicy/cost/latency.py
      - src/densepolicy/params/latency_heads.py
      - src/densepolicy/atomic.py
      - src/densepolicy/layout.py
      - src/densepolicy/runtime.py
      - src/densepolicy/fields.py
      - src/densepolicy/params/settings.py
      - src/densepolicy/params/files.py
      - src/densepolicy/cost/paramcount.py
      - src/densepolicy/config.py
      - src/densepolicy/policy.py
      - src/densepolicy/normalizer.py
      - src/densepolicy/heads
      - src/densepolicy/encoders
      - src/densepolicy/__init__.py
      - src/densepolicy/cost/__init__.py
      - src/densepolicy/envs/__init__.py
      - src/densepolicy/paper.py
      - src/densepolicy/params/__init__.py
    params:
      - latency
    outs:
      # One <device>.json per machine; persist keeps the other machines' files.
      - results/${item.scale}/latency:
          cache: false
          persist: true
  train: &train
    matrix:
      scale: ["${scale}"]
      variant: ${train.variants}
      task: ${train.tasks}
      seed: ${train.seeds}
    cmd: python -m densepolicy.train --variant ${item.variant} --task ${item.task} --seed ${item.seed}
    deps:
      - data/${item.scale}/demos/${item.task}.zarr
      - src/densepolicy/train.py
      - src/densepolicy/atomic.py
      - src/densepolicy/layout.py
      - src/densepolicy/runtime.py
      - src/densepolicy/fields.py
      - src/densepolicy/params/settings.py
      - src/densepolicy/params/files.py
      - src/densepolicy/data.py
      - src/densepolicy/store.py
      - src/densepolicy/policy.py
      - src/densepolicy/config.py
      - src/densepolicy/normalizer.py
      - src/densepolicy/heads
      - src/densepolicy/encoders
      - src/densepolicy/__init__.py
      - src/densepolicy/envs/__init__.py
      - src/densepolicy/params/__init__.py
      - src/densepolicy/params/latency_heads.py
      - src/densepolicy/writer_lock.py
    params:
      - policy
      - variants.${item.variant}
      - train.epochs
      - train.eval_every
      - train.batch_size
      - train.precision
      - train.threads
      - train.kernels
    # persist: a run replaces its outputs itself, only once it has finished (a failed or killed
    # run leaves the previous ones in place and resumes from .scratch/<scale>/).
    outs:
      - runs/${item.scale}/${item.variant}/${item.task}/seed${item.seed}/checkpoints:
          persist: true
      - results/${item.scale}/runs/${item.variant}/${item.task}/seed${item.seed}/train_log.jsonl:
          cache: false
          persist: true
  evaluate: &evaluate
    matrix:
      scale: ["${scale}"]
      variant: ${train.variants}
      task: ${train.tasks}
      seed: ${train.seeds}
    cmd: python -m densepolicy.evaluate --variant ${item.variant} --task ${item.task} --seed ${item.seed}
    deps:
      - runs/${item.scale}/${item.variant}/${item.task}/seed${item.seed}/checkpoints
      - src/densepolicy/evaluate.py
      - src/densepolicy/recorded.py
      - src/densepolicy/metrics.py
      - src/densepolicy/atomic.py
      - src/densepolicy/layout.py
      - src/densepolicy/runtime.py
      - src/densepolicy/fields.py
      - src/densepolicy/params/settings.py
      - src/densepolicy/params/files.py
      - src/densepolicy/policy.py
      - src/densepolicy/config.py
      - src/densepolicy/normalizer.py
      - src/densepolicy/heads
      - src/densepolicy/encoders
      - src/densepolicy/envs
      - src/densepolicy/__init__.py
      - src/densepolicy/params/__init__.py
      - src/densepolicy/params/latency_heads.py
      - src/densepolicy/writer_lock.py
    params:
      - evaluate.episodes
      - evaluate.episode_length
      - evaluate.batch_episodes
      - train.kernels
      - adroit
      - demos.seed
      - demos.camera
      - demos.camera_pos
      - demos.depth_clip
      - demos.image_size
      - demos.depth_size
      - demos.n_points
      - demos.cloud_frame
      - demos.cloud_rotation
      - demos.pixel_centres
      - demos.crop_box
      - demos.proprio
    outs:
      - runs/${item.scale}/${item.variant}/${item.task}/seed${item.seed}/rollout.mp4:
          persist: true
    metrics:
      - results/${item.scale}/runs/${item.variant}/${item.task}/seed${item.seed}/eval.json:
          cache: false
          persist: true
  # The extra grid (train.extra_variants x train.extra_tasks x seeds): the same stages on other matrices,
  # with the extra grid's own budget (train.extra_epochs, train.extra_eval_every, evaluate.extra_episodes).
  train_extra:
    <<: *train
    matrix:
      scale: ["${scale}"]
      variant: ${train.extra_variants}
      task: ${train.extra_tasks}
      seed: ${train.seeds}
    params:
      - policy
      - variants.${item.variant}
      - train.epochs
      - train.eval_every
      - train.extra_epochs
      - train.extra_eval_every
      - train.batch_size
      - train.precision
      - train.threads
      - train.kernels
  evaluate_extra:
    <<: *evaluate
    matrix:
      scale: ["${scale}"]
      variant: ${train.extra_variants}
      task: ${train.extra_tasks}
      seed: ${train.seeds}
    params:
      - evaluate.episodes
      - evaluate.extra_episodes
      - evaluate.episode_length
      - evaluate.batch_episodes
      - train.kernels
      - adroit
      - demos.seed
      - demos.camera
      - demos.camera_pos
      - demos.depth_clip
      - demos.image_size
      - demos.depth_size
      - demos.n_points
      - demos.cloud_frame
      - demos.cloud_rotation
      - demos.pixel_centres
      - demos.crop_box
      - demos.proprio
  aggregate:
    matrix:
      scale: ["${scale}"]
    cmd: python -m densepolicy.aggregate
    deps:
      - results/${item.scale}/runs
      - src/densepolicy/aggregate.py
      - src/densepolicy/comparison.py
      - src/densepolicy/evaluations.py
      - src/densepolicy/recorded.py
      - src/densepolicy/paper.py
      - src/densepolicy/config.py
      - src/densepolicy/metrics.py
      - src/densepolicy/atomic.py
      - src/densepolicy/layout.py
      - src/densepolicy/fields.py
      - src/densepolicy/params/settings.py
      - src/densepolicy/params/files.py
      - src/densepolicy/__init__.py
      - src/densepolicy/envs/__init__.py
      - src/densepolicy/params/__init__.py
      - src/densepolicy/params/latency_heads.py
      - src/densepolicy/plots.py
      - src/densepolicy/runtime.py
    params:
      - train.variants
      - train.tasks
      - train.seeds
      - train.extra_variants
      - train.extra_tasks
    outs:
      - results/${item.scale}/table_sim.csv:
          cache: false
      - results/${item.scale}/curves.csv:
          cache: false
      - results/${item.scale}/comparison.csv:
          cache: false

  notebooks:
    matrix:
      scale: ["${scale}"]
      notebook: [table_sim, fig_ablation, fig_inference, fig_training_efficiency, table_real, demos]
    # densepolicy.render checks the notebook's inputs, runs it with papermill (ipykernel's python3
    # kernelspec: .venv's python under `make repro`; kernel started in notebooks/, as JupyterLab does),
    # renders it to HTML and swaps results/<scale>/figures/<notebook>/ in whole.
    cmd: python -m densepolicy.render ${item.notebook}
    deps:
      - notebooks/${item.notebook}.ipynb
      - notebooks/page.css
      - src/densepolicy/render.py
      - src/densepolicy/templates/page
      - src/densepolicy/atomic.py
      - src/densepolicy/plots.py
      - src/densepolicy/paper.py
      - src/densepolicy/__init__.py
      - src/densepolicy/config.py
      - src/densepolicy/envs/__init__.py
      - src/densepolicy/fields.py
      - src/densepolicy/layout.py
      - src/densepolicy/params/__init__.py
      - src/densepolicy/params/files.py
      - src/densepolicy/params/latency_heads.py
      - src/densepolicy/params/settings.py
      - src/densepolicy/runtime.py
      - results/${item.scale}/table_sim.csv
      - results/${item.scale}/curves.csv
      - results/${item.scale}/comparison.csv
      - results/${item.scale}/latency
      - results/${item.scale}/demos
      # The demos notebook's rollout outcome (eval.json); the page leaves out the DVC-cached videos.
      - results/${item.scale}/runs
    outs:
      # PNGs and the executed notebook as HTML, committed to git. persist: DVC leaves the committed
      # figures in place until the render has succeeded and swapped the new ones in.
      - results/${item.scale}/figures/${item.notebook}:
          cache: false
          persist: true
# The CPU evidence profile's curves (`dvc plots show`).
plots:
  - running_top5_by_test_point:
      template: linear
      x: test_point
      y:
        results/cpu/curves.csv: running_top5
