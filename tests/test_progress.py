"""The sweep's live status: progress read from the stages' logs, estimates from recorded timings, the summary."""

import io
import json
import time

from densepolicy import progress
from densepolicy.layout import Layout, Run

TRAIN = "python -m densepolicy.train --variant dense-state --task hammer-v3 --seed {}"
EVALUATE = "python -m densepolicy.evaluate --variant dense-state --task hammer-v3 --seed {}"


def test_a_stage_log_s_progress_is_its_last_progress_bar_state(tmp_path):
    log = tmp_path / "train.log"
    states = [
        f"\rdense-state/hammer-v3/seed0:  {k}%|##        | {k}/100 [00:0{k % 10}<01:00,  1.1s/it, loss=0.3]"
        for k in (1, 2, 57)
    ]
    log.write_text("resuming after epoch 0\n" + "".join(states))
    assert progress.log_progress(log) == ("dense-state/hammer-v3/seed0", 57, 100)
    # Nested bars (evaluation's test points, then each one's episodes): the outer one's state.
    log.write_text(
        "\rrun:   0%|   | 0/4 [00:00<?]\r  eval:  50%|#  | 1/2 [00:01<00:01]\rrun:  25%|#  | 1/4 [00:02<00:06]\r  eval:   0%|   | 0/2 [00:00<?]"
    )
    assert progress.log_progress(log) == ("run", 1, 4)
    # A long log whose last TAIL_BYTES start inside a state's description: the last whole state, not the cut one.
    bar = "\rdense-pointcloud/adroit-door/seed0:  {0}%|#  | {0}/400 [00:01<01:00,  9.4s/it, loss=0.06]"
    text = "".join(bar.format(k) for k in range(100, 200))  # states of one length
    text += " " * ((len("\rdense-p") - (len(text) - progress.TAIL_BYTES)) % len(bar.format(100)))
    assert text[len(text) - progress.TAIL_BYTES :].startswith("ointcloud/adroit-door/seed0:")
    log.write_text(text)
    assert progress.log_progress(log) == ("dense-pointcloud/adroit-door/seed0", 199, 400)
    log.write_text("no bar yet\n")
    assert progress.log_progress(log) is None and progress.log_progress(tmp_path / "missing.log") is None


def test_estimates_are_a_stage_s_recorded_time_else_the_mean_of_its_kind(tmp_path):
    layout = Layout(tmp_path, "quick")
    run = Run("dense-state", "hammer-v3", 0, layout)
    run.train_timing.parent.mkdir(parents=True)
    run.train_timing.write_text("".join(json.dumps({"epoch": e, "seconds": 1.5}) + "\n" for e in (1, 2)))
    run.eval_timing.write_text(json.dumps({"run": run.name, "seconds": 40.0, "workers": 1, "test_points": []}))
    commands = {f"train@{s}": TRAIN.format(s) for s in (0, 1)} | {"evaluate@0": EVALUATE.format(0), "other": "make x"}
    assert progress.estimates(commands, layout) == {"train@0": 3.0, "train@1": 3.0, "evaluate@0": 40.0, "other": None}


def test_on_a_non_terminal_the_status_is_plain_lines_with_the_running_stages_and_the_time_left(tmp_path):
    logs = {name: tmp_path / f"{name}.log" for name in ("train@0", "train@1", "train@2")}
    out = io.StringIO()
    status = progress.Status(
        logs, {"train@0": 100.0, "train@1": 100.0, "train@2": None}, slots=2, waves=1, stream=out, interval=3600
    )
    status.start_wave(["train@0", "train@1"])
    logs["train@0"].write_text("\rrun:  50%|#####     | 50/100 [00:50<00:50]")
    status.finished("train@1")
    line = status.line()
    assert line == "sweep 0:00 | wave 1/1: 1/2 done, about 0:00 left | running: 0 50/100", line
    # 50 of 100 epochs in 50 s: 50 s left at that rate.
    status.seen_running["train@0"] -= 50
    assert "about 0:50 left" in status.line()
    status.finished("train@0", "it broke")
    status.close()
    printed = out.getvalue().splitlines()
    assert printed[0].startswith("  done   train@1 (0:00 into wave 1)") and "\r" not in out.getvalue()
    assert printed[1] == f"  FAILED train@0: it broke (log: {logs['train@0']})"
    summary = status.summary({"train@0": "it broke"}, up_to_date=3, results=tmp_path / "results")
    assert "\n  2 stages in 0:00, 1 failed" in summary and "3 run stages were up to date" in summary
    assert "not finished: train@0: it broke" in summary


def test_the_time_left_is_unknown_while_a_stage_has_neither_a_record_nor_progress(tmp_path):
    logs = {"a": tmp_path / "a.log"}
    status = progress.Status(logs, {"a": None}, slots=1, waves=1, stream=io.StringIO(), interval=3600)
    status.start_wave(["a"])
    assert "time left unknown" in status.line()
    logs["a"].write_text("\ra:  25%|##        | 1/4 [00:01<00:03]")
    assert "about " in status.line()
    status.close()


def test_a_stage_s_start_is_noted_within_a_second_though_lines_come_once_a_minute(tmp_path):
    logs = {"a": tmp_path / "a.log"}
    out = io.StringIO()
    status = progress.Status(logs, {"a": None}, slots=1, waves=1, stream=out, interval=60)
    status.start_wave(["a"])
    logs["a"].write_text("\ra:   0%|          | 0/4 [00:00<?]")
    started = time.time()
    while "a" not in status.seen_running and time.time() - started < 10:
        time.sleep(0.1)
    status.close()
    assert status.seen_running["a"] - started < 5 and out.getvalue() == ""
