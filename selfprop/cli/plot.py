"""``selfprop plot SWEEP_DIR -o FIG.png``: a sweep's observables against its continuation value."""

from __future__ import annotations

import argparse
from typing import Any


def _cmd_plot(args: argparse.Namespace) -> int:
    from selfprop.workflows.sweep import save_sweep_plot

    out = save_sweep_plot(args.sweep, args.output, force=args.force)
    print(f"wrote {out}")
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser(
        "plot", help="E, |M| and the order parameter of a sweep against its continuation value",
        description="Plot a finished sweep: E, |M| and the order parameter of every step against the continuation "
                    "value (gamma for the study's sweeps), one colour per chain, solid up and dashed down, with "
                    "error bars; vortex steps are filled. From Python: selfprop.plot(SWEEP_DIR) returns the Figure.",
        epilog="example:\n  selfprop sweep examples/hysteresis.toml -o runs/h && selfprop plot runs/h -o h.png")
    p.add_argument("sweep", metavar="SWEEP_DIR", help="the -o directory of a selfprop sweep")
    p.add_argument("-o", "--output", required=True, metavar="FILE", help="FILE.png, FILE.pdf or FILE.svg")
    p.add_argument("--force", action="store_true", help="replace FILE if it exists")
    p.set_defaults(func=_cmd_plot)
