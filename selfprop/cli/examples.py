"""``selfprop examples DIR``: the packaged example scenes and sweeps, written into DIR."""

from __future__ import annotations

import argparse
from typing import Any


def _cmd_examples(args: argparse.Namespace) -> int:
    from selfprop.examples import write_examples

    written = write_examples(args.directory, force=args.force)
    print(f"wrote {len(written)} examples into {args.directory}: {' '.join(p.name for p in written)}")
    print(f"run one: selfprop run {args.directory}/gas.toml -o runs/gas")
    return 0


def register(sub: Any) -> None:
    e = sub.add_parser(
        "examples", help="write the example scenes and sweeps (gas.toml, hysteresis.toml, ...) into DIR",
        description="Write the example scene and sweep files that come with the package (one per experiment "
                    "of the study; the README's table describes them) into DIR, which is made if needed. "
                    "Files of other names in DIR are left alone.",
        epilog="example:\n  selfprop examples ex && selfprop run ex/gas.toml -o runs/gas")
    e.add_argument("directory", metavar="DIR", help="folder to write the examples into")
    e.add_argument("--force", action="store_true", help="replace example files already in DIR (only those)")
    e.set_defaults(func=_cmd_examples)
