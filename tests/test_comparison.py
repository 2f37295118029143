"""Dense against its baseline: the difference of top-5 success with a bootstrap interval and a t interval over
seeds, each with a reading only where it excludes 0; and the CPU-hour estimate of a grid from measured timings."""

import json
import math
import re
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from densepolicy import comparison, plots
from densepolicy.cost import budget
from densepolicy.layout import Layout, grid
from densepolicy.metrics import top_k_mean
from densepolicy.params.settings import parse_settings

from conftest import REPO, TINY_HEADS, tiny_params, tiny_settings


def run_of(rates: list[float], episodes: int = 20) -> list[list[bool]]:
    """A run's test points, each with round(rate x episodes) successes."""
    return [[i < round(rate * episodes) for i in range(episodes)] for rate in rates]


def test_a_clear_gap_excludes_zero_and_equal_heads_are_within_the_spread():
    strong = [run_of([0.9, 0.8, 0.9, 0.85, 0.9, 0.8]) for _ in range(3)]
    weak = [run_of([0.1, 0.2, 0.1, 0.15, 0.1, 0.2]) for _ in range(3)]
    difference, low, high = comparison.bootstrap_difference(strong, weak)
    assert difference == pytest.approx(0.87 - 0.15) and 0 < low < difference < high
    assert comparison.verdict(low, high, "Dense", "baseline") == "Dense ahead"
    assert comparison.verdict(-high, -low, "Dense", "baseline") == "baseline ahead"
    # The same runs on both sides differ by 0 in every draw: the starts are shared, so their luck cancels.
    assert comparison.bootstrap_difference(strong, strong) == (0.0, 0.0, 0.0)
    # Equal rates on other starts: within the spread.
    other_starts = [[point[::-1] for point in run] for run in strong]
    difference, low, high = comparison.bootstrap_difference(strong, other_starts)
    assert (
        difference == 0 and low < 0 < high and comparison.verdict(low, high, "Dense", "baseline") == "within the spread"
    )


def random_starts(rng, successes: int, points: int = 10, episodes: int = 20, shared: bool = False) -> list[list[bool]]:
    """A run whose every test point succeeds on `successes` of its `episodes` starts: drawn anew at each point,
    or (`shared`) the same starts at every point, as when some starts are easy and the rest hard."""
    starts = rng.choice(episodes, successes, replace=False)
    picks = [starts if shared else rng.choice(episodes, successes, replace=False) for _ in range(points)]
    return [[k in set(chosen) for k in range(episodes)] for chosen in picks]


def test_the_interval_widens_when_a_runs_test_points_succeed_on_the_same_starts():
    """The 20 starts are the same at every test point: where a run's successes fall on the same starts at each
    (correlated outcomes, as measured: +0.44 to +0.75 across test points), its top-5 rests on 20 starts, not
    on 100 episodes, and resampling the starts as shared units shows it."""
    rng = np.random.default_rng(0)
    theirs = [random_starts(rng, 5) for _ in range(3)]
    independent = [random_starts(rng, 10) for _ in range(3)]
    correlated = [random_starts(rng, 10, shared=True) for _ in range(3)]
    widths = {}
    for name, ours in (("independent", independent), ("correlated", correlated)):
        _, low, high = comparison.bootstrap_difference(ours, theirs)
        widths[name] = high - low
    assert widths["correlated"] > 1.5 * widths["independent"]


def test_runs_evaluated_on_different_numbers_of_starts_share_none_and_are_refused_by_name():
    with pytest.raises(
        ValueError, match=r"^episodes per test point differ \(Dense on hammer-v3: 20, DP3 on hammer-v3: 10\)"
    ):
        comparison.bootstrap_strata([[([run_of([0.5])], 1), ([run_of([0.5], 10)], -1)]],
                                    names=[["Dense on hammer-v3", "DP3 on hammer-v3"]])  # fmt: skip


def test_the_average_over_tasks_is_the_mean_of_their_differences_its_interval_stratified_by_task():
    rng = np.random.default_rng(1)
    sides = {task: ([random_starts(rng, k + seed, shared=True) for seed in (-1, 0, 1)],
                    [random_starts(rng, 5 + seed, shared=True) for seed in (0, 1, 2)])
             for task, k in (("hammer-v3", 15), ("box-close-v3", 10))}  # fmt: skip
    sides["shelf-place-v3"] = ([run_of([0.5])], [])  # one side only: left out of the average
    row = comparison.average("baseline", "dense-pointcloud", "diffusion-pointcloud", sides)
    per_task = [comparison.row("baseline", t, "dense-pointcloud", "diffusion-pointcloud", *sides[t])
                for t in ("hammer-v3", "box-close-v3")]  # fmt: skip
    assert (row["task"], row["tasks"], row["seeds"], row["reference_seeds"]) == ("Avg", 2, 3, 3)
    assert row["difference"] == pytest.approx(np.mean([r["difference"] for r in per_task]))
    assert row["top5"] == pytest.approx(np.mean([r["top5"] for r in per_task]))
    # Averaging two independent tasks narrows the interval below either task's own.
    assert row["high"] - row["low"] < min(r["high"] - r["low"] for r in per_task)
    assert row["t_low"] < row["difference"] < row["t_high"]
    # The paper's Avg over the same two tasks (Table 1: 3D Dense 100 and 69, DP3 76 and 42).
    assert (row["paper_top5"], row["paper_reference_top5"]) == pytest.approx((84.5, 59))


def test_the_top5_is_dp3s_the_best_five_test_points_and_seeds_widen_the_interval():
    late = run_of([0, 0, 0, 0, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5])  # learns late: top-5 0.5, plain mean 0.3
    assert comparison._top5_mean([late]) == pytest.approx(0.5)
    spread_seeds = [run_of([0.8] * 6), run_of([0.2] * 6), run_of([0.5] * 6)]
    same_seeds = [run_of([0.5] * 6)] * 3
    _, low_spread, high_spread = comparison.bootstrap_difference(spread_seeds, same_seeds)
    _, low_same, high_same = comparison.bootstrap_difference(same_seeds, same_seeds)
    assert high_spread - low_spread > 2 * (high_same - low_same)


def test_the_t_interval_over_seeds_is_welchs_and_wider_than_the_bootstrap_for_three_seeds():
    """Box Close's shape in the evidence grid: seeds 71/48/64 against 41/47/47. The bootstrap's interval
    excludes 0; Welch's t over the seeds (scipy's own test as the reference) holds it."""
    ours = [run_of([rate] * 5) for rate in (0.71, 0.48, 0.64)]
    theirs = [run_of([rate] * 5) for rate in (0.41, 0.47, 0.47)]
    welch = stats.ttest_ind([0.70, 0.50, 0.65], [0.40, 0.45, 0.45], equal_var=False).confidence_interval()
    assert comparison.seed_interval(ours, theirs) == pytest.approx((welch.low, welch.high))  # 20 episodes round
    difference, low, high = comparison.bootstrap_difference(ours, theirs)
    t_low, t_high = comparison.seed_interval(ours, theirs)
    assert t_low < 0 < low and t_high - t_low > high - low
    row = comparison.row("baseline", "box-close-v3", "Dense", "DP3", ours, theirs)
    assert (row["reading"], row["t_reading"]) == ("Dense ahead", "within the spread")
    # Seeds that do not spread give the difference itself; one seed on a side gives no interval.
    assert comparison.seed_interval([run_of([0.5])] * 2, [run_of([0.25])] * 3) == (0.25, 0.25)
    assert all(map(math.isnan, comparison.seed_interval(ours[:1], theirs)))


def test_a_lead_is_claimed_only_where_both_intervals_find_it():
    def said(reading, t_reading):
        return comparison.claim(SimpleNamespace(reading=reading, t_reading=t_reading))

    assert said("Dense ahead", "Dense ahead") == "Dense ahead"
    assert said("Dense ahead", "within the spread") == "Dense ahead by the bootstrap only"
    assert said("within the spread", "DP3 ahead") == "DP3 ahead by the t interval only"
    assert said("within the spread", "within the spread") == "within the spread"
    # One seed a side: the bootstrap's reading, which says that it holds the episodes' spread only.
    one_seed = "Dense ahead (one seed each: starts only)"
    assert said(one_seed, "needs 2 seeds a side") == one_seed


def test_the_interval_is_seeded_the_same_runs_give_the_same_interval():
    a, b = [run_of([0.6, 0.5, 0.7])], [run_of([0.4, 0.5, 0.3])]
    assert comparison.bootstrap_difference(a, b) == comparison.bootstrap_difference(a, b)


def write_run(run, rates, epoch_seconds=2.0, eval_seconds=40.0, workers=1):
    points = [
        {"epoch": 1 + i, "success_rate": r, "successes": run_of([r], 4)[0], "env_steps": 40}
        for i, r in enumerate(rates)
    ]
    run.evaluation.parent.mkdir(parents=True, exist_ok=True)
    identity = {"variant": run.variant, "task": run.task, "seed": run.seed, "scale": run.layout.scale, "episodes": 4}
    scores = {"top5_success": top_k_mean(rates), "final_success": rates[-1]}
    run.evaluation.write_text(json.dumps(identity | scores | {"test_points": points}))
    run.train_timing.parent.mkdir(parents=True, exist_ok=True)
    run.train_timing.write_text("".join(json.dumps({"epoch": e, "seconds": epoch_seconds}) + "\n" for e in (1, 2)))
    run.eval_timing.write_text(json.dumps({"seconds": eval_seconds, "workers": workers, "test_points": []}))


def test_the_comparison_table_reads_not_yet_until_both_heads_have_runs(workdir):
    settings = tiny_settings(variants=["dense-state", "diffusion-state"], seeds=[0])
    runs = grid(settings, workdir)

    def cells():  # the one row, as the notebooks and the README show it
        return list(plots.comparison_table(comparison.table(settings, workdir), "baseline").iloc[0])

    assert cells() == ["0 / 0", "not yet", "not yet", "", "", "not yet", "", "not yet"]
    dense, diffusion = runs
    write_run(dense, [1.0, 1.0])  # one side in: its top-5 shows, the difference waits for the other
    assert cells() == ["1 / 0", "100", "not yet", "", "", "not yet", "", "not yet"]
    write_run(diffusion, [0.0, 0.0])
    assert cells() == ["1 / 1", "100", "0", "", "+100 [+100, +100]", "dense-state ahead (one seed each: starts only)",
                       "", "needs 2 seeds a side"]  # fmt: skip


def test_dense_is_the_first_side_against_a_baseline_and_the_second_against_an_ablation(workdir):
    params = tiny_params(variants=["dense-state", "diffusion-state", "next_token-state"], seeds=[0])
    params["variants"]["next_token-state"] = params["variants"]["dense-state"] | {
        "method": "next_token",
        "head": TINY_HEADS["next_token"],
    }
    settings = parse_settings(params)
    assert comparison.contrasts(settings) == [
        ("baseline", "dense-state", "diffusion-state"),
        ("ablation", "next_token-state", "dense-state"),
    ]
    for run in grid(settings, workdir):
        write_run(run, {"dense-state": [0.5, 0.75], "diffusion-state": [0.25, 0.25]}.get(run.variant, [0.0, 0.0]))
    frame = comparison.table(settings, workdir).set_index("variant")
    assert frame.loc["dense-state", "kind"] == "baseline" and frame.loc["next_token-state", "kind"] == "ablation"
    # Unrounded, so that a table rounds once: top-5 of (0.5, 0.75) is their mean.
    assert frame.loc["dense-state", "top5"] == pytest.approx(62.5) and frame.loc["dense-state", "difference"] == 37.5
    assert frame.loc["next_token-state", "difference"] == pytest.approx(-62.5)


def test_an_interval_end_that_excludes_zero_by_a_fraction_keeps_its_sign_in_print():
    assert plots.difference_text(16.0, 0.33, 27.3) == "+16 [+0.3, +27]"
    assert plots.difference_text(-16.0, -27.3, -0.33) == "-16 [-27, -0.3]"
    assert plots.difference_text(4.0, 0.0, 13.0) == "+4 [+0, +13]"  # holds 0: whole numbers
    assert plots.difference_text(11.3, -10.0, 29.7) == "+11 [-10, +30]"


def test_rescoring_the_same_runs_tells_the_budget_and_the_protocol_apart(workdir):
    settings = tiny_settings(variants=["dense-state", "diffusion-state"], seeds=[0, 1])
    for run in grid(settings, workdir):  # test points at epochs 1, 2, 3: Dense learns late, the baseline peaks early
        write_run(run, {"dense-state": [0.0, 0.5, 1.0], "diffusion-state": [0.75, 0.75, 0.25]}[run.variant])
    frame = comparison.rescored(settings, workdir, budget=1).set_index("kind")
    assert list(frame.index) == [
        "DP3's: top-5 of every test point",
        "the last test point",
        "top-5 of the test points up to epoch 1",
    ]
    assert list(frame["difference"]) == pytest.approx([50 - 175 / 3, 75, -75])
    assert list(frame["reading"][1:]) == ["dense-state ahead", "diffusion-state ahead"]
    # The first scoring is the profile's own table's.
    assert frame.iloc[0]["difference"] == comparison.table(settings, workdir).iloc[0]["difference"]


def test_a_scoring_that_keeps_no_test_point_of_a_run_is_refused_by_name(workdir):
    settings = tiny_settings(variants=["dense-state", "diffusion-state"], seeds=[0])
    runs = grid(settings, workdir)
    for run in runs:
        write_run(run, [0.5, 0.5])  # epochs 1 and 2
    with pytest.raises(ValueError, match=rf"{runs[0].evaluation}: none of its test points \(epochs \[1, 2\]\)"):
        comparison.rescored(settings, workdir, budget=0)


def test_a_variant_without_dense_of_its_modality_has_nothing_to_be_compared_with(workdir):
    settings = tiny_settings(variants=["diffusion-state"], seeds=[0])
    assert comparison.contrasts(settings) == [] and comparison.table(settings, workdir).empty


def test_across_profiles_each_side_reads_its_own_profiles_runs(tmp_path):
    ours = tiny_settings(variants=["dense-state"], seeds=[0, 1])
    theirs = tiny_settings(variants=["dense-state"], seeds=[0])
    ours_layout, theirs_layout = Layout(tmp_path / "a"), Layout(tmp_path / "b")
    for run in grid(ours, ours_layout):
        write_run(run, [1.0, 1.0])
    for run in grid(theirs, theirs_layout):
        write_run(run, [0.0, 0.0])
    task = grid(ours, ours_layout)[0].task
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(comparison.Layout, "of", lambda s: ours_layout if s is ours else theirs_layout)
        row = comparison.across(task, (ours, "dense-state"), (theirs, "dense-state"))
    assert row["kind"] == "across profiles" and (row["seeds"], row["reference_seeds"]) == (2, 1)
    assert row["difference"] == 100 and row["reading"].endswith("dense-state ahead")


def test_whether_a_change_favours_one_head_is_the_difference_of_the_heads_gains(tmp_path):
    heads = ["dense-state", "diffusion-state"]
    changed, base = (tiny_settings(variants=heads, seeds=[0, 1, 2]) for _ in range(2))
    layouts = {id(changed): Layout(tmp_path / "changed"), id(base): Layout(tmp_path / "base")}
    rates = {  # each seed's success at both test points, 4 episodes each
        (id(base), "dense-state"): [0.0, 0.25, 0.0], (id(base), "diffusion-state"): [0.25, 0.25, 0.5],
        (id(changed), "dense-state"): [0.5, 0.75, 0.5], (id(changed), "diffusion-state"): [0.75, 0.75, 1.0],
    }  # fmt: skip

    def write(settings, variant):
        for run, rate in zip([r for r in grid(settings, layouts[id(settings)]) if r.variant == variant],
                             rates[id(settings), variant]):  # fmt: skip
            write_run(run, [rate, rate])

    task = grid(base, layouts[id(base)])[0].task
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(comparison.Layout, "of", lambda s: layouts[id(s)])
        for settings in (base, changed):
            write(settings, "dense-state")
        write(base, "diffusion-state")
        waiting = comparison.interaction(task, *heads, changed, base)
        assert (waiting["top5"], waiting["reading"]) == (pytest.approx(50), "not yet")
        write(changed, "diffusion-state")
        gains = [comparison.across(task, (changed, head), (base, head)) for head in heads]
        both = comparison.interaction(task, *heads, changed, base)
        rates[id(changed), "dense-state"] = [1.0, 1.0, 1.0]  # now Dense gains 92 points and DP3 none
        rates[id(changed), "diffusion-state"] = rates[id(base), "diffusion-state"]
        for head in heads:
            write(changed, head)
        one = comparison.interaction(task, *heads, changed, base)
    # Both heads gain 50 points: each gain alone is a lead, and the difference of the gains holds 0.
    assert [g["difference"] for g in gains] == pytest.approx([50, 50])
    assert all(g["reading"].endswith("ahead") for g in gains)
    assert (both["top5"], both["reference_top5"], both["difference"]) == pytest.approx((50, 50, 0))
    assert both["reading"] == both["t_reading"] == "within the spread"
    assert (one["reference_top5"], one["difference"]) == (0, pytest.approx(275 / 3))
    assert one["reading"] == one["t_reading"] == "dense-state ahead" and one["kind"] == "interaction"
    table = plots.comparison_table(pd.DataFrame([both]), "interaction")
    assert list(table.columns[1:3]) == ["gain", "against: gain"] and list(table.iloc[0, 1:3]) == ["+50", "+50"]


def test_against_another_profile_sets_each_variant_against_its_partner_and_reads_the_interaction(tmp_path):
    heads = ["dense-state", "diffusion-state"]
    changed = tiny_settings(variants=heads, seeds=[0, 1])
    params = tiny_params(variants=["dense_other-state", "diffusion-state"], seeds=[0, 1])
    params["variants"]["dense_other-state"] = params["variants"]["dense-state"]
    base = parse_settings(params)
    layouts = {id(changed): Layout(tmp_path / "changed"), id(base): Layout(tmp_path / "base")}
    rates = {"dense-state": 1.0, "diffusion-state": 0.5, "dense_other-state": 0.25}
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(comparison.Layout, "of", lambda s: layouts[id(s)])
        for settings in (changed, base):
            for run in grid(settings, layouts[id(settings)]):
                write_run(run, [rates[run.variant] if settings is changed else 0.25] * 2)
        task = grid(changed, layouts[id(changed)])[0].task
        same_names = comparison.against(changed, base)
        paired = comparison.against(changed, base, {"dense-state": "dense_other-state"})
        expected = [
            comparison.across(task, (changed, "dense-state"), (base, "dense_other-state")),
            comparison.across(task, (changed, "diffusion-state"), (base, "diffusion-state")),
            comparison.interaction(task, *heads, changed, base, {"dense-state": "dense_other-state"}),
        ]
    # Without a partner named, Dense has none in the base profile: only DP3's row, and no interaction.
    assert list(same_names["variant"]) == ["quick/diffusion-state"]
    assert list(paired["kind"]) == ["across profiles", "across profiles", "interaction"]
    assert list(paired["reference"][:2]) == ["quick/dense_other-state", "quick/diffusion-state"]
    pd.testing.assert_frame_equal(paired, pd.DataFrame(expected, columns=comparison.COLUMNS))
    # Dense gains 75 points and DP3 25: the interaction is the difference of the two gains.
    assert (paired.iloc[2]["top5"], paired.iloc[2]["reference_top5"], paired.iloc[2]["difference"]) == (75, 25, 50)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--pair", "a=b"], "--pair needs --against PARAMS"),
        (["--against", "params-evidence.yaml", "--pair", "dense-pointcloud=nope"],
         "--pair 'dense-pointcloud=nope': params-evidence.yaml trains no variant 'nope'"),
        (["--against", "params-evidence.yaml", "--pair", "dense-pointcloud"], "trains no variant '' (expected VARIANT=OTHER)"),
        (["--budget", "0"], "--budget 0: expected a whole number of epochs"),
        (["--against", "params-nowhere.yaml"], "params-nowhere.yaml"),
    ],
)  # fmt: skip
def test_the_command_refuses_a_bad_argument_in_one_line_before_reading_any_run(argv, message, monkeypatch):
    monkeypatch.chdir(REPO)
    with pytest.raises(SystemExit, match=re.escape(message)):
        comparison.main(["--params", "params-evidence-ourobs.yaml", *argv])


def test_the_t_interval_of_a_difference_of_differences_is_welch_satterthwaites_over_four_sides():
    sides = [[0.5, 0.6, 0.8], [0.1, 0.2], [0.3, 0.3, 0.4, 0.6], [0.0, 0.2, 0.2]]
    signs = [1, -1, -1, 1]
    terms = [([run_of([rate], 10) for rate in rates], sign) for rates, sign in zip(sides, signs)]
    means = [np.mean(rates) for rates in sides]
    variances = [np.var(rates, ddof=1) / len(rates) for rates in sides]
    dof = sum(variances) ** 2 / sum(v**2 / (len(r) - 1) for v, r in zip(variances, sides))
    half = stats.t.ppf(0.975, dof) * math.sqrt(sum(variances))
    contrast = sum(sign * mean for sign, mean in zip(signs, means))
    assert comparison.welch_interval(terms) == pytest.approx((contrast - half, contrast + half))
    assert all(map(math.isnan, comparison.welch_interval(terms[:3] + [(terms[3][0][:1], 1)])))


def test_the_estimate_scales_measured_epoch_and_env_step_costs_to_the_planned_grid(workdir):
    measured = tiny_settings(variants=["dense-state", "diffusion-state"], seeds=[0])
    for run in grid(measured, workdir):
        write_run(run, [0.5, 0.5], epoch_seconds=3.6, eval_seconds=80.0, workers=2)
    planned = tiny_settings(variants=["dense-state", "diffusion-state"], seeds=[0, 1], epochs=1000)
    text = budget.markdown(planned, measured, workdir)
    # 1000 epochs x 3.6 s = 1 h; test points x 20 episodes x 10 steps x (80 s x 2 workers / 80 steps) / 3600.
    points = len(planned.budget(extra=False).test_points)
    evaluation = points * planned.evaluate.episodes * 10 * 2.0 / 3600
    assert f"| `dense-state` | {grid(planned, workdir)[0].task} | 2 | 1.00 | {evaluation:.2f} | measured |" in text
    assert "4 runs" in text


def test_the_runs_finished_so_far_are_set_against_their_estimate(workdir, tmp_path):
    settings = tiny_settings(variants=["dense-state", "diffusion-state"], seeds=[0])
    runs = grid(settings, workdir)
    for run in runs:  # each: 2 epochs of 30 min, and 15 min of evaluation on 2 workers
        write_run(run, [0.5, 0.5], epoch_seconds=1800.0, eval_seconds=900.0, workers=2)
    measured = budget._measured(settings, workdir)
    estimate = sum(sum(budget._cost_of(run, settings, measured, settings.variants)[:2]) for run in runs)
    text = budget.markdown(settings, settings, workdir, workdir)
    assert text.endswith(
        f"Spent so far: 2 of 2 runs, 2.0 hours of training and 1.0 of evaluation by their own timings (wall time, "
        f"evaluation's times its workers: a run slowed by other jobs counts its waits), against {estimate:.1f} "
        "CPU-hours estimated for those runs."
    )
    assert "Spent so far" not in budget.markdown(settings, settings, workdir, Layout(tmp_path / "elsewhere"))
    total, spent = text.split("\n")[-2:]  # without the tables: the two lines under them, each a paragraph
    assert budget.markdown(settings, settings, workdir, workdir, tables=False) == f"{total}\n\n{spent}"


def test_a_variant_never_measured_is_named(workdir):
    planned = tiny_settings(variants=["dense-state"], seeds=[0])
    with pytest.raises(ValueError, match=r"no measured run of dense-state to estimate it from"):
        budget.markdown(planned, planned, workdir)
