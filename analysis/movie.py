"""``selfprop movie``: a run's dump as an animation, drawn one frame at a time.

Each frame shows the disks to scale, their velocity arrows, the walls, and in the corner
the time and the order parameter Φ of that frame. Frames are read one at a time from the
dump (:func:`selfprop.analysis.dump.iter_frames`) and handed to a matplotlib animation
writer as soon as they are drawn, so the dump is never held in memory: an MP4 streams
through ffmpeg (the binary packaged by imageio-ffmpeg), while a GIF (Pillow) keeps the
rendered images until it is written, about ``width x height x 4`` bytes per frame.

Only matplotlib's object API is used (a ``Figure`` with an Agg canvas): importing this
module or writing a movie never changes the pyplot backend.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from selfprop.analysis.dump import Frame, iter_frames
from selfprop.analysis.errors import InputError
from selfprop.analysis.observables import order_parameter
from selfprop.analysis.pipeline import Overrides, check_options, dump_run
from selfprop.files import writable_file
from selfprop.scene import available_memory

log = logging.getLogger(__name__)

FORMATS = (".gif", ".mp4")
#: arrows are drawn for at most this many disks (chosen once per movie), so big systems stay legible
MAX_ARROWS = 2500
#: the largest side of a frame in pixels (8K), and the most frames per second
MAX_SIDE_PX = 7680
MIN_SIDE_PX = 16
MAX_FPS = 1000


def check_movie_options(fps: Any, every: Any, width_px: Any, radius: Any, dt: Any) -> None:
    """The one check of ``selfprop movie``'s options and of :func:`write_movie`'s
    arguments, before any file is read or any canvas allocated: integers within their
    bounds, radius and dt as the analysis checks them (:func:`~selfprop.analysis.pipeline.check_options`)."""

    for key, value, lo, hi, example in (("--fps", fps, 1, MAX_FPS, 15),
                                        ("--width", width_px, MIN_SIDE_PX, MAX_SIDE_PX, 640)):
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(key, value, "must be a whole number", f"give e.g. {key} {example}")
        unit = " pixels" if key == "--width" else ""
        if value < lo:
            raise InputError(key, value, f"must be >= {lo}{unit}", f"give e.g. {key} {example}")
        if value > hi:
            raise InputError(key, value, f"is above {hi}{unit}, more than a movie uses", f"give e.g. {key} {example}")
    check_options(Overrides(R=radius, dt=dt), every, cli=True)


def _height(lx: float, ly: float, width_px: int) -> int:
    """The frame's height in pixels: the box's aspect, rounded to an even number (yuv420p)."""
    return max(2, 2 * round(width_px * ly / lx / 2))


def check_canvas(source: str | Path, lx: float, ly: float, width_px: int, n_frames: int, gif: bool) -> None:
    """Refuse a frame taller than MAX_SIDE_PX (a narrow box) and a GIF whose frames, all
    kept until it is written, would not fit in the memory available."""

    height = _height(lx, ly, width_px)
    if height > MAX_SIDE_PX:
        raise InputError("--width", width_px, f"gives frames {height} pixels tall for the {lx:g} x {ly:g} box of "
                         f"{source}, more than {MAX_SIDE_PX}",
                         f"give --width <= {max(MIN_SIDE_PX, int(MAX_SIDE_PX * lx / ly))}")
    need = n_frames * width_px * height * 4
    if gif and need > available_memory() // 2:
        raise InputError("-o", "GIF", f"would keep {n_frames} frames of {width_px} x {height} pixels, "
                         f"{need / 1e9:.3g} GB, until it is written: more than this machine has free",
                         "write an .mp4 (it streams), or give a smaller --width or a larger --every")


@dataclass(frozen=True)
class Movie:
    path: Path
    n_frames: int
    fps: int


def _writer(suffix: str, fps: int) -> tuple[Any, Any]:
    """The animation writer of a file type, and the rcParams it runs under."""
    from matplotlib import animation

    if suffix == ".gif":
        return animation.PillowWriter(fps=fps), {}
    try:
        import imageio_ffmpeg
    except ModuleNotFoundError:
        raise InputError("-o", suffix, "needs ffmpeg, and imageio-ffmpeg is not installed",
                         "pip install imageio-ffmpeg, or write a .gif") from None
    # yuv420p: the pixel format every player reads (it needs even frame sizes, see _figure)
    writer = animation.FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p"])
    return writer, {"animation.ffmpeg_path": imageio_ffmpeg.get_ffmpeg_exe()}


def _figure(lx: float, ly: float, width_px: int, dpi: int) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    height_px = _height(lx, ly, width_px)
    fig = Figure(figsize=(width_px / dpi, height_px / dpi), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.set_axis_off()
    return fig, ax


class _Painter:
    """Redraws one axes per frame: disks, arrows, walls, and the corner label."""

    def __init__(self, ax: Any, radius: float, dt: float | None, seed: int = 0) -> None:
        self.ax, self.radius, self.dt = ax, radius, dt
        self.rng = np.random.default_rng(seed)
        self.artists: list[Any] = []
        self.label = ax.text(0.015, 0.985, "", transform=ax.transAxes, ha="left", va="top", family="monospace",
                             fontsize=9, zorder=5, bbox={"facecolor": "white", "alpha": 0.8, "lw": 0, "pad": 2})

    def draw(self, f: Frame) -> None:
        from matplotlib.collections import EllipseCollection
        from matplotlib.patches import Rectangle

        for a in self.artists:
            a.remove()
        ax = self.ax
        pad = 0.01 * max(f.lx, f.ly)
        ax.set_xlim(-pad, f.lx + pad)
        ax.set_ylim(-pad, f.ly + pad)
        r = f.radius if f.radius is not None else np.full(f.n, self.radius)
        disks = EllipseCollection(2 * r, 2 * r, np.zeros(f.n), units="xy", offsets=f.positions,
                                  offset_transform=ax.transData, facecolors="#dfe6ee", edgecolors="#45525e",
                                  linewidths=0.4)
        ax.add_collection(disks)
        self.artists = [disks]
        closed = f.walls
        box = Rectangle((0, 0), f.lx, f.ly, fill=False, lw=1.6 if all(closed) else 0.8,
                        ls="-" if all(closed) else "--", ec="black" if any(closed) else "0.5")
        ax.add_patch(box)
        self.artists.append(box)
        speed = np.hypot(f.velocities[:, 0], f.velocities[:, 1])
        vref = float(np.sqrt(np.mean(speed**2))) if f.n else 0.0
        if vref > 0:
            show = np.arange(f.n)
            if f.n > MAX_ARROWS:
                show = np.sort(self.rng.choice(f.n, MAX_ARROWS, replace=False))
            # an rms-speed arrow is one disk diameter long, in every frame (the key gives the speed)
            q = ax.quiver(f.positions[show, 0], f.positions[show, 1], f.velocities[show, 0], f.velocities[show, 1],
                          angles="xy", scale_units="xy", scale=vref / (2 * float(np.mean(r))), color="#b03a2e",
                          width=0.003, headwidth=3.5, headlength=4.0, headaxislength=3.5, zorder=3)
            self.artists.append(q)
        phi = order_parameter(f.positions, f.velocities, f.centre) if f.n else math.nan
        when = f"t = {f.step * self.dt:.2f}" if self.dt is not None else f"step {f.step}"
        self.label.set_text(f"{when}   Φ = {phi:+.2f}   N = {f.n}\narrow of one diameter: |v| = {vref:.2g}")


def write_movie(source: str | Path, output: str | Path, *, fps: int = 15, every: int = 1,
                width_px: int = 640, dpi: int = 100, radius: float | None = None, dt: float | None = None,
                force: bool = False) -> Movie:
    """Render the dump of ``source`` (a run directory or a dump file) into ``output`` (.gif or .mp4).

    The time of a frame is step x dt, dt from the run's scene.json or log (or ``dt``); the
    disk radius comes from the dump's radius column, the scene, or ``radius`` (default 0.5).
    An existing ``output`` is replaced only with ``force``; the movie is written beside it
    under a temporary name and renamed when complete."""
    import matplotlib


    out = writable_file(output, key="-o", force=force)
    if out.suffix.lower() not in FORMATS:
        raise InputError("-o", str(out), "is neither a .gif nor an .mp4 file", "end the name with .gif or .mp4")
    check_movie_options(fps, every, width_px, radius, dt)
    run, params = dump_run(source, "movie input", Overrides(R=radius, dt=dt))
    index = run.dump
    assert index is not None  # dump_run
    n_frames = len(range(len(index))[::every])
    if n_frames == 0:
        raise InputError("movie input", str(source), "has an empty dump", "give a dump with at least one frame")
    first = index.frames[0]
    lx, ly = first.lengths
    check_canvas(source, lx, ly, width_px, n_frames, out.suffix.lower() == ".gif")
    fig, ax = _figure(lx, ly, width_px, dpi)
    painter = _Painter(ax, params.R, params.dt)
    writer, rc = _writer(out.suffix.lower(), fps)
    out.parent.mkdir(parents=True, exist_ok=True)
    part = out.with_name(f".{out.stem}.part{out.suffix}")
    log.info("movie: %d frames of %s -> %s", n_frames, index.path, out)
    done = 0
    try:
        with matplotlib.rc_context(rc), writer.saving(fig, str(part), dpi):
            for frame in iter_frames(index, every=every):
                painter.draw(frame)
                writer.grab_frame()
                done += 1
                if done % 50 == 0:
                    log.info("movie: %d/%d frames", done, n_frames)
        os.replace(part, out)
    finally:
        part.unlink(missing_ok=True)
    return Movie(out, done, fps)
