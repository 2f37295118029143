"""The latency stage at tiny sizes: its JSON schema, the sequential evaluations counted by hooks, the atomic write."""

import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from densepolicy.cost.latency import SMOKE_WIDTH, build, count_evaluations, main, measure_inference, write_json
from densepolicy.cost.paramcount import n_params
from densepolicy.params.latency_heads import HEADS, selected_heads

from conftest import tiny_params

PARAMS = Path(__file__).resolve().parents[2] / "params.yaml"

# Figure 2b at T = 128, written out here so that the test does not share the formula it checks.
PASSES_AT_128 = {
    "dense": 7,
    "dp_small_10": 10,
    "dp_small_20": 20,
    "dp3_10": 10,
    "act": 1,
    "next_token": 128,
    "next_chunk": 64,
}


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    out, settings = tmp_path_factory.mktemp("latency"), tmp_path_factory.mktemp("params") / "params.yaml"
    params = yaml.safe_load(PARAMS.read_text())
    params["latency"]["heads"] = [spec.name for spec in HEADS]
    settings.write_text(yaml.safe_dump(params))
    path = main(["--smoke", "--device", "cpu", "--params", str(settings), "--out", str(out)])
    return out, path, json.loads(path.read_text())


@pytest.mark.slow
def test_schema(written):
    _, path, result = written
    assert path.name.endswith("-smoke.json") and result["smoke"] and result["device"] == "cpu"
    assert result["device_name"] and result["torch_threads"] >= 1 and len(result["load_average_before"]) == 3
    assert list(result["heads"]) == [spec.name for spec in HEADS]
    for spec in HEADS:
        head = result["heads"][spec.name]
        assert head["parameters"]["total"] == head["parameters"]["trainable"] > 0
        latency = head["latency"]
        assert latency["median_ms"] > 0 and latency["horizon"] == 16
        assert [point["horizon"] for point in head["sweep"]] == [4, 8, 16, 32, 64, 128]
        assert ("training" in head) == spec.times_training
        if spec.times_training:
            assert head["training"]["train_step_s"] > 0 and head["training"]["forward_backward_s"] > 0
        for table in ("ms_per_million_parameters_per_pass", "ms_per_million_weights_read"):
            assert result["explanation"][table][spec.name] > 0
    bert = result["heads"]["dense"]["parameters"]["as_huggingface_bert_model"]
    assert (
        bert["total"]
        == bert["ours"]
        + bert["word_embeddings (unused)"]
        + bert["pooler (unused)"]
        + bert["position rows beyond those used"]
        + bert["second token type (unused)"]
    )
    assert all(ratio["measured"] > 0 for ratio in result["ratios"].values())
    assert result["explanation"]["reported"]["Dense"] == {"parameters_millions": 28.77, "latency_ms": 9.65}


def test_counted_sequential_evaluations_follow_figure_2b(written):
    heads = written[2]["heads"]
    for name, head in heads.items():
        for point in [head["latency"], *head["sweep"]]:
            assert point["passes_counted"] == point["passes_formula"], (name, point["horizon"])
        assert head["sweep"][-1]["passes_counted"] == PASSES_AT_128[name]


def test_shared_weights_count_once_per_pass():
    dense = build(HEADS[0], 16, smoke=True).head.eval()
    with torch.inference_mode():
        passes, weights_read = count_evaluations(dense, "dense", torch.randn(1, 2, SMOKE_WIDTH))
    assert passes == 4
    assert weights_read == passes * n_params(dense.encoder) + n_params(dense.to_action)


def test_writes_atomically(written, tmp_path):
    out, path, _ = written
    assert list(out.iterdir()) == [path]
    target = tmp_path / "latency.json"
    write_json(target, {"old": 1})
    with pytest.raises(TypeError):
        write_json(target, {"new": object()})
    assert json.loads(target.read_text()) == {"old": 1}
    assert list(tmp_path.iterdir()) == [target]


def test_head_selection_names_unknown_heads_and_keeps_the_ratios_heads():
    assert [spec.name for spec in selected_heads(["act", "dense", "dp_small_20", "next_token"])] == [
        "dense",
        "dp_small_20",
        "act",
        "next_token",
    ]
    with pytest.raises(ValueError, match=r"^latency\.heads: unknown head 'dp4'; expected some of dense, "):
        selected_heads(["dense", "dp4"])
    with pytest.raises(ValueError, match=r"^latency\.heads: 'dp_small_20' is needed for the paper's ratios"):
        selected_heads(["dense", "act", "next_token"])


def test_which_device_names_the_device_the_stage_would_time(capsys):
    assert main(["--which-device", "--device", "cpu"]) is None
    # The CPU's model name as the kernel reports it (the first processor's), not another call of ours.
    cpuinfo = Path("/proc/cpuinfo").read_text().splitlines()
    models = [line.split(":", 1)[1].strip() for line in cpuinfo if line.startswith("model name")]
    assert capsys.readouterr().out.strip() == (models[0] if models else os.uname().machine)


def test_latency_is_the_median_and_90th_percentile_of_the_timed_calls(monkeypatch):
    # One call per repeat, 1 ms to 10 ms: the median 5.5 ms, the 90th percentile (linear) 9.1 ms.
    monkeypatch.setattr(
        "densepolicy.cost.latency.timed", lambda fns, warmup, repeats, device: np.arange(1, 11)[:, None] / 1e3
    )
    latency = measure_inference(build(HEADS[0], 16, smoke=True), repeats=10, warmup=0, device=torch.device("cpu"))
    assert latency["median_ms"] == pytest.approx(5.5) and latency["p90_ms"] == pytest.approx(9.1)
    assert latency["repeats"] == 10 and latency["passes_counted"] == 4


@pytest.mark.slow
def test_the_device_check_runs_in_smoke_mode_and_writes_its_budget(tmp_path):
    import subprocess
    import sys

    (tmp_path / "params.yaml").write_text(json.dumps(tiny_params(epochs=4, eval_every=2)))
    args = ["--device", "cpu", "--smoke", "--params", "params.yaml", "--out", "out"]
    done = subprocess.run(
        [sys.executable, "-m", "densepolicy.cost.gpucheck", *args],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    (check,) = (tmp_path / "out").glob("*-check.json")
    result = json.loads(check.read_text())
    assert (
        result["smoke"]
        and result["demos"] == "synthetic"
        and set(result["variants"]) == {"dense-state", "diffusion-state"}
    )
    for measured in result["variants"].values():
        assert measured["fp32"]["steps_per_s"] > 0 and measured["bf16"]["steps_per_s"] > 0
        assert measured["evaluation"]["test_point_s"] > 0
    budget = result["budget"]
    assert budget["test_points_per_run"] == 2 and budget["paper_profile_gpu_hours"] > 0
    assert (tmp_path / "out" / result["latency_file"]).is_file()
