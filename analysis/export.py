"""``selfprop export``: a run's dump as a GSD file (HOOMD-blue's format, which OVITO,
freud and most active-matter tools read) or as extended XYZ, one frame at a time.

Every frame keeps its positions, velocities, radii, masses, atom ids and types, the box,
its boundary flags, the timestep and the time (step x dt, dt from the run's scene.json or
log, or ``dt``). In GSD these are HOOMD's schema chunks (``configuration/step``,
``configuration/box`` with Lz = 0 and ``dimensions`` = 2, ``particles/position`` centred
on the box's centre, ``velocity``, ``diameter`` = 2R, ``mass``, ``typeid`` and ``types``
named after LAMMPS's type numbers), in single precision as every HOOMD and OVITO version
reads them, and beside them, in ``log/`` chunks that HOOMD's schema reserves for
additional data, LAMMPS's view at full precision (:data:`selfprop.analysis.dump.GSD_POSITION`
and its neighbours), so ``selfprop analyze traj.gsd`` gives the numbers of the dump
itself. Extended XYZ holds the same per frame in text at full precision (``Lattice``,
``Origin``, ``pbc``, ``Time``, ``Timestep``; columns species, pos, velo, radius, mass, id
and lammps_type), as ASE and OVITO read it.

The file is written under a temporary name beside the target and renamed when complete;
a target that exists is replaced only with ``force``.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from selfprop.analysis.dump import (
    GSD_BOUNDARY,
    GSD_BOX_HI,
    GSD_BOX_LO,
    GSD_DT,
    GSD_ID,
    GSD_MASS,
    GSD_POSITION,
    GSD_RADIUS,
    GSD_TIME,
    GSD_VELOCITY,
    Frame,
    iter_frames,
)
from selfprop.analysis.errors import InputError
from selfprop.analysis.pipeline import Overrides, RunInputs, check_options, dump_run
from selfprop.files import writable_file

log = logging.getLogger(__name__)

#: what ``-o`` may end with, and the format each name is written in
FORMATS = {".gsd": "gsd", ".extxyz": "extxyz", ".xyz": "extxyz"}


@dataclass(frozen=True)
class Export:
    path: Path
    format: str  # "gsd" or "extxyz"
    n_frames: int
    n_atoms: int  # of the last frame
    dt: float


def export_format(output: str | Path) -> str:
    """The format a target's name asks for; an InputError for any other name."""
    fmt = FORMATS.get(Path(output).suffix.lower())
    if fmt is None:
        raise InputError("-o", str(output), "is neither a .gsd nor an .extxyz file",
                         "end the name with .gsd (HOOMD-blue, OVITO, freud) or .extxyz (extended XYZ)")
    return fmt


def check_export_options(every: Any, radius: Any, dt: Any) -> None:
    """The one check of ``selfprop export``'s options and of :func:`export_trajectory`'s
    arguments (the analysis's own checks of ``--every``, ``--R`` and ``--dt``)."""
    check_options(Overrides(R=radius, dt=dt), every, cli=True)


def _frames_of(source: str | Path, every: int, radius: float | None, dt: float | None
               ) -> tuple[RunInputs, Iterator[Frame], float, float, float]:
    run, params = dump_run(source, "export input", Overrides(R=radius, dt=dt))
    assert run.dump is not None  # dump_run
    if params.dt is None:
        raise InputError("--dt", None, f"is needed: neither a scene.json nor a log beside {run.dump.path} gives "
                         "the time step, and every exported frame carries its time",
                         "give the run's time step, e.g. --dt 3.5e-4")
    return run, iter_frames(run.dump, every=every), params.dt, params.R, params.m


def export_trajectory(source: str | Path, output: str | Path, *, every: int = 1, radius: float | None = None,
                      dt: float | None = None, force: bool = False) -> Export:
    """Write the dump of ``source`` (a run directory, a dump or a GSD file) to ``output``,
    a ``.gsd`` or ``.extxyz`` file, every ``every``-th frame. The radius comes from the
    dump, the scene or ``radius``; the time step from the scene, the log or ``dt``."""
    out = writable_file(output, key="-o", force=force)
    fmt = export_format(out)
    check_export_options(every, radius, dt)
    run, frames, step_dt, R, m = _frames_of(source, every, radius, dt)
    assert run.dump is not None
    out.parent.mkdir(parents=True, exist_ok=True)
    part = out.with_name(f".{out.stem}.part{out.suffix}")
    log.info("export: %d frames of %s -> %s (%s)", len(range(len(run.dump))[::every]), run.dump.path, out, fmt)
    try:
        if fmt == "gsd":
            n, last = _write_gsd(part, frames, step_dt, R, m)
        else:
            with open(part, "w", encoding="ascii") as fh:
                n, last = _write_extxyz(fh, frames, step_dt, R, m)
        # gsd creates its files readable by the owner's group only; the export is a plain file
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(part, 0o666 & ~umask)
        os.replace(part, out)
    finally:
        part.unlink(missing_ok=True)
    return Export(out, fmt, n, last, step_dt)


def _types(f: Frame) -> np.ndarray:
    # selfprop's scenes hold one type, and its default dump does not write it
    return f.types if f.types is not None else np.ones(f.n, dtype=np.int64)


def _per_disk(values: np.ndarray | None, default: float, n: int) -> np.ndarray:
    return np.ascontiguousarray(values, dtype=np.float64) if values is not None else np.full(n, default)


def _write_gsd(path: Path, frames: Iterator[Frame], dt: float, R: float, m: float) -> tuple[int, int]:
    import gsd.hoomd

    n_frames = last = 0
    with gsd.hoomd.open(str(path), "w") as traj:
        for f in frames:
            g = gsd.hoomd.Frame()
            lengths = np.array([f.lx, f.ly])
            g.configuration.step = f.step
            g.configuration.dimensions = 2
            # HOOMD's 2D box has Lz = 0; its positions lie in [-L/2, L/2), so a periodic
            # axis's unwrapped coordinate (xu) is wrapped and its image kept
            g.configuration.box = [f.lx, f.ly, 0.0, 0.0, 0.0, 0.0]
            image = np.zeros((f.n, 3), dtype=np.int32)
            centred = f.positions - lengths / 2
            for axis, periodic in enumerate(f.periodic):
                if periodic:
                    k = np.floor((centred[:, axis] + lengths[axis] / 2) / lengths[axis])
                    centred[:, axis] -= k * lengths[axis]
                    image[:, axis] = k.astype(np.int32)
            g.particles.N = f.n
            g.particles.position = np.column_stack([centred, np.zeros(f.n)]).astype(np.float32)
            g.particles.velocity = np.column_stack([f.velocities, np.zeros(f.n)]).astype(np.float32)
            g.particles.image = image
            radius = _per_disk(f.radius, R, f.n)
            mass = _per_disk(f.mass, m, f.n)
            g.particles.diameter = (2 * radius).astype(np.float32)
            g.particles.mass = mass.astype(np.float32)
            types = _types(f)
            top = int(types.max()) if f.n else 1
            g.particles.types = [str(t) for t in range(1, top + 1)]
            g.particles.typeid = (types - 1).astype(np.uint32)
            (xlo, ylo), hi = f.origin, np.array(f.origin) + lengths
            g.log = {
                GSD_ID.removeprefix("log/"): f.ids.astype(np.int64),
                GSD_POSITION.removeprefix("log/"): np.ascontiguousarray(f.positions, dtype=np.float64),
                GSD_VELOCITY.removeprefix("log/"): np.ascontiguousarray(f.velocities, dtype=np.float64),
                GSD_RADIUS.removeprefix("log/"): np.ascontiguousarray(radius),
                GSD_BOX_LO.removeprefix("log/"): np.array([xlo, ylo, -0.5]),
                GSD_BOX_HI.removeprefix("log/"): np.array([hi[0], hi[1], 0.5]),
                GSD_BOUNDARY.removeprefix("log/"): np.frombuffer(
                    f"{f.boundary[0]}{f.boundary[1]}pp".encode("ascii"), dtype=np.uint8).copy(),
                GSD_TIME.removeprefix("log/"): np.array([f.step * dt]),
                GSD_DT.removeprefix("log/"): np.array([dt]),
            }
            if f.mass is not None:
                g.log[GSD_MASS.removeprefix("log/")] = mass
            traj.append(g)
            n_frames, last = n_frames + 1, f.n
    return n_frames, last


def _write_extxyz(fh: IO[str], frames: Iterator[Frame], dt: float, R: float, m: float) -> tuple[int, int]:
    n_frames = last = 0
    for f in frames:
        pbc = " ".join("T" if p else "F" for p in f.periodic)
        (xlo, ylo) = f.origin
        # %.17g: the text holds every double exactly; z and vz are zero in a 2D run
        fh.write(f"{f.n}\n")
        fh.write(f'Lattice="{f.lx!r} 0.0 0.0 0.0 {f.ly!r} 0.0 0.0 0.0 1.0" Origin="{xlo!r} {ylo!r} -0.5" '
                 "Properties=species:S:1:pos:R:3:velo:R:3:radius:R:1:mass:R:1:id:I:1:lammps_type:I:1 "
                 f'Time={f.step * dt!r} Timestep={f.step} dt={dt!r} pbc="{pbc} T"\n')
        radius = _per_disk(f.radius, R, f.n)
        mass = _per_disk(f.mass, m, f.n)
        x = f.positions + np.array(f.origin)
        cols = np.column_stack([x, np.zeros(f.n), f.velocities, np.zeros(f.n), radius, mass])
        ids, types = f.ids, _types(f)
        for k in range(f.n):
            # species X (ASE's dummy atom): LAMMPS's type numbers are no element symbols
            fh.write("X " + " ".join(f"{v:.17g}" for v in cols[k]) + f" {ids[k]} {types[k]}\n")
        n_frames, last = n_frames + 1, f.n
    return n_frames, last
