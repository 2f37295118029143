"""Stage `aggregate`: the per-run evaluations of params.yaml's `train` grid -> the tables the notebooks plot.

    results/table_sim.csv   per variant x task: mean and std over seeds of the top-5 success (the
                            paper's Table 1 metric) and of the final success, in percent
    results/curves.csv      per run and test point: success and the running top-5 mean so far
                            (the paper's ablation figure)

Standard deviations are over seeds with ddof=0 (numpy's default, as DP3 reports).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd

from .atomic import replacing
from .evaluate import top_k_mean
from .runs import Run, load_params, variant_settings

TABLE, CURVES = Path("results/table_sim.csv"), Path("results/curves.csv")


def grid(params: dict) -> list[Run]:
    train = params["train"]
    return [Run(v, t, s) for v in train["variants"] for t in train["tasks"] for s in train["seeds"]]


def load_evaluations(runs: list[Run]) -> list[dict]:
    missing = [run for run in runs if not (run.result_dir / "eval.json").is_file()]
    if missing:
        run = missing[0]
        raise FileNotFoundError(f"{run.result_dir / 'eval.json'}: missing; run `dvc repro evaluate@{run.variant}-{run.task}-{run.seed}`"
                                f" ({len(missing)} of {len(runs)} evaluations missing)")
    return [json.loads((run.result_dir / "eval.json").read_text()) for run in runs]


def curves(evaluations: list[dict], params: dict) -> pd.DataFrame:
    rows = []
    for ev in evaluations:
        settings = variant_settings(params, ev["variant"])
        rates = [point["success_rate"] for point in ev["test_points"]]
        for i, point in enumerate(ev["test_points"]):
            rows.append({"variant": ev["variant"], "method": settings["method"], "modality": settings["modality"],
                         "task": ev["task"], "seed": ev["seed"], "test_point": i + 1, "epoch": point["epoch"],
                         "success": 100 * point["success_rate"], "running_top5": 100 * top_k_mean(rates[: i + 1])})
    return pd.DataFrame(rows)


def table(evaluations: list[dict], params: dict) -> pd.DataFrame:
    runs = pd.DataFrame([{"variant": ev["variant"], "task": ev["task"], "seed": ev["seed"], "top5": 100 * ev["top5_success"],
                          "final": 100 * ev["final_success"], "inference_ms": ev["inference_ms"]} for ev in evaluations])
    out = runs.groupby(["variant", "task"], sort=False).agg(
        seeds=("seed", "count"), top5_mean=("top5", "mean"), top5_std=("top5", lambda x: np.std(x)),
        final_mean=("final", "mean"), final_std=("final", lambda x: np.std(x)), inference_ms=("inference_ms", "mean"),
    ).reset_index()
    out.insert(1, "method", [variant_settings(params, v)["method"] for v in out["variant"]])
    out.insert(2, "modality", [variant_settings(params, v)["modality"] for v in out["variant"]])
    out["scale"] = params.get("scale")
    out["episodes"] = params["evaluate"]["episodes"]
    return out.round(2)


def write_csv(frame: pd.DataFrame, path: Path) -> None:
    with replacing(path) as tmp:
        frame.to_csv(tmp, index=False)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--params", default="params.yaml")
    args = parser.parse_args(argv)
    params = load_params(args.params)
    try:
        evaluations = load_evaluations(grid(params))
    except FileNotFoundError as error:
        raise SystemExit(f"error: {error}") from None
    write_csv(table(evaluations, params), TABLE)
    write_csv(curves(evaluations, params), CURVES)
    print(pd.read_csv(TABLE).to_string(index=False))


if __name__ == "__main__":
    main()
