"""Binary collisions of the accuracy study: disk-disk and disk-wall contacts at several
gamma, each repeated at start times spread over one step, measured against the mapping's
analytic restitution e, dissipation d = 1 - e and contact time t_c (the first part of
workflows/studies/accuracy.py's study)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from selfprop import mapping
from selfprop.deck import write_deck
from selfprop.engine import open_lammps
from selfprop.layout import DECK_NAME, LOG_NAME
from selfprop.provenance import scene_identity
from selfprop.rundir import RunDir
from selfprop.scene import Scene, scene_from_dict, tc_undamped
from selfprop.workflows.studies.accuracy_config import FULL, StudyConfig


# ------------------------------------------------------------------ collisions
@dataclass(frozen=True)
class _Collision:
    kind: str  # "pair" or "wall"
    phase: float  # where in a step the contact starts, in [0, 1)
    t0: float  # exact start of the contact
    ids: tuple[int, ...]  # LAMMPS atom ids (1-based): (left, right) or (disk,)


def collision_scene(integrator: str, k: float, gamma: float, cfg: StudyConfig = FULL) -> tuple[Scene, list[_Collision]]:
    """One scene holding n_phases head-on pair collisions and as many wall collisions.

    Pairs approach at relative speed 2 in the middle of the box, wall disks hit x = 0
    at speed 1; rows are 2.5 apart so nothing else touches. No drive, so the flights
    before and after contact are straight lines (exact for both integrators).
    """
    R, n = cfg.R, cfg.n_phases
    dt = tc_undamped(cfg.Y) / k
    L = 2.5 * (n + 1)
    xc = 0.6 * L
    positions: list[list[float]] = []
    velocities: list[list[float]] = []
    collisions: list[_Collision] = []
    for i in range(n):
        phase = (i + 0.5) / n
        # two free steps before the contact, then the contact starts `phase` into a step
        t0 = (2.0 + phase) * dt
        y = 2.5 * (i + 1)
        gap = 2.0 * t0
        positions += [[xc - R - gap / 2, y], [xc + R + gap / 2, y]]
        velocities += [[1.0, 0.0], [-1.0, 0.0]]
        collisions.append(_Collision("pair", phase, t0, (len(positions) - 1, len(positions))))
    for i in range(n):
        phase = (i + 0.5) / n
        t0 = (2.0 + phase) * dt
        positions.append([R + t0, 2.5 * (i + 1)])
        velocities.append([-1.0, 0.0])
        collisions.append(_Collision("wall", phase, t0, (len(positions),)))
    t_wall = mapping.contact_time_wall(cfg.Y, gamma)
    t_run = 3.0 * dt + 1.2 * max(t_wall, mapping.contact_time_pair(cfg.Y, gamma)) + 10.0 * dt
    scene = scene_from_dict({
        "name": f"collisions-{integrator}-k{k:g}-gamma{gamma:g}",
        "box": {"L": L, "walls": "dissipative"},
        "disks": {"R": R, "positions": positions, "velocities": velocities},
        "contact": {"Y": cfg.Y, "gamma": gamma},
        "drive": {"a": 0.0},
        "run": {"dt": f"tc/{k:g}", "t_equil": 0.0, "t_measure": t_run, "integrator": integrator,
                "thermo_every": 10, "sample_every": 1},
    })
    return scene, collisions


def _final_state(directory: Path) -> tuple[float, np.ndarray, np.ndarray]:
    """Run the deck in-process and return (time, x, v) by atom id, at full precision
    (a dump would round them)."""
    lmp = open_lammps(log=directory / LOG_NAME)
    cwd = os.getcwd()
    os.chdir(directory)
    try:
        lmp.file("in.lmp")
        n = int(lmp.extract_global("nlocal"))
        ids = np.array(lmp.numpy.extract_atom("id")[:n], dtype=np.int64)
        x = np.array(lmp.numpy.extract_atom("x")[:n, :2], dtype=float)
        v = np.array(lmp.numpy.extract_atom("v")[:n, :2], dtype=float)
        t = float(lmp.extract_global("ntimestep")) * float(lmp.extract_global("dt"))
    finally:
        lmp.close()
        os.chdir(cwd)
    order = np.argsort(ids)
    return t, x[order], v[order]


def measure_collisions(integrator: str, k: float, gamma: float, directory: str | Path,
                       cfg: StudyConfig = FULL) -> list[dict[str, Any]]:
    """Simulate the collisions of :func:`collision_scene`; one row per collision."""
    scene, collisions = collision_scene(integrator, k, gamma, cfg)
    rd = RunDir(directory, scene_identity(scene))
    d = rd.path
    with rd.lock():  # the study's own directory: what an earlier study left there is replaced
        rd.clear(inputs=True)
        write_deck(scene, d, ident=rd.identity, command=f"lmp -in {DECK_NAME}")
        t, x, v = _final_state(d)
    R, Y = cfg.R, cfg.Y
    rows: list[dict[str, Any]] = []
    for c in collisions:
        if c.kind == "pair":
            i, j = c.ids[0] - 1, c.ids[1] - 1
            gap = float(np.linalg.norm(x[j] - x[i])) - 2 * R
            v_out = float(v[j, 0] - v[i, 0])
            v_in = 2.0
            e_exact, tc_exact = mapping.restitution_pair(Y, gamma), mapping.contact_time_pair(Y, gamma)
        else:
            i = c.ids[0] - 1
            gap = float(x[i, 0]) - R
            v_out = float(v[i, 0])
            v_in = 1.0
            e_exact, tc_exact = mapping.restitution_wall(Y, gamma), mapping.contact_time_wall(Y, gamma)
        if gap <= 0 or v_out <= 0:
            raise RuntimeError(f"{c.kind} collision (phase {c.phase}) not over after t = {t}: "
                               f"gap {gap}, separation speed {v_out} (in {d})")
        e = v_out / v_in
        tc = (t - gap / v_out) - c.t0
        rows.append({
            "integrator": integrator, "k": k, "gamma": gamma, "kind": c.kind,
            "phase": c.phase, "e": e, "e_exact": e_exact, "tc": tc, "tc_exact": tc_exact,
            "err_e": e / e_exact - 1.0,
            "err_d": (1.0 - e) / (1.0 - e_exact) - 1.0,
            "err_tc": tc / tc_exact - 1.0,
        })
    return rows


def collision_summary(rows: pd.DataFrame) -> pd.DataFrame:
    """Per (integrator, k): largest |bias| (mean over phases) and largest |error| over
    gamma and collision kind."""
    g = rows.groupby(["integrator", "k", "gamma", "kind"])
    bias = g[["err_e", "err_d", "err_tc"]].mean().abs()
    spread = rows.assign(
        err_e=rows["err_e"].abs(), err_d=rows["err_d"].abs(), err_tc=rows["err_tc"].abs()
    ).groupby(["integrator", "k"])[["err_e", "err_d", "err_tc"]].max()
    out = bias.groupby(["integrator", "k"]).max().add_prefix("bias_")
    return out.join(spread.add_prefix("max_")).reset_index()


