"""Scenes: the study's parameters as a TOML file and a typed, validated object.

A scene says what is simulated in the paper's words (box side L, packing fraction C,
stiffness Y, dissipation gamma, force factor a, ...). Everything LAMMPS needs is
derived from it in :mod:`selfprop.mapping`. Validation happens here, before any
LAMMPS process starts; each failure is a :class:`~selfprop.errors.SceneError` whose
one-line message names the key, the value and the fix.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import os
import re
import tomllib
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from selfprop.errors import SceneError, read_input
from selfprop.packing import check_overlaps, square_capacity, triangular_capacity

#: LAMMPS accepts random seeds in 1..900000000
SEED_MAX = 900_000_000

#: Packing fractions each initial-state generator reaches. RSA saturates near 0.547
#: for disks, but the approach to saturation is algebraically slow, so RSA is
#: offered up to RSA_MAX_C; auto switches to the square lattice at AUTO_LATTICE_C.
#: Walls lower RSA's reach in small boxes (measured in 10^6 trials: about 0.50 at
#: L = 10-15, 0.44 at L = 5): there the generator itself fails, naming the C it reached.
#: Lattices are also checked against what fits the box (selfprop.initial *_capacity).
RSA_SATURATION_C = 0.547
RSA_MAX_C = 0.52
AUTO_LATTICE_C = 0.5
SQUARE_MAX_C = math.pi / 4
TRIANGULAR_MAX_C = math.pi / (2 * math.sqrt(3))

#: dt may not exceed tc / DT_MIN_FRACTION (tc: the undamped binary contact time)
DT_MIN_FRACTION = 5.0
#: default time step: tc / DEFAULT_DT_FRACTION (justified by `selfprop accuracy`)
DEFAULT_DT_FRACTION = 20.0
#: default period, in steps, of the density drive's factor f(C_local) (measured in
#: docs/explorations.md section 5: its observables move by less than their errors)
DEFAULT_DENSITY_EVERY = 100
#: the fastest dashpot decay rate (2*gamma for a pair) must be resolved: 2*gamma*dt <= this
MAX_DAMPING_STEP = 0.5
#: the same bound for fix gear3. Its corrector (coefficients for second-order equations)
#: is stable on a pure drag v' = -lambda v only for lambda*dt < 6/11 = 0.545 (tests/test_gear3.py),
#: and in a dense triangular packing the fastest dashpot mode decays about 4.4 times faster
#: than a lone pair's 2*gamma: with gamma = 0.95 sqrt(2Y), C = 0.85, 2*gamma*dt = 0.12 runs,
#: 0.15 and above blow the energy balance up. Verlet's explicit drag is stable to lambda*dt < 2.
GEAR3_MAX_DAMPING_STEP = 0.12

#: LAMMPS reads counts (steps of one run, thermo/dump/restart intervals, atom IDs) as
#: 32-bit ints: MAXSMALLINT
LAMMPS_MAX_INT = 2**31 - 1
#: no quantity of this model needs a magnitude outside [MAGNITUDE_MIN, MAGNITUDE_MAX]
#: (nonzero values): products and squares of such numbers stay finite in double
MAGNITUDE_MAX = 1.0e100
MAGNITUDE_MIN = 1.0e-100
#: stiffest contacts offered: at Y = 1e12 the default dt is 1.1e-7 and one time unit
#: takes 9e6 steps, so a run of the study's length (30) still fits LAMMPS_MAX_INT steps
Y_MAX = 1.0e12
#: finest time step, dt >= tc / MAX_STEPS_PER_CONTACT: the accuracy study
#: (docs/accuracy.md) needs no more than K = 200 steps per contact; a million is 5000
#: times finer, past any use, and keeps tc/K and t/dt far from underflow and overflow
MAX_STEPS_PER_CONTACT = 1.0e6
#: largest box side in disk diameters: at 1e8 the spacing of doubles near x = L is
#: 1.5e-8 diameters, 4e-5 of one step's displacement (v dt = 3.5e-4 at v = 1, Y = 1e5, tc/20)
BOX_MAX_DIAMETERS = 1.0e8
#: decks run a new `run ... upto` at every restart step: at most this many in one deck
MAX_RESTART_RUNS = 100_000
#: scene and sweep names go into deck comments and data-file titles, so they are held
#: to characters LAMMPS reads as plain text (no newline, '&', '$', '#', quotes, braces)
NAME_PATTERN = re.compile(r"[A-Za-z0-9_.,:;+=@%/()\[\] -]{1,1000}")
_NAME_BAD = re.compile(r"[^A-Za-z0-9_.,:;+=@%/()\[\] -]")

WALLS = ("dissipative", "elastic", "periodic")
#: the LAMMPS fix that applies the walls' laws: the plugin's one pass for both axes, or
#: LAMMPS's own fix wall/gran hooke (one per axis), kept as the reference it is tested against
WALL_FIXES = ("selfprop/walls", "wall/gran")
INITS = ("auto", "rsa", "square", "triangular", "explicit", "from_run")
INIT_VELOCITIES = ("random", "rest", "uniform", "two_vortices")
DRIVERS = ("selfprop", "propel_self", "addforce", "python_callback")
INTEGRATORS = ("verlet", "gear3")
REST_MODES = ("none", "random")
DUMP_FIELDS = ("id", "type", "radius", "mass", "x", "y", "z", "vx", "vy", "vz", "fx", "fy", "fz")


def _fields(cls: type) -> list[str]:
    return [f.name for f in fields(cls)]


@dataclass(frozen=True)
class Box:
    L: float | None = None
    Lx: float | None = None
    Ly: float | None = None
    walls: str = "dissipative"
    wall_fix: str = "selfprop/walls"

    @property
    def periodic(self) -> bool:
        """The box's boundary kind, the one test of it: periodic, or closed by walls
        (``walls`` = dissipative or elastic) on both axes."""
        return self.walls == "periodic"

    @property
    def lx(self) -> float:
        return float(self.Lx if self.Lx is not None else self.L)  # type: ignore[arg-type]

    @property
    def ly(self) -> float:
        return float(self.Ly if self.Ly is not None else self.L)  # type: ignore[arg-type]

    @property
    def area(self) -> float:
        return self.lx * self.ly


@dataclass(frozen=True)
class Disks:
    N: int | None = None
    C: float | None = None
    R: float = 0.5
    m: float = 1.0
    init: str = "auto"
    seed: int = 1
    init_velocity: str = "random"
    init_speed: float = 1.0
    positions: tuple[tuple[float, float], ...] | None = None
    velocities: tuple[tuple[float, float], ...] | None = None
    #: with init = "from_run": the directory of a finished selfprop run whose final state
    #: (the last frame of its dump) this scene starts from; its identity, not this path,
    #: is part of the new run's (selfprop.provenance.physics_of)
    from_run: str | None = None


@dataclass(frozen=True)
class Contact:
    Y: float = 1.0e5
    gamma: float | None = 1.0
    gamma_n: float | None = None
    gamma_s: float | None = None
    allow_overdamped: bool = False

    @property
    def gn(self) -> float:
        return float(self.gamma_n if self.gamma_n is not None else self.gamma)  # type: ignore[arg-type]

    @property
    def gs(self) -> float:
        return float(self.gamma_s if self.gamma_s is not None else self.gamma)  # type: ignore[arg-type]


@dataclass(frozen=True)
class Drive:
    a: float = 1.0
    driver: str = "selfprop"
    vmin: float = 1.0e-7
    rest: str = "none"
    noise: float = 0.0  # rotational diffusion coefficient D_r of the force direction, 1/time
    density_c_star: float = 0.0  # density drive a max(0, 1 - C_local/C_star); 0: off
    density_rc: float = 2.0  # radius C_local is measured in (length)
    density_every: int = DEFAULT_DENSITY_EVERY  # f(C_local) recomputed every this many steps, held between


@dataclass(frozen=True)
class Run:
    dt: float | str = f"tc/{DEFAULT_DT_FRACTION:g}"
    t_equil: float = 10.0
    t_measure: float = 20.0
    thermo_every: int = 100
    sample_every: int = 10
    integrator: str = "verlet"
    overlap_limit: float = 0.5
    allow_large_dt: bool = False
    #: measure until the window earns its verdict (selfprop.workflows.runs): t_equil and
    #: t_measure make the first chunk, the run is extended in place until every judged
    #: series is steady or the run reaches t_max
    until_steady: bool = False
    t_max: float = 300.0


@dataclass(frozen=True)
class Output:
    dump_every: int = 0
    dump_fields: tuple[str, ...] = ("id", "radius", "x", "y", "z", "vx", "vy", "vz")
    restart_every: int = 0
    # false: no contact tally (compute selfprop/contacts): no elastic energy, dissipated
    # power, contact counts or overlap guard, and a deck that needs no plugin at all when
    # the drive, walls and integrator are LAMMPS's own
    contacts: bool = True


SECTIONS: dict[str, type] = {
    "box": Box,
    "disks": Disks,
    "contact": Contact,
    "drive": Drive,
    "run": Run,
    "output": Output,
}


@dataclass(frozen=True)
class Scene:
    box: Box = field(default_factory=Box)
    disks: Disks = field(default_factory=Disks)
    contact: Contact = field(default_factory=Contact)
    drive: Drive = field(default_factory=Drive)
    run: Run = field(default_factory=Run)
    output: Output = field(default_factory=Output)
    name: str = "scene"

    # ----------------------------------------------------------------- derived
    @property
    def N(self) -> int:
        if self.disks.N is not None:
            return int(self.disks.N)
        assert self.disks.C is not None
        return max(1, round(self.disks.C * self.box.area / (math.pi * self.disks.R**2)))

    @property
    def C(self) -> float:
        return self.N * math.pi * self.disks.R**2 / self.box.area

    @property
    def init(self) -> str:
        if self.disks.init != "auto":
            return self.disks.init
        if self.disks.positions is not None:
            return "explicit"
        return "rsa" if self.C < AUTO_LATTICE_C else "square"

    # ------------------------------------------------------------- conversion
    def to_dict(self) -> dict[str, Any]:
        """The scene as plain data (lists where the scene holds tuples), as a TOML file or
        scene.json gives it: ``scene_from_dict(s.to_dict()) == s``."""
        return _plain(asdict(self))

    def with_updates(self, updates: dict[str, Any]) -> Scene:
        """A copy with dotted keys replaced, e.g. ``{"contact.gamma": 3.0}``, validated like a
        new scene: the one way to change a scene (it is frozen)."""
        data = self.to_dict()
        for key, value in updates.items():
            set_dotted(data, key, value)
        return scene_from_dict(data)


def _plain(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_plain(v) for v in x]
    return x


def _frozen(x: Any) -> Any:
    """Lists as tuples, at every depth: a frozen scene holds nothing mutable."""
    if isinstance(x, list | tuple):
        return tuple(_frozen(v) for v in x)
    return x


def set_dotted(data: dict[str, Any], key: str, value: Any) -> None:
    """Set ``section.key`` in a scene dict, refusing names that are no scene key."""
    parts = key.split(".")
    if len(parts) != 2 or parts[0] not in SECTIONS:
        raise SceneError(
            key, value, "is not a scene key",
            f"use section.key with a section among {', '.join(SECTIONS)}",
        )
    section, name = parts
    valid = _fields(SECTIONS[section])
    if name not in valid:
        raise SceneError(key, value, "is not a scene key", f"valid [{section}] keys: {', '.join(valid)}")
    data.setdefault(section, {})[name] = value


# --------------------------------------------------------------------- loading
def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene TOML file."""
    p = Path(path)
    text = read_input(p, "scene file", "scene")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError("scene file", str(p), f"is not valid TOML ({exc})", "fix the syntax at that line") from None
    data.setdefault("name", name_from_file(p))
    disks = data.get("disks")
    if isinstance(disks, dict) and isinstance(disks.get("from_run"), str) and "\0" not in disks["from_run"]:
        # like a sweep's base scene: a run named relative to the file that names it
        disks["from_run"] = str(p.parent / disks["from_run"]) if not Path(disks["from_run"]).is_absolute() \
            else disks["from_run"]
    return scene_from_dict(data)


def scene_from_dict(data: dict[str, Any]) -> Scene:
    data = copy.deepcopy(data)
    name = check_name("name", data.pop("name", "scene"))
    unknown = [k for k in data if k not in SECTIONS]
    if unknown:
        raise SceneError(
            unknown[0], data[unknown[0]], "is not a scene section",
            f"valid top-level keys: name, {', '.join(f'[{s}]' for s in SECTIONS)}",
        )
    parts: dict[str, Any] = {}
    for section, cls in SECTIONS.items():
        raw = data.get(section, {})
        if not isinstance(raw, dict):
            raise SceneError(section, raw, "must be a table", f"write [{section}] followed by key = value lines")
        valid = _fields(cls)
        for key in raw:
            if key not in valid:
                raise SceneError(
                    f"{section}.{key}", raw[key], "is not a scene key",
                    f"valid [{section}] keys: {', '.join(valid)}",
                )
            check_value(f"{section}.{key}", raw[key])
        parts[section] = cls(**{k: _frozen(v) for k, v in raw.items()})
    # gamma_n/gamma_s given without gamma: gamma is not used
    c = parts["contact"]
    given = data.get("contact", {})
    if c.gamma_n is not None and c.gamma_s is not None and "gamma" not in given:
        parts["contact"] = dataclasses.replace(c, gamma=None)
    elif (c.gamma_n is None) != (c.gamma_s is None) and "gamma" not in given:
        # one of them alone would silently pair with gamma's default for the other
        key = "gamma_n" if c.gamma_n is not None else "gamma_s"
        raise SceneError(f"contact.{key}", given[key], "is given without the other dashpot",
                         "give gamma (both dashpots), or both gamma_n and gamma_s")
    d = parts["disks"]
    if d.N is None and isinstance(d.positions, tuple):
        parts["disks"] = dataclasses.replace(d, N=len(d.positions))  # explicit positions count the disks
    if isinstance(d.from_run, str):
        # one path for the run wherever the scene is read from: it is the provenance, not the identity
        resolved = str(Path(check_path_text("disks.from_run", d.from_run)).resolve())
        source = from_run_source(resolved)
        parts["disks"] = d = dataclasses.replace(
            parts["disks"], from_run=resolved,
            N=d.N if d.N is not None or d.C is not None else source.get("derived", {}).get("N"))
    scene = Scene(name=name, **parts)
    validate(scene)
    return scene


# ------------------------------------------------------------------ from_run
#: the files that make a directory a finished selfprop run whose final state can be read
FROM_RUN_FILES = ("scene.json", "run.json", "dump.lammpstrj")


def check_path_text(key: str, value: str) -> str:
    if not value or any(ord(c) < 32 for c in value):
        raise SceneError(key, value, "holds no path, or a control character", "give the run's directory")
    return value


def from_run_source(directory: str) -> dict[str, Any]:
    """The scene.json of the finished selfprop run a scene starts from, or the SceneError
    that says why the directory is not one."""
    d = Path(directory)
    fix = "give the directory of a finished selfprop run with a dump ([output] dump_every > 0)"
    if not d.is_dir():
        raise SceneError("disks.from_run", directory, "is not a directory", fix)
    missing = [f for f in FROM_RUN_FILES if not (d / f).is_file()]
    if missing:
        what = "not a finished selfprop run" if "dump.lammpstrj" not in missing or len(missing) > 1 else \
            "a finished run without a dump, so its final state was not written"
        raise SceneError("disks.from_run", directory, f"is {what} (no {', '.join(missing)})", fix)
    try:
        record = json.loads((d / "scene.json").read_text())
    except (OSError, ValueError) as exc:
        raise SceneError("disks.from_run", directory, f"has a scene.json that cannot be read ({exc})", fix) from None
    if not isinstance(record, dict) or not isinstance(record.get("scene"), dict) or \
            not isinstance(record.get("identity"), str):
        raise SceneError("disks.from_run", directory, "has a scene.json that is not selfprop's", fix)
    return record


def _check_from_run(scene: Scene) -> None:
    """init = "from_run": a finished run in a box of the same size, walls and disk radius,
    with the same number of disks, and nothing else that would set the initial state."""
    d, b = scene.disks, scene.box
    if d.init != "from_run":
        if d.from_run is not None:
            raise SceneError("disks.from_run", d.from_run, f"is ignored with init = {d.init!r}",
                             'set init = "from_run", or drop from_run')
        return
    if d.from_run is None:
        raise SceneError("disks.init", "from_run", "needs from_run", 'give [disks] from_run = "DIR" (a finished run)')
    for key, value in (("positions", d.positions), ("velocities", d.velocities)):
        if value is not None:
            raise SceneError(f"disks.{key}", f"<{_len(value)} entries>", "is ignored: the state comes from the run",
                             f"drop {key}, or use init = \"explicit\"")
    if d.init_velocity != Disks.init_velocity:
        raise SceneError("disks.init_velocity", d.init_velocity, "is ignored: the velocities come from the run",
                         "drop init_velocity")
    src = from_run_source(d.from_run)
    other = src["scene"]
    ob, od = other.get("box", {}), other.get("disks", {})
    derived = src.get("derived", {})
    olx = derived.get("xhi", 0.0) - derived.get("xlo", 0.0)
    oly = derived.get("yhi", 0.0) - derived.get("ylo", 0.0)
    if (olx, oly) != (b.lx, b.ly):
        raise SceneError("box.L" if b.L is not None else "box.Lx", b.lx if b.L is None else b.L,
                         f"differs from the box of {d.from_run} ({olx:g} x {oly:g}), whose final state this scene "
                         "starts from", f"give the same box as that run (L = {olx:g})" if olx == oly else
                         f"give Lx = {olx:g}, Ly = {oly:g}")
    if ob.get("walls", Box.walls) != b.walls:
        raise SceneError("box.walls", b.walls, f"differs from the walls of {d.from_run} ({ob.get('walls')!r})",
                         f"give walls = {ob.get('walls')!r}")
    if od.get("R", Disks.R) != d.R:
        raise SceneError("disks.R", d.R, f"differs from the radius of the disks of {d.from_run} ({od.get('R')})",
                         f"give R = {od.get('R')}")
    fields_ = other.get("output", {}).get("dump_fields", list(Output.dump_fields))
    if not {"id", "x", "y", "vx", "vy"} <= set(fields_):
        raise SceneError("disks.from_run", d.from_run, f"dumps {' '.join(fields_)}, not the id x y vx vy a state needs",
                         "give a run whose [output] dump_fields hold id, x, y, vx and vy")
    if scene.N != derived.get("N"):
        raise SceneError("disks.N", scene.N, f"differs from the {derived.get('N')} disks of {d.from_run}",
                         "drop N and C (they come from the run), or give its N")


# ------------------------------------------------------------------ validation
def check_name(key: str, value: Any) -> str:
    """A scene or sweep name: it reaches deck comments and data-file titles verbatim."""
    if not isinstance(value, str):
        raise SceneError(key, value, "must be a string", f'write {key} = "my_scene"')
    if not NAME_PATTERN.fullmatch(value):
        bad = _NAME_BAD.search(value)
        what = f"holds {bad.group(0)!r}" if bad else "is empty or longer than 1000 characters"
        if bad is not None and bad.group(0).isalpha():
            # deck comments and data-file titles are read by LAMMPS, which replaces or warns
            # about non-ASCII bytes in its input: a name stays within ASCII
            what += " (a letter outside ASCII)"
        raise SceneError(key, value, f"{what}, which a name may not",
                         "use ASCII letters (a-z, A-Z), digits, spaces and _ . , : ; + = @ % / ( ) [ ] -")
    return value


def plain_text(text: str) -> str:
    """Text with every character a name may not hold replaced by '?': what a deck comment
    or a data-file title shows, whatever reached it (validation refuses such names first)."""
    return _NAME_BAD.sub("?", text)


def name_from_file(path: Path) -> str:
    """The default name of a scene or sweep file: its stem, with what a name may not hold
    replaced by '_' (the user wrote no name, so nothing of theirs is refused)."""
    return _NAME_BAD.sub("_", path.stem)[:1000] or "scene"


def check_number(key: str, value: Any, *, positive: bool = False, nonneg: bool = False,
            maximum: float = MAGNITUDE_MAX) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SceneError(key, value, "must be a number", f"write {key.split('.')[-1]} = 1.0")
    v = float(value) if abs(value) <= 1e308 else math.inf  # a TOML integer may exceed any float
    if not math.isfinite(v):
        raise SceneError(key, value, "must be finite", "give a finite number")
    if positive and v <= 0:
        raise SceneError(key, value, "must be > 0", "give a positive value")
    if nonneg and v < 0:
        raise SceneError(key, value, "must be >= 0", "give zero or a positive value")
    if abs(v) > maximum:
        raise SceneError(key, value, f"is beyond {maximum:g}, more than this model can use",
                         f"give a value up to {maximum:g}")
    if v != 0 and abs(v) < MAGNITUDE_MIN:
        raise SceneError(key, value, f"is below {MAGNITUDE_MIN:g} in magnitude, less than this model can use",
                         "give 0 or a larger value")
    return v


def check_integer(key: str, value: Any, *, minimum: int | None = None, maximum: int = LAMMPS_MAX_INT) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise SceneError(key, value, "must be an integer", f"write {key.split('.')[-1]} = 100")
    if minimum is not None and value < minimum:
        raise SceneError(key, value, f"must be >= {minimum}", f"give an integer of at least {minimum}")
    if value > maximum:
        raise SceneError(key, value, f"is above {maximum}, the largest LAMMPS reads here",
                         f"give an integer up to {maximum}")
    return int(value)


def _choice(key: str, value: Any, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise SceneError(key, value, "is not allowed", f"use one of: {', '.join(choices)}")
    return str(value)


def _flag(key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise SceneError(key, value, "must be true or false", f"write {key.split('.')[-1]} = true")
    return value


def _len(value: Any) -> int | str:
    return len(value) if isinstance(value, list | tuple) else "?"


def _pairs(key: str, value: Any, form: str) -> None:
    """A list of 2-vectors of numbers; a bad entry is named by its index."""
    if not isinstance(value, list | tuple) or not value:
        raise SceneError(key, value if not isinstance(value, list | tuple) else "[]",
                         f"must be a non-empty list of {form} pairs", f"write {key.split('.')[-1]} = [{form}, ...]")
    for i, p in enumerate(value):
        if not (isinstance(p, list | tuple) and len(p) == 2
                and all(isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in p)):
            raise SceneError(f"{key}[{i}]", p, f"is not a {form} pair of finite numbers", f"write it as {form}")


def _string(key: str, value: Any) -> str:
    if not isinstance(value, str):
        raise SceneError(key, value, "must be a string", f'write {key.split(".")[-1]} = "..."')
    return value


def _dump_fields(key: str, value: Any) -> tuple[str, ...]:
    if not isinstance(value, list | tuple) or not value:
        raise SceneError(key, value, "must be a non-empty list",
                         'write dump_fields = ["id", "x", "y", "z", "vx", "vy", "vz"]')
    for f in value:
        if not isinstance(f, str) or f not in DUMP_FIELDS:
            raise SceneError(key, f, "is not a dump field", f"use among: {', '.join(DUMP_FIELDS)}")
    return tuple(value)


#: keys with a bound of their own, below MAGNITUDE_MAX
_MAXIMA = {"contact.Y": Y_MAX}

#: the type check of every scene key, by the type of its field (scene and sweep files
#: both go through it, so a sweep accepts exactly what a scene accepts)
_TYPE_CHECKS: dict[str, Any] = {
    "int": lambda k, v: check_integer(k, v),
    "bool": _flag,
    "str": _string,
    "tuple[str, ...]": _dump_fields,
    "tuple[tuple[float, float], ...]": lambda k, v: _pairs(k, v, "[x, y]" if "pos" in k else "[vx, vy]"),
}


def key_type(key: str) -> str:
    """The type of a dotted scene key's field, as written in its dataclass ("float | None")."""
    section, name = key.split(".")
    return {f.name: str(f.type) for f in fields(SECTIONS[section])}[name]


def list_element_error(exc: SceneError, written: str) -> SceneError:
    """``exc`` about one element of a list (a sweep's grid or continuation values): its
    fix shows the list, ``write "drive.a" = [1.0, ...]``, not one value."""
    m = re.fullmatch(r"write \S+ = (.+)", exc.fix)
    fix = f"write {written} = [{m.group(1)}, ...]" if m else exc.fix
    return SceneError(exc.key, exc.value, exc.problem, fix)


def check_value(key: str, value: Any, label: str | None = None) -> Any:
    """The type check of one dotted scene key (``"contact.gamma"``), the error naming
    ``label`` (default: the key); ranges and relations between keys are :func:`validate`'s.
    With a ``label`` the value is an element of a sweep's list for the key."""
    if label is not None and label != key:
        try:
            return check_value(key, value)
        except SceneError as exc:
            raise list_element_error(SceneError(label, exc.value, exc.problem, exc.fix), f'"{key}"') from None
    kind, name = key_type(key), label or key
    if kind.endswith(" | None") and value is None:
        return value
    kind = kind.removesuffix(" | None")
    if kind == "float" or (kind == "float | str" and not isinstance(value, str)):
        return check_number(name, value, maximum=_MAXIMA.get(key, MAGNITUDE_MAX))
    if kind == "float | str":
        return value  # the "tc/K" form, parsed by resolve_dt
    check = _TYPE_CHECKS.get(kind)
    # a field of a type not listed here is left to validate(), which checks every key
    return check(name, value) if check is not None else value


def _check_reach(scene: Scene) -> None:
    """C within what the chosen initial state generator reaches, in general and in this box."""
    d, b = scene.disks, scene.box
    key, value = ("disks.C", d.C) if d.C is not None else ("disks.N", d.N)
    C, init, R = scene.C, scene.init, d.R
    limits = {
        "rsa": (RSA_MAX_C, f"RSA saturates near {RSA_SATURATION_C} and slows down long before; "
                f"offered up to C = {RSA_MAX_C}", 'use init = "square" or "triangular"'),
        "square": (SQUARE_MAX_C, "a square lattice of disks cannot exceed pi/4 = 0.785", 'use init = "triangular"'),
        "triangular": (TRIANGULAR_MAX_C, "a triangular lattice cannot exceed 0.907", "lower C"),
        "explicit": (TRIANGULAR_MAX_C, "no packing of disks exceeds 0.907", "lower C"),
        "from_run": (TRIANGULAR_MAX_C, "no packing of disks exceeds 0.907", "lower C"),
    }
    cmax, why, fix = limits[init]
    if C > cmax:
        raise SceneError(key, value, f"gives C = {C:.4f} beyond what init = {init!r} reaches ({why})", fix)
    capacity = {"square": square_capacity, "triangular": triangular_capacity}.get(init)
    if capacity is not None:
        nmax = capacity(b.lx, b.ly, R)
        if scene.N > nmax:
            raise SceneError(
                key, value,
                f"gives N = {scene.N}, more than the {nmax} disks (C = {nmax * math.pi * R * R / b.area:.4f}) "
                f"a {init} lattice places in this {b.lx:g} x {b.ly:g} box with R = {R:g}",
                fix if init == "square" else "lower C or enlarge the box",
            )


def tc_undamped(Y: float) -> float:
    """Undamped binary contact time pi/sqrt(2Y): the scale of every dt rule."""
    return math.pi / math.sqrt(2.0 * Y)


_TC_OVER_K = re.compile(r"\s*tc\s*/\s*(\S+)\s*")


def resolve_dt(scene: Scene) -> float:
    """The time step as a number; ``"tc/K"`` means K steps per undamped contact time.
    Refused below tc / MAX_STEPS_PER_CONTACT."""
    dt = scene.run.dt
    tc = tc_undamped(scene.contact.Y)
    if isinstance(dt, str):
        m = _TC_OVER_K.fullmatch(dt)
        if m is None:
            raise SceneError("run.dt", dt, "is neither a number nor 'tc/K'", 'write dt = 1e-4 or dt = "tc/50"')
        try:
            k = float(m.group(1))
        except ValueError:
            raise SceneError("run.dt", dt, "has no number after tc/", 'write dt = "tc/50"') from None
        if not math.isfinite(k) or k <= 0:
            raise SceneError("run.dt", dt, "needs a positive number after tc/", 'write dt = "tc/50"')
        if k > MAX_STEPS_PER_CONTACT:
            raise SceneError("run.dt", dt, f"asks for more than {MAX_STEPS_PER_CONTACT:g} steps per contact time "
                             "(5000 times finer than the accuracy study needs)",
                             f'use at most "tc/{MAX_STEPS_PER_CONTACT:g}"; the default is "tc/{DEFAULT_DT_FRACTION:g}"')
        return tc / k
    value = check_number("run.dt", dt, positive=True)
    if value < tc / MAX_STEPS_PER_CONTACT:
        raise SceneError("run.dt", dt, f"is below tc/{MAX_STEPS_PER_CONTACT:g} = {tc / MAX_STEPS_PER_CONTACT:.3g} "
                         f"(tc = pi/sqrt(2Y) = {tc:.4g}), 5000 times finer than the accuracy study needs",
                         f'use a larger dt such as "tc/{DEFAULT_DT_FRACTION:g}"')
    return value


def _check_steps(scene: Scene, dt: float) -> None:
    """Step counts LAMMPS can run, named by the key that made them too many or too few."""
    r = scene.run
    n_equil, n_measure = round(r.t_equil / dt), round(r.t_measure / dt)
    # a run measured until steady may reach t_max: its counts are those of t_max
    n = max(n_equil + n_measure, round(r.t_max / dt)) if r.until_steady else n_equil + n_measure
    length = "run.t_max" if r.until_steady else ("run.t_measure" if r.t_measure >= r.t_equil else "run.t_equil")
    # An empty window (no step after t_equil) has no thermo row to average; a window of
    # one step has one, since LAMMPS prints a row at the last step of every run.
    if n_measure < 1:
        raise SceneError("run.t_measure", r.t_measure,
                         f"is shorter than half a time step (dt = {dt:.4g}): the measuring window would be empty"
                         + (" and the run of zero steps" if n_equil == 0 else ""),
                         f"give t_measure of at least one thermo interval "
                         f"({r.thermo_every} steps, {r.thermo_every * dt:.4g})")
    if n_measure < r.thermo_every:
        # the power averages P_in, P_diss and every thermo row come once per interval: a
        # shorter window holds no complete average, and its P_in would read 0
        raise SceneError("run.t_measure", r.t_measure,
                         f"is shorter than one thermo interval (thermo_every = {r.thermo_every} steps = "
                         f"{r.thermo_every * dt:.4g} at dt = {dt:.4g}): the window holds no complete power average",
                         f"give t_measure >= {r.thermo_every * dt:.4g}, or a smaller thermo_every")
    if n > LAMMPS_MAX_INT:
        key = "run.dt" if r.dt != Run.dt else length
        raise SceneError(key, getattr(r, key.split(".")[1]),
                         f"gives {n:.3g} steps (t_equil + t_measure = {r.t_equil + r.t_measure:g} at dt = {dt:.4g}), "
                         f"more than the {LAMMPS_MAX_INT} LAMMPS runs at once",
                         "shorten t_equil/t_measure or raise dt")
    o = scene.output
    if o.restart_every and n // o.restart_every > MAX_RESTART_RUNS:
        raise SceneError("output.restart_every", o.restart_every,
                         f"writes {n // o.restart_every} restart files over {n} steps, each its own run command "
                         f"(at most {MAX_RESTART_RUNS})",
                         f"use restart_every >= {-(-n // MAX_RESTART_RUNS)}")


def plugin_styles(scene: Scene) -> list[str]:
    """The settings of ``scene`` that need selfprop's plugin, as 'key = value'."""
    need = []
    if scene.drive.a > 0 and scene.drive.driver == "selfprop":
        need.append('drive.driver = "selfprop"')
    if not scene.box.periodic and scene.box.wall_fix == "selfprop/walls":
        need.append('box.wall_fix = "selfprop/walls"')
    if scene.run.integrator == "gear3":
        need.append('run.integrator = "gear3"')
    if scene.output.contacts:
        need.append("output.contacts = true")
    return need


def _check_plugin_free(scene: Scene) -> None:
    """``output.contacts = false`` is asked for to run without the plugin: the other
    plugin styles would still need it, and a deck without the tally but with them saves nothing."""
    need = plugin_styles(scene)  # contacts = false here: what is left are the other styles
    if need:
        raise SceneError("output.contacts", False, f"drops the contact tally to need no plugin, but {', '.join(need)} "
                         "still needs it",
                         'use drive.driver = "propel_self", box.wall_fix = "wall/gran" and run.integrator = '
                         '"verlet", or contacts = true')


# ------------------------------------------------------------------ resources
def neighbor_skin(scene: Scene) -> float:
    """Skin of the neighbour list: 0.3 disk diameters (see docs/benchmarks.md)."""
    return 0.3 * 2.0 * scene.disks.R


#: bytes per disk while a deck is made and run, the largest of the moments: the
#: initial state as arrays and as Python floats and data-file lines (measured with
#: tracemalloc for 9e4 disks: 680 B), then the LAMMPS atom (287 B, docs/benchmarks.md);
#: rounded up to cover the RSA grid and the allocator
BYTES_PER_DISK = 1200
#: LAMMPS bins the box for its neighbour lists into squares of half the neighbour cutoff
#: (2R + skin), whatever few disks the box holds, and refuses more than 2^31 - 1 bins
#: ("Too many neighbor bins"). Measured: 30 disks take 462 MB more in L = 5000 than in
#: L = 50 (peak RSS of lmp, 5.9e7 bins), 7.8 B per bin
BYTES_PER_BIN = 8
MAX_BINS = 2**31 - 1


def neighbor_bins(scene: Scene) -> tuple[float, float]:
    """(number, side) of the LAMMPS neighbour bins of the scene's box (a float: it may be huge)."""
    size = 0.5 * (2 * scene.disks.R + neighbor_skin(scene))
    # the bins cover the box and a margin of ghost bins on each side
    return (scene.box.lx / size + 4) * (scene.box.ly / size + 4), size


def available_memory() -> int:
    """Bytes of memory this machine can give now (MemAvailable), or its total."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))


def check_memory(scene: Scene) -> None:
    """Refuse, before anything is allocated, a scene whose initial state or LAMMPS run
    needs more memory than this machine has, naming the number and the fix."""
    bins, size = neighbor_bins(scene)
    box_key = "box.L" if scene.box.L is not None else ("box.Lx" if scene.box.lx >= scene.box.ly else "box.Ly")
    box_value = scene.box.L if scene.box.L is not None else max(scene.box.lx, scene.box.ly)
    disks = BYTES_PER_DISK * scene.N
    need = disks + BYTES_PER_BIN * bins
    have = available_memory()
    if need > have:
        if disks >= BYTES_PER_BIN * bins:
            key, value = ("disks.C", scene.disks.C) if scene.disks.N is None else ("disks.N", scene.disks.N)
            what, fix = f"{scene.N} disks", "lower N (or C), or run on a machine with more memory"
        else:
            key, value = box_key, box_value
            what, fix = f"{bins:.3g} neighbour bins of LAMMPS", "use a smaller box, or a machine with more memory"
        raise SceneError(key, value, f"needs about {need / 2**30:.3g} GiB of memory ({what}), more than the "
                         f"{have / 2**30:.3g} GiB available", fix)
    if bins > MAX_BINS:
        raise SceneError(box_key, box_value,
                         f"needs {bins:.3g} neighbour bins of LAMMPS (squares of side {size:g}), "
                         f"more than the {MAX_BINS} it allows", "use a smaller box")


def _validate_box(scene: Scene) -> None:
    """The box: its kind, its sides, and sides a position can still resolve."""
    b, d = scene.box, scene.disks
    _choice("box.walls", b.walls, WALLS)
    _choice("box.wall_fix", b.wall_fix, WALL_FIXES)
    if b.L is not None and (b.Lx is not None or b.Ly is not None):
        raise SceneError("box.L", b.L, "is given together with Lx/Ly", "give either L or both Lx and Ly")
    if b.L is None and (b.Lx is None or b.Ly is None):
        raise SceneError("box.L", None, "is missing", "give L (square box) or both Lx and Ly")
    for key in ("L", "Lx", "Ly"):
        val = getattr(b, key)
        if val is not None:
            check_number(f"box.{key}", val, positive=True)
    check_number("disks.R", d.R, positive=True)
    for key in ("L", "Lx", "Ly"):
        val = getattr(b, key)
        if val is not None and val > BOX_MAX_DIAMETERS * 2 * d.R:
            raise SceneError(f"box.{key}", val,
                             f"is more than {BOX_MAX_DIAMETERS:g} disk diameters (2R = {2 * d.R:g}): "
                             "positions would lose the digits that resolve an overlap",
                             f"use a box of at most {BOX_MAX_DIAMETERS * 2 * d.R:g}")


def _validate_disks(scene: Scene) -> None:
    """The disks: their size, mass, initial state and number, and that the box can hold them."""
    b, d = scene.box, scene.disks
    R = check_number("disks.R", d.R, positive=True)
    m = check_number("disks.m", d.m, positive=True)
    # the data file holds m as the density m / (4/3 pi R^3), which a double must hold
    density = m / (4.0 / 3.0 * math.pi * R**3) if R**3 > 0 else math.inf
    if not 1e-300 < density < 1e300:
        raise SceneError("disks.R", R, f"with m = {m:g} gives the data-file density m/(4/3 pi R^3) = {density:.3g}, "
                         "beyond what a double holds", "keep R and m nearer 1 (the study's units: 2R = 1, m = 1)")
    for key, side in (("Lx", b.lx), ("Ly", b.ly)):
        if side < 2 * R:
            raise SceneError(
                f"box.{key if b.L is None else 'L'}", side, f"is below a disk diameter 2R = {2 * R:g}",
                "make the box larger than one disk",
            )
    init = _choice("disks.init", d.init, INITS)
    _choice("disks.init_velocity", d.init_velocity, INIT_VELOCITIES)
    if d.init_velocity == "two_vortices" and b.periodic:
        # the rotations turn about centres the walls hold; across a periodic side their rims
        # run in opposite directions side by side, and the order parameter about the box
        # centre, which tells one vortex from two, means nothing there
        raise SceneError("disks.init_velocity", d.init_velocity,
                         "needs walls: in a periodic box the two rotations shear against each other across its sides",
                         'use walls = "dissipative" or "elastic", or init_velocity = "random"')
    check_number("disks.init_speed", d.init_speed, positive=True)
    seed = check_integer("disks.seed", d.seed)
    if not 1 <= seed <= SEED_MAX:
        raise SceneError("disks.seed", seed, f"is outside LAMMPS's seed range 1..{SEED_MAX}",
                         "pick a seed in that range")

    if d.positions is not None:
        _pairs("disks.positions", d.positions, "[x, y]")
        if d.N is not None and d.N != len(d.positions):
            raise SceneError("disks.N", d.N, f"disagrees with the {len(d.positions)} positions given",
                             "drop N or make it match")
        if init not in ("auto", "explicit"):
            raise SceneError("disks.init", init, "ignores the positions given",
                             'use init = "explicit" (or "auto"), or drop positions')
    if init == "explicit" and d.positions is None:
        raise SceneError("disks.init", init, "needs positions", "give [disks] positions = [[x, y], ...]")
    if d.velocities is not None:
        if d.init_velocity != Disks.init_velocity:
            # explicit velocities replace every generated one: the choice would be ignored
            raise SceneError("disks.init_velocity", d.init_velocity, "is ignored when velocities are given",
                             "drop init_velocity, or drop velocities to let it set them")
        if d.positions is None:
            raise SceneError("disks.velocities", f"<{_len(d.velocities)} entries>", "needs explicit positions",
                             "give positions as well, or drop velocities")
        _pairs("disks.velocities", d.velocities, "[vx, vy]")
        if len(d.velocities) != len(d.positions):
            raise SceneError("disks.velocities", f"<{len(d.velocities)} entries>",
                             f"must hold one [vx, vy] pair per position ({len(d.positions)})",
                             "give as many velocities as positions")

    _check_from_run(scene)
    if d.N is None and d.C is None:
        raise SceneError("disks.N", None, "is missing, and so is C", "give N (number of disks) or C (packing fraction)")
    if d.N is not None:
        check_integer("disks.N", d.N, minimum=1)
    step = math.pi * R**2 / b.area
    if d.C is not None:
        C = check_number("disks.C", d.C, positive=True)
        if d.N is None and round(C / step) < 1:
            raise SceneError("disks.C", d.C, f"gives fewer than one disk in this {b.lx:g} x {b.ly:g} box",
                             "raise C or enlarge the box")
        if d.N is not None and abs(d.N * step - C) > 0.5 * step + 1e-12:
            raise SceneError(
                "disks.N", d.N,
                f"disagrees with C = {C:g} in this box (C gives N = {round(C / step)})",
                "give only one of N and C",
            )
    # before the lattice capacities, whose loops run over the rows of the box
    check_memory(scene)
    _check_reach(scene)
    if scene.init == "explicit":
        check_overlaps(np.asarray(d.positions, dtype=float).reshape(-1, 2), d.R, b.lx, b.ly,
                       periodic=b.periodic)


def _validate_contact(scene: Scene) -> None:
    """The contact: the stiffness and the dashpots, below critical damping."""
    c = scene.contact
    Y = check_number("contact.Y", c.Y, positive=True, maximum=_MAXIMA["contact.Y"])
    if c.gamma is None and (c.gamma_n is None or c.gamma_s is None):
        raise SceneError("contact.gamma", None, "is missing", "give gamma, or both gamma_n and gamma_s")
    for key in ("gamma", "gamma_n", "gamma_s"):
        val = getattr(c, key)
        if val is not None:
            check_number(f"contact.{key}", val, nonneg=True)
    _flag("contact.allow_overdamped", c.allow_overdamped)
    gcrit = math.sqrt(2.0 * Y)
    if c.gn >= gcrit and not c.allow_overdamped:
        raise SceneError(
            "contact.gamma_n" if c.gamma_n is not None else "contact.gamma", c.gn,
            f"is at or above critical damping sqrt(2Y) = {gcrit:.4g} (disks would not bounce)",
            "lower gamma, raise Y, or set allow_overdamped = true",
        )


def _validate_drive(scene: Scene) -> None:
    """The drive: its force, its variants and the drivers that implement them."""
    b, d, dr = scene.box, scene.disks, scene.drive
    check_number("drive.a", dr.a, nonneg=True)
    _choice("drive.driver", dr.driver, DRIVERS)
    check_number("drive.vmin", dr.vmin, nonneg=True)
    _choice("drive.rest", dr.rest, REST_MODES)
    if dr.driver == "propel_self" and dr.vmin != Drive.vmin:
        raise SceneError("drive.vmin", dr.vmin, "is fixed at 1e-7 by fix propel/self (|v|^2 <= 1e-14 gets no force)",
                         'drop vmin, or use driver = "selfprop"')
    check_number("drive.noise", dr.noise, nonneg=True)
    if dr.noise > 0 and dr.driver != "selfprop":
        raise SceneError("drive.noise", dr.noise, f"is only implemented by driver = 'selfprop', not {dr.driver!r}",
                         'use driver = "selfprop" or noise = 0')
    check_number("drive.density_c_star", dr.density_c_star, nonneg=True)
    check_number("drive.density_rc", dr.density_rc, positive=True)
    if dr.density_c_star > 0 and dr.driver != "selfprop":
        raise SceneError("drive.density_c_star", dr.density_c_star,
                         f"is only implemented by driver = 'selfprop', not {dr.driver!r}",
                         'use driver = "selfprop" or density_c_star = 0')
    check_integer("drive.density_every", dr.density_every, minimum=1)
    if dr.density_c_star > 0 and dr.density_rc <= 2.0 * d.R:
        raise SceneError("drive.density_rc", dr.density_rc,
                         f"counts no neighbour: disk centres are at least 2R = {2.0 * d.R:g} apart",
                         f"give density_rc > {2.0 * d.R:g} (a few diameters, e.g. {8.0 * d.R:g})")
    if dr.density_c_star > 0 and dr.density_rc > 0.5 * min(b.lx, b.ly):
        # beyond half the box a disk would count a neighbour twice across a periodic side, and
        # LAMMPS's neighbour bins cannot cover a ghost cutoff larger than the box
        raise SceneError("drive.density_rc", dr.density_rc,
                         f"is more than half the box ({b.lx:g} x {b.ly:g}): the local density would be measured "
                         "over more than the box", f"give density_rc <= {0.5 * min(b.lx, b.ly):g}, or a larger box")
    if dr.rest == "random" and dr.driver != "selfprop":
        raise SceneError("drive.rest", dr.rest, f"is only implemented by driver = 'selfprop', not {dr.driver!r}",
                         'use driver = "selfprop" or rest = "none"')


def _validate_run(scene: Scene) -> None:
    """The run: the time step against the contact time and the dashpots, the windows, the sampling."""
    c, r = scene.contact, scene.run
    Y = c.Y
    _flag("run.allow_large_dt", r.allow_large_dt)
    dt = resolve_dt(scene)
    tc = tc_undamped(Y)
    if dt > tc / DT_MIN_FRACTION and not r.allow_large_dt:
        raise SceneError(
            "run.dt", r.dt, f"is {dt:.4g}, above tc/{DT_MIN_FRACTION:g} = {tc / DT_MIN_FRACTION:.4g} "
            f"(tc = pi/sqrt(2Y) = {tc:.4g})",
            f'use a smaller dt such as "tc/{DEFAULT_DT_FRACTION:g}" (or a smaller Y: softer disks, longer contacts)',
        )
    # both dashpots relax a pair's relative velocity at the rate 2*gamma
    g_max = max(c.gn, c.gs)
    g_name = "gamma" if c.gamma_n is None and c.gamma_s is None else ("gamma_n" if c.gn >= c.gs else "gamma_s")
    if 2.0 * g_max * dt > MAX_DAMPING_STEP and not r.allow_large_dt:
        raise SceneError(
            "run.dt", r.dt, f"is {dt:.4g}, so 2*{g_name}*dt = {2 * g_max * dt:.3g} exceeds {MAX_DAMPING_STEP} "
            "(the dashpot decay time is not resolved)",
            f"use dt <= {MAX_DAMPING_STEP / (2 * g_max):.4g}",
        )
    if r.integrator == "gear3" and 2.0 * g_max * dt > GEAR3_MAX_DAMPING_STEP and not r.allow_large_dt:
        raise SceneError(
            "run.dt", r.dt,
            f"is {dt:.4g}, so 2*{g_name}*dt = {2 * g_max * dt:.3g} exceeds {GEAR3_MAX_DAMPING_STEP}, "
            "the bound under which fix gear3 keeps the dashpots stable in dense packings",
            f'use dt <= {GEAR3_MAX_DAMPING_STEP / (2 * g_max):.4g}, or integrator = "verlet" '
            f"(stable up to 2*gamma*dt = {MAX_DAMPING_STEP})",
        )
    check_number("run.t_equil", r.t_equil, nonneg=True)
    check_number("run.t_measure", r.t_measure, nonneg=True)
    if r.t_equil + r.t_measure <= 0:
        raise SceneError("run.t_measure", r.t_measure, "leaves nothing to run", "give t_equil + t_measure > 0")
    if _flag("run.until_steady", r.until_steady):
        t_max = check_number("run.t_max", r.t_max, positive=True)
        if t_max < r.t_equil + r.t_measure:
            raise SceneError("run.t_max", t_max, f"is below the first chunk t_equil + t_measure = "
                             f"{r.t_equil + r.t_measure:g}: the run could not be extended at all",
                             f"give t_max > {r.t_equil + r.t_measure:g}, or shorten t_equil and t_measure")
    check_integer("run.thermo_every", r.thermo_every, minimum=1)
    check_integer("run.sample_every", r.sample_every, minimum=1)
    if r.thermo_every % r.sample_every:
        raise SceneError("run.sample_every", r.sample_every,
                         f"does not divide thermo_every = {r.thermo_every}", "pick a divisor of thermo_every")
    _choice("run.integrator", r.integrator, INTEGRATORS)
    ov = check_number("run.overlap_limit", r.overlap_limit, positive=True)
    if ov >= 1.0:
        raise SceneError("run.overlap_limit", ov, "must be below 1 (an overlap of R puts a centre on the rim)",
                         "use e.g. 0.5")


def _validate_output(scene: Scene) -> None:
    """The output: the dump, the restart files, the contact tally, the step counts."""
    r, o = scene.run, scene.output
    dt = resolve_dt(scene)
    check_integer("output.dump_every", o.dump_every, minimum=0)
    check_integer("output.restart_every", o.restart_every, minimum=0)
    if o.restart_every and o.restart_every % r.thermo_every:
        # a run resumed from a restart file starts a new power average there
        near = r.thermo_every * max(1, round(o.restart_every / r.thermo_every))
        raise SceneError("output.restart_every", o.restart_every,
                         f"is not a multiple of run.thermo_every = {r.thermo_every}", f"use a multiple such as {near}")
    _dump_fields("output.dump_fields", o.dump_fields)
    if not _flag("output.contacts", o.contacts):
        _check_plugin_free(scene)
    _check_steps(scene, dt)


#: the sections in the order they are checked: a later one may rely on an earlier one's values
_SECTION_CHECKS = (_validate_box, _validate_disks, _validate_contact, _validate_drive, _validate_run,
                   _validate_output)


def validate(scene: Scene) -> None:
    """Check every value; raise SceneError on the first that cannot be simulated."""
    for check in _SECTION_CHECKS:
        check(scene)
    check_name("name", scene.name)
