"""LAMMPS ``dump custom`` text files, read frame by frame with bounded memory.

Any 2D LAMMPS run's dump works, not only selfprop's: it needs the columns ``id``, a
position pair (``x y``, ``xu yu`` or scaled ``xs ys``) and ``vx vy``; ``radius`` and
``mass`` are used when present. The box of every frame comes from the file's
``BOX BOUNDS`` lines, and its boundary flags tell the observables which edges are walls:
``f`` (fixed) is a wall, ``p`` periodic, ``s`` and ``m`` (shrink-wrapped) neither: such an
edge follows the outermost atom, so nothing holds the disks there. The run must be 2D: a
dump whose ``z`` or ``vz`` column varies is refused (:class:`InputError`), since every
observable here would describe only its projection on the xy plane. The number of atoms
may change from frame to frame (``fix pour``, ``fix evaporate``): each :class:`Frame`
holds its own.

Dumps compressed with gzip, bzip2 or xz (recognised by their first bytes, whatever their
name) are read as a stream, one frame at a time, like plain ones.

Two engines return the same :class:`Frame` objects:

* ``"mdanalysis"`` -- MDAnalysis's LAMMPSDUMP reader
  (:class:`MDAnalysis.coordinates.LAMMPS.DumpReader`), the reference. It parses atom
  lines in Python (about 0.12 s per frame at 20 000 disks here) and needs a full
  ``x y z`` triple.
* ``"columnar"`` (the default) -- each frame's atom block is parsed by pyarrow's CSV
  reader (pandas' whitespace parser for padded formats), 3x (400 disks) to 17x (20 000)
  faster (docs/benchmarks-analysis.md); tests check it against the reference frame by frame.

Both start with :func:`scan_dump`, one pass over the file that records where each frame
starts and checks that it is complete (n atom lines, each ended by a newline). A plain file
is memory-mapped, a compressed one decompressed as a stream, and only one frame is parsed
at a time, so a dump larger than RAM is fine.
A last frame cut off mid-write (a run killed while dumping) is dropped with a
:class:`~selfprop.analysis.errors.TruncatedDumpWarning`; a damaged frame in the middle
of the file, an empty file or missing columns raise
:class:`~selfprop.analysis.errors.InputError`.

GSD files (HOOMD-blue's format, ``selfprop export`` writes them) are read here too, through
the ``gsd`` package, into the same :class:`Frame` objects: :func:`scan_dump` recognises one
by its first bytes and :func:`iter_frames` reads it whatever the engine. The standard
chunks are single precision; where the file holds selfprop's double-precision copies
(``log/particles/selfprop/*``, written by :mod:`selfprop.analysis.export`) they are read
instead, so a dump and its export give the same frames to the bit. A GSD box is periodic
unless ``log/selfprop/boundary`` gives LAMMPS's flags.

Positions are measured from the box's lower corner (MDAnalysis's convention): a frame's
box is ``[0, lx] x [0, ly]`` and its centre ``(lx/2, ly/2)``; ``origin`` keeps the file's
``(xlo, ylo)``.
"""

from __future__ import annotations

import bz2
import gzip
import io
import itertools
import lzma
import math
import mmap
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import IO, Protocol, cast

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.csv as pacsv

from selfprop.analysis.errors import InputError, TruncatedDumpWarning
from selfprop.errors import check_regular_file, one_line

ENGINES = ("columnar", "mdanalysis")

#: position columns LAMMPS can write, in the order MDAnalysis's reader prefers them
POSITION_CONVENTIONS = (("x", "y", "z"), ("xs", "ys", "zs"), ("xu", "yu", "zu"), ("xsu", "ysu", "zsu"))
REQUIRED = ("id", "x", "y", "vx", "vy")
_HEADER_ITEMS = {"TIMESTEP": 1, "NUMBER OF ATOMS": 1, "BOX BOUNDS": 3, "TIME": 1, "UNITS": 1}
#: first bytes of the compressed formats read as streams, and their openers
COMPRESSIONS: dict[str, tuple[bytes, Callable[[Path], IO[bytes]]]] = {
    "gzip": (b"\x1f\x8b", lambda p: cast(IO[bytes], gzip.open(p, "rb"))),
    "bzip2": (b"BZh", lambda p: bz2.open(p, "rb")),
    "xz": (b"\xfd7zXZ\x00", lambda p: lzma.open(p, "rb")),
}
#: a 2D run keeps z constant and vz zero; beyond these fractions of the box and of the
#: in-plane speeds the dump is taken for a 3D one (LAMMPS prints about 1e-16 of noise)
FLAT_Z = 1e-6
FLAT_VZ = 1e-6


def compression(path: str | Path) -> str | None:
    """``"gzip"``, ``"bzip2"`` or ``"xz"`` when the file starts like one, else None."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(6)
    except OSError:
        return None
    return next((name for name, (magic, _) in COMPRESSIONS.items() if head.startswith(magic)), None)


@dataclass(frozen=True, slots=True)
class FrameHeader:
    """Where a frame lies in the file and what its header says."""

    step: int
    n_atoms: int
    bounds: tuple[tuple[float, float], tuple[float, float], tuple[float, float]]
    boundary: tuple[str, str, str]  # e.g. ("ff", "ff", "pp"); "fm" = fixed low edge, shrink-wrapped high
    columns: tuple[str, ...]
    start: int  # byte offset of the frame's first ITEM line
    atoms: int  # byte offset of its first atom line
    end: int  # byte offset just past its last atom line

    @property
    def lengths(self) -> tuple[float, float]:
        (xlo, xhi), (ylo, yhi), _ = self.bounds
        return xhi - xlo, yhi - ylo

    @property
    def periodic(self) -> tuple[bool, bool]:
        return self.boundary[0] == "pp", self.boundary[1] == "pp"


@dataclass(frozen=True)
class DumpIndex:
    """The complete frames of a dump file, in file order."""

    path: Path
    frames: tuple[FrameHeader, ...]
    truncated: bool  # a cut-off last frame was dropped
    compression: str | None = None  # a key of COMPRESSIONS; offsets are then in the decompressed text
    format: str = "lammps"  # or "gsd": then a frame's start, atoms and end are its index in the file

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def atom_counts(self) -> np.ndarray:
        """N of every frame (it changes with fix pour, fix evaporate, lost atoms)."""
        return np.array([f.n_atoms for f in self.frames], dtype=np.int64)

    @property
    def box_changes(self) -> bool:
        """Whether any frame's box differs from the first's (a shrink-wrapped or deforming box)."""
        return any(f.bounds[:2] != self.frames[0].bounds[:2] for f in self.frames)

    @property
    def columns(self) -> tuple[str, ...]:
        return self.frames[0].columns

    @property
    def n_atoms(self) -> int:
        return self.frames[0].n_atoms

    @property
    def steps(self) -> np.ndarray:
        return np.array([f.step for f in self.frames], dtype=np.int64)


@dataclass(frozen=True)
class Frame:
    """One snapshot: arrays sorted by atom id, positions from the box's lower corner."""

    step: int
    lx: float
    ly: float
    origin: tuple[float, float]
    periodic: tuple[bool, bool]
    ids: np.ndarray  # (n,) int64
    positions: np.ndarray  # (n, 2) float64, in [0, lx] x [0, ly]
    velocities: np.ndarray  # (n, 2) float64
    radius: np.ndarray | None  # (n,) or None when not dumped
    mass: np.ndarray | None  # (n,) or None when not dumped
    boundary: tuple[str, str] = ("ff", "ff")  # LAMMPS's flags of the x and y edges (lo, hi)
    types: np.ndarray | None = None  # (n,) int64 LAMMPS atom types, or None when not dumped

    @property
    def n(self) -> int:
        return int(self.ids.size)

    @property
    def centre(self) -> tuple[float, float]:
        return 0.5 * self.lx, 0.5 * self.ly

    @property
    def walls(self) -> tuple[bool, bool]:
        """Which directions are closed by walls at both box edges (fixed, ``f``, boundaries).

        A shrink-wrapped edge (``s``, ``m``) is no wall: the box follows the outermost atom."""
        return self.boundary[0] == "ff", self.boundary[1] == "ff"


# ----------------------------------------------------------------------- scanning
def _problem(path: Path, problem: str, fix: str) -> InputError:
    return InputError("dump file", str(path), problem, fix)


def _position_columns(columns: tuple[str, ...]) -> tuple[str, str, str] | None:
    for conv in POSITION_CONVENTIONS:
        if conv[0] in columns and conv[1] in columns:
            return conv
    return None


def check_columns(path: Path, columns: tuple[str, ...]) -> None:
    """Raise InputError naming every required column the dump lacks."""
    missing = [c for c in ("id", "vx", "vy") if c not in columns]
    if _position_columns(columns) is None:
        missing[1:1] = ["x", "y"]
    if missing:
        raise _problem(
            path, f"lacks the column(s) {', '.join(missing)} (it has: {' '.join(columns)})",
            "dump at least 'id x y vx vy', e.g. dump d all custom 1000 dump.lammpstrj id radius x y z vx vy vz",
        )


def scan_dump(path: str | Path) -> DumpIndex:
    """Index the complete frames of a dump (one pass; warns if the last frame was cut off);
    a GSD file is indexed by :func:`scan_gsd`."""
    p = Path(path)
    if check_regular_file(p, "dump file", "give the path of a LAMMPS dump custom file or of a run directory",
                          directory_ok=True, error=InputError) and p.is_dir():
        raise _problem(p, "is a directory", "give the dump file inside it, or pass the directory to 'selfprop analyze'")
    if is_gsd(p):
        return scan_gsd(p)
    try:
        fh = open(p, "rb")
    except OSError as exc:
        raise _problem(p, f"cannot be read ({exc.strerror})", "check its permissions") from None
    with fh:
        size = p.stat().st_size
        if size == 0:
            raise _problem(p, "is empty (0 bytes): no frame to analyse",
                           "check that the run dumped (dump_every > 0) and reached its first dump step")
        packed = compression(p)
        if packed is not None:
            with COMPRESSIONS[packed][1](p) as stream:
                frames, truncated, reason = _scan_stream(p, stream)
        else:
            with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
                frames, truncated, reason = _scan(p, mm, size)
    if not frames:
        raise _problem(p, f"holds no complete frame ({reason})",
                       "the run stopped before its first dump finished; rerun it or use a longer run")
    check_columns(p, frames[0].columns)
    _check_steps(p, frames, packed)
    if truncated:
        last = frames[-1]
        warnings.warn(
            f"{p}: the last frame after step {last.step} is incomplete ({reason}): it was cut off "
            f"mid-write; reading the {len(frames)} complete frame(s) before it",
            TruncatedDumpWarning,
            stacklevel=2,
        )
    return DumpIndex(p, tuple(frames), truncated, packed)


def _append(frames: list[FrameHeader], h: FrameHeader) -> None:
    """Add a frame to the index, sharing the previous frame's equal tuples (the index of a
    long dump stays a few hundred bytes a frame)."""
    if frames:
        prev = frames[-1]
        h = replace(h, bounds=prev.bounds if h.bounds == prev.bounds else h.bounds,
                    boundary=prev.boundary if h.boundary == prev.boundary else h.boundary,
                    columns=prev.columns if h.columns == prev.columns else h.columns)
    frames.append(h)


def _scan(p: Path, mm: mmap.mmap, size: int) -> tuple[list[FrameHeader], bool, str]:
    frames: list[FrameHeader] = []
    pos = 0
    while pos < size:
        mm.seek(pos)
        header = _read_header(p, mm, pos)
        if isinstance(header, str):
            return frames, True, header
        step, n_atoms, bounds, boundary, columns, atoms = header
        # atom lines never contain "ITEM:", so the next one starts the next frame
        nxt = mm.find(b"ITEM:", atoms)
        end = size if nxt < 0 else nxt
        block = mm[atoms:end]
        lines = block.count(b"\n")
        if lines == n_atoms and (n_atoms == 0 or block.endswith(b"\n")):
            _append(frames, FrameHeader(step, n_atoms, bounds, boundary, columns, pos, atoms, end))
            pos = end
            continue
        if nxt >= 0 or lines > n_atoms:
            raise _problem(
                p, f"frame at step {step} (byte {pos}) has {lines} atom lines where its header says {n_atoms}",
                "the file is damaged mid-way (two runs writing one dump?); cut it before that frame",
            )
        if lines < n_atoms:
            return frames, True, f"{lines} complete atom lines of {n_atoms}"
        # n complete atom lines, then the cut-off first bytes of another frame
        cut = block.rindex(b"\n") + 1
        _append(frames, FrameHeader(step, n_atoms, bounds, boundary, columns, pos, atoms, atoms + cut))
        return frames, True, "a cut-off header"
    return frames, False, ""


class _Chunks:
    """A decompressed stream read in chunks, with the readline/tell a header needs and a
    skip over n atom lines done with array operations (a readline per atom line costs
    ten times the decompression). It holds one chunk and at most one line before it."""

    CHUNK = 1 << 18

    def __init__(self, fh: IO[bytes]) -> None:
        self.fh = fh
        self.buf = b""
        self.pos = 0  # index in buf
        self.base = 0  # stream offset of buf[0]

    def _fill(self) -> bool:
        # read1: what the decompressor has, so a stream cut off mid-write gives every byte
        # before the cut and raises EOFError only on the next call
        data = self.fh.read1(self.CHUNK)  # type: ignore[attr-defined]
        if not data:
            return False
        self.buf = self.buf[self.pos :] + data
        self.base += self.pos
        self.pos = 0
        return True

    def tell(self) -> int:
        return self.base + self.pos

    def more(self) -> bool:
        return self.pos < len(self.buf) or self._fill()

    def readline(self) -> bytes:
        while True:
            i = self.buf.find(b"\n", self.pos)
            if i >= 0 or not self._fill():
                end = len(self.buf) if i < 0 else i + 1
                line, self.pos = self.buf[self.pos : end], end
                return line

    def skip_lines(self, n: int) -> tuple[int, bool]:
        """Pass over up to n complete lines: (how many, whether an ``ITEM:`` line cut them short)."""
        k, window = 0, max(4096, 80 * n)  # look at about the bytes n lines take, not at the whole chunk
        while k < n:
            if self.pos >= len(self.buf) and not self._fill():
                break
            stop = min(len(self.buf), self.pos + window)
            view = np.frombuffer(self.buf, dtype=np.uint8, count=stop - self.pos, offset=self.pos)
            newlines = np.flatnonzero(view == 10)
            if newlines.size == 0:
                if stop < len(self.buf):
                    window *= 2
                elif not self._fill():
                    break
                continue
            take = min(n - k, int(newlines.size))
            end = self.pos + int(newlines[take - 1]) + 1
            item = self.buf.find(b"ITEM:", self.pos, end)
            if item >= 0:
                return k + self.buf.count(b"\n", self.pos, item), True
            k, self.pos = k + take, end
        return k, False


def _scan_stream(p: Path, fh: IO[bytes]) -> tuple[list[FrameHeader], bool, str]:
    """:func:`_scan` for a decompressed stream: nothing can be searched ahead, so an atom
    block ends after its n lines and the next header must follow."""
    frames: list[FrameHeader] = []
    src = _Chunks(fh)
    pos = 0
    try:
        while src.more():
            header = _read_header(p, src, pos)
            if isinstance(header, str):
                return frames, True, header
            step, n_atoms, bounds, boundary, columns, atoms = header
            k, damaged = src.skip_lines(n_atoms)
            if damaged:
                raise _problem(
                    p, f"frame at step {step} (byte {pos} of the decompressed text) has {k} atom lines "
                       f"where its header says {n_atoms}",
                    "the file is damaged mid-way (two runs writing one dump?); cut it before that frame",
                )
            if k < n_atoms:
                return frames, True, f"{k} complete atom lines of {n_atoms}"
            end = src.tell()
            _append(frames, FrameHeader(step, n_atoms, bounds, boundary, columns, pos, atoms, end))
            pos = end
    except EOFError:  # a compressed stream cut off while it was written
        return frames, True, "the compressed stream ends early"
    except OSError as exc:
        raise _problem(p, f"cannot be decompressed after {len(frames)} frame(s) ({exc})",
                       "the file is damaged; decompress what is left by hand and cut it") from None
    return frames, False, ""


class _Lines(Protocol):
    def readline(self) -> bytes: ...
    def tell(self) -> int: ...


HeaderTuple = tuple[int, int, tuple[tuple[float, float], tuple[float, float], tuple[float, float]],
                    tuple[str, str, str], tuple[str, ...], int]


def _read_header(p: Path, mm: _Lines, pos: int) -> HeaderTuple | str:
    """Parse ITEM lines up to ``ITEM: ATOMS``; a string return says where the file was cut."""
    step: int | None = None
    n_atoms: int | None = None
    bounds: list[tuple[float, float]] = []
    boundary: tuple[str, ...] = ("pp", "pp", "pp")
    tilted = False
    while True:
        raw = mm.readline()
        if not raw.endswith(b"\n"):
            return "a cut-off header"
        line = raw.decode("ascii", errors="replace").strip()
        if not line.startswith("ITEM:"):
            if not bounds and step is None and pos == 0:
                raise _problem(p, f"does not start with 'ITEM: TIMESTEP' (first line: {line[:60]!r})",
                               "give a LAMMPS text dump written by 'dump custom' (not a data, log or binary file)")
            raise _problem(p, f"has an unexpected line {line[:60]!r} at byte {mm.tell() - len(raw)}",
                           "the file is damaged; cut it before that frame")
        item = line[5:].strip()
        if item.startswith("ATOMS"):
            columns = tuple(item.split()[1:])
            if step is None or n_atoms is None or len(bounds) != 3:
                raise _problem(p, f"has a frame header without TIMESTEP, NUMBER OF ATOMS or BOX BOUNDS (byte {pos})",
                               "give a dump written by LAMMPS 'dump custom'")
            b = (bounds[0], bounds[1], bounds[2])
            flags = (*boundary, "pp", "pp", "pp")[:3]
            return step, n_atoms, b, (flags[0], flags[1], flags[2]), columns, mm.tell()
        key = next((k for k in _HEADER_ITEMS if item.startswith(k)), None)
        if key is None:
            raise _problem(p, f"has an ITEM line this reader does not know: {line[:60]!r}",
                           "dump with 'dump custom' (TIMESTEP, NUMBER OF ATOMS, BOX BOUNDS, ATOMS)")
        values = []
        for _ in range(_HEADER_ITEMS[key]):
            raw = mm.readline()
            if not raw.endswith(b"\n"):
                return "a cut-off header"
            values.append(raw.decode("ascii", errors="replace").split())
        try:
            if key == "TIMESTEP":
                step = int(values[0][0])
            elif key == "NUMBER OF ATOMS":
                n_atoms = int(values[0][0])
            elif key == "BOX BOUNDS":
                words = item.split()[2:]
                tilted = "xy" in words
                boundary = tuple(w for w in words if w not in ("xy", "xz", "yz")) or boundary
                bounds = [(float(v[0]), float(v[1])) for v in values]
        except (ValueError, IndexError):
            raise _problem(p, f"has an unreadable {key} value {values!r} at byte {pos}",
                           "the file is damaged; cut it before that frame") from None
        if key == "BOX BOUNDS":
            # a valid dump of a box this analysis does not handle, not a damaged one
            if tilted:
                raise _problem(p, f"has a triclinic (tilted) box at step {step}: the disk observables (walls, "
                                  "profiles, the velocity field) are defined on an orthogonal box only",
                               "analyse a run in an orthogonal box (a region block without tilt factors)")
            _check_box(p, step, bounds)


def _check_box(p: Path, step: int | None, bounds: list[tuple[float, float]]) -> None:
    """Refuse a box side that is inverted, of zero width or not finite: every position,
    profile and density of the frame would divide by it."""
    for axis, (lo, hi) in zip("xy", bounds, strict=False):
        if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
            what = "not finite" if not (math.isfinite(lo) and math.isfinite(hi)) else \
                "of zero width" if hi == lo else "inverted"
            raise _problem(p, f"has a box that is {what} at step {step}: {axis} runs from {lo:g} to {hi:g}",
                           f"give a dump whose BOX BOUNDS have {axis}lo < {axis}hi (the file is damaged, or "
                           "not written by LAMMPS)")


def _check_steps(p: Path, frames: list[FrameHeader], packed: str | None) -> None:
    """Refuse a dump whose timesteps go back or repeat: a second run appended to the file
    (``dump_modify append``, or ``cat``) would be read as one series, its times folded."""
    for prev, h in itertools.pairwise(frames):
        if h.step <= prev.step:
            where = f"byte {h.start}" + (" of the decompressed text" if packed else "")
            cut = (f"cut it there (head -c {h.start} FILE > first.lammpstrj; tail -c +{h.start + 1} FILE > "
                   "second.lammpstrj)") if packed is None else "decompress it and cut it there"
            raise _problem(p, f"goes back in time: the frame at {where} has step {h.step} after step {prev.step}, "
                              "so a second run was appended to it",
                           f"analyse each run on its own: {cut}")


# ------------------------------------------------------------------------ reading
def iter_frames(
    source: str | Path | DumpIndex, *, engine: str = "columnar", start: int = 0,
    stop: int | None = None, every: int = 1,
) -> Iterator[Frame]:
    """Frames ``start:stop:every`` of a dump (a path or the :class:`DumpIndex` of one)."""
    if engine not in ENGINES:
        raise ValueError(f"engine = {engine!r} is not a dump engine; use one of {', '.join(ENGINES)}")
    if every < 1:
        raise ValueError(f"every = {every} must be >= 1 (1 reads every frame)")
    index = source if isinstance(source, DumpIndex) else scan_dump(source)
    chosen = range(len(index))[start:stop:every]
    if index.format == "gsd":  # one reader, the gsd package's, whatever the engine
        return _iter_gsd(index, chosen)
    if engine == "columnar":
        return _iter_columnar(index, chosen)
    return _iter_mdanalysis(index, chosen)


def read_frame(source: str | Path | DumpIndex, i: int, *, engine: str = "columnar") -> Frame:
    """Frame ``i`` (negative counts from the end) of a dump."""
    index = source if isinstance(source, DumpIndex) else scan_dump(source)
    n = len(index)
    if not -n <= i < n:
        raise IndexError(f"frame {i} does not exist: the dump has {n} complete frame(s)")
    j = i % n
    return next(iter_frames(index, engine=engine, start=j, stop=j + 1))


def _frame(h: FrameHeader, ids: np.ndarray, pos: np.ndarray, vel: np.ndarray,
           radius: np.ndarray | None, mass: np.ndarray | None, types: np.ndarray | None = None) -> Frame:
    lx, ly = h.lengths
    (xlo, _), (ylo, _), _ = h.bounds
    return Frame(h.step, lx, ly, (xlo, ylo), h.periodic, ids, pos, vel, radius, mass, (h.boundary[0], h.boundary[1]),
                 types)


def check_flat(p: Path, h: FrameHeader, vel: np.ndarray, z: np.ndarray | None, vz: np.ndarray | None) -> None:
    """Raise InputError when a frame is not two-dimensional (z varies or vz is not zero)."""
    if z is not None and z.size and np.ptp(z) > FLAT_Z * max(*h.lengths, 1.0):
        found = f"z spans [{z.min():.4g}, {z.max():.4g}]"
    elif vz is not None and vz.size and np.max(np.abs(vz)) > FLAT_VZ * max(float(np.max(np.abs(vel))), 1e-300):
        found = f"|vz| reaches {np.max(np.abs(vz)):.3g} against |vx|, |vy| up to {np.max(np.abs(vel)):.3g}"
    else:
        return
    raise _problem(
        p, f"holds a three-dimensional system: at step {h.step}, {found}; the disk observables are 2D and would "
           "describe its xy projection only",
        "analyse a 2D run (dimension 2, fix enforce2d); to study the projection on purpose, dump without z and vz "
        "(dump custom ... id x y vx vy)",
    )


@contextmanager
def _blocks(index: DumpIndex) -> Iterator[Callable[[FrameHeader], bytes]]:
    """A reader of frames' atom blocks: slices of a memory map, or a forward read of a
    decompressed stream (cheap for frames in file order, the only order used here)."""
    if index.compression is None:
        with open(index.path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
            yield lambda h: mm[h.atoms : h.end]
        return
    with COMPRESSIONS[index.compression][1](index.path) as stream:

        def block(h: FrameHeader) -> bytes:
            stream.seek(h.atoms)
            return stream.read(h.end - h.atoms)

        yield block


def _iter_columnar(index: DumpIndex, chosen: range) -> Iterator[Frame]:
    p = index.path
    with _blocks(index) as block:
        for i in chosen:
            h = index.frames[i]
            check_columns(p, h.columns)
            yield _parse_block(p, h, block(h))


def _parse_block(p: Path, h: FrameHeader, block: bytes) -> Frame:
    cols = h.columns
    conv = _position_columns(cols)
    assert conv is not None  # check_columns
    names = ["id", conv[0], conv[1], "vx", "vy"] + [c for c in ("radius", "mass", conv[2], "vz", "type") if c in cols]
    use = [cols.index(c) for c in names]
    n = h.n_atoms
    table = _read_table(block, use, len(cols), n)
    if table is None:
        raise _problem(p, f"frame at step {h.step} has non-numeric or non-finite values in {' '.join(names)}",
                       "the run blew up (NaN) or the file is damaged; analyse the frames before it")
    order = np.argsort(table[:, 0], kind="stable")
    t = table[order]
    pos = t[:, 1:3].copy()
    (xlo, xhi), (ylo, yhi), _ = h.bounds
    if conv[0].startswith("xs"):
        pos *= np.array([xhi - xlo, yhi - ylo])
    else:
        pos -= np.array([xlo, ylo])
    extra = {name: t[:, k] for k, name in enumerate(names) if k >= 5}
    vel = t[:, 3:5].copy()
    check_flat(p, h, vel, extra.get(conv[2]), extra.get("vz"))
    types = extra.get("type")
    return _frame(h, t[:, 0].astype(np.int64), pos, vel, extra.get("radius"), extra.get("mass"),
                  None if types is None else types.astype(np.int64))


def _read_table(block: bytes, use: list[int], ncols: int, n: int) -> np.ndarray | None:
    """Columns ``use`` of n atom lines of ``ncols`` values, in that order; None if they are
    not all finite numbers."""
    if n == 0:
        return np.empty((0, len(use)))
    first = block[: block.index(b"\n")]
    # LAMMPS separates values by one space. A padded 'dump_modify format' needs the
    # whitespace splitter; a padded later line has more fields and fails the fast tries.
    padded = first.startswith((b" ", b"\t")) or b"  " in first or b"\t" in first
    tries: list[Callable[[], np.ndarray]] = [lambda: _read_whitespace(block, use)]
    if not padded:
        tries[:0] = [lambda: _read_arrow(block, use, ncols), lambda: _read_pandas(block, use, " ")]
    for attempt in tries:
        try:
            arr = attempt()
        except (ValueError, pa.ArrowException, pd.errors.ParserError, pd.errors.EmptyDataError):
            continue
        if arr.shape == (n, len(use)) and np.all(np.isfinite(arr)):
            return arr
    return None


def _read_arrow(block: bytes, use: list[int], ncols: int) -> np.ndarray:
    """pyarrow's CSV reader: about 3x faster than pandas on 400-disk frames, as fast at 20 000."""
    names = [f"c{i}" for i in range(ncols)]
    table = pacsv.read_csv(
        pa.py_buffer(block),
        read_options=pacsv.ReadOptions(column_names=names, use_threads=False),
        parse_options=pacsv.ParseOptions(delimiter=" "),
        convert_options=pacsv.ConvertOptions(include_columns=[names[i] for i in use],
                                             column_types={names[i]: pa.float64() for i in use}),
    )
    return np.column_stack([table.column(k).to_numpy() for k in range(len(use))])


def _read_pandas(block: bytes, use: list[int], sep: str) -> np.ndarray:
    df = pd.read_csv(io.BytesIO(block), sep=sep, header=None, usecols=use, engine="c", dtype=np.float64)
    return df[use].to_numpy()


def _read_whitespace(block: bytes, use: list[int]) -> np.ndarray:
    return _read_pandas(block, use, r"\s+")


#: how to get the reference reader, which is an extra (pyproject.toml's ``mdanalysis``)
MDANALYSIS_INSTALL = 'pip install "selfprop[mdanalysis]" (or pip install MDAnalysis)'


def _iter_mdanalysis(index: DumpIndex, chosen: range) -> Iterator[Frame]:
    try:
        from MDAnalysis.coordinates.LAMMPS import DumpReader
    except ModuleNotFoundError:
        raise InputError("--engine", "mdanalysis", "needs MDAnalysis, which is not installed",
                         f"{MDANALYSIS_INSTALL}, or use the default columnar reader") from None

    p = index.path
    cols = index.columns
    conv = _position_columns(cols)
    if conv is None or conv[2] not in cols:
        raise _problem(p, f"has no {conv[2] if conv else 'z'} column, which MDAnalysis's reader needs",
                       "use the columnar engine (--engine columnar), or dump x y z")
    if len({f.n_atoms for f in index.frames}) > 1:
        raise _problem(p, "changes its number of atoms between frames, which MDAnalysis cannot read",
                       "use the columnar engine (--engine columnar)")
    full_v = all(c in cols for c in ("vx", "vy", "vz"))
    extra = ["id"] + ([] if full_v else ["vx", "vy"]) + [c for c in ("radius", "mass", "type") if c in cols]
    scaled = conv[0].startswith("xs")
    # dt is only used for ts.time, which we do not read; giving it silences MDAnalysis's warning
    reader = DumpReader(str(p), additional_columns=extra, dt=1.0)
    try:
        if chosen.stop > reader.n_frames:
            raise _problem(p, f"has {reader.n_frames} frame(s) for MDAnalysis but {len(index)} complete ones",
                           "the file's frames differ in length; use the columnar engine")
        for i in chosen:
            ts = reader[i]
            h = index.frames[i]
            if int(ts.data["step"]) != h.step:
                raise _problem(p, f"frame {i}: MDAnalysis reads step {ts.data['step']}, the scan {h.step}",
                               "the file's frames differ in length; use the columnar engine")
            pos = np.asarray(ts.positions[:, :2], dtype=np.float64)
            if scaled:
                # MDAnalysis subtracts (xlo, ylo) from scaled coordinates too, which are
                # already measured from the lower corner once unscaled
                (xlo, _), (ylo, _), _ = h.bounds
                pos = pos + np.array([xlo, ylo])
            if full_v:
                vel = np.asarray(ts.velocities[:, :2], dtype=np.float64)
            else:
                vel = np.column_stack([ts.data["vx"], ts.data["vy"]]).astype(np.float64)
            check_flat(p, h, vel, np.asarray(ts.positions[:, 2], dtype=np.float64),
                       np.asarray(ts.velocities[:, 2], dtype=np.float64) if full_v else None)
            ids = np.asarray(ts.data["id"]).astype(np.int64)
            radius = np.asarray(ts.data["radius"], dtype=np.float64) if "radius" in cols else None
            mass = np.asarray(ts.data["mass"], dtype=np.float64) if "mass" in cols else None
            types = np.asarray(ts.data["type"]).astype(np.int64) if "type" in cols else None
            yield _frame(h, ids, pos, vel, radius, mass, types)
    finally:
        reader.close()


# ------------------------------------------------------------------------ GSD files
#: the first bytes of every GSD file (its magic number, 0x65DF65DF65DF65DF little-endian)
GSD_MAGIC = b"\xdf\x65\xdf\x65\xdf\x65\xdf\x65"
#: selfprop's chunks beside HOOMD's schema (``selfprop export``): LAMMPS's view of a frame
#: at full precision, which HOOMD, OVITO and freud ignore and :func:`_iter_gsd` prefers
GSD_ID = "log/particles/selfprop/id"
GSD_POSITION = "log/particles/selfprop/position"  # (N, 2) float64, from the box's lower corner
GSD_VELOCITY = "log/particles/selfprop/velocity"  # (N, 2) float64
GSD_RADIUS = "log/particles/selfprop/radius"  # (N,) float64
GSD_MASS = "log/particles/selfprop/mass"  # (N,) float64, only where the dump had masses
GSD_BOX_LO = "log/selfprop/box_lo"  # (xlo, ylo, zlo) float64
GSD_BOX_HI = "log/selfprop/box_hi"  # (xhi, yhi, zhi) float64
GSD_BOUNDARY = "log/selfprop/boundary"  # LAMMPS's six boundary letters (e.g. b"ffffpp") as uint8
GSD_TIME = "log/selfprop/time"  # (1,) float64: step x dt
GSD_DT = "log/selfprop/dt"  # (1,) float64


def is_gsd(path: str | Path) -> bool:
    """Whether a file starts like a GSD file."""
    try:
        with open(path, "rb") as fh:
            return fh.read(len(GSD_MAGIC)) == GSD_MAGIC
    except OSError:
        return False


class _GSDChunks:
    """HOOMD's rule for a chunk a frame does not hold: frame 0's value, else the schema's
    default (gsd writes a chunk only where it differs from frame 0's)."""

    def __init__(self, fl: object) -> None:
        self.fl = fl

    def get(self, i: int, name: str) -> np.ndarray | None:
        fl = self.fl
        for j in (i, 0):
            if fl.chunk_exists(j, name):  # type: ignore[attr-defined]
                return np.asarray(fl.read_chunk(j, name))  # type: ignore[attr-defined]
        return None


def _gsd_open(p: Path) -> object:
    import gsd.fl

    try:
        fl = gsd.fl.open(str(p), "r")
    except (RuntimeError, OSError, ValueError) as exc:
        raise _problem(p, f"is not a readable GSD file ({one_line(str(exc))})",
                       "give a GSD file written by HOOMD-blue, OVITO or selfprop export") from None
    if fl.schema != "hoomd":
        fl.close()
        raise _problem(p, f"is a GSD file of the schema {fl.schema!r}, not 'hoomd'",
                       "give a HOOMD-blue trajectory (selfprop export writes one)")
    return fl


def _gsd_boundary(raw: np.ndarray | None) -> tuple[str, str, str]:
    if raw is None:
        return ("pp", "pp", "pp")  # HOOMD's boxes are periodic
    text = bytes(np.asarray(raw, dtype=np.uint8)).decode("ascii", errors="replace")
    if len(text) != 6 or any(c not in "pfsm" for c in text):
        return ("pp", "pp", "pp")
    return text[0:2], text[2:4], text[4:6]


def scan_gsd(path: str | Path) -> DumpIndex:
    """Index a HOOMD-schema GSD file: every frame's step, N and box (``gsd.fl``, no
    particle data read). Its columns name what :func:`_iter_gsd` reads, in a dump's words."""
    p = Path(path)
    fl = _gsd_open(p)
    try:
        chunks = _GSDChunks(fl)
        n = int(fl.nframes)  # type: ignore[attr-defined]
        if n == 0:
            raise _problem(p, "holds no frame", "export a run that wrote at least one frame")
        frames: list[FrameHeader] = []
        for i in range(n):
            step_raw = chunks.get(i, "configuration/step")
            n_raw = chunks.get(i, "particles/N")
            box = chunks.get(i, "configuration/box")
            box = np.array([1.0, 1.0, 1.0, 0, 0, 0]) if box is None else box.astype(np.float64)
            if np.any(box[3:] != 0):
                raise _problem(p, f"has a triclinic (tilted) box at frame {i}: the disk observables are defined on "
                                  "an orthogonal box only", "analyse a run in an orthogonal box")
            lo_raw, hi_raw = chunks.get(i, GSD_BOX_LO), chunks.get(i, GSD_BOX_HI)
            if lo_raw is not None and hi_raw is not None:
                lo, hi = lo_raw.astype(np.float64), hi_raw.astype(np.float64)
            else:  # HOOMD's box is centred on the origin
                lo, hi = -box[:3] / 2, box[:3] / 2
            bounds = ((float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1])), (float(lo[2]), float(hi[2])))
            step = int(step_raw[0]) if step_raw is not None else 0
            _check_box(p, step, list(bounds))
            columns = ["id", "x", "y", "z"]
            if chunks.get(i, "particles/velocity") is not None or chunks.get(i, GSD_VELOCITY) is not None:
                columns += ["vx", "vy", "vz"]
            columns += [c for c, names in (("radius", ("particles/diameter", GSD_RADIUS)),
                                           ("mass", ("particles/mass", GSD_MASS)))
                        if any(chunks.get(i, nm) is not None for nm in names)]
            columns.append("type")
            _append(frames, FrameHeader(step, int(n_raw[0]) if n_raw is not None else 0, bounds,
                                        _gsd_boundary(chunks.get(i, GSD_BOUNDARY)), tuple(columns), i, i, i))
    finally:
        fl.close()  # type: ignore[attr-defined]
    check_columns(p, frames[0].columns)
    _check_steps(p, frames, None)
    return DumpIndex(p, tuple(frames), False, None, "gsd")


def _iter_gsd(index: DumpIndex, chosen: range) -> Iterator[Frame]:
    import gsd.hoomd

    p = index.path
    fl = _gsd_open(p)
    chunks = _GSDChunks(fl)
    try:
        with gsd.hoomd.open(str(p), "r") as traj:
            for i in chosen:
                h = index.frames[i]
                check_columns(p, h.columns)
                g = traj[i]
                n = h.n_atoms
                lx, ly = h.lengths
                exact = chunks.get(i, GSD_POSITION)
                if exact is not None and exact.shape == (n, 2):
                    pos = exact.astype(np.float64)
                    vel = np.asarray(chunks.get(i, GSD_VELOCITY), dtype=np.float64).reshape(n, 2)
                else:
                    pos = np.asarray(g.particles.position[:, :2], dtype=np.float64) + np.array([lx / 2, ly / 2])
                    vel = np.asarray(g.particles.velocity[:, :2], dtype=np.float64)
                ids_raw = chunks.get(i, GSD_ID)
                ids = ids_raw.astype(np.int64) if ids_raw is not None and ids_raw.shape == (n,) else \
                    np.arange(1, n + 1, dtype=np.int64)
                radius = mass = None
                if "radius" in h.columns:
                    r = chunks.get(i, GSD_RADIUS)
                    radius = r.astype(np.float64) if r is not None and r.shape == (n,) else \
                        np.asarray(g.particles.diameter, dtype=np.float64) / 2
                if "mass" in h.columns:
                    m = chunks.get(i, GSD_MASS)
                    mass = m.astype(np.float64) if m is not None and m.shape == (n,) else \
                        np.asarray(g.particles.mass, dtype=np.float64)
                names = list(g.particles.types)
                typeid = np.asarray(g.particles.typeid, dtype=np.int64)
                # LAMMPS's types are numbers; a HOOMD name such as "A" becomes its index + 1
                numbers = [int(t) if t.isdigit() else k + 1 for k, t in enumerate(names)]
                types = np.asarray(numbers, dtype=np.int64)[typeid] if n else np.empty(0, np.int64)
                check_flat(p, h, vel, np.asarray(g.particles.position[:, 2], dtype=np.float64),
                           np.asarray(g.particles.velocity[:, 2], dtype=np.float64))
                order = np.argsort(ids, kind="stable")
                yield _frame(h, ids[order], pos[order], vel[order], None if radius is None else radius[order],
                             None if mass is None else mass[order], types[order])
    finally:
        fl.close()  # type: ignore[attr-defined]
