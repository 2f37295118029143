# yaml-language-server: $schema=params.schema.json
# The 2-D rows on Hammer (issue 43 item 5, `make repro PROFILE=evidence-2d`): 2D Dense against Diffusion Policy,
# seed 0 first, at the evidence budget and recipe, with the 84 x 84 images cropped to 76 that DP and DP3 use. Its
# curves choose the budget for seeds 1 and 2: a 2-D run trains 49 (Dense) and 78 (DP) s per epoch on one thread,
# 8 to 14 times a 3-D run. The paper has 86 against 15 on Hammer; the 100-epoch cpu profile 11 +- 8 against 0.
extends: params-evidence.yaml
scale: evidence-2d

demos:
  tasks: [hammer-v3]

train:
  variants: [dense-image, diffusion-image]
  tasks: [hammer-v3]
  seeds: [0]
  extra_variants: []
  extra_tasks: []
  # DP's UNet with its convolutions as GEMMs (issue 42): a step of 4.26 s against 7.79 under `exact`
  # (docs/measurements.md). 2D Dense has no UNet: `fast` leaves every byte of its run as `exact` makes it.
  kernels: fast
