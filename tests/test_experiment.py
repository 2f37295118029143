"""`make experiment`: an overlay of a profile with its own scale and Hydra-style overrides, checked before it runs."""

import shutil
import subprocess
import sys

import pytest

from densepolicy.experiment import override, split_key, write_experiment
from densepolicy.params.files import UNSET
from densepolicy.params.settings import load_settings

from conftest import REPO


@pytest.fixture
def root(tmp_path):
    for name in ("params.yaml", "params-evidence.yaml", "params-paper.yaml", "params.schema.json"):
        shutil.copy(REPO / name, tmp_path / name)
    return tmp_path


def test_overrides_read_values_as_yaml_with_numbers_as_hydra_reads_them():
    assert override("train.epochs=3") == ("train.epochs", 3)
    assert override("variants.dense-pointcloud.optim.lr=3e-4") == ("variants.dense-pointcloud.optim.lr", 3e-4)
    assert override("train.tasks=[reach-v3,hammer-v3]") == ("train.tasks", ["reach-v3", "hammer-v3"])
    assert override("variants.x.optim={lr: 1e-3, ema: false}") == ("variants.x.optim", {"lr": 1e-3, "ema": False})
    assert override("~train.extra_variants") == ("train.extra_variants", UNSET)
    for bad, expected in (("train.epochs", "expected key.path=value"), ("=3", "expected key.path=value"),
                          ("train..epochs=3", "expected key.path=value"), ("train.tasks=[a", "is not YAML"),
                          ("~", "expected ~key.path")):  # fmt: skip
        with pytest.raises(ValueError, match=expected):
            override(bad)


def test_a_key_path_matches_the_longest_key_the_profile_has_so_a_variant_name_may_hold_dots():
    base = {"variants": {"dense.v2": {"optim": {"lr": 1}}, "dense": {}}}
    assert split_key("variants.dense.v2.optim.lr", base) == ["variants", "dense.v2", "optim", "lr"]
    assert split_key("variants.dense.optim.lr", base) == ["variants", "dense", "optim", "lr"]
    assert split_key("train.new_key", base) == ["train", "new_key"]


def test_the_overlay_is_its_own_profile_with_the_overrides_and_a_rerun_reuses_it(root):
    overrides = [
        "train.epochs=3",
        "train.eval_every=1",
        "train.tasks=[hammer-v3]",
        "variants.dense-pointcloud.optim.lr=3e-4",
    ]
    target = write_experiment("try", overrides, "params.yaml", root)
    assert target == root / "params-try.yaml"
    assert target.read_text().startswith("# yaml-language-server: $schema=params.schema.json\n")
    settings = load_settings(target)
    assert (settings.scale, settings.train.epochs, settings.train.eval_every) == ("try", 3, 1)
    assert tuple(settings.train.tasks) == ("hammer-v3",) and settings.variant("dense-pointcloud").optim.lr == 3e-4
    assert settings.variant("dense-state") == load_settings(root / "params.yaml").variant("dense-state")
    assert write_experiment("try", overrides, "params.yaml", root) == target  # the same experiment resumes
    with pytest.raises(ValueError, match=r"params-try\.yaml: an earlier experiment try with other settings"):
        write_experiment("try", ["train.epochs=4", "train.eval_every=1"], "params.yaml", root)
    evidence = write_experiment("lr", ["variants.dense-pointcloud.optim.lr=3e-4"], "evidence", root)
    assert load_settings(evidence).train.epochs == load_settings(root / "params-evidence.yaml").train.epochs


@pytest.mark.parametrize(
    "name, overrides, source, expected",
    [
        ("try", ["train.epoch=3"], "params.yaml", r"^train\.epoch: unknown key; expected one of .*\(\S*params-try\.yaml, line \d+\)$"),
        ("try", ["train.epochs=-3"], "params.yaml", r"^train\.epochs: expected an integer >= 1, got -3 \(\S*params-try\.yaml"),
        ("try", ["train.epochs=3"], "params.yaml", r"^train\.eval_every: 25 is larger than train\.epochs=3"),
        ("quick", ["train.epochs=3"], "params.yaml", r"^NAME=quick: the scale of params\.yaml, whose results the experiment"),
        ("evidence", [], "params.yaml", r"^NAME=evidence: the scale of params-evidence\.yaml"),
        ("Try", [], "params.yaml", r"^NAME='Try': expected lower-case letters"),
        ("try", [], "nope", r"^FROM=nope: no params-nope\.yaml; expected one of params-evidence\.yaml, params-paper\.yaml, params\.yaml$"),
        ("try", ["scale=other"], "params.yaml", r"^--set scale: the experiment's scale is its NAME \(try\)$"),
    ],
)  # fmt: skip
def test_a_bad_experiment_is_one_line_and_writes_nothing(root, name, overrides, source, expected):
    before = sorted(path.name for path in root.iterdir())
    with pytest.raises(ValueError, match=expected):
        write_experiment(name, overrides, source, root)
    assert sorted(path.name for path in root.iterdir()) == before


def test_the_command_refuses_a_bad_key_in_one_line_before_anything_runs(root):
    done = subprocess.run([sys.executable, "-m", "densepolicy.experiment", "try", "--set", "train.epoch=3"],
                          cwd=root, capture_output=True, text=True)  # fmt: skip
    assert done.returncode == 1 and "Traceback" not in done.stderr
    assert done.stderr.strip().startswith("error: train.epoch: unknown key;") and len(done.stderr.splitlines()) == 1
    assert not (root / "params-try.yaml").exists()
