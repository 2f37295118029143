"""The params chain from the shell.

python -m densepolicy.params params-cpu.yaml      the profile materialised: the files it extends, laid under it
python -m densepolicy.params --json-schema        the JSON Schema editors check params files with
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .. import runtime
from .files import materialise
from .json_schema import params_schema


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m densepolicy.params", description=__doc__.split("\n")[0])
    parser.add_argument("profile", type=Path, nargs="?", help="a params file, e.g. params-cpu.yaml")
    parser.add_argument("--json-schema", action="store_true", help="print the schema (params.schema.json)")
    args = parser.parse_args(argv)
    if args.json_schema:
        print(json.dumps(params_schema(), indent=1))
        return
    if args.profile is None:
        parser.error("a params file is needed (or --json-schema)")
    with runtime.one_line_errors():
        text, _ = materialise(args.profile)
    header = (
        f"# Materialised from {args.profile} by `python -m densepolicy.params {args.profile}` "
        "(`make repro PROFILE=...`);\n# edit the profile's own file for lasting changes. DVC tracks this file.\n"
    )
    sys.stdout.write(header + text)


if __name__ == "__main__":
    main()
