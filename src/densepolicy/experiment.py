"""Your own experiment: a profile with a few keys changed, run beside the committed results and compared with them.

    make experiment NAME=try SET='train.epochs=3 train.tasks=[hammer-v3]'            from the current profile
    make experiment NAME=lr3 SET='variants.dense-pointcloud.optim.lr=3e-4' FROM=evidence
    python -m densepolicy.experiment try --set train.epochs=3 'train.tasks=[hammer-v3]' --write-only

It writes params-<NAME>.yaml, an overlay of FROM (default params.yaml, the current profile) with `scale: <NAME>`
and the overrides. Every run of the experiment goes to results/<NAME>/, runs/<NAME>/ and data/<NAME>/, so no
committed result, params.yaml or dvc.lock changes. The overlay is checked as every params file is, before
anything runs: a bad key or value stops in one line naming it, and the file is not left behind. Then the
experiment's runs are trained and evaluated on every core by the sweep outside DVC (`sweep --params`: each
run's evaluation right after its training, and a killed experiment resumes where it stopped), aggregated
into results/<NAME>/, and compared with FROM's runs of the same variants and tasks, with their intervals
(`comparison --against`).

Overrides take Hydra's grammar for the common cases: `key.path=value`, the value read as YAML (`3`, `3e-4`,
`[reach-v3,hammer-v3]`, `{lr: 3e-4}`), and `~key.path` to remove a key. A variant name may hold dots: each
part of the path is matched against the keys FROM has, longest first.
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import yaml

from . import runtime
from .params.files import UNSET, read_params
from .params.settings import SCALE_NAME, load_settings

HEADER = "# yaml-language-server: $schema=params.schema.json\n"
MADE = "# An experiment: `make experiment"  # what marks a params file as an experiment's, which a rerun may reuse


def override(text: str) -> tuple[str, object]:
    """`key.path=value` -> (key.path, the value as YAML reads it, numbers as numbers), `~key.path` -> (key.path,
    UNSET); a ValueError in one line otherwise."""
    if text.startswith("~"):
        if not text[1:] or "=" in text:
            raise ValueError(f"--set {text!r}: expected ~key.path, to remove the key")
        return text[1:], UNSET
    key, equals, raw = text.partition("=")
    if not equals or not key or key.startswith(".") or key.endswith(".") or ".." in key:
        raise ValueError(f"--set {text!r}: expected key.path=value (for example train.epochs=3)")
    try:
        return key, _numbers(yaml.safe_load(raw) if raw else "")
    except yaml.YAMLError as error:
        raise ValueError(f"--set {text!r}: the value is not YAML ({getattr(error, 'problem', error)})") from None


def _numbers(value):
    """YAML 1.1 reads 3e-4 as a string; Hydra, and every user, as a number."""
    if isinstance(value, str) and re.fullmatch(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+", value):
        return float(value)
    if isinstance(value, list):
        return [_numbers(item) for item in value]
    if isinstance(value, dict):
        return {key: _numbers(item) for key, item in value.items()}
    return value


def split_key(dotted: str, base: object) -> list[str]:
    """`dotted` as the path of keys of `base` it names: at each level the longest key of `base` that the rest
    starts with (a variant name may hold dots), else up to the next dot (a key `base` does not have yet)."""
    parts = []
    while dotted:
        keys = sorted((str(k) for k in base), key=len, reverse=True) if isinstance(base, dict) else []
        key = next((k for k in keys if dotted == k or dotted.startswith(k + ".")), dotted.split(".")[0])
        parts.append(key)
        base = base.get(key) if isinstance(base, dict) else None
        dotted = dotted[len(key) + 1 :]
    return parts


def overlay(name: str, base_file: str, base: dict, overrides: list[tuple[str, object]]) -> str:
    """The overlay's text: extends `base_file`, its own scale, then the overrides as nested mappings."""
    tree: dict = {}
    for dotted, value in overrides:
        *parents, leaf = split_key(dotted, base)
        if (parents or [leaf])[0] == "scale":
            raise ValueError(f"--set {dotted}: the experiment's scale is its NAME ({name})")
        node = tree
        for part in parents:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ValueError(f"--set {dotted}: {part} is set to a value above, so it has no keys")
        node[leaf] = value
    body = yaml.safe_dump(tree, sort_keys=False, default_flow_style=None, width=120) if tree else ""
    body = body.replace(f"'{UNSET}'", UNSET)
    return f"{HEADER}{MADE} NAME={name}` wrote this file.\nextends: {base_file}\nscale: {name}\n\n{body}"


def profile_file(source: str) -> str:
    """FROM as a params file: a file name as it is, a profile name as params-<name>.yaml."""
    return source if source.endswith(".yaml") else f"params-{source}.yaml"


def write_experiment(name: str, overrides: list[str], source: str, root: Path = Path(".")) -> Path:
    """Check and write params-<name>.yaml; a ValueError in one line, with nothing written, otherwise."""
    if not re.fullmatch(SCALE_NAME, name):
        raise ValueError(f"NAME={name!r}: expected lower-case letters, digits, - and _ (it names folders)")
    base_file = profile_file(source)
    if not (root / base_file).is_file():
        profiles = sorted(p.name for p in root.glob("params*.yaml"))
        raise ValueError(f"FROM={source}: no {base_file}; expected one of {', '.join(profiles)}")
    target = root / f"params-{name}.yaml"
    for path in root.glob("params*.yaml"):
        text = path.read_text()
        if re.search(rf"^scale: {re.escape(name)}\s*$", text, re.M) and not (path == target and MADE in text):
            raise ValueError(f"NAME={name}: the scale of {path.name}, whose results the experiment would write over")
    base, _ = read_params(root / base_file)
    text = overlay(name, base_file, base, [override(text) for text in overrides])
    if target.is_file():
        if target.read_text() != text:
            raise ValueError(f"{target}: an earlier experiment {name} with other settings, whose runs are in "
                             f"results/{name}/; choose another NAME, or remove both to start it again")  # fmt: skip
        return target  # the same experiment again: its finished runs are kept, the rest resume
    target.write_text(text)
    try:
        load_settings(target)
    except runtime.BAD_INPUT:
        target.unlink()
        raise
    return target


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("name", help="the experiment's name: its params file, params-<name>.yaml, and its scale")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="overrides, Hydra's grammar")
    parser.add_argument("--from", dest="source", default="params.yaml",
                        help="the profile it changes: a name or a params file (default params.yaml)")  # fmt: skip
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="runs at once (default: every core)")
    parser.add_argument("--sweep", default="", metavar="FLAGS",
                        help="the sweep's flags instead of -j JOBS (make's SWEEP: '--backend slurm ...')")  # fmt: skip
    parser.add_argument("--write-only", action="store_true", help="write and check the params file, run nothing")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        raise SystemExit(f"error: --jobs {args.jobs}: expected at least 1")
    with runtime.one_line_errors():
        target = write_experiment(args.name, args.set, args.source)
    print(f"wrote {target}")
    if args.write_only:
        return
    runtime.setup()
    python, base = sys.executable, profile_file(args.source)
    steps = [
        [python, "-m", "densepolicy.sweep", "--params", str(target), *shlex.split(args.sweep or f"-j {args.jobs}")],
        [python, "-m", "densepolicy.aggregate", "--params", str(target)],
        [python, "-m", "densepolicy.comparison", "--params", str(target), "--against", base],
    ]
    for step in steps:
        if subprocess.run(step).returncode != 0:
            raise SystemExit(f"error: `{' '.join(step[1:])}` failed; the same command resumes the experiment")


if __name__ == "__main__":
    main()
