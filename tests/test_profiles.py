"""Profiles as overlays: each params-*.yaml holds only what it changes over the profile it extends, the
materialised profile is what DVC tracks, and every committed profile is whole (nothing it committed is
pending in a fresh clone)."""

import functools
import re
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml
from dvc.utils.serialize import parse_yaml

from densepolicy.fields import SettingsError
from densepolicy.params.files import materialise, read_params
from densepolicy.params.settings import load_settings

REPO = Path(__file__).resolve().parents[1]
PROFILES = sorted(path.name for path in REPO.glob("params*.yaml"))
# Read as DVC reads it (YAML 1.2: `1e-06` is a number there, a string to PyYAML).
LOCK = parse_yaml((REPO / "dvc.lock").read_text(), "dvc.lock")["stages"]


def scale_of(stage: str, scales: list[str]) -> str | None:
    """The profile a lock entry belongs to: its matrix key starts with the profile's name (the longest
    that fits: `cpu-plateau-...` is cpu-plateau's, not cpu's)."""
    key = stage.partition("@")[2]
    fitting = [scale for scale in scales if key == scale or key.startswith(f"{scale}-")]
    return max(fitting, key=len) if fitting else None


@functools.cache
def profile_scales() -> dict[str, str]:
    return {name: read_params(REPO / name)[0]["scale"] for name in PROFILES}


def lookup(params: dict, dotted: str):
    value = params
    for part in dotted.split("."):
        value = value[part]
    return value


def test_every_profile_materialises_and_parses():
    for name in PROFILES:
        settings = load_settings(REPO / name)
        assert settings.scale, name
    assert any("extends" in (REPO / name).read_text() for name in PROFILES)


def test_every_committed_stage_ran_with_the_values_its_profile_materialises_to():
    """The overlays are today's profiles: a key the lock records for a profile's stage has the value the
    profile gives it, so converting a profile to an overlay left nothing pending."""
    materialised = [parse_yaml(materialise(REPO / name)[0], name) for name in PROFILES]
    profiles = {params["scale"]: params for params in materialised}
    checked, stale = 0, set().union(*STALE.values())
    for stage, entry in LOCK.items():
        if stage in stale:  # recorded under other values, which is why it is stale
            continue
        scale = scale_of(stage, list(profiles))
        for key, value in entry.get("params", {}).get("params.yaml", {}).items():
            assert scale is not None, f"{stage}: no profile named by its matrix key"
            assert lookup(profiles[scale], key) == value, f"{stage}: {key}"
            checked += 1
    assert checked > 1000


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


BASE = """\
heads:
  dense: &dense_head {n_layers: 4, dropout: 0.1}
optimizers:
  dense: &dense_optim {lr: 3.0e-4, ema: false}
variants:
  a: {head: *dense_head, optim: *dense_optim}
  b: {head: {<<: *dense_head, dropout: 0.2}, optim: *dense_optim}
train: {epochs: 100, seeds: [0, 1, 2], note: null}
"""


def test_the_profiles_page_has_a_row_for_every_profile_file_under_its_scale():
    page = (REPO / "docs" / "pipeline-and-profiles.md").read_text()
    rows = dict(re.findall(r"^\| `([\w-]+)` \| `(params[\w-]*\.yaml)`", page, re.MULTILINE))
    assert {file: scale for scale, file in rows.items()} == profile_scales()


def test_an_anchor_changed_where_it_is_defined_changes_every_alias_and_merge(tmp_path):
    write(tmp_path, "base.yaml", BASE)
    top = write(
        tmp_path, "top.yaml", "extends: base.yaml\nscale: top\nheads: {dense: {n_layers: 2}}\ntrain: {seeds: [0]}\n"
    )
    params, _ = read_params(top)
    assert params["variants"]["a"]["head"] == {"n_layers": 2, "dropout": 0.1}
    assert params["variants"]["b"]["head"] == {"n_layers": 2, "dropout": 0.2}
    assert params["train"] == {"epochs": 100, "seeds": [0], "note": None}


def test_a_mapping_reached_through_an_alias_changes_there_only(tmp_path):
    write(tmp_path, "base.yaml", BASE)
    top = write(tmp_path, "top.yaml", "extends: base.yaml\nscale: top\nvariants: {a: {optim: {lr: 1.0e-4}}}\n")
    params, _ = read_params(top)
    assert params["variants"]["a"]["optim"] == {"lr": 1e-4, "ema": False}
    assert params["variants"]["b"]["optim"] == params["optimizers"]["dense"] == {"lr": 3e-4, "ema": False}


def test_the_materialised_text_keeps_anchor_names_and_values_as_written(tmp_path):
    write(tmp_path, "base.yaml", BASE)
    top = write(tmp_path, "top.yaml", "extends: base.yaml\nscale: top\ntrain: {epochs: 300}\n")
    text, _ = materialise(top)
    assert "&dense_head" in text and "*dense_optim" in text and "lr: 3.0e-4" in text
    assert "extends" not in text and yaml.safe_load(text)["train"]["epochs"] == 300


def test_unset_removes_a_key_and_null_is_a_value(tmp_path):
    write(tmp_path, "base.yaml", BASE)
    top = write(tmp_path, "top.yaml", "extends: base.yaml\nscale: top\ntrain:\n  epochs: !unset\n  seeds: null\n")
    assert read_params(top)[0]["train"] == {"seeds": None, "note": None}
    bad = write(tmp_path, "bad.yaml", "extends: base.yaml\nscale: top\ntrain:\n  epoch: !unset\n")
    with pytest.raises(SettingsError, match=r"bad\.yaml, line 4: train\.epoch: !unset, but the extended profile has no such key$"):  # fmt: skip
        read_params(bad)


BAD_FILES = {
    "duplicate key": ("train:\n  epochs: 1\n  seeds: [0]\n  epochs: 2\n", r"x\.yaml, lines 2 and 4: train\.epochs is written twice"),
    "duplicate section": ("train: {}\nscale: a\ntrain: {}\n", r"x\.yaml, lines 1 and 3: train is written twice"),
    "extends itself": ("extends: x.yaml\n", r"x\.yaml: `extends` comes back to itself"),
    "extends nothing": ("extends: missing.yaml\n", r"missing\.yaml: no params file \(extended by "),
    "extends not a path": ("extends: [a]\n", r"x\.yaml, line 1: extends: expected the path of a params file$"),
    "overlay without its own scale": (
        "extends: base.yaml\ntrain: {epochs: 7}\n",
        r"x\.yaml: scale: missing; a profile that `extends` another must name its own, or its runs would overwrite "
        r"those of .*base\.yaml \(scale base\)$",
    ),
    "not a mapping": ("- a\n", r"x\.yaml: expected a mapping of sections"),
    "unset without a base": ("train: !unset\n", r"x\.yaml: could not determine a constructor for the tag '!unset'"),
}  # fmt: skip


@pytest.mark.parametrize("case", BAD_FILES)
def test_a_bad_params_file_is_one_line_naming_the_file_and_line(tmp_path, case):
    text, message = BAD_FILES[case]
    write(tmp_path, "base.yaml", "scale: base\ntrain: {epochs: 1}\n")
    path = write(tmp_path, "x.yaml", text)
    with pytest.raises((SettingsError, FileNotFoundError), match=message) as error:
        read_params(path)
    assert "\n" not in str(error.value)


def test_a_settings_error_names_the_line_and_a_key_at_the_wrong_depth_where_it_belongs(tmp_path):
    text = (
        (REPO / "params-evidence.yaml")
        .read_text()
        .replace("extends: params-paper.yaml", f"extends: {REPO}/params-paper.yaml")
    )
    wrong_depth = write(tmp_path, "p.yaml", text.replace("evaluate:\n", "evaluate:\n  epochs: 3\n"))
    with pytest.raises(SettingsError, match=r"^evaluate\.epochs: unknown key; expected one of episodes, .*; `epochs` is a key of train \(.*p\.yaml, line \d+\)$"):  # fmt: skip
        load_settings(wrong_depth)
    # The overlay's line for what the overlay wrote, the extended file's for the rest.
    zero = write(tmp_path, "q.yaml", f"extends: {REPO}/params-paper.yaml\nscale: q\ndemos: {{n_obs: 1}}\n")
    with pytest.raises(SettingsError, match=r"^demos\.n_obs: unknown key; .* \(.*q\.yaml, line 3\)$"):
        load_settings(zero)
    no_demos = write(tmp_path, "r.yaml", f"extends: {REPO}/params-paper.yaml\nscale: r\ndemos: {{n_demos: 0}}\n")
    with pytest.raises(SettingsError, match=r"^demos\.n_demos: expected an integer >= 1, got 0 \(.*r\.yaml, line 3\)$"):
        load_settings(no_demos)
    paper_line = write(tmp_path, "s.yaml", f"extends: {REPO}/params-paper.yaml\nscale: s\ntrain: {{epochs: 100}}\n")
    with pytest.raises(SettingsError, match=r"^train\.eval_every: .* \(.*params-paper\.yaml, line \d+\)$"):
        load_settings(paper_line)


def test_make_writes_the_materialised_profile_over_params_yaml(tmp_path):
    for name in ("Makefile", "environment.lock", *PROFILES):
        shutil.copy2(REPO / name, tmp_path / name)
    venv = REPO / ".venv"
    done = subprocess.run(
        ["make", "-s", "profile-params", "PROFILE=cpu-plateau", f"VENV={venv}"],
        cwd=tmp_path, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    written = (tmp_path / "params.yaml").read_text()
    assert written.startswith("# Materialised from params-cpu-plateau.yaml")
    assert yaml.safe_load(written) == read_params(REPO / "params-cpu-plateau.yaml")[0]


def tracked_tree(destination: Path) -> None:
    """The checkout's files that git tracks or would (not data/, runs/, .venv): what a fresh clone holds."""
    listed = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=REPO, capture_output=True, check=True,
    ).stdout.decode().split("\0")  # fmt: skip
    for name in filter(None, listed):
        source = REPO / name
        if source.is_file():
            (destination / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, destination / name)
    subprocess.run(["git", "init", "-q"], cwd=destination, check=True)


@pytest.fixture(scope="module")
def fresh_clone(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("clone")
    tracked_tree(root)
    return root


# Committed stages known to be stale, each with why: the test fails if one more is, or one of these is not.
# None today: every committed profile's lock entries are current (cpu-plateau's were rerun on 2026-12-20).
STALE: dict[str, set[str]] = {}


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # DVC's own, hundreds per stage graph
@pytest.mark.parametrize("name", PROFILES)
def test_no_committed_stage_of_a_profile_is_pending_in_a_fresh_clone(fresh_clone, name, monkeypatch):
    """`sweep --allow-missing --dry-run` with the profile's params: a stage the lock records for it must
    not be pending (its committed result would be recomputed), but for the ones STALE names. Stages the
    lock does not hold yet (a grid still running) are pending by design; the docs say what each profile
    still lacks."""
    from dvc.repo import Repo

    from densepolicy.sweep import find_pending

    text, _ = materialise(REPO / name)
    (fresh_clone / "params.yaml").write_text(text)
    monkeypatch.chdir(fresh_clone)  # DVC resolves a stage's paths from the working directory
    with Repo(str(fresh_clone)) as repo:
        plan = find_pending(repo, allow_missing=True)
        stages = {stage.addressing for stage in repo.index.stages}
    # A committed demos stage that an uncommitted run needs is pending for that alone (it remakes a missing
    # store, the committed hash): the sweep's plan holds it, but it is not stale.
    pending = {*plan.upstream, *(stage.name for wave in plan.waves for stage in wave), *plan.after}
    stale = plan.stale
    assert stale <= pending
    assert stale & set(LOCK) == STALE.get(name, set()), f"{name}: committed stages stale"
    scales = profile_scales()
    committed = {stage for stage in LOCK if scale_of(stage, list(scales.values())) == scales[name]}
    assert committed <= stages, f"{name}: lock entries of stages the profile no longer has"
