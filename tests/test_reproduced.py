"""`make check-reproduced`'s verdict: timings may change on a rerun, results may not."""

import json
import os
import subprocess
from pathlib import Path

from densepolicy import reproduced, runtime
from densepolicy.layout import Run, run_of
from densepolicy.params.settings import load_settings

from conftest import TASK, tiny_params


def test_timings_may_change_and_results_may_not():
    files = [
        "results/quick/timings/runs/dense-state/hammer-v3/seed0/train.jsonl",
        "results/quick/latency/amd-epyc.json",
        "results/quick/figures/fig_inference/fig_inference.png",
        "results/quick/figures/fig_training_efficiency/fig_wallclock.png",
    ]
    stages = ["latency@quick", "notebooks@quick-fig_inference", "notebooks@quick-fig_training_efficiency"]
    assert reproduced.verdict(files, stages)[0] == []
    changed = reproduced.verdict(
        files + ["results/quick/runs/dense-state/hammer-v3/seed0/eval.json"], stages + ["train@quick-x"]
    )
    assert changed[0] == ["results/quick/runs/dense-state/hammer-v3/seed0/eval.json", "dvc.lock: train@quick-x"]
    assert reproduced.verdict(["results/quick/figures/table_sim/table_sim.html"], [])[0] != []


def test_changed_lock_stages_are_those_whose_outputs_differ():
    outs = [{"path": "x", "md5": "1"}]
    old = {"stages": {"a": {"deps": [{"md5": "code"}], "outs": outs}, "b": {"outs": outs}, "gone": {"outs": outs}}}
    new = {
        "stages": {
            "a": {"deps": [{"md5": "new code"}], "outs": outs},
            "b": {"outs": [{"md5": "2"}]},
            "added": {"outs": outs},
        }
    }
    # a: new code, the same outputs: reproduced.
    assert reproduced.changed_stages(old, new) == ["added", "b", "gone"]


def test_the_verdict_reads_git(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setenv("GIT_CONFIG_NOSYSTEM", "1")
    git = ["git", "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run(["git", "init", "-q"], cwd=tmp_path, check=True)
    (tmp_path / "results/quick/timings").mkdir(parents=True)
    (tmp_path / "results/quick/table_sim.csv").write_text("a\n")
    (tmp_path / "results/quick/timings/t.json").write_text("1\n")
    (tmp_path / "dvc.lock").write_text("schema: '2.0'\nstages: {}\n")
    subprocess.run(["git", "add", "-A"], cwd=tmp_path, check=True)
    subprocess.run([*git, "commit", "-qm", "x"], cwd=tmp_path, check=True)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "results/quick/timings/t.json").write_text("2\n")
    assert reproduced.main([]) == 0
    (tmp_path / "results/quick/table_sim.csv").write_text("b\n")
    assert reproduced.main([]) == 1


def committed_run(tmp_path, monkeypatch, record: dict | None, successes: list[bool]) -> Run:
    """A git checkout holding one run's results (its machine `record` beside its timings, or none), the
    run's eval.json rewritten with `successes` at each of its 10 test points after the commit."""
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setenv("GIT_CONFIG_NOSYSTEM", "1")
    monkeypatch.chdir(tmp_path)
    params = tiny_params(variants=["dense-state"], seeds=[0])
    Path("params.yaml").write_text(json.dumps(params))
    run = run_of(load_settings("params.yaml"), "dense-state", TASK, 0)

    def write_eval(outcomes: list[bool]) -> None:
        points = [{"epoch": e, "success_rate": sum(outcomes) / len(outcomes), "successes": outcomes} for e in range(10)]
        run.evaluation.write_text(json.dumps({"top5_success": points[0]["success_rate"], "test_points": points}))

    run.result_dir.mkdir(parents=True)
    write_eval([True] * 10 + [False] * 10)
    run.eval_timing.parent.mkdir(parents=True)
    run.eval_timing.write_text(json.dumps({"seconds": 1.0} | ({"machine": record} if record else {})))
    if record:
        run.machine_record.write_text(json.dumps(record))
    Path("dvc.lock").write_text("schema: '2.0'\nstages: {}\n")
    subprocess.run(["git", "init", "-q"], check=True)
    subprocess.run(["git", "add", "-A"], check=True)
    subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "x"], check=True)
    write_eval(successes)
    return run


def this_machine(**changed) -> dict:
    return runtime.machine("exact") | {"threads": 1} | changed


def test_a_run_recorded_on_this_machines_kernels_must_reproduce_bit_for_bit(tmp_path, monkeypatch, capsys):
    run = committed_run(tmp_path, monkeypatch, this_machine(), [True] * 11 + [False] * 9)
    assert reproduced.main(["--expect"]) == 0
    assert f"{run.name}: bit for bit expected here" in capsys.readouterr().out
    assert reproduced.main([]) == 1
    assert f"RESULT CHANGED: {run.evaluation.as_posix()}" in capsys.readouterr().out


def test_a_run_from_other_kernels_or_unrecorded_is_compared_by_its_success_within_the_spread(
    tmp_path, monkeypatch, capsys
):
    other = next(isa for isa in ("AVX512", "AVX2") if isa != this_machine()["cpu_capability"])
    run = committed_run(tmp_path, monkeypatch, this_machine(cpu_capability=other), [True] * 11 + [False] * 9)
    assert reproduced.main([]) == 0
    out = capsys.readouterr().out
    assert f"{run.name}: not bit for bit here: trained with cpu_capability {other}" in out
    assert "top-5 55 against 50 committed: +5" in out and "within the spread" in out
    assert out.splitlines()[-1].startswith("reproduced within the spread: 1 runs not bit for bit")


def test_an_unrecorded_run_whose_success_moved_beyond_the_spread_is_not_reproduced(tmp_path, monkeypatch, capsys):
    committed_run(tmp_path, monkeypatch, None, [True] * 20)
    assert reproduced.main([]) == 1
    out = capsys.readouterr().out
    assert "no machine record: made before runs kept one" in out and "BEYOND THE SPREAD" in out


def test_kernels_capped_at_avx2_count_only_when_every_cap_is_set():
    assert reproduced.caps_in_part({}) == []
    assert reproduced.caps_in_part(reproduced.AVX2_CAPS) == []
    assert reproduced.caps_in_part({"ATEN_CPU_CAPABILITY": "AVX2"}) == [
        "ONEDNN_MAX_CPU_ISA", "MKL_ENABLE_INSTRUCTIONS", "NPY_DISABLE_CPU_FEATURES"
    ]  # fmt: skip


def test_an_avx2_run_on_an_avx512_machine_is_told_of_the_caps_and_partial_caps_void_the_expectation(
    tmp_path, monkeypatch
):
    run = committed_run(tmp_path, monkeypatch, this_machine(cpu_capability="AVX2"), [True] * 10 + [False] * 10)
    why = reproduced.expectation(run, 1, this_machine(cpu_capability="AVX512"))
    assert "trained with cpu_capability AVX2, here AVX512" in why and "ISA=avx2 caps" in why
    assert reproduced.expectation(run, 1, this_machine(cpu_capability="AVX2")) is None
    monkeypatch.setenv("ATEN_CPU_CAPABILITY", "avx2")
    why = reproduced.expectation(run, 1, this_machine(cpu_capability="AVX2"))
    assert (
        why
        == "kernels capped at AVX2 in part: ONEDNN_MAX_CPU_ISA, MKL_ENABLE_INSTRUCTIONS, NPY_DISABLE_CPU_FEATURES not set (ISA=avx2 sets them all)"
    )


def test_make_isa_avx2_exports_every_cap_to_every_command_and_refuses_another_value():
    repo = Path(__file__).resolve().parents[1]
    show = ["make", "-s", "-C", str(repo), "--eval", "show-caps:\n\t@env", "show-caps"]
    environ = {key: value for key, value in os.environ.items() if key not in reproduced.AVX2_CAPS}
    shown = subprocess.run([*show, "ISA=avx2"], capture_output=True, text=True, env=environ, check=True).stdout
    assert {f"{key}={value}" for key, value in reproduced.AVX2_CAPS.items()} <= set(shown.splitlines())
    shown = subprocess.run(show, capture_output=True, text=True, env=environ, check=True).stdout
    assert not any(line.split("=")[0] in reproduced.AVX2_CAPS for line in shown.splitlines())
    refused = subprocess.run([*show, "ISA=avx3"], capture_output=True, text=True, env=environ)
    assert refused.returncode != 0 and "ISA: expected avx2 or nothing, got 'avx3'" in refused.stderr
