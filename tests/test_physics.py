"""Simulated experiments against theory, through the real scene -> deck -> lmp pipeline,
at the default stiffness Y = 1e5 and time step dt = t_c/20 (t_c = pi/sqrt(2Y)).

Binary collisions are scenes with explicit positions and velocities, no drive, and a
periodic box (pairs) or a wall far from the others; every step is dumped, so contact
start and end are interpolated between steps.

Tolerances are those of velocity Verlet at this dt; with omega0^2 = 2Y (pair) or Y (wall)
and the normal equation delta'' + G delta' + omega0^2 delta = 0 (G = 2 gamma_n for a
pair, gamma_n for a wall):

* contact time: Verlet's harmonic period is short by (omega0 dt)^2/24, and the dashpot
  acts with the half-step velocity v(t - dt/2), an extra stiffness G omega0^2 dt/2 that
  shortens the contact by G dt/4. The measured t_c must equal that prediction to 1e-5
  (what interpolating between steps leaves), and the analytic t_c to 1e-3.
* restitution and tangential decay: the dashpot force jumps by m G v when a contact
  opens and closes, and Verlet places each jump only to within a step, so the
  dissipated fraction is uncertain by G dt (3.1e-3 for a pair at gamma = 11); the
  spring's kink at delta = 0 adds a phase-dependent error of at most 3e-4 (measured
  over eight contact phases for elastic collisions: 1.4e-5 pair, 2.0e-4 wall).
"""

from __future__ import annotations

import math
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from simhelpers import Trajectory, collide, run_scene_dict

from selfprop import mapping
from selfprop.engine import lmp_command, parse_log, run_env
from selfprop.scene import DEFAULT_DT_FRACTION, WALL_FIXES, resolve_dt, scene_from_dict

Y = 1.0e5
L_BOX = 20.0
GAMMAS = [0.5, 2.0, 5.0, 11.0]
#: both bounds were measured at dt = tc/50 (3e-4 and 1e-5) and grow with dt as (dt)^2:
#: at the default tc/20 the head-on pair gives 3.4e-4 and 1.8e-5
_DT_SCALE = (50.0 / DEFAULT_DT_FRACTION) ** 2
#: phase-dependent Verlet error of the spring's kink at contact (see the module docstring)
KINK = 3.0e-4 * _DT_SCALE
#: what linear interpolation of contact start and end leaves of t_c
TC_INTERP = 1.0e-5 * _DT_SCALE

DT = resolve_dt(scene_from_dict({"box": {"L": L_BOX}, "disks": {"N": 1}}))


def pair_scene(gamma_n: float, gamma_s: float, *, b: float = 0.0, gap: float = 0.05, v: float = 1.0,
               R: float = 0.5, m: float = 1.0, t: float = 0.06) -> dict[str, Any]:
    """Two disks approaching along x at +-v with impact parameter b, 'gap' apart along x
    from first contact; periodic box with nothing else in it."""
    hx = 0.5 * (math.sqrt(4 * R * R - b * b) + gap)
    c = 0.5 * L_BOX
    return {
        "box": {"L": L_BOX, "walls": "periodic"},
        "disks": {"positions": [[c - hx, c - b / 2], [c + hx, c + b / 2]], "velocities": [[v, 0.0], [-v, 0.0]],
                  "R": R, "m": m},
        "contact": {"gamma_n": gamma_n, "gamma_s": gamma_s},
        "drive": {"a": 0.0},
        "run": {"t_equil": 0.0, "t_measure": t, "thermo_every": 1, "sample_every": 1},
    }


def wall_scene(gamma_n: float, gamma_s: float, *, vt: float = 0.0, gap: float = 0.05, v: float = 1.0,
               R: float = 0.5, walls: str = "dissipative", t: float = 0.08,
               wall_fix: str = "selfprop/walls") -> dict[str, Any]:
    """One disk 'gap' from the wall x = 0, moving towards it at v with tangential speed vt."""
    return {
        "box": {"L": L_BOX, "walls": walls, "wall_fix": wall_fix},
        "disks": {"positions": [[R + gap, 0.5 * L_BOX]], "velocities": [[-v, vt]], "R": R},
        "contact": {"gamma_n": gamma_n, "gamma_s": gamma_s},
        "drive": {"a": 0.0},
        "run": {"t_equil": 0.0, "t_measure": t, "thermo_every": 1, "sample_every": 1},
    }


def overlap(tr: Trajectory, R: float, wall: bool) -> np.ndarray:
    if wall:
        return R - tr.x[:, 0, 0]
    return 2 * R - np.linalg.norm(tr.x[:, 1] - tr.x[:, 0], axis=1)


def contact_interval(tr: Trajectory, delta: np.ndarray) -> tuple[float, float]:
    """Start and end of the single contact (delta > 0), interpolated linearly between steps:
    free flight before is exactly linear, and at the end delta'' ~ G delta' is small."""
    inside = np.flatnonzero(delta > 0)
    assert len(inside) > 10, "no contact happened"
    i0, i1 = int(inside[0]), int(inside[-1])
    assert i1 - i0 + 1 == len(inside), "more than one contact"
    assert i0 > 0 and i1 + 1 < len(delta), "the run must start and end in free flight"
    t, dt = tr.time, tr.dt
    start = t[i0 - 1] + dt * delta[i0 - 1] / (delta[i0 - 1] - delta[i0])
    end = t[i1] + dt * delta[i1] / (delta[i1] - delta[i1 + 1])
    return float(start), float(end)


def tc_verlet_bias(omega0: float, G: float, dt: float) -> float:
    """Relative shift of the Verlet contact time (module docstring)."""
    return -((omega0 * dt) ** 2) / 24 - G * dt / 4


# ------------------------------------------------------------ set-up sanity
def test_disks_have_the_scene_mass_in_lammps(tmp_path: Path) -> None:
    """KE at step 0 is sum m v^2 / 2 with the scene's m: read_data gives the mass asked for."""
    data = pair_scene(1.0, 1.0, R=1.5, m=3.0, t=0.001)
    data["disks"]["velocities"] = [[1.0, 0.5], [-0.25, 0.0]]
    tr = collide(data, tmp_path)
    assert tr.thermo["KE"].iloc[0] == pytest.approx(0.5 * 3.0 * (1.25 + 0.0625), rel=1e-12)


# ------------------------------------------------------------- normal contact
@pytest.mark.parametrize("gamma", GAMMAS)
def test_head_on_pair_collision(tmp_path: Path, gamma: float) -> None:
    tr = collide(pair_scene(gamma, gamma), tmp_path)
    start, end = contact_interval(tr, overlap(tr, 0.5, wall=False))
    tc = end - start
    tc_th = mapping.contact_time_pair(Y, gamma)
    # Verlet shortens the contact by (omega0 dt)^2/24 + Gamma dt/4, at most 3e-3 at the
    # default dt = tc/20; the next line checks that prediction to TC_INTERP
    assert abs(tc / tc_th - 1) < 4e-3
    assert tc / (tc_th * (1 + tc_verlet_bias(math.sqrt(2 * Y), 2 * gamma, tr.dt))) == pytest.approx(1, abs=TC_INTERP)
    vrel0 = tr.v[0, 1] - tr.v[0, 0]
    vrel1 = tr.v[-1, 1] - tr.v[-1, 0]
    e = -vrel1[0] / vrel0[0]
    assert abs(vrel1[1]) < 1e-12  # head on: no sideways motion appears
    assert e == pytest.approx(mapping.restitution_pair(Y, gamma), abs=2 * gamma * tr.dt + KINK)


@pytest.mark.parametrize("wall_fix", WALL_FIXES)
@pytest.mark.parametrize("gamma", GAMMAS)
def test_disk_hits_wall(tmp_path: Path, gamma: float, wall_fix: str) -> None:
    tr = collide(wall_scene(gamma, gamma, wall_fix=wall_fix), tmp_path)
    start, end = contact_interval(tr, overlap(tr, 0.5, wall=True))
    tc = end - start
    tc_th = mapping.contact_time_wall(Y, gamma)
    assert abs(tc / tc_th - 1) < 4e-3  # as for pairs
    assert tc / (tc_th * (1 + tc_verlet_bias(math.sqrt(Y), gamma, tr.dt))) == pytest.approx(1, abs=TC_INTERP)
    e = -tr.v[-1, 0, 0] / tr.v[0, 0, 0]
    assert e == pytest.approx(mapping.restitution_wall(Y, gamma), abs=gamma * tr.dt + KINK)


@pytest.mark.parametrize("wall_fix", WALL_FIXES)
def test_disk_from_afar_bounces_off_wall(tmp_path: Path, wall_fix: str) -> None:
    """A disk 3 units (20 skins) from the wall at speed 10: many neighbour-list builds
    happen before it arrives, and fix selfprop/walls must have taken it into its list of
    disks near a wall by then; it bounces with e_wall like the one that starts close."""
    gamma = 11.0
    tr = collide(wall_scene(gamma, gamma, gap=3.0, v=10.0, t=0.45, wall_fix=wall_fix), tmp_path)
    assert tr.x[:, 0, 0].min() < 0.5  # it reached the wall
    e = -tr.v[-1, 0, 0] / tr.v[0, 0, 0]
    assert e == pytest.approx(mapping.restitution_wall(Y, gamma), abs=gamma * tr.dt + KINK)
    assert int(tr.thermo["n_wall_contacts"].sum()) > 0


# --------------------------------------------------------- tangential damping
@pytest.mark.parametrize(("gamma_n", "gamma_s"), [(2.0, 2.0), (11.0, 11.0), (1.0, 11.0)])
def test_oblique_pair_collision_damps_relative_tangential_motion(
    tmp_path: Path, gamma_n: float, gamma_s: float
) -> None:
    """The normal force is central, so only the tangential dashpot changes the pair's
    relative angular momentum l = r x v_rel, and dl/dt = -2 gamma_s l during contact:
    l_after / l_before = exp(-2 gamma_s t_c) exactly, although n turns during the contact."""
    tr = collide(pair_scene(gamma_n, gamma_s, b=0.6), tmp_path)
    r0, r1 = tr.x[0, 1] - tr.x[0, 0], tr.x[-1, 1] - tr.x[-1, 0]
    v0, v1 = tr.v[0, 1] - tr.v[0, 0], tr.v[-1, 1] - tr.v[-1, 0]
    ratio = (r1[0] * v1[1] - r1[1] * v1[0]) / (r0[0] * v0[1] - r0[1] * v0[0])
    expected = math.exp(-2 * gamma_s * mapping.contact_time_pair(Y, gamma_n))
    # the dashpot acts over a whole number of steps: the exponent is known to 2 gamma_s dt
    assert math.log(ratio) == pytest.approx(math.log(expected), abs=2 * gamma_s * tr.dt)
    assert 0 < ratio < 1


@pytest.mark.parametrize("wall_fix", WALL_FIXES)
@pytest.mark.parametrize(("gamma_n", "gamma_s"), [(2.0, 2.0), (11.0, 11.0), (1.0, 11.0)])
def test_oblique_wall_collision_damps_tangential_speed(tmp_path: Path, gamma_n: float, gamma_s: float,
                                                       wall_fix: str) -> None:
    """v_t after / before = exp(-gamma_s t_c,wall), for R = 0.5 and R = 1.5 alike: the hooke
    wall has no contact-radius factor in its tangential damping (LAMMPS-NOTES.md)."""
    ratios = []
    for R in (0.5, 1.5):
        tr = collide(wall_scene(gamma_n, gamma_s, vt=0.5, R=R, wall_fix=wall_fix), tmp_path / f"R{R}")
        ratios.append(tr.v[-1, 0, 1] / tr.v[0, 0, 1])
    expected = math.exp(-gamma_s * mapping.contact_time_wall(Y, gamma_n))
    for ratio in ratios:
        assert math.log(ratio) == pytest.approx(math.log(expected), abs=gamma_s * DT)
    # a radius factor would change the exponent threefold; rounding is all that may differ
    assert ratios[1] == pytest.approx(ratios[0], rel=1e-12)


@pytest.mark.parametrize("walls", ["dissipative", "elastic"])
def test_selfprop_walls_follow_wall_gran(tmp_path: Path, walls: str) -> None:
    """fix selfprop/walls applies the laws of LAMMPS's fix wall/gran hooke (rotation left
    out, as the disks do not turn): a driven gas of 92 disks in contact with all four walls
    follows the same trajectory with either, to the 10 digits the dump prints, for 850
    steps. (Beyond about 1000 steps the chaos of the gas lifts rounding above that.)"""
    scene = {"box": {"L": 12.0, "walls": walls}, "disks": {"C": 0.5, "init": "rsa", "seed": 3, "init_speed": 3.0},
             "contact": {"gamma": 5.0}, "drive": {"a": 2.0},
             "run": {"t_equil": 0.0, "t_measure": 0.3, "thermo_every": 1, "sample_every": 1}}
    runs = {}
    for wall_fix in WALL_FIXES:
        runs[wall_fix] = collide({**scene, "box": {**scene["box"], "wall_fix": wall_fix}},
                                 tmp_path / wall_fix.replace("/", "_"))
    ours, theirs = runs["selfprop/walls"], runs["wall/gran"]
    assert ours.x.shape[0] > 800
    assert ours.thermo["n_wall_contacts"].sum() > 200, "the test needs many disk-wall contact steps"
    np.testing.assert_allclose(ours.x, theirs.x, rtol=0, atol=1e-8)
    np.testing.assert_allclose(ours.v, theirs.v, rtol=0, atol=1e-7)


# --------------------------------------------------------------- observables
@pytest.mark.parametrize("wall", [False, *WALL_FIXES])
def test_elastic_collision_keeps_verlet_energy(tmp_path: Path, wall: bool | str) -> None:
    """gamma = 0: through a Hookean contact, velocity Verlet conserves exactly the shadow
    energy KE + (1 - (omega0 dt)^2/4) E_el, so E - (omega0 dt)^2/4 E_el (thermo columns,
    E_el from compute selfprop/contacts) must stay constant to the 12 digits thermo
    prints. That holds only if E_el uses the force's stiffness and KE the disk's mass;
    across the whole run E returns to E0 within the kink error."""
    data = wall_scene(0.0, 0.0, walls="elastic", wall_fix=wall) if isinstance(wall, str) else pair_scene(0.0, 0.0)
    tr = collide(data, tmp_path)
    E = tr.thermo["E"].to_numpy()
    E_el = tr.thermo["E_el"].to_numpy()
    in_contact = E_el > 0
    omega0 = math.sqrt(Y if wall else 2 * Y)
    assert in_contact.sum() > 0.8 * math.pi / omega0 / tr.dt  # every step of the contact seen
    assert E_el.max() > 0.9 * E[0]  # the peak holds the collision energy
    shadow = E - (omega0 * tr.dt) ** 2 / 4 * E_el
    assert np.ptp(shadow[in_contact]) < 1e-9 * E[0]
    assert np.abs(E / E[0] - 1).max() < (omega0 * tr.dt) ** 2 / 4 * E_el.max() / E[0] + KINK
    assert E[-1] == pytest.approx(E[0], abs=KINK * E[0])


def test_trajectory_does_not_depend_on_mass(tmp_path: Path) -> None:
    """A driven, colliding gas with walls: m = 3 follows the m = 1 trajectory (all forces
    are proportional to m). Rounding differs (a factor 3 in every force), and chaos
    amplifies it over the run's few collisions per disk; 1e-8 of L bounds that."""
    base: dict[str, Any] = {
        "box": {"L": 7.0, "walls": "dissipative"},
        "disks": {"N": 20, "seed": 3},
        "contact": {"gamma": 2.0},
        "drive": {"a": 2.0},
        "run": {"t_equil": 0.0, "t_measure": 1.0, "thermo_every": 50, "sample_every": 10},
    }
    runs = []
    for m in (1.0, 3.0):
        data = {**base, "disks": {**base["disks"], "m": m}}
        runs.append(collide_every(data, tmp_path / f"m{m}", every=7000))
    (x1, th1), (x3, th3) = runs
    assert th1["n_contacts"].sum() > 10  # contacts seen at every 50th step: dozens of collisions
    np.testing.assert_allclose(x3, x1, rtol=0, atol=1e-8 * 7.0)
    np.testing.assert_allclose(th3["M"], th1["M"], rtol=1e-8, atol=1e-8 * np.abs(th1["M"]).max())
    np.testing.assert_allclose(th3["E"] / 3.0, th1["E"], rtol=1e-8)


def collide_every(data: dict[str, Any], directory: Path, every: int) -> tuple[np.ndarray, pd.DataFrame]:
    from simhelpers import read_dump

    from selfprop.deck import write_deck
    from selfprop.engine import run_lmp
    from selfprop.layout import DUMP_NAME, LOG_NAME

    data = {**data, "output": {"dump_every": every, "dump_fields": ["id", "x", "y", "z"]}}
    write_deck(scene_from_dict(data), directory)
    run_lmp(directory)
    _, c = read_dump(directory / DUMP_NAME)
    return np.stack([c["x"], c["y"]], axis=-1), parse_log(directory / LOG_NAME)


# ------------------------------------------------------------ steady state
GAS = {
    "box": {"L": 15.0, "walls": "dissipative"},
    "disks": {"C": 0.45, "seed": 7},
    "contact": {"gamma": 1.0},
    "drive": {"a": 1.0},
    "run": {"t_equil": 10.0, "t_measure": 30.0},
}


def test_disordered_steady_state_power_balance(tmp_path: Path) -> None:
    """examples/gas.toml run 30 time units: the injected power (fix selfprop's tally) equals
    the dissipation rate (compute selfprop/contacts: pair and wall dashpots) within 2 %.

    The window mean of P_in - P_diss is (E_end - E_start)/T, which E's fluctuations
    (tens of energy units over T = 20 to 30) make a few tenths of a percent of P_in; the
    bookkeeping itself is checked tighter: both tallies over the window, minus the
    change of E, leave less than 3e-3 of the work put in. What they leave (measured
    +5e-4 to +9e-4, about the same with sample_every = 1 as with 10, so not sampling
    noise) is the tallies' O(dt) bias: the compute evaluates the dashpots with full-step
    velocities, the forces used half-step ones, and contacts open and close between steps."""
    run = run_scene_dict(GAS, tmp_path)
    s = run.summary
    assert s["abs_order"] < 0.3  # disordered: no vortex
    assert s["t_end"] - s["t_start"] > 10.0
    assert abs(s["balance_residual"]) < 0.02
    df = run.thermo
    w = df[df["time"] >= s["t_start"] - 1e-9]
    dt_row = float(np.diff(w["time"]).mean())
    # each row averages the power over the thermo interval that ends there
    work_in = float(w["P_in_avg"].iloc[1:].sum()) * dt_row
    work_out = float(w["P_diss_avg"].iloc[1:].sum()) * dt_row
    gained = float(w["E"].iloc[-1] - w["E"].iloc[0])
    assert (work_in - work_out - gained) / work_in == pytest.approx(0, abs=3e-3)


def test_selfprop_run_equals_lmp_by_hand(tmp_path: Path) -> None:
    """The deck selfprop writes, run by hand with plain lmp in a copy, gives the same thermo."""
    data = {**GAS, "run": {"t_equil": 0.2, "t_measure": 0.3}}
    run = run_scene_dict(data, tmp_path / "selfprop")
    by_hand = tmp_path / "by_hand"
    by_hand.mkdir()
    for name in ("in.lmp", "data.lmp"):
        shutil.copy(run.directory / name, by_hand / name)
    subprocess.run([*lmp_command(), "-in", "in.lmp"], cwd=by_hand, env=run_env(), check=True,
                   capture_output=True, timeout=60)
    pd.testing.assert_frame_equal(parse_log(by_hand / "log.lammps"), run.thermo)
