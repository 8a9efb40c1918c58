"""Stability guards: what stops a run that has gone numerically wrong, and how it is reported.

Before a run, :func:`selfprop.scene.validate` and :mod:`selfprop.initial` refuse what
cannot be integrated (dt above t_c/5, 2*gamma*dt above MAX_DAMPING_STEP, overdamped
contacts, explicit disks overlapping a wall or each other, lattices that do not fit);
:func:`preflight` adds the one check that needs the initial velocities, the overlap a
head-on collision at the initial speed would reach.

During a run the deck's ``guards`` block (templates/deck.lmp.j2) stops LAMMPS at once,
through ``fix halt ... error hard``, every ``run.sample_every`` steps, when

* the total energy is not finite (``guard_finite``),
* the largest overlap exceeds ``run.overlap_limit`` R (``guard_overlap``; default 0.5 R),
* fewer than N disks are left in the box (``guard_lost``).

LAMMPS's own checks ("Lost atoms", "Non-numeric atom coords") catch the same failures
at thermo output or reneighbouring. :func:`tripped` turns any of these messages into a
:class:`GuardTripped` error naming the cause, the step and the run directory;
:func:`selfprop.run.run_scene` and the sweeps run :func:`preflight` first and raise the
translation (outputs are kept: the log, the thermo tables written so far and the FAILED
marker).
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from selfprop.engine import parse_log
from selfprop.errors import RunError, SceneError
from selfprop.initial import State, make_state
from selfprop.layout import DUMP_NAME, FAILED, LOG_NAME, THERMO_TABLES
from selfprop.scene import Scene

#: fix IDs of the deck's guards and the cause each one names
GUARD_CAUSES = {
    "guard_finite": "non-finite energy",
    "guard_overlap": "overlap beyond limit",
    "guard_lost": "disk left the box",
}

#: what to change when a guard trips
_FIXES = {
    "non-finite energy": "the integration blew up: use a smaller run.dt (check dt/t_c and 2*gamma*dt)",
    "overlap beyond limit": "overlaps grow as speed/sqrt(2Y): raise contact.Y (stiffer disks) or lower run.dt",
    "disk left the box": "a disk went through a wall, usually after an overlap blew up: "
    "use a smaller run.dt or a larger contact.Y",
}

_HALT = re.compile(r"Fix halt condition for fix-id (\S+) met on step (\d+) with value (\S+)")
_LOST = re.compile(r"Lost atoms: original (\d+) current (\d+)")
_NONNUMERIC = re.compile(r"Non-numeric atom coords|Non-numeric pressure|Non-numeric variable value")


class GuardTripped(RunError):
    """A stability guard stopped the run; cause, step and directory are attributes too."""

    def __init__(self, cause: str, step: int | None, value: float | None, run_dir: Path | None,
                 detail: str, lammps_message: str = "", fix: str | None = None) -> None:
        self.cause = cause
        self.step = step
        self.value = value
        self.lammps_message = lammps_message
        where = f"at step {step}" if step is not None else "(step unknown)"
        kept = _kept_outputs(run_dir)
        said = f"; LAMMPS said: {lammps_message}" if lammps_message else ""
        super().__init__(
            f"stability guard tripped {where}: {cause} ({detail}); {fix or _FIXES[cause]}; "
            f"outputs kept: {kept}{said}",
            run_dir,
        )


def _kept_outputs(run_dir: Path | None) -> str:
    if run_dir is None:
        return "none"
    names = [n for n in (LOG_NAME, *THERMO_TABLES[::-1], DUMP_NAME, FAILED)
             if (Path(run_dir) / n).exists()]
    return ", ".join(names) if names else "none yet"


def _last_thermo_step(run_dir: Path | None) -> int | None:
    if run_dir is None:
        return None
    try:
        df = parse_log(Path(run_dir) / LOG_NAME)
    except RunError:
        return None
    return int(df["step"].iloc[-1]) if "step" in df and len(df) else None


def _scene_json(run_dir: Path | None) -> dict[str, Any]:
    """The run's scene.json (what the deck was made from), or {} if unreadable."""
    if run_dir is None:
        return {}
    try:
        data: dict[str, Any] = json.loads((Path(run_dir) / "scene.json").read_text())
    except (OSError, ValueError):
        return {}
    return data


def _overlap_limit(run_dir: Path | None) -> str:
    try:
        return f"run.overlap_limit = {_scene_json(run_dir)['scene']['run']['overlap_limit']:g} R"
    except (KeyError, TypeError, ValueError):
        return "run.overlap_limit"


def _n_disks(run_dir: Path | None) -> str:
    try:
        return str(int(_scene_json(run_dir)["derived"]["N"]))
    except (KeyError, TypeError, ValueError):
        return "N"


#: a drive that alone presses a row of this many disks into a wall beyond the overlap
#: limit is the cause of a tripped guard (the drive adds up along a row: the last disk
#: of k carries k m a, a static overlap k a / Y)
DRIVE_ROW = 10


def drive_fix(scene: dict[str, Any]) -> str | None:
    """The fix to give when the drive itself is strong enough to break the contacts:
    at rest, a disk pushed by m a into a wall sinks in by a / Y (force balance with the
    spring Y m delta); None when a row of DRIVE_ROW disks stays within the overlap limit."""
    try:
        a = float(scene["drive"]["a"])
        Y, R = float(scene["contact"]["Y"]), float(scene["disks"]["R"])
        limit = float(scene["run"]["overlap_limit"])
    except (KeyError, TypeError, ValueError):
        return None
    static = a / (Y * R)
    if DRIVE_ROW * static <= limit:
        return None
    return (f"the drive is the cause: m*a alone presses a disk into a wall by a/Y = {static:.3g} R "
            f"({DRIVE_ROW} in a row: {DRIVE_ROW * static:.3g} R) against run.overlap_limit = {limit:g} R; "
            f"lower drive.a to at most {limit * Y * R / DRIVE_ROW:.3g}, "
            f"or raise contact.Y to at least {DRIVE_ROW * a / (limit * R):.3g}")


def _num(text: str) -> str:
    try:
        return f"{float(text):.4g}"
    except ValueError:
        return text


def tripped(error: BaseException | str, run_dir: str | Path | None = None) -> GuardTripped | None:
    """The guard that stopped a run, read from its LAMMPS error message; None if no guard did."""
    text = str(error)
    m_err = re.search(r"ERROR[^\n]*?(?= \(run directory: |$)", text)
    said = m_err.group(0).strip() if m_err else ""
    d = Path(run_dir) if run_dir is not None else getattr(error, "run_dir", None)
    d = Path(d) if d is not None else None
    fix = drive_fix(_scene_json(d).get("scene", {}))
    m = _HALT.search(text)
    if m and m.group(1) in GUARD_CAUSES:
        cause = GUARD_CAUSES[m.group(1)]
        step = int(m.group(2))
        try:
            value: float | None = float(m.group(3))
        except ValueError:
            value = None
        if cause == "overlap beyond limit":
            detail = f"largest overlap {_num(m.group(3))} R above {_overlap_limit(d)}"
        elif cause == "non-finite energy":
            detail = "E = kinetic + elastic is NaN or infinite"
        else:
            detail = f"{_num(m.group(3))} of {_n_disks(d)} disks left in the box"
        return GuardTripped(cause, step, value, d, detail, said, fix)
    m = _LOST.search(text)
    if m:
        last = _last_thermo_step(d)
        return GuardTripped("disk left the box", last, float(m.group(2)), d,
                            f"{int(m.group(1)) - int(m.group(2))} of {m.group(1)} disks lost, "
                            f"detected at thermo output after step {last}", said, fix)
    if _NONNUMERIC.search(text):
        last = _last_thermo_step(d)
        return GuardTripped("non-finite energy", last, None, d,
                            f"LAMMPS found non-numeric coordinates after step {last}", said, fix)
    return None


def raise_if_tripped(error: BaseException, run_dir: str | Path | None = None) -> None:
    """Re-raise a failed run's error as GuardTripped when a guard caused it (else do nothing)."""
    g = tripped(error, run_dir)
    if g is not None:
        raise g from error


def preflight(scene: Scene) -> State:
    """The check beyond scene.validate that needs the initial state: the overlap a
    head-on collision at the initial speed would reach. Returns the state, which the
    deck then writes (making it twice cost a second RSA per run).

    A head-on collision at relative speed w reaches the overlap w/sqrt(2Y) (pairs) or
    w/sqrt(Y) (walls) when undamped; with the fastest initial disk at speed v0 the worst
    case is the larger of 2 v0/sqrt(2Y) and v0/sqrt(Y), i.e. v0/sqrt(Y)*sqrt(2).
    """
    state = make_state(scene)
    if len(state.velocities) == 0:
        return state
    v0 = float(np.max(np.linalg.norm(state.velocities, axis=1)))
    if not math.isfinite(v0):
        raise SceneError("disks.velocities", "...", "contain a non-finite value", "give finite velocities")
    Y, R, limit = scene.contact.Y, scene.disks.R, scene.run.overlap_limit
    overlap = v0 * math.sqrt(2.0 / Y) / R
    if overlap > limit:
        y_needed = 2.0 * (v0 / (limit * R)) ** 2
        raise SceneError(
            "contact.Y", Y,
            f"lets a head-on collision at the initial speed {v0:.4g} overlap {overlap:.3g} R, "
            f"above run.overlap_limit = {limit:g} R",
            f"raise Y to at least {y_needed:.3g} or lower the initial speed",
        )
    return state
