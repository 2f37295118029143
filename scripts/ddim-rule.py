"""Evaluate one saved sample-prediction diffusion policy twice on the same seeded episodes: with
diffusers' corrected DDIM update (ours) and with the update of diffusers 0.11.1, which DP3 pins,
where the predicted x0 stands in for the noise estimate in the direction term (diffusers issue
#1486, fixed by PR #2094). Deterministic sampling (eta 0) as in both.

    .venv/bin/python scripts/ddim-rule.py CHECKPOINT --task hammer-v3 --episodes 20 --params params-cpu.yaml
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from densepolicy import runtime


def dp3_pinned_step(self, model_output, timestep, sample, **_):
    """diffusers 0.11.1's DDIMScheduler.step for prediction_type "sample", eta 0, use_clipped_model_output
    False (DP3's call): x_prev = sqrt(a_prev) * clip(x0) + sqrt(1 - a_prev) * model_output."""
    from diffusers.schedulers.scheduling_ddim import DDIMSchedulerOutput

    prev_t = timestep - self.config.num_train_timesteps // self.num_inference_steps
    alpha_prev = self.alphas_cumprod[prev_t] if prev_t >= 0 else self.final_alpha_cumprod
    x0 = model_output.clamp(-1, 1) if self.config.clip_sample else model_output
    prev = alpha_prev**0.5 * x0 + (1 - alpha_prev) ** 0.5 * model_output
    return DDIMSchedulerOutput(prev_sample=prev, pred_original_sample=x0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("--task", required=True)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--params", default="params.yaml")
    args = parser.parse_args()
    runtime.setup(gl=True, threads=1)
    from diffusers import DDIMScheduler

    from densepolicy.evaluate import evaluate_policy
    from densepolicy.params.settings import load_settings
    from densepolicy.policy import load_policy

    env_settings = load_settings(args.params).env_settings(args.task)
    results = {}
    corrected = DDIMScheduler.step
    for rule, step in (("diffusers 0.43 (ours)", corrected), ("diffusers 0.11.1 (DP3's pin)", dp3_pinned_step)):
        DDIMScheduler.step = step
        result = evaluate_policy(load_policy(args.checkpoint), args.task, args.episodes, env_settings, progress=False)
        results[rule] = {"success_rate": result["success_rate"], "successes": result["successes"]}
        print(rule, result["success_rate"], flush=True)
    DDIMScheduler.step = corrected
    print(json.dumps({"checkpoint": str(args.checkpoint), "task": args.task, **results}, indent=1))


if __name__ == "__main__":
    main()
