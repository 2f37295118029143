"""environment.lock must agree with pyproject.toml (run `make lock` when it does not).

Offline: only reads the two files next to the repository root.
"""

from __future__ import annotations

import re
import sys
import tomllib
from pathlib import Path

import pytest
from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parent.parent
PYPROJECT = ROOT / "pyproject.toml"
LOCK = ROOT / "environment.lock"

EXACT = {"torch": "2.14.1", "torchvision": "0.29.1"}
_HASH = re.compile(r"--hash=(\S+)")


def _env() -> dict[str, str]:
    # The lock is universal (it even forks on 3.11 patch releases), so evaluate
    # its markers for this interpreter; the project supports only 3.11, so any
    # other interpreter is treated as the newest 3.11.
    env = default_environment()
    if sys.version_info[:2] != (3, 11):
        env.update(python_version="3.11", python_full_version="3.11.99")
    return env


def _lock_entries() -> list[tuple[Requirement, list[str]]]:
    """(requirement, hashes) for every logical line of the lock."""
    logical, buf = [], ""
    for raw in LOCK.read_text().splitlines():
        line = raw.split(" #", 1)[0].rstrip() if not raw.lstrip().startswith("#") else ""
        if not line.strip():
            continue
        if line.endswith("\\"):
            buf += line[:-1] + " "
            continue
        logical.append(buf + line)
        buf = ""
    if buf.strip():
        logical.append(buf)
    entries = []
    for text in logical:
        hashes = _HASH.findall(text)
        spec = _HASH.sub("", text).strip()
        if spec.startswith("-"):  # pip options such as --index-url
            continue
        entries.append((Requirement(spec), hashes))
    return entries


def _pins() -> dict[str, Version]:
    """name -> pinned version, for the fork of the lock that applies to 3.11."""
    env, pins = _env(), {}
    for req, _ in _lock_entries():
        if req.marker is not None and not req.marker.evaluate(env):
            continue
        (spec,) = req.specifier  # every lock line is a single ==pin
        assert spec.operator == "==", f"lock entry not pinned: {req}"
        name = canonicalize_name(req.name)
        assert name not in pins, f"{name} pinned twice for python 3.11"
        pins[name] = Version(spec.version)
    return pins


def _project_requirements() -> list[Requirement]:
    project = tomllib.loads(PYPROJECT.read_text())["project"]
    reqs = list(project["dependencies"])
    reqs += project.get("optional-dependencies", {}).get("test", [])
    return [Requirement(r) for r in reqs]


def test_lock_exists():
    assert LOCK.is_file(), "environment.lock missing: run `make lock`"


def test_every_project_requirement_is_satisfied_by_the_lock():
    pins, env = _pins(), _env()
    problems = []
    for req in _project_requirements():
        if req.marker is not None and not req.marker.evaluate(env):
            continue
        name = canonicalize_name(req.name)
        if name not in pins:
            problems.append(f"{req}: not in environment.lock")
        elif not req.specifier.contains(pins[name], prereleases=True):
            problems.append(f"{req}: lock pins {pins[name]}")
    assert not problems, "pyproject.toml and environment.lock disagree (run `make lock`):\n" + "\n".join(problems)


@pytest.mark.parametrize("name,version", sorted(EXACT.items()))
def test_torch_stack_pinned_exactly(name, version):
    assert _pins().get(name) == Version(version)


def test_every_pin_is_hashed():
    entries = _lock_entries()
    assert entries, "environment.lock has no requirements"
    unhashed = [str(req) for req, hashes in entries if not hashes]
    assert not unhashed, f"pins without --hash: {unhashed}"
    bad = [h for _, hashes in entries for h in hashes if not re.fullmatch(r"sha256:[0-9a-f]{64}", h)]
    assert not bad, f"malformed hashes: {bad[:5]}"
