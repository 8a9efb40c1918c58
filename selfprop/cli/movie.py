"""``selfprop movie RUN_DIR_OR_DUMP -o FILE.gif|FILE.mp4`` (selfprop.analysis.movie)."""

from __future__ import annotations

import argparse
from typing import Any


def _cmd_movie(args: argparse.Namespace) -> int:
    from selfprop.analysis.movie import write_movie

    movie = write_movie(args.input, args.output, fps=args.fps, every=args.every, width_px=args.width,
                        radius=args.R, dt=args.dt, force=args.force)
    print(f"wrote {movie.path}: {movie.n_frames} frames at {movie.fps} frames per second")
    return 0


def register(sub: Any) -> None:
    m = sub.add_parser(
        "movie", help="an animation of a run's dump (GIF or MP4)",
        description="Render the dump of a run as an animation: disks to scale, velocity arrows (an rms-speed "
                    "arrow is one diameter long), the walls, the time and the order parameter in the corner. "
                    "The dump is read one frame at a time.")
    m.add_argument("input", metavar="RUN_DIR_OR_DUMP", help="a run directory with one dump, or a dump custom file")
    m.add_argument("-o", "--output", required=True, metavar="FILE", help="FILE.gif (Pillow) or FILE.mp4 (ffmpeg)")
    m.add_argument("--fps", type=int, default=15, help="frames per second (default 15)")
    m.add_argument("--every", type=int, default=1, help="draw every K-th dump frame (default 1)")
    m.add_argument("--width", type=int, default=640, help="width in pixels (default 640)")
    m.add_argument("--R", type=float, help="disk radius when the dump has no radius column (default 0.5)")
    m.add_argument("--dt", type=float, help="time step, when neither scene.json nor the log gives it")
    m.add_argument("--force", action="store_true", help="replace FILE if it exists")
    m.set_defaults(func=_cmd_movie)
