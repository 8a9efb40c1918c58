"""``selfprop analyze``: from run directories, logs, thermo tables and dumps to a summary
table with error bars, per-run tables and figures.

One input is one run: a run directory (selfprop's, or any folder holding a LAMMPS log
and/or one dump), a LAMMPS log, a thermo table (.parquet/.csv as ``selfprop run`` writes
them) or a dump file (plain or compressed). Each file is recognised by what it holds (its
first bytes), not by its name; one that is empty, binary or of no known kind stops the
analysis with one line naming it. What is known about the run comes, in this order, from
the command line (:class:`Overrides`), from the files themselves (box, boundaries and N
from the dump; the time step, pair style, box boundaries and N from the log), from
``scene.json`` next to the inputs, then from the study's units (R = 0.5, m = 1). A
``scene.json`` that contradicts what the files say about themselves (another time step,
N, box, or a pair style that is not a granular contact) is an error naming both: it
belongs to another run.

Time series (E, M, order) come from the thermo table when it has those columns (every
thermo step, the better statistics), else from the dump, frame by frame. Distributions
(speeds, density profile, velocity field and correlations) need a dump. The measurement
window and the phase follow :mod:`selfprop.analysis.steady`; each window gets the verdict of
:mod:`selfprop.analysis.verdict` (``steady``, ``warnings``) on every series it averages, the
columns ``--column`` maps included, and the phase wherever the data decide it.
"""

from __future__ import annotations

import json
import logging
import math
import re
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from selfprop.analysis import figures
from selfprop.analysis import observables as ob
from selfprop.analysis.dump import (
    COMPRESSIONS,
    ENGINES,
    GSD_MAGIC,
    DumpIndex,
    Frame,
    compression,
    iter_frames,
    read_frame,
    scan_dump,
)
from selfprop.analysis.errors import ChangingSystemWarning, InputError
from selfprop.analysis.stats import Estimate, mean_with_error
from selfprop.analysis.steady import NOT_APPLICABLE, measurement_start, phase_rule_exclusions
from selfprop.analysis.summary import window_averages
from selfprop.analysis.vortices import find_vortices
from selfprop.engine import parse_log
from selfprop.errors import RunError, check_regular_file
from selfprop.files import check_path, write_frame
from selfprop.layout import THERMO_TABLES
from selfprop.ownership import Kind, check_folder, claim
from selfprop.scene import check_number

log = logging.getLogger(__name__)
#: an analysis folder: summary tables, and a folder of tables and figures per run
ANALYSIS = Kind("analysis", lambda name: name in ("summary.parquet", "summary.csv"))
DUMP_PATTERNS = ("*.lammpstrj", "dump.*", "*.dump", *(f"*.lammpstrj.{z}" for z in ("gz", "bz2", "xz")), "*.gsd")
#: how much of a file is read to tell what it is
SNIFF_BYTES = 4096
#: the time series analysed, and the thermo columns (selfprop's names) they come from
SERIES = ("E", "KE", "M", "order")
#: speeds are histogrammed in units of the frame's rms speed, on this grid
SPEED_EDGES = np.linspace(0.0, 5.0, 201)
#: velocity correlations use at most this many disks per frame (a random subset) and frames
CORR_MAX_DISKS = 4000
CORR_MAX_FRAMES = 16


@dataclass(frozen=True)
class Overrides:
    """Run parameters given on the command line; None means 'not given'."""

    Y: float | None = None
    R: float | None = None
    m: float | None = None
    dt: float | None = None
    t_equil: float | None = None
    gamma: float | None = None
    a: float | None = None
    columns: dict[str, str] = field(default_factory=dict)  # our name -> column of the thermo table


#: the series a thermo column may be mapped onto (--column NAME=COLUMN)
COLUMN_TARGETS = ("E", "KE", "M", "order", "step", "time")
#: the radial density profile has bins of width R, at most this many (a radius far
#: below the box's would otherwise ask for a profile of billions of bins)
MAX_RADIAL_BINS = 10_000
#: above this relative difference the log's kinetic energy and the dump's disagree
KE_TOLERANCE = 0.02
#: the time column and the time step agree within this relative difference (a log
#: prints about 6 digits)
DT_TOLERANCE = 1e-4


def option_key(name: str, cli: bool) -> str:
    """An option as the caller wrote it: ``--t-equil`` on the command line, ``t_equil`` in the API."""
    return f"--{name.replace('_', '-')}" if cli else name


def check_every(every: Any, key: str) -> int:
    """``every``, the stride over dump frames (analyze and movie): an integer >= 1."""
    if isinstance(every, bool) or not isinstance(every, int | np.integer):
        raise InputError(key, every, "must be a whole number of frames", f"give e.g. {key} 2")
    if every < 1:
        raise InputError(key, int(every), "must be >= 1", "use 1 to read every frame, K for every K-th")
    return int(every)


def check_options(over: Overrides | None, every: Any = 1, *, cli: bool = False) -> Overrides:
    """The one check of the analysis options, for ``selfprop analyze`` (and ``movie``: R,
    dt) and for :func:`selfprop.analyze`, before any file is read: Y, R, m and dt > 0,
    t_equil, gamma and a >= 0, each a finite number within the model's magnitudes
    (selfprop.scene), ``every`` >= 1, ``columns`` mapping known names onto column names."""

    check_every(every, option_key("every", cli))
    over = over if over is not None else Overrides()
    if not isinstance(over, Overrides):
        raise InputError("over", over, "is not an Overrides", "give selfprop.analysis.pipeline.Overrides(...)")
    for name in ("Y", "R", "m", "dt", "t_equil", "gamma", "a"):
        val = getattr(over, name)
        if val is not None:
            positive = name in ("Y", "R", "m", "dt")
            check_number(option_key(name, cli), val, positive=positive, nonneg=not positive)
    if not isinstance(over.columns, dict):
        raise InputError(option_key("columns", cli), over.columns, "must map a series onto a thermo column",
                         'give e.g. {"E": "TotEng"}')
    for ours, theirs in over.columns.items():
        if ours not in COLUMN_TARGETS:
            raise InputError("--column" if cli else "columns", f"{ours}={theirs}",
                             f"maps onto {ours!r}, which the analysis does not use",
                             f"map onto one of {', '.join(COLUMN_TARGETS)}")
        if not isinstance(theirs, str) or not theirs:
            raise InputError("--column" if cli else "columns", f"{ours}={theirs}", "names no column",
                             "give the column's name, e.g. E=TotEng")
    return over


@dataclass
class RunParams:
    N: int | None = None
    lx: float | None = None
    ly: float | None = None
    R: float = 0.5
    m: float = 1.0
    Y: float | None = None
    gamma: float | None = None
    a: float | None = None
    dt: float | None = None
    t_equil: float = 0.0
    #: where m comes from: "dump" (its mass column), "scene.json", "option" (--m) or "assumed" (m = 1)
    m_source: str = "assumed"
    walls: tuple[bool, bool] | None = None
    boundary: tuple[str, str] | None = None  # LAMMPS's flags of the x and y edges, where a file says them
    n_changes: bool = False  # the dump's N is not the same in every frame
    box_changes: bool = False  # nor its box


@dataclass
class RunInputs:
    """The files of one run, found and opened (a dump is scanned once, here)."""

    name: str
    source: Path
    thermo: Path | None = None
    dump: DumpIndex | None = None
    scene_json: Path | None = None
    log: Path | None = None  # the run's log (itself, or beside a table or dump), for what it says of the run
    log_facts: dict[str, Any] = field(default_factory=dict)  # what the log says of the run (_log_facts)


# ------------------------------------------------------------------- locating
def sniff(path: Path) -> str:
    """What a file holds, from its first bytes: ``empty``, ``dump`` (plain or compressed, or GSD),
    ``parquet``, ``log`` (a LAMMPS log), ``csv`` (text named .csv), ``compressed`` (not a
    dump), ``binary`` or ``text`` (none of these)."""
    with open(path, "rb") as fh:
        head = fh.read(SNIFF_BYTES)
    if not head:
        return "empty"
    if head.startswith(b"PAR1"):
        return "parquet"
    if head.startswith(GSD_MAGIC):  # a GSD trajectory is read like a dump (analysis/dump.py)
        return "dump"
    packed = compression(path)
    if packed is not None:
        inner = b""
        try:
            with COMPRESSIONS[packed][1](path) as fh:
                # read1: what the decompressor has before a cut, which read() would discard
                while len(inner) < 5 and (chunk := fh.read1(5 - len(inner))):  # type: ignore[attr-defined]
                    inner += chunk
        except EOFError:  # cut off: judged by what came before the cut
            if not inner:
                return "cut-off"
        except OSError:
            return "damaged"
        return "dump" if inner.startswith(b"ITEM:"[: len(inner)]) and inner else "compressed"
    if head.startswith(b"ITEM:"):
        return "dump"
    try:
        # a multi-byte character may be cut at the end of the sample
        text = head.decode("utf-8") if len(head) < SNIFF_BYTES else head[:-4].decode("utf-8")
    except UnicodeDecodeError:
        return "binary"
    if "\0" in text or any(ord(c) < 32 and c not in "\t\n\r\f" for c in text):
        return "binary"
    if text.startswith("LAMMPS ("):
        return "log"
    if path.suffix == ".csv":
        return "csv"
    if re.search(r"^\s*Step\s|^-+ Step\s|^keywords:", text, re.MULTILINE):
        return "log"
    return "text"


def _first_binary(path: Path) -> str:
    """Where a file stops being text, for a message: the first byte that is not UTF-8 text."""
    with open(path, "rb") as fh:
        head = fh.read(SNIFF_BYTES)
    control = next((i for i, b in enumerate(head) if b < 32 and chr(b) not in "\t\n\r\f"), len(head))
    try:
        head.decode("utf-8")
        bad = len(head)
    except UnicodeDecodeError as exc:
        bad = exc.start
    at = min(control, bad)
    if at == len(head):
        return "it is compressed or damaged"
    return f"byte {head[at]:#04x} at offset {at}" + (" is not UTF-8" if at == bad else ", a control character")


def _named(path: Path) -> str:
    """What the file's name says it is, for messages about a file that is not that."""
    name = path.name.removesuffix(path.suffix) if path.suffix in (".gz", ".bz2", ".xz") else path.name
    if name.startswith("log.") or name.endswith(".log"):
        return "log file"
    if name.startswith("dump.") or name.endswith((".lammpstrj", ".dump", ".gsd")):
        return "dump file"
    if name.endswith((".csv", ".parquet")):
        return "thermo table"
    return "input"


_FIX_BY_KIND = {
    "log file": "give a LAMMPS log (it starts with 'LAMMPS (' and has thermo output)",
    "dump file": "give a text dump written by 'dump custom' (it starts with 'ITEM: TIMESTEP'); convert a binary "
                 "one with LAMMPS's tools/binary2txt",
    "thermo table": "give a table as 'selfprop run' writes (thermo.parquet or thermo.csv)",
    "input": "give a run directory, a LAMMPS log, a dump custom file or a thermo table (.parquet/.csv)",
}
_EMPTY_FIX = {
    "log file": "LAMMPS wrote nothing to it: the run did not start; rerun it and check its screen output",
    "dump file": "check that the run dumped (dump_every > 0) and reached its first dump step",
}


def classify(path: Path) -> str:
    """:func:`sniff`, or the InputError that names the file, what it holds and the fix
    when that is nothing ``analyze`` reads. Returns ``dump``, ``parquet``, ``log`` or ``csv``."""
    try:
        kind = sniff(path)
    except OSError as exc:
        raise InputError("input", str(path), f"cannot be read ({exc.strerror})", "check its permissions") from None
    named = _named(path)
    fix = _FIX_BY_KIND[named]
    if kind == "empty":
        raise InputError(named, str(path), "is empty (0 bytes)", _EMPTY_FIX.get(named, fix))
    if kind == "binary":
        raise InputError(named, str(path), f"is not text ({_first_binary(path)}), so it is not a LAMMPS log, "
                         "a text dump or a CSV table", fix)
    if kind in ("cut-off", "damaged"):
        how = ("is cut off before the first bytes of its text: the stream ends early" if kind == "cut-off"
               else "cannot be decompressed: its compressed stream is damaged")
        raise InputError(named, str(path), f"is {compression(path)}-compressed but {how}",
                         "the file was cut short while it was written or copied; write or copy it again")
    if kind == "compressed":
        raise InputError(named, str(path), f"is {compression(path)}-compressed but holds no LAMMPS dump "
                         "(its text does not start with 'ITEM:')", "decompress it and give the file it holds")
    if kind == "text" or (kind == "parquet") != (path.suffix == ".parquet"):
        with open(path, "rb") as fh:
            first = fh.readline(80).decode("utf-8", errors="replace").strip()
        if path.suffix == ".parquet" and kind != "parquet":
            raise InputError("thermo table", str(path), f"cannot be read: it is not a Parquet file (it starts "
                             f"with {first!r}, not PAR1)", fix)
        if kind == "text":
            what = {"log file": "a LAMMPS log: no 'LAMMPS (' header, no thermo 'Step' line",
                    "dump file": "a LAMMPS dump: its first line is not 'ITEM: TIMESTEP'"}.get(
                        named, "a LAMMPS log, a dump or a thermo table")
            raise InputError(named, str(path), f"is not {what} (first line: {first!r})", fix)
    return kind


def locate(arg: str | Path) -> RunInputs:
    """Find what one command-line input holds; raise InputError if it holds nothing usable."""
    run = _locate(arg)
    log.debug("%s: thermo %s, dump %s (%s), log %s, scene %s", run.name, run.thermo,
              run.dump.path if run.dump else None, f"{len(run.dump)} frames, {run.dump.format}" if run.dump else "-",
              run.log, run.scene_json)
    return run


def _locate(arg: str | Path) -> RunInputs:
    p = check_path("input", arg)
    check_regular_file(p, "input", "give a run directory, a LAMMPS log, a thermo table (.parquet/.csv) or a dump file",
                       directory_ok=True, error=InputError)
    if p.is_dir():
        return _locate_dir(p)
    try:
        with open(p, "rb") as fh:
            fh.read(1)
    except OSError as exc:
        raise InputError("input", str(p), f"cannot be read ({exc.strerror})", "check its permissions") from None
    scene_json = p.parent / "scene.json"
    # dump.X, log.X and thermo.X say nothing of the run: prefix the folder's name
    generic = p.name.split(".")[0] in ("dump", "log", "thermo")
    name = f"{p.resolve().parent.name}-{p.name}" if generic else (p.stem or p.name)
    run = RunInputs(name, p, scene_json=scene_json if scene_json.is_file() else None)
    kind = classify(p)
    # a log beside a table or dump gives the time step
    sibling_log = p.parent / "log.lammps"
    run.log = sibling_log if sibling_log.is_file() and kind != "log" and _is_log(sibling_log) else None
    if kind in ("parquet", "csv"):
        run.thermo = p
    elif kind == "dump":
        run.dump = scan_dump(p)
    else:
        run.thermo = run.log = p
    if run.log is not None:
        run.log_facts = _log_facts(run.log)
    return run


def _is_log(path: Path) -> bool:
    """Whether a neighbouring file is a log worth reading (one that is not is ignored)."""
    try:
        return sniff(path) == "log"
    except OSError:
        return False


def _locate_dir(d: Path) -> RunInputs:
    run = RunInputs(d.resolve().name or str(d), d)
    if (d / "scene.json").is_file():
        run.scene_json = d / "scene.json"
    # log.lammps must be a log; another log.* that is none (LAMMPS's log.cite) is passed over
    logs = sorted(q for q in d.glob("log.*") if q.is_file() and not q.name.endswith(".tmp") and _is_log(q))
    if (d / "log.lammps").is_file():
        logs = [d / "log.lammps"]
        if classify(logs[0]) != "log":
            raise InputError("log file", str(logs[0]), f"is not a LAMMPS log (it holds a {sniff(logs[0])} file)",
                             "rename it, or pass the files of the run themselves")
    run.log = logs[0] if logs else None
    tables = [d / t for t in THERMO_TABLES if (d / t).is_file()]
    if tables and classify(tables[0]) not in ("parquet", "csv"):
        raise InputError("thermo table", str(tables[0]), f"holds a {sniff(tables[0])} file, not a table",
                         "rerun the run that wrote it, or remove it")
    run.thermo = tables[0] if tables else run.log
    # a FIFO or a device of a dump's name is named as such (scan_dump), not passed over
    dumps = sorted({q for pat in DUMP_PATTERNS for q in d.glob(pat)
                    if q.exists() and not q.is_dir() and not q.name.endswith(".tmp")})
    # the run's own dump before a GSD export of it written beside it
    if any(q.suffix != ".gsd" for q in dumps):
        dumps = [q for q in dumps if q.suffix != ".gsd"]
    if len(dumps) > 1:
        names = ", ".join(q.name for q in dumps)
        raise InputError("run directory", str(d), f"holds several dumps ({names})",
                         "pass the dump file you mean instead of the directory")
    if dumps:
        check_regular_file(dumps[0], "dump file", _FIX_BY_KIND["dump file"], error=InputError)
        if classify(dumps[0]) != "dump":
            raise InputError("dump file", str(dumps[0]), "does not start with 'ITEM: TIMESTEP'",
                             _FIX_BY_KIND["dump file"])
        run.dump = scan_dump(dumps[0])
    if run.log is not None:
        run.log_facts = _log_facts(run.log)
    if run.thermo is None and run.dump is None:
        raise InputError("run directory", str(d), "holds no thermo table, LAMMPS log (log.*) or dump (*.lammpstrj)",
                         "run the scene first, or pass the files themselves")
    return run


# ----------------------------------------------------------------- parameters
def _log_facts(log: Path) -> dict[str, Any]:
    """What a LAMMPS log says about its run, from the commands it echoes: ``dt`` (one
    ``timestep`` value), ``pair_style`` (the last one), ``boundary`` (x and y flags),
    ``N`` (atoms at the end of every run, when always the same) and ``field`` (an
    external force such as ``fix gravity``). Keys are absent where the log does not say."""
    try:
        text = log.read_text(errors="replace")
    except OSError:
        return {}
    facts: dict[str, Any] = {}
    dts = set()
    for m in re.finditer(r"^\s*timestep\s+([-+0-9.eE]+)(?:\s|$)", text, re.MULTILINE):
        try:
            dts.add(float(m.group(1)))
        except ValueError:  # not a number LAMMPS would have taken
            continue
    if len(dts) == 1:
        facts["dt"] = dts.pop()
    pairs = re.findall(r"^\s*pair_style\s+(\S+)", text, re.MULTILINE)
    if pairs:
        facts["pair_style"] = pairs[-1]
    bounds = re.findall(r"^\s*boundary\s+(\S+)\s+(\S+)", text, re.MULTILINE)
    if bounds:
        facts["boundary"] = tuple(f if len(f) == 2 else f * 2 for f in bounds[-1])
    counts = {int(n) for n in re.findall(r"^Loop time of .* with (\d+) atoms", text, re.MULTILINE)}
    if len(counts) == 1:
        facts["N"] = counts.pop()
    field_fix = re.search(r"^\s*fix\s+\S+\s+\S+\s+(gravity)\b", text, re.MULTILINE)
    if field_fix:
        facts["field"] = f"fix {field_fix.group(1)}"
    crash = log_crash(text)
    if crash is not None:
        facts["crash"] = crash
    units = re.findall(r"^\s*units\s+(\S+)", text, re.MULTILINE)
    norm = re.findall(r"^\s*thermo_modify\s.*\bnorm\s+(yes|no)\b", text, re.MULTILINE)
    # thermo_modify norm: extensive quantities per atom; LAMMPS's default for lj units
    facts["norm"] = norm[-1] == "yes" if norm else (units[-1] if units else "lj") == "lj"
    return facts


_ERROR_LINE = re.compile(r"^ERROR(?: on proc \d+)?:.*$", re.MULTILINE)


def log_crash(text: str) -> str | None:
    """LAMMPS's ERROR line when a log ends with one (the run stopped there: no ``Total
    wall time`` after it), else None."""
    errors = list(_ERROR_LINE.finditer(text))
    if not errors:
        return None
    last = errors[-1]
    if "Total wall time" in text[last.end():]:
        return None  # an error caught and passed over (a later run completed)
    return " ".join(last.group(0).split())


def _scene_boundary(flags: str) -> tuple[str, str]:
    """'f f p' (scene.json's derived boundary) as the dump's per-edge flags ('ff', 'ff')."""
    x, y = flags.split()[:2]
    return x * 2 if len(x) == 1 else x, y * 2 if len(y) == 1 else y


def _differ(a: float, b: float) -> bool:
    return not math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-12)


def check_scene_against_files(run: RunInputs, info: dict[str, Any], over: Overrides) -> None:
    """Raise InputError when ``scene.json`` says of the run something its own files
    contradict: then it was written for another run. A value given on the command line
    settles the question for that value."""
    s, der = info.get("scene", {}), info.get("derived", {})
    assert run.scene_json is not None
    facts = run.log_facts
    found: list[tuple[str, str, object, object]] = []  # (what, which file, scene's value, file's value)
    if "dt" in facts and "dt" in der and over.dt is None and _differ(float(der["dt"]), facts["dt"]):
        found.append(("dt", str(run.log), f"{float(der['dt']):.6g}", f"{facts['dt']:.6g}"))
    if "N" in facts and "N" in der and int(der["N"]) != facts["N"]:
        found.append(("N", str(run.log), der["N"], facts["N"]))
    style = facts.get("pair_style")
    if style is not None and "Y" in s.get("contact", {}) and over.Y is None and not style.startswith("gran"):
        found.append(("contact", str(run.log), f"Hookean disks (Y = {s['contact']['Y']:g})",
                      f"pair_style {style}"))
    if run.dump is not None:
        h = run.dump.frames[0]
        if "N" in der and int(der["N"]) != h.n_atoms:
            found.append(("N", str(run.dump.path), der["N"], h.n_atoms))
        if "xhi" in der:
            box = (float(der["xhi"]) - float(der["xlo"]), float(der["yhi"]) - float(der["ylo"]))
            if any(_differ(a, b) for a, b in zip(box, h.lengths, strict=True)):
                found.append(("box", str(run.dump.path), f"{box[0]:g} x {box[1]:g}",
                              f"{h.lengths[0]:g} x {h.lengths[1]:g}"))
        if "boundary" in der and _scene_boundary(der["boundary"]) != h.boundary[:2]:
            found.append(("boundary", str(run.dump.path), der["boundary"], " ".join(h.boundary)))
    if found:
        told = "; ".join(f"{what} = {ours} there, {theirs} in {where}" for what, where, ours, theirs in found)
        raise InputError(
            "scene.json", str(run.scene_json), f"does not describe the run beside it: {told}",
            "analyse those files without it (move scene.json away, or the files to a folder of their own); "
            "--dt and --Y settle the time step and the contact law",
        )


def resolve_params(run: RunInputs, over: Overrides) -> RunParams:
    p = RunParams()
    if run.scene_json is not None:
        try:
            info = json.loads(run.scene_json.read_text())
            s, der = info.get("scene", {}), info.get("derived", {})
            disks, contact, drive = s.get("disks", {}), s.get("contact", {}), s.get("drive", {})
            p.N = int(der["N"]) if "N" in der else None
            if "xhi" in der:
                p.lx, p.ly = float(der["xhi"]) - float(der["xlo"]), float(der["yhi"]) - float(der["ylo"])
            p.R = float(disks.get("R", p.R))
            if "mass" in der or "m" in disks:
                p.m, p.m_source = float(der.get("mass", disks.get("m", p.m))), "scene.json"
            p.Y = float(contact["Y"]) if "Y" in contact else None
            g = contact.get("gamma_n") if contact.get("gamma_n") is not None else contact.get("gamma")
            p.gamma = float(g) if g is not None else None
            p.a = float(drive["a"]) if "a" in drive else None
            p.dt = float(der["dt"]) if "dt" in der else None
            p.t_equil = float(s.get("run", {}).get("t_equil", 0.0))
            if "walls" in der:
                p.walls = (bool(der["walls"]), bool(der["walls"]))
            if "boundary" in der:
                p.boundary = _scene_boundary(der["boundary"])
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            raise InputError("scene.json", str(run.scene_json), f"cannot be read ({exc})",
                             "remove it or rerun the scene: it is not one selfprop wrote") from None
        check_scene_against_files(run, info, over)
    if "dt" in run.log_facts:
        p.dt = float(run.log_facts["dt"])
    p.boundary = run.log_facts.get("boundary", p.boundary)
    if run.dump is not None:
        idx = run.dump
        last = idx.frames[-1]
        counts = idx.atom_counts
        p.N = int(counts[-1])
        # one grid for every frame: the largest box (a shrink-wrapped edge moves)
        p.lx = max(f.lengths[0] for f in idx.frames)
        p.ly = max(f.lengths[1] for f in idx.frames)
        p.walls = (last.boundary[0] == "ff", last.boundary[1] == "ff")
        p.boundary = (last.boundary[0], last.boundary[1])
        if "radius" in last.columns and last.n_atoms:
            # the dump's radii: their rms makes N pi R^2 the area the last frame's disks cover
            f = read_frame(idx, -1)
            assert f.radius is not None
            p.R = float(np.sqrt(np.mean(f.radius**2)))
        p.n_changes = bool(counts.min() != counts.max())
        p.box_changes = idx.box_changes
        changes = []
        if p.n_changes:
            changes.append(f"N changes between frames ({counts[0]} at first, {counts.min()} to {counts.max()}, "
                           f"{counts[-1]} at last)")
        if p.box_changes:
            changes.append(f"the box changes between frames (boundary {' '.join(last.boundary)}; "
                           "its profiles are binned on the largest box)")
        if changes:
            warnings.warn(f"{idx.path}: {'; '.join(changes)}: N and C are those of the last frame, frames.csv "
                          "has N per frame, and the phase rule does not apply", ChangingSystemWarning, stacklevel=2)
    if run.dump is not None and "mass" in run.dump.columns:
        p.m_source = "dump"
    for name in ("Y", "R", "m", "dt", "t_equil", "gamma", "a"):
        val = getattr(over, name)
        if val is not None:
            setattr(p, name, float(val))
    if over.m is not None and p.m_source != "dump":
        p.m_source = "option"
    return p


# -------------------------------------------------------------------- thermo
def load_thermo(path: Path, over: Overrides) -> pd.DataFrame:
    """A thermo table with selfprop's column names (overrides map other names onto them)."""
    try:
        kind = sniff(path)
        if kind == "parquet":
            df = pd.read_parquet(path)
        elif kind == "csv":
            df = pd.read_csv(path)
        else:
            try:
                df = parse_log(path)
            except RunError:
                raise InputError("log file", str(path), "holds no thermo output (no 'Step ...' header line, "
                                 "thermo_style multi or yaml block)",
                                 "give a LAMMPS log of a run that printed thermo output") from None
    except InputError:
        raise
    except (OSError, ValueError) as exc:
        raise InputError("thermo table", str(path), f"cannot be read ({str(exc).strip()})",
                         "give a .parquet or .csv table as 'selfprop run' writes, or a LAMMPS log") from None
    for ours, theirs in over.columns.items():
        if theirs not in df:
            raise InputError("--column", f"{ours}={theirs}",
                             f"names no column of {path} (it has: {' '.join(map(str, df.columns))})",
                             "use one of the columns listed")
        df[ours] = df[theirs]
    if "step" not in df and "Step" in df:
        df = df.rename(columns={"Step": "step"})
    if "time" not in df and "Time" in df:
        df = df.rename(columns={"Time": "time"})
    if "step" not in df and "time" not in df:
        raise InputError("thermo table", str(path), f"has no step or time column (it has: {_listing(df.columns)})",
                         "print 'step' (and 'time') in thermo_style")
    for col in ("step", "time", *SERIES):
        if col in df and not pd.api.types.is_numeric_dtype(df[col]):
            bad_rows = np.flatnonzero(pd.to_numeric(df[col], errors="coerce").isna().to_numpy())
            bad = int(bad_rows[0]) if bad_rows.size else 0
            raise InputError("thermo table", str(path), f"column {col!r} holds a value that is not a number "
                             f"({df[col].iloc[bad]!r} in row {bad + 1})",
                             "give a table of numbers (as 'selfprop run' writes), or rename that column")
    return df


def _listing(names: Any, most: int = 12) -> str:
    """Column names for a message, at most ``most`` of them."""
    names = [str(n) for n in names]
    more = f" ... ({len(names)} in all)" if len(names) > most else ""
    return " ".join(names[:most]) + more


# ------------------------------------------------------------- per frame
@dataclass
class FrameStats:
    """Per-frame scalars and accumulators of the dump pass (bounded by frames x bins)."""

    rows: list[dict[str, float]] = field(default_factory=list)
    speed_hist: list[np.ndarray] = field(default_factory=list)
    radial: list[np.ndarray] = field(default_factory=list)  # centres per unit area in each annulus
    field_sums: list[np.ndarray] = field(default_factory=list)  # (3, ny, nx): count, sum vx, sum vy
    corr: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)  # frame -> (C*pairs, pairs)


def grid_shape(lx: float, ly: float, R: float) -> tuple[int, int]:
    """Cells of the coarse-grained velocity field: about 3 disk diameters wide, 4 to 40 each way."""
    cell = 6.0 * R
    return int(np.clip(round(lx / cell), 4, 40)), int(np.clip(round(ly / cell), 4, 40))


def radial_edges(lx: float, ly: float, R: float) -> np.ndarray:
    rmax = 0.5 * math.hypot(lx, ly)
    return np.linspace(0.0, rmax, min(MAX_RADIAL_BINS, max(2, math.ceil(rmax / R))) + 1)


def corr_edges(lx: float, ly: float, R: float) -> np.ndarray:
    rmax = min(0.5 * min(lx, ly), 40.0 * R)
    return np.linspace(0.0, rmax, max(2, math.ceil(rmax / R)) + 1)


def process_frame(f: Frame, params: RunParams, stats: FrameStats, *, with_corr: bool,
                  rng: np.random.Generator, elastic: bool = True) -> None:
    """Observables of one frame into ``stats``; ``elastic=False`` skips the elastic energy (the
    costliest part, a neighbour search) when the thermo table already has E."""
    radius = f.radius if f.radius is not None else params.R
    mass = f.mass if f.mass is not None else params.m
    c = f.centre
    # every frame is binned on one grid, the run's (largest) box, so frames add up
    lx, ly = params.lx or f.lx, params.ly or f.ly
    if f.n == 0:  # fix pour before its first insertion: nothing to measure, but the frame counts
        stats.speed_hist.append(np.zeros(SPEED_EDGES.size - 1, dtype=np.int64))
        stats.radial.append(np.zeros(radial_edges(lx, ly, params.R).size - 1))
        nx, ny = grid_shape(lx, ly, params.R)
        stats.field_sums.append(np.zeros((3, ny, nx)))
        stats.rows.append({"step": f.step, "N": 0})
        return
    ke = ob.kinetic_energy(f.velocities, mass)
    # counts stay integers in frames.csv (step, N, vortices); the observables are floats
    row: dict[str, float] = {"step": f.step, "N": f.n, "KE": ke}
    if params.Y is not None and elastic:
        m_el = float(np.mean(mass)) if f.mass is not None else params.m
        e_el = ob.elastic_energy(f.positions, radius, params.Y, m_el, box=(f.lx, f.ly), walls=f.walls,
                                 periodic=f.periodic)
        row["E_el"], row["E"] = e_el, ke + e_el
    row["M"] = ob.kinetic_momentum(f.positions, f.velocities, c)
    row["order"] = ob.order_parameter(f.positions, f.velocities, c)
    row["order_noise"] = ob.order_parameter_noise(f.positions, f.velocities, c)
    sp = ob.speeds(f.velocities)
    if sp.size >= 2:
        ks = ob.maxwell_ks(sp)
        row["ks_D"], row["ks_reject"] = ks.D, float(ks.rejects(0.05))
        row["kurtosis"] = ob.velocity_kurtosis(f.velocities)
        vrms = math.sqrt(2.0 * ks.s2)
        stats.speed_hist.append(np.histogram(sp / vrms if vrms > 0 else sp, bins=SPEED_EDGES)[0])
    else:
        stats.speed_hist.append(np.zeros(SPEED_EDGES.size - 1, dtype=np.int64))
    # about the frame's centre, on the run's box (frames add up on one grid)
    stats.radial.append(ob.radial_density(f.positions - np.asarray(c) + (0.5 * lx, 0.5 * ly), (lx, ly),
                                          radial_edges(lx, ly, params.R)).density)
    shape = grid_shape(lx, ly, params.R)
    vf = ob.velocity_field(f.positions, f.velocities, (lx, ly), shape)
    stats.field_sums.append(np.stack([vf.count, np.nan_to_num(vf.u) * vf.count, np.nan_to_num(vf.v) * vf.count]))
    row["n_vortices"] = len(find_vortices(vf, periodic=f.periodic))
    if with_corr:
        sel = np.arange(f.n)
        if f.n > CORR_MAX_DISKS:
            sel = rng.choice(f.n, CORR_MAX_DISKS, replace=False)
        vc = ob.velocity_correlation(f.positions[sel], f.velocities[sel], corr_edges(f.lx, f.ly, params.R),
                                     box=(f.lx, f.ly), periodic=f.periodic)
        stats.corr[len(stats.rows)] = (np.nan_to_num(vc.C) * vc.pairs, vc.pairs)
        row["xi"] = ob.correlation_length(vc.r, vc.C)
    stats.rows.append(row)


# ------------------------------------------------------------------- analysis
@dataclass
class RunResult:
    summary: dict[str, Any]
    files: list[Path]


def _estimate(x: np.ndarray) -> Estimate | None:
    a = x[np.isfinite(x)]
    if a.size == 0:
        return None
    return mean_with_error(a)


def _put(out: dict[str, Any], name: str, est: Estimate | None) -> None:
    if est is None:
        return
    out[name], out[f"{name}_err"], out[f"{name}_tau"] = est.mean, est.err, est.tau


def _title(params: RunParams, frame: Frame | None = None) -> str:
    """The run's N, C, gamma and a; those of ``frame`` for N and C when given (N may change)."""
    parts = []
    n = frame.n if frame is not None else params.N
    lx, ly = (frame.lx, frame.ly) if frame is not None else (params.lx, params.ly)
    if n is not None:
        parts.append(f"$N = {n}$")
    if n and lx and ly:
        covered = float(np.sum(np.pi * frame.radius**2)) if frame is not None and frame.radius is not None \
            else n * math.pi * params.R**2
        parts.append(f"$C = {covered / (lx * ly):.3f}$")
    if params.gamma is not None:
        parts.append(rf"$\gamma = {params.gamma:g}$")
    if params.a is not None:
        parts.append(f"$a = {params.a:g}$")
    return ", ".join(parts)


def time_column_dt(thermo: pd.DataFrame | None) -> float | None:
    """The time step a thermo table's own time and step columns give, when they give one
    (two rows or more, and one dt throughout); None otherwise."""
    if thermo is None or "time" not in thermo or "step" not in thermo or len(thermo) < 2:
        return None
    t, st = thermo["time"].to_numpy(float), thermo["step"].to_numpy(float)
    ds = np.diff(st)
    ok = ds > 0
    if not ok.any():
        return None
    rates = np.diff(t)[ok] / ds[ok]
    dt = float(np.median(rates))
    if not (math.isfinite(dt) and dt > 0) or np.any(np.abs(rates - dt) > 1e-3 * dt):
        return None  # a variable time step (fix dt/reset): times are the run's own, no one dt
    return dt


def check_radius(run: RunInputs, params: RunParams, over: Overrides) -> None:
    """A disk radius the box can hold, before a frame is drawn or binned: --R far beyond
    the box would ask for overlaps of every pair (and a movie of one disk's edge)."""
    if over.R is None or params.lx is None or params.ly is None:
        return
    side = min(params.lx, params.ly)
    if over.R > side / 2:
        raise InputError("--R", over.R, f"is more than half the side of {run.source}'s box "
                         f"({params.lx:g} x {params.ly:g}): a disk would not fit in it",
                         f"give the disks' radius, at most {side / 2:g}")


def dump_run(source: str | Path, role: str, over: Overrides) -> tuple[RunInputs, RunParams]:
    """The run of a command that reads a dump (``movie``, ``export``): its inputs, which
    must hold a dump, and its parameters, the radius checked against the box."""
    run = locate(source)
    if run.dump is None:
        raise InputError(role, str(source), "holds no dump",
                         "set [output] dump_every in the scene and run it again, or give a dump file")
    params = resolve_params(run, over)
    check_radius(run, params, over)
    return run, params


@dataclass
class Prepared:
    """What a run's analysis knows before its dump is read: the resolved parameters, the
    thermo table (with a time column where the time step is known) and the time axis."""

    params: RunParams
    thermo: pd.DataFrame | None
    time_of: Callable[[np.ndarray], np.ndarray | None]
    time_known: bool
    series_cols: list[str]


def prepare(run: RunInputs, over: Overrides) -> Prepared:
    """Parameters, thermo table and time axis of ``run``; refuses what cannot be analysed
    before any frame is read."""
    params = resolve_params(run, over)
    check_radius(run, params, over)
    thermo = load_thermo(run.thermo, over) if run.thermo is not None else None
    dt_logged = time_column_dt(thermo)
    if dt_logged is not None:
        if over.dt is not None and abs(over.dt - dt_logged) > DT_TOLERANCE * dt_logged:
            raise InputError("--dt", over.dt, f"disagrees with the time column of {run.thermo}, whose times advance "
                             f"by {dt_logged:.6g} per step",
                             "leave --dt out: the run's own times are used (and its dt reported)")
        params.dt = dt_logged  # what the summary reports is what its times say

    def time_of(steps: np.ndarray) -> np.ndarray | None:
        """Thermo time, or step * dt."""
        if thermo is not None and "time" in thermo and "step" in thermo and len(thermo) > 1:
            return np.interp(steps, thermo["step"].to_numpy(float), thermo["time"].to_numpy(float))
        if params.dt is not None:
            return steps * params.dt
        return None

    if thermo is not None and "time" not in thermo:
        t_th = time_of(thermo["step"].to_numpy(float))
        thermo = thermo.assign(time=t_th) if t_th is not None else thermo
    time_known = (thermo is not None and "time" in thermo) or params.dt is not None
    if not time_known and params.t_equil > 0:
        raise InputError("--t-equil", params.t_equil, f"cannot be applied to {run.source}: its time step is unknown",
                         "give --dt (the run's timestep), or --t-equil 0")
    series_cols = [c for c in SERIES if thermo is not None and c in thermo]
    if not series_cols and run.dump is not None and not run.dump.atom_counts.any():
        raise InputError("dump file", str(run.dump.path), f"holds 0 atoms in every one of its {len(run.dump)} "
                         "frames: nothing to measure",
                         "give the dump of a run with disks in it (or its log, for the thermo series)")
    if thermo is not None and not series_cols and run.dump is None:
        raise InputError(
            "thermo table", str(run.thermo),
            f"has none of the columns {', '.join(SERIES)} (it has: {' '.join(map(str, thermo.columns))})",
            "print them in thermo_style (selfprop decks do), map one with --column E=TotEng, or also give a dump",
        )
    return Prepared(params, thermo, time_of, time_known, series_cols)


def read_frames(run: RunInputs, prep: Prepared, *, engine: str, every: int,
                progress: Callable[[str], None] | None) -> tuple[FrameStats, pd.DataFrame, list[int]]:
    """The per-frame pass over the dump (:func:`process_frame` on each chosen frame): the
    accumulators, the per-frame table (with its time) and the frames' indices in the dump."""
    stats = FrameStats()
    if run.dump is None:
        return stats, pd.DataFrame(), []
    idx = run.dump
    chosen = list(range(0, len(idx), every))
    stride = max(1, math.ceil(len(chosen) / CORR_MAX_FRAMES))
    rng = np.random.default_rng(12345)
    need_e = prep.thermo is None or "E" not in prep.thermo
    for k, f in enumerate(iter_frames(idx, engine=engine, every=every)):
        process_frame(f, prep.params, stats, with_corr=(k % stride == 0), rng=rng, elastic=need_e)
    if progress:
        progress(f"{run.name}: {len(chosen)} frames read ({engine})")
    frame_df = pd.DataFrame(stats.rows)
    if len(frame_df):
        dump_t = prep.time_of(frame_df["step"].to_numpy(float))
        frame_df.insert(1, "time", dump_t if dump_t is not None else frame_df["step"].astype(float))
    return stats, frame_df, chosen


def mass_notes(run: RunInputs, prep: Prepared, frame_df: pd.DataFrame) -> list[str]:
    """What the kinetic energy of a dump without masses rests on: the mass assumed, and
    whether the log's own KinEng (at the same steps) agrees with it."""
    p = prep.params
    if run.dump is None or p.m_source == "dump" or not len(frame_df) or "KE" not in frame_df:
        return []
    notes = []
    if p.m_source == "assumed":
        notes.append(f"{run.dump.path} has no mass column and nothing gives the mass: m = {p.m:g} was assumed "
                     "(the study's unit) for KE and E; give --m if the disks weigh otherwise")
    th = prep.thermo
    if th is None and run.log is not None:  # a dump given alone: the log beside it
        try:
            th = load_thermo(run.log, Overrides())
        except InputError:
            return notes
    if th is None or "KinEng" not in th or "step" not in th:
        return notes
    logged = th.set_index("step")["KinEng"]
    logged = logged[~logged.index.duplicated(keep="last")]
    steps = frame_df["step"].to_numpy(np.int64)
    common = np.intersect1d(steps, logged.index.to_numpy(np.int64))
    if not common.size:
        return notes
    ke = frame_df.set_index("step").loc[common, "KE"].to_numpy(float)
    kin = logged.loc[common].to_numpy(float)
    ok = (ke > 0) & np.isfinite(kin)
    if not ok.any():
        return notes
    ratio = float(np.median(kin[ok] / ke[ok]))
    per_atom = ratio * float(frame_df.set_index("step").loc[common, "N"].to_numpy(float)[ok].mean())
    normed = run.log_facts.get("norm", False)
    implied = per_atom if normed else ratio
    if abs(implied - 1.0) > KE_TOLERANCE:
        how = " (per atom: thermo_modify norm)" if normed else ""
        notes.append(f"the log's KinEng{how} is {implied:.4g} times the kinetic energy of {run.dump.path} at "
                     f"m = {p.m:g} ({p.m_source}): the disks' mass is likely m = {p.m * implied:.4g}; give --m "
                     f"{p.m * implied:.4g}")
    return notes


@dataclass
class Window:
    """The measuring window of a run's time series."""

    series: pd.DataFrame  # the whole series (thermo, else the dump's frames)
    tcol: str  # its time axis: 'time' or 'step'
    start: int  # index of the window's first row
    source: str  # 'thermo' or 'dump'

    @property
    def rows(self) -> pd.DataFrame:
        return self.series.iloc[self.start:]

    @property
    def t(self) -> np.ndarray:
        return self.series[self.tcol].to_numpy(float)


def measuring_window(run: RunInputs, prep: Prepared, frame_df: pd.DataFrame) -> Window:
    """The time series (thermo if it has the observables, else the dump's frames) and the
    start of its window (analysis/steady.py's transient rule)."""
    if prep.series_cols:
        assert prep.thermo is not None
        ts, source = prep.thermo, "thermo"
    elif len(frame_df):
        # an empty frame (a pour before its first insertion) has no observables to judge
        ts, source = (frame_df[frame_df["N"] > 0] if "N" in frame_df else frame_df), "dump"
    else:
        raise InputError("input", str(run.source), "gives no time series (no usable thermo columns, no dump frames)",
                         "give a thermo table with E, M, order or a dump with id x y vx vy")
    tcol = "time" if "time" in ts else "step"
    t = ts[tcol].to_numpy(float)
    ref = {c: ts[c].to_numpy(float) for c in ("E", "order") if c in ts}
    if not ref and "KE" in ts:
        ref = {"KE": ts["KE"].to_numpy(float)}
    p = prep.params
    start = measurement_start(t, ref, p.t_equil if prep.time_known else 0.0)
    if start >= len(t):
        raise InputError("t_equil", p.t_equil, f"leaves no sample of {run.source} (its last time is {t[-1]:g})",
                         "lower --t-equil or run longer")
    return Window(ts, tcol, start, source)


def window_summary(run: RunInputs, params: RunParams, w: Window) -> dict[str, Any]:
    """The run's parameters and the averages, verdict and phase of its window."""
    t = w.t
    C = params.N * math.pi * params.R**2 / (params.lx * params.ly) if params.N and params.lx and params.ly else None
    out: dict[str, Any] = {
        "series_source": w.source, "N": params.N, "Lx": params.lx, "Ly": params.ly, "R": params.R,
        "C": C,
        "gamma": params.gamma, "a": params.a, "Y": params.Y, "dt": params.dt,
        "time_axis": w.tcol, "t_start": float(t[w.start]), "t_end": float(t[-1]), "n_samples": len(t) - w.start,
    }
    if params.a is not None:
        driven = params.a > 0
    else:  # a foreign run: driven if its power average ever injects
        driven = "P_in_avg" in w.series and bool((w.series["P_in_avg"].to_numpy(float) != 0).any())
    out.update(window_averages(w.rows, driven=driven))
    out["m"], out["m_source"] = params.m, params.m_source
    crash = run.log_facts.get("crash")
    out["crashed"] = crash is not None
    if crash is not None:
        out["crash"] = crash
        out["warnings"] = [f"the run crashed: its log {run.log} ends with LAMMPS's {crash!r}; the series stop "
                           "there", *out.get("warnings", [])]
    why_not = phase_rule_exclusions(n_changes=params.n_changes, box_changes=params.box_changes,
                                    boundary=params.boundary, field=run.log_facts.get("field"))
    if why_not:
        out["phase"], out["phase_note"] = NOT_APPLICABLE, "; ".join(why_not)
    if "E" in out and params.gamma is not None and params.a and params.N:
        scale = params.gamma / (params.N * params.m * params.a)
        out["En"], out["En_err"] = out["E"] * scale, out["E_err"] * scale
    return out


@dataclass
class Distributions:
    """What the dump frames inside the window add up to."""

    profile: ob.RadialProfile
    speed_hist: np.ndarray
    field_sums: np.ndarray  # (3, ny, nx): count, sum vx, sum vy
    corr_r: np.ndarray | None
    corr_c: np.ndarray | None


def frame_distributions(out: dict[str, Any], params: RunParams, stats: FrameStats, frame_df: pd.DataFrame,
                        steady: np.ndarray) -> Distributions:
    """Pool the accumulators of the steady frames; their scalars (kurtosis, n_vortices, the
    KS distance, C_centre/C_wall, xi) go into ``out``."""
    sf = frame_df[steady]
    _put(out, "kurtosis", _estimate(sf["kurtosis"].to_numpy(float)) if "kurtosis" in sf else None)
    out["n_vortices"] = float(sf["n_vortices"].median())
    if "ks_reject" in sf:
        out["ks_reject_fraction"] = float(sf["ks_reject"].mean())
    hist = np.sum([h for h, s in zip(stats.speed_hist, steady, strict=True) if s], axis=0)
    total = int(hist.sum())
    if total:
        u = SPEED_EDGES[1:]
        out["ks_D_pooled"] = float(np.max(np.abs(np.cumsum(hist) / total - (1.0 - np.exp(-u * u)))))
    lx, ly = params.lx or 1.0, params.ly or 1.0
    dens = np.array([r for r, s in zip(stats.radial, steady, strict=True) if s], dtype=float)
    edges = radial_edges(lx, ly, params.R)
    area = np.diff(ob.disk_rectangle_area(edges, 0.5 * lx, 0.5 * ly))
    nfr = dens.shape[0]
    # one frame: the counting error of that frame; more: the scatter of the frames
    err = dens.std(axis=0, ddof=1) / math.sqrt(nfr) if nfr > 1 else np.sqrt(dens[0] * area) / area
    prof = ob.RadialProfile(edges, dens.mean(axis=0), err, area)
    apd = math.pi * params.R**2
    inner = prof.r < 0.25 * min(lx, ly)
    near_wall = (prof.edges[1:] <= 0.5 * min(lx, ly)) & (prof.edges[:-1] >= 0.5 * min(lx, ly) - 4.0 * params.R)
    walled = params.walls is not None and all(params.walls)
    for key, sel in (("C_centre", inner), ("C_wall", near_wall)):
        if sel.any() and (walled or key == "C_centre"):
            w = prof.area[sel]
            out[key] = float(np.sum(prof.density[sel] * w) / np.sum(w) * apd)
            out[f"{key}_err"] = float(np.sqrt(np.sum((prof.err[sel] * w) ** 2)) / np.sum(w) * apd)
    fsum = np.sum([g for g, s in zip(stats.field_sums, steady, strict=True) if s], axis=0)
    corr_rows = [k for k in stats.corr if steady[k]]
    corr_r = corr_c = None
    if corr_rows:
        cs = np.sum([stats.corr[k][0] for k in corr_rows], axis=0)
        ps = np.sum([stats.corr[k][1] for k in corr_rows], axis=0)
        cedges = corr_edges(lx, ly, params.R)
        corr_r = 0.5 * (cedges[1:] + cedges[:-1])
        with np.errstate(invalid="ignore", divide="ignore"):
            corr_c = np.where(ps > 0, cs / ps, np.nan)
        out["xi"] = ob.correlation_length(corr_r, corr_c)
        per = frame_df["xi"].to_numpy(float)[corr_rows]
        per = per[np.isfinite(per)]
        out["xi_err"] = float(per.std(ddof=1) / math.sqrt(per.size)) if per.size > 1 else math.nan
        out["xi_frames"] = len(corr_rows)
    return Distributions(prof, hist, fsum, corr_r, corr_c)


def analyze_run(
    run: RunInputs, out_dir: Path | None, *, over: Overrides | None = None, engine: str = "columnar",
    every: int = 1, make_figures: bool = True, progress: Callable[[str], None] | None = None,
) -> RunResult:
    """Analyse one run; write its tables and figures under ``out_dir`` (None: write nothing).

    Three stages: :func:`prepare` (parameters, thermo, time axis), the per-frame pass
    (:func:`read_frames`, one :func:`process_frame` per frame) and the conclusions over the
    measuring window (:func:`window_summary`, :func:`frame_distributions`). A new per-frame
    observable is one entry of :func:`process_frame`'s row."""
    prep = prepare(run, over or Overrides())
    params = prep.params
    stats, frame_df, frames_idx = read_frames(run, prep, engine=engine, every=every, progress=progress)
    w = measuring_window(run, prep, frame_df)
    out: dict[str, Any] = {"run": run.name, "input": str(run.source),
                           "thermo_file": str(run.thermo) if run.thermo else "",
                           "dump_file": str(run.dump.path) if run.dump else ""}
    out.update(window_summary(run, params, w))
    notes = mass_notes(run, prep, frame_df)
    if notes:
        out["warnings"] = [*out.get("warnings", []), *notes]

    files: list[Path] = []
    steady = np.zeros(0, dtype=bool)
    if len(frame_df):
        t_start = out["t_start"]
        ft = frame_df[w.tcol].to_numpy(float)
        steady = ft >= t_start - 1e-12 * max(1.0, abs(t_start))
        out["n_frames"], out["n_frames_steady"] = len(frame_df), int(steady.sum())
    if steady.any():
        dist = frame_distributions(out, params, stats, frame_df, steady)
        if out_dir is not None:
            apd = math.pi * params.R**2
            files += _write_run_tables(out_dir, frame_df, dist.profile, apd, dist.speed_hist, dist.corr_r,
                                       dist.corr_c)
            if make_figures:
                files += _run_figures(run, out_dir, params, dist.profile, apd, dist.speed_hist, dist.field_sums,
                                      frames_idx, steady, engine, out, ks_D=out.get("ks_D_pooled"),
                                      time_of=prep.time_of)
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        if len(frame_df):
            files.append(write_frame(frame_df, out_dir / "frames.csv"))
        t = w.t
        if make_figures and len(t) > 1:
            title = _title(params)
            xlabel = "$t$" if w.tcol == "time" else "step"
            for name, symbol, zero in (("M", "M", True), ("E", "E", False)):
                if name in w.series:
                    fig = figures.time_series(t, w.series[name].to_numpy(float), symbol=symbol, start=w.start,
                                              estimate=_estimate(w.rows[name].to_numpy(float)), xlabel=xlabel,
                                              zero_line=zero, title=title)
                    files += figures.save(fig, out_dir / f"{name}_t")
    return RunResult(out, files)


def _write_run_tables(out_dir: Path, frame_df: pd.DataFrame, prof: ob.RadialProfile, apd: float,
                      hist: np.ndarray, corr_r: np.ndarray | None, corr_c: np.ndarray | None) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    files = [
        write_frame(pd.DataFrame({"r_lo": prof.edges[:-1], "r_hi": prof.edges[1:], "C": prof.density * apd,
                                 "C_err": prof.err * apd}), out_dir / "density_profile.csv"),
        write_frame(pd.DataFrame({"u_lo": SPEED_EDGES[:-1], "u_hi": SPEED_EDGES[1:], "count": hist}),
                   out_dir / "speed_histogram.csv"),
    ]
    if corr_r is not None and corr_c is not None:
        files.append(write_frame(pd.DataFrame({"r": corr_r, "C_vv": corr_c}), out_dir / "velocity_correlation.csv"))
    return files


def _run_figures(run: RunInputs, out_dir: Path, params: RunParams, prof: ob.RadialProfile, apd: float,
                 hist: np.ndarray, fsum: np.ndarray, frames_idx: list[int], steady: np.ndarray, engine: str,
                 out: dict[str, Any], ks_D: float | None,
                 time_of: Callable[[np.ndarray], np.ndarray | None]) -> list[Path]:
    assert run.dump is not None
    title = _title(params)
    lx, ly = params.lx or 1.0, params.ly or 1.0
    walls = params.walls or (True, True)
    last = frames_idx[int(np.nonzero(steady)[0][-1])]
    f = read_frame(run.dump, last, engine=engine)
    t_snap = time_of(np.array([float(f.step)]))
    snap_title = _title(params, f) + (f", $t = {float(t_snap[0]):.4g}$" if t_snap is not None else f", step {f.step}")
    snap_field = ob.velocity_field(f.positions, f.velocities, (f.lx, f.ly), grid_shape(f.lx, f.ly, params.R))
    snap = figures.snapshot(f.positions, f.velocities, (f.lx, f.ly),
                            radius=f.radius if f.radius is not None else params.R, walls=f.walls, edges=f.boundary,
                            title=snap_title, vortices=find_vortices(snap_field, periodic=f.periodic))
    files = figures.save(snap, out_dir / "snapshot")
    files += figures.save(figures.density_profile(prof, box=(lx, ly), area_per_disk=apd, mean_C=out.get("C"),
                                                  title=title), out_dir / "density_profile")
    files += figures.save(figures.speed_histogram(hist, SPEED_EDGES, ks_D=ks_D, kurtosis=out.get("kurtosis"),
                                                  title=title), out_dir / "speeds")
    count, su, sv = fsum
    with np.errstate(invalid="ignore", divide="ignore"):
        u, v = np.where(count > 0, su / count, np.nan), np.where(count > 0, sv / count, np.nan)
    nx, ny = grid_shape(lx, ly, params.R)
    vf = ob.VelocityField((np.arange(nx) + 0.5) * lx / nx, (np.arange(ny) + 0.5) * ly / ny, u, v, count)
    files += figures.save(figures.velocity_field_plot(vf, (lx, ly), walls=walls, edges=params.boundary, title=title,
                                                      vortices=find_vortices(vf, periodic=f.periodic)),
                          out_dir / "velocity_field")
    return files


# ---------------------------------------------------------------------- driver
def unique_names(runs: Sequence[RunInputs]) -> None:
    seen: dict[str, int] = {}
    for r in runs:
        k = seen.get(r.name, 0)
        seen[r.name] = k + 1
        if k:
            r.name = f"{r.name}-{k + 1}"


def analyze(
    inputs: Sequence[str | Path], out: str | Path, *, over: Overrides | None = None, engine: str = "columnar",
    every: int = 1, make_figures: bool = True, progress: Callable[[str], None] | None = None,
    force: bool = False,
) -> pd.DataFrame:
    """Analyse every input (each one run); write OUT/summary.parquet, OUT/summary.csv and
    OUT/<run>/ tables and figures; return the summary (one row per run). OUT is the
    analysis's (selfprop.ownership): files selfprop did not write there are refused
    unless ``force``, and kept with it."""
    over = check_options(over, every)
    if engine not in ENGINES:
        raise InputError("engine", engine, "is not a dump reader", f"use one of {', '.join(ENGINES)}")
    if not inputs:
        raise InputError("inputs", "[]", "is empty", "give at least one run directory or file")
    runs = [locate(a) for a in inputs]  # every input is checked before any work
    unique_names(runs)
    out_dir = Path(out)
    writes = {"summary.parquet", "summary.csv", *(run.name for run in runs)}
    check_folder(out_dir, ANALYSIS, writes, force=force)
    claim(out_dir, ANALYSIS, writes)
    rows = []
    for run in runs:
        res = analyze_run(run, out_dir / run.name, over=over, engine=engine, every=every,
                          make_figures=make_figures, progress=progress)
        rows.append(res.summary)
    table = pd.DataFrame(rows)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_frame(table, out_dir / "summary.parquet")
    write_frame(table, out_dir / "summary.csv")
    return table

