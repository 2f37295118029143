"""Latency, parameters and training cost of every action head, and how inference grows with the horizon.

    python -m densepolicy.cost.latency [--device cuda] [--smoke]

Reproduces the paper's Figure "Inference time & number of parameters of action heads" (the head
alone on given observation features, batch 1, in the profiling configuration of `paramcount`)
and measures its Figure 2b: the sequential network evaluations per inference, counted with
forward hooks, for T = 4 ... 128. Writes results/<scale>/latency/<device>.json, one file per machine.
`--smoke` shrinks every head and repeat count so that the tests run in seconds.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import torch

from .. import paper, runtime
from ..atomic import write_text
from ..config import METHOD_SPECS
from ..layout import Layout
from ..params.latency_heads import TimedHead, selected_heads
from ..params.settings import LatencySettings, load_settings
from ..policy import Policy
from .paramcount import bert_equivalent, head_parameters, profiling_config

PAPER_HORIZON = 16


# The paper's figure, hardware not stated (the authors' robot workstation had an RTX 2080 Ti).
REPORTED = paper.INFERENCE  # the paper's figure, labelled as reported in the output

SMOKE_WIDTH = 16
SMOKE_SETTINGS = dict(repeats=3, warmup=1, sweep_repeats=1, sweep_warmup=1, train_batch=4, train_steps=1)

EXPLANATION = (
    "At batch 1 on a CPU a pass is memory-bandwidth bound: it costs about the time to read the weights "
    "it uses, so latency follows the parameters read per inference (ms_per_million_weights_read is "
    "roughly the same for every head) and the number of sequential passes multiplies it. On a GPU at "
    "batch 1 the fixed cost per kernel launch dominates instead, which is why the CPU ratios differ "
    "from the paper's GPU ones."
)


def build(spec: TimedHead, horizon: int, smoke: bool) -> Policy:
    head = dict(spec.head)
    if smoke:
        down_dims = head.get("down_dims")
        head.update(METHOD_SPECS[spec.method].tiny)
        if down_dims:  # keep the number of UNet levels, hence the horizon constraint
            head["down_dims"] = tuple(width // 32 for width in down_dims)
    config = profiling_config(spec.method, head, spec.uses_proprio, horizon)
    if smoke:
        config = dataclasses.replace(config, d_model=SMOKE_WIDTH, encoder={"state_dim": SMOKE_WIDTH, "hidden": ()})
    return Policy(config)


def count_evaluations(head: torch.nn.Module, method: str, cond: torch.Tensor) -> tuple[int, int]:
    """(sequential evaluations, parameters read) in one `head.sample(cond)`, counted with forward hooks.

    A module's own parameters count once per call, so weights reused across passes count every time.
    """
    counts = {"passes": 0, "weights_read": 0}

    def on_pass(*_):
        counts["passes"] += 1

    def on_call(module, *_):
        counts["weights_read"] += sum(p.numel() for p in module.parameters(recurse=False))

    hooks = [head.get_submodule(METHOD_SPECS[method].sequential_module).register_forward_hook(on_pass)]
    hooks += [
        m.register_forward_hook(on_call) for m in head.modules() if next(m.parameters(recurse=False), None) is not None
    ]
    try:
        head.sample(cond)
    finally:
        for hook in hooks:
            hook.remove()
    return counts["passes"], counts["weights_read"]


def timed(fns, warmup: int, repeats: int, device: torch.device) -> np.ndarray:
    """Seconds per call, (repeats, len(fns)), after `warmup` untimed rounds. The calls alternate, so that
    a change in the machine's load hits every fn alike; CUDA work is waited for inside the timed region."""
    sync = torch.cuda.synchronize if device.type == "cuda" else lambda: None
    for _ in range(warmup):
        for fn in fns:
            fn()
    seconds = np.empty((repeats, len(fns)))
    for i in range(repeats):
        for j, fn in enumerate(fns):
            sync()
            start = time.perf_counter()
            fn()
            sync()
            seconds[i, j] = time.perf_counter() - start
    return seconds


def measure_inference(policy: Policy, repeats: int, warmup: int, device: torch.device) -> dict:
    config, head = policy.config, policy.head.eval()
    cond = torch.randn(1, config.n_cond_tokens, config.d_model, device=device)
    with torch.inference_mode():
        passes, weights_read = count_evaluations(head, config.method, cond)
        ms = 1e3 * timed([lambda: head.sample(cond)], warmup, repeats, device)[:, 0]
    return {
        "horizon": config.horizon,
        "median_ms": float(np.median(ms)),
        "p90_ms": float(np.percentile(ms, 90)),
        "repeats": repeats,
        "passes_counted": passes,
        "passes_formula": config.spec.passes(config),
        "weights_read": weights_read,
    }


def measure_training(policy: Policy, batch: int, steps: int, device: torch.device) -> dict:
    """Median seconds of a training step (forward, backward, fused AdamW) and of a bare forward + backward."""
    config, head = policy.config, policy.head.train()
    cond = torch.randn(batch, config.n_cond_tokens, config.d_model, device=device)
    action = 2 * torch.rand(batch, config.horizon, config.action_dim, device=device) - 1  # normalized range
    # fused: one kernel over all parameters; on a 2-core CPU about 7x faster than the per-tensor loop.
    optimizer = torch.optim.AdamW(head.parameters(), lr=1e-4, fused=True)

    def forward_backward():
        head.zero_grad(set_to_none=True)
        head.compute_loss(cond, action)[0].backward()

    def train_step():
        forward_backward()
        optimizer.step()

    # One warm-up round: the first step allocates the gradients and AdamW's moment buffers.
    step_s, bare_s = np.median(timed([train_step, forward_backward], 1, steps, device), axis=0)
    return {"batch": batch, "steps": steps, "train_step_s": float(step_s), "forward_backward_s": float(bare_s)}


def parameter_counts(policy: Policy) -> dict:
    modules = [m for m in (policy.head, policy.encoder.proprio) if m is not None]
    counts = {
        "total": head_parameters(policy),
        "trainable": sum(p.numel() for m in modules for p in m.parameters() if p.requires_grad),
    }
    if policy.config.method == "dense":
        extra = bert_equivalent(policy)
        counts["as_huggingface_bert_model"] = {
            "ours": counts["total"],
            **extra,
            "total": counts["total"] + sum(extra.values()),
        }
    return counts


def device_name(device: torch.device) -> str:
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    cpuinfo = Path("/proc/cpuinfo")
    models = re.findall(r"^model name\s*:\s*(.+)$", cpuinfo.read_text(), re.M) if cpuinfo.exists() else []
    return models[0].strip() if models else os.uname().machine


def report(settings: LatencySettings, device: torch.device, smoke: bool = False) -> dict:
    torch.manual_seed(0)
    load_before = os.getloadavg()
    heads = {}
    for spec in selected_heads(settings.heads):
        policy = build(spec, PAPER_HORIZON, smoke).to(device)
        heads[spec.name] = {
            "method": spec.method,
            "config": dataclasses.asdict(policy.config.head) | {"d_model": policy.config.d_model},
            "parameters": parameter_counts(policy),
            "latency": measure_inference(policy, settings.repeats, settings.warmup, device),
            "sweep": [
                measure_inference(
                    build(spec, horizon, smoke).to(device), settings.sweep_repeats, settings.sweep_warmup, device
                )
                for horizon in settings.horizons
            ],
        }
        if spec.times_training:
            heads[spec.name]["training"] = measure_training(policy, settings.train_batch, settings.train_steps, device)
        print(f"  {spec.name}: {heads[spec.name]['latency']['median_ms']:.2f} ms", flush=True)
    return {
        "device": device.type,
        "device_name": device_name(device),
        "torch_version": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "cpu_count": os.cpu_count(),
        "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
        "measured_at": datetime.now(UTC).isoformat(timespec="seconds"),
        "smoke": smoke,
        "settings": dataclasses.asdict(settings),
        "heads": heads,
        "ratios": ratios(heads),
        "explanation": explanation(heads),
    }


def reported_ratio(numerator: str, denominator: str, key: str = "latency_ms") -> float:
    return REPORTED[numerator][key] / REPORTED[denominator][key]


def ratios(heads: dict) -> dict:
    latency = {name: h["latency"]["median_ms"] for name, h in heads.items()}
    params = {name: h["parameters"]["total"] for name, h in heads.items()}

    def growth(name):
        sweep = {point["horizon"]: point["median_ms"] for point in heads[name]["sweep"]}
        return sweep[128] / sweep[16] if {16, 128} <= sweep.keys() else None

    return {
        "dp_small_20 / dense latency": {
            "measured": latency["dp_small_20"] / latency["dense"],
            "reported": reported_ratio("DP", "Dense"),
        },
        "dense / act latency": {
            "measured": latency["dense"] / latency["act"],
            "reported": reported_ratio("Dense", "ACT"),
        },
        "dense / act parameters": {
            "measured": params["dense"] / params["act"],
            "reported": reported_ratio("Dense", "ACT", "parameters_millions"),
        },
        "dense latency T=128 / T=16": {"measured": growth("dense")},
        "next_token latency T=128 / T=16": {"measured": growth("next_token")},
    }


def explanation(heads: dict) -> dict:
    per_pass, per_weight = {}, {}
    for name, h in heads.items():
        latency = h["latency"]
        per_pass[name] = latency["median_ms"] / (h["parameters"]["total"] / 1e6) / latency["passes_counted"]
        per_weight[name] = latency["median_ms"] / (latency["weights_read"] / 1e6)
    return {
        "note": EXPLANATION,
        "ms_per_million_parameters_per_pass": per_pass,
        "ms_per_million_weights_read": per_weight,
        "reported": REPORTED,
    }


def write_json(path: Path, data: dict) -> None:
    """A reader never sees half a report (atomic.replacing)."""
    write_text(path, json.dumps(data, indent=2) + "\n")


def row(first, *cells, width: int = 11) -> str:
    return f"{first:<12}" + "".join(f"{cell:>{width}}" for cell in cells)


def table(result: dict) -> str:
    """Plain text: every head at T = 16, the horizon sweep, the ratios."""
    per_pass = result["explanation"]["ms_per_million_parameters_per_pass"]
    per_weight = result["explanation"]["ms_per_million_weights_read"]
    load = " ".join(f"{x:.2f}" for x in result["load_average_before"])
    lines = [
        f"{result['device_name']} ({result['device']}), {result['torch_threads']} torch threads, load average {load}"
    ]
    lines.append(
        row("head", "params M", "passes", "median ms", "p90 ms", "ms/M/pass", "ms/M read", "step s", "fwd+bwd s")
    )
    for name, h in result["heads"].items():
        latency, train = h["latency"], h.get("training")
        training = (f"{train['train_step_s']:.3f}", f"{train['forward_backward_s']:.3f}") if train else ("-", "-")
        lines.append(row(
            name, f"{h['parameters']['total'] / 1e6:.2f}", latency["passes_counted"], f"{latency['median_ms']:.2f}",
            f"{latency['p90_ms']:.2f}", f"{per_pass[name]:.3f}", f"{per_weight[name]:.3f}", *training,
        ))  # fmt: skip
    horizons = [point["horizon"] for point in next(iter(result["heads"].values()))["sweep"]]
    lines += [
        "",
        "median ms (counted sequential passes) over the horizon T",
        row("head", *(f"T={t}" for t in horizons), width=16),
    ]
    for name, h in result["heads"].items():
        lines.append(row(name, *(f"{p['median_ms']:.2f} ({p['passes_counted']})" for p in h["sweep"]), width=16))
    lines.append("")
    for name, ratio in result["ratios"].items():
        measured = "-" if ratio["measured"] is None else f"{ratio['measured']:.2f}"
        reported = f" (paper: {ratio['reported']:.2f})" if "reported" in ratio else ""
        lines.append(f"{name}: {measured}{reported}")
    return "\n".join(lines)


def main(argv=None) -> Path | None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--smoke", action="store_true", help="tiny heads and few repeats, for tests")
    parser.add_argument("--params", type=Path, default=Path("params.yaml"))
    parser.add_argument("--out", type=Path, help="default: the profile's results/<scale>/latency")
    parser.add_argument(
        "--which-device", action="store_true", help="print the name of the device it would time, and stop"
    )
    args = parser.parse_args(argv)
    runtime.setup()
    if args.which_device:
        print(device_name(torch.device(args.device)))
        return None
    with runtime.one_line_errors():
        all_settings = load_settings(args.params)
    settings, out = all_settings.latency, args.out or Layout.of(all_settings).latency
    if args.smoke:
        settings = dataclasses.replace(settings, **SMOKE_SETTINGS)
    if settings.threads:
        torch.set_num_threads(settings.threads)
    device = torch.device(args.device)
    result = report(settings, device, args.smoke)
    slug = re.sub(r"[^a-z0-9]+", "-", result["device_name"].lower()).strip("-")
    path = out / f"{slug}{'-smoke' if args.smoke else ''}.json"
    write_json(path, result)
    print(table(result))
    print(f"wrote {path}")
    return path


if __name__ == "__main__":
    main()
