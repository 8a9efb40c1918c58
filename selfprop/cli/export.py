"""``selfprop export RUN_DIR_OR_DUMP -o FILE.gsd|FILE.extxyz`` (selfprop.analysis.export)."""

from __future__ import annotations

import argparse
from typing import Any


def _cmd_export(args: argparse.Namespace) -> int:
    from selfprop.analysis.export import export_trajectory

    done = export_trajectory(args.input, args.output, every=args.every, radius=args.R, dt=args.dt, force=args.force)
    print(f"wrote {done.path}: {done.n_frames} frames ({done.format}, dt = {done.dt:g})")
    return 0


def register(sub: Any) -> None:
    e = sub.add_parser(
        "export", help="a run's dump as GSD (HOOMD-blue, OVITO, freud) or extended XYZ",
        description="Write the dump of a run as a GSD file (HOOMD-blue's format: OVITO, freud and HOOMD read it "
                    "with the gsd library) or as extended XYZ (ASE, OVITO): every frame with its positions, "
                    "velocities, radii, masses, ids and types, the box, the timestep and the time. selfprop "
                    "analyze reads the GSD file back like a dump.",
        epilog="examples:\n  selfprop export runs/vortex -o vortex.gsd\n"
               "  selfprop export runs/vortex/dump.lammpstrj -o vortex.extxyz --every 5")
    e.add_argument("input", metavar="RUN_DIR_OR_DUMP", help="a run directory with one dump, a dump or a GSD file")
    e.add_argument("-o", "--output", required=True, metavar="FILE", help="FILE.gsd or FILE.extxyz")
    e.add_argument("--every", type=int, default=1, help="write every K-th dump frame (default 1)")
    e.add_argument("--R", type=float, help="disk radius when the dump has no radius column (default 0.5)")
    e.add_argument("--dt", type=float, help="time step, when neither scene.json nor the log gives it")
    e.add_argument("--force", action="store_true", help="replace FILE if it exists")
    e.set_defaults(func=_cmd_export)
