"""``selfprop explore -o DIR [SECTION ...]``: the explorations of docs/explorations.md."""

from __future__ import annotations

import argparse
from typing import Any


def _cmd_explore(args: argparse.Namespace) -> int:
    from selfprop.api import explore
    from selfprop.files import writable_dir
    from selfprop.workflows.options import check_workers
    from selfprop.workflows.studies.explore import SECTIONS

    check_workers(args.workers, "--workers")
    out = writable_dir(args.output)  # proves it writable without making it
    record = explore(out, args.sections or None, workers=args.workers, force=args.force,
                     progress=args.quietness == 0)
    print((out / "explore.md").read_text(), end="")
    print(f"done: {len(args.sections) or len(SECTIONS)} sections in {record['call_wall_time_s']:.0f} s; "
          f"{out / 'explore.json'}")
    return 0


def register(sub: Any) -> None:
    from selfprop.workflows.studies.explore import SECTIONS

    e = sub.add_parser("explore", help="the explorations beyond the study (docs/explorations.md)",
                       description="Run the explorations of docs/explorations.md: " + ", ".join(SECTIONS)
                       + " (default: all). Runs are kept under DIR and reused on a rerun.",
                       epilog="examples:\n  selfprop explore -o explorations\n"
                              "  selfprop explore rectangles periodic -o explorations --workers 2")
    e.add_argument("sections", nargs="*", metavar="SECTION", help=f"any of {', '.join(SECTIONS)}")
    e.add_argument("-o", "--output", required=True, help="output directory (its runs are reused)")
    e.add_argument("--workers", type=int, default=None, help="runs at a time (default: one per core)")
    e.add_argument("--force", action="store_true", help="replace run directories that hold another run")
    e.set_defaults(func=_cmd_explore)
