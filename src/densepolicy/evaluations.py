"""A run's eval.json, read and checked where it is read: by aggregate, the comparisons, the budget and the
README's blocks. Every number in a table comes from a file that a stage wrote, so a file that no evaluation of
this run could have written (another run's, a damaged one, one older than the run's training) stops the reader
in one line that names the file, what is wrong, and the stage that writes it again.

What `evaluate` writes: the run's identity (variant, task, seed, scale), `episodes` per test point, and per test
point its epoch, the episodes' successes in the order of their starts, their rate and the environment steps;
then the top-5 (DP3's metric) and the last test point's rate, both recomputed here from the rates.
"""

from __future__ import annotations

import json
import math

from .layout import Run
from .metrics import top_k_mean
from .recorded import Lock

TOLERANCE = 1e-9  # a rate or mean written by evaluate, read back: JSON keeps a float's repr exactly


def read_evaluation(run: Run) -> dict:
    """`run`'s eval.json, checked: its identity is the run's, every test point's successes are true/false, as
    many as its episodes, and its rate and the file's top-5 and final rates are theirs; where the run's training
    log is here, its last test point is the log's last epoch, and where dvc.lock records this evaluation, it
    scored the checkpoints of the training on disk (`Lock.check_evaluation_current`). A ValueError in one line
    otherwise."""
    path = run.evaluation
    redo = f"rerun `dvc repro {run.evaluate_stage}`"
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"{path}: not JSON ({error.msg} at line {error.lineno}); {redo}") from None
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not text; {redo}") from None

    def bad(what: str) -> ValueError:
        return ValueError(f"{path}: {what}; {redo}")

    if not isinstance(data, dict):
        raise bad(f"expected a mapping, got {type(data).__name__}")
    identity = {"variant": run.variant, "task": run.task, "seed": run.seed}
    identity |= {"scale": run.layout.scale} if run.layout.scale else {}
    for key, expected in identity.items():
        if data.get(key) != expected:
            raise bad(f"{key} is {data.get(key)!r}, expected {expected!r}: another run's evaluation")
    episodes = data.get("episodes")
    if not _count(episodes):
        raise bad(f"episodes: expected an integer >= 1, got {episodes!r}")
    points = data.get("test_points")
    if not isinstance(points, list) or not points:
        raise bad(f"test_points: expected a non-empty list, got {points!r}")
    for i, point in enumerate(points):
        _check_point(point, episodes, f"test_points[{i}]", bad)
    epochs = [point["epoch"] for point in points]
    if epochs != sorted(set(epochs)):
        raise bad(f"test_points: epochs {epochs}, expected increasing")
    trained = _last_epoch(run)
    if trained is not None and epochs[-1] != trained:
        raise bad(f"its last test point is epoch {epochs[-1]}, but {run.train_log.name} ends at epoch {trained}: an "
                  "evaluation of another training")  # fmt: skip
    Lock.of(run.layout.root).check_evaluation_current(run)
    rates = [point["success_rate"] for point in points]
    for key, expected in (("top5_success", top_k_mean(rates)), ("final_success", rates[-1])):
        if not _rate(data.get(key)) or abs(data[key] - expected) > TOLERANCE:
            raise bad(f"{key} is {data.get(key)!r}, but its test points' rates give {expected!r}")
    return data


def _check_point(point, episodes: int, at: str, bad) -> None:
    if not isinstance(point, dict):
        raise bad(f"{at}: expected a mapping, got {point!r}")
    successes = point.get("successes")
    if not isinstance(successes, list) or not all(isinstance(s, bool) for s in successes):
        raise bad(f"{at}.successes: expected a list of true/false, one per episode")
    if len(successes) != episodes:
        raise bad(f"{at}: {len(successes)} successes, expected one per episode ({episodes})")
    if not _count(point.get("epoch")):
        raise bad(f"{at}.epoch: expected an integer >= 1, got {point.get('epoch')!r}")
    rate = point.get("success_rate")
    if not _rate(rate):
        raise bad(f"{at}.success_rate: expected a number in [0, 1], got {rate!r}")
    if abs(rate - sum(successes) / episodes) > TOLERANCE:
        raise bad(f"{at}.success_rate is {rate!r}, but its successes give {sum(successes) / episodes!r}")
    steps = point.get("env_steps")
    if not _count(steps) or steps < episodes:
        raise bad(f"{at}.env_steps: expected an integer >= its {episodes} episodes, got {steps!r}")


def _last_epoch(run: Run) -> int | None:
    """The last epoch of the run's training log, None where there is no readable one (the log is checked where
    it is written and read for training; here it only dates the evaluation)."""
    try:
        return json.loads(run.train_log.read_text().splitlines()[-1])["epoch"]
    except (OSError, IndexError, KeyError, TypeError, ValueError):
        return None


def _count(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 1


def _rate(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value) and 0 <= value <= 1
