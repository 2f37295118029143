"""`make check-reproduced`'s verdict: timings may change on a rerun, results may not."""

import subprocess

from densepolicy import reproduced


def test_timings_may_change_and_results_may_not():
    files = [
        "results/quick/timings/runs/dense-state/hammer-v3/seed0/train.jsonl",
        "results/quick/profile/amd-epyc.json",
        "results/quick/figures/fig_inference/fig_inference.png",
        "results/quick/figures/fig_training_efficiency/fig_wallclock.png",
    ]
    stages = ["profile@quick", "notebooks@quick-fig_inference", "notebooks@quick-fig_training_efficiency"]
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
