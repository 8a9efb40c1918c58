r"""The one place where the study's parameters become LAMMPS settings.

Model (docs/model.md), for two disks i, j of mass m in contact with overlap
delta = 2R - r_ij, n the unit vector from i to j and s = n turned by 90 degrees::

    F_i = -Y m delta n - gamma_n m (v_ij . n) n - gamma_s m (v_ij . s) s

``pair_style gran/hooke Kn Kt gamma_n gamma_t xmu dampflag`` applies
``Kn delta - m_eff gamma_n^L v_n`` and ``-m_eff gamma_t^L v_t`` (capped at
``xmu |F_n|``) with m_eff = m_i m_j / (m_i + m_j) = m/2 for equal disks. Hence

    Kn = Y m,   gamma_n^L = 2 gamma_n,   gamma_t^L = 2 gamma_s,   xmu = 1e4 (its maximum),

and the Coulomb cap is effectively off (the study has no friction). It still bites
for the instant where F_n passes through zero at the end of a damped contact. Kt is
unused by gran/hooke (no shear history).

The normal relative coordinate obeys delta'' + 2 gamma_n delta' + 2 Y delta = 0:

    e   = exp(-pi gamma_n / sqrt(2Y - gamma_n^2)),   t_c = pi / sqrt(2Y - gamma_n^2),

overdamped for gamma_n >= sqrt(2Y). The tangential relative speed of a sliding
pair decays as exp(-2 gamma_s t) during the contact.

Walls (``fix selfprop/walls``, or LAMMPS's ``fix wall/gran hooke`` with ``box.wall_fix``)
use m_eff = m (the wall does not move), so the same laws need Kn = Y m,
gamma_n^L = gamma_n, gamma_t^L = gamma_s (and the same xmu), and a wall contact obeys
delta'' + gamma_n delta' + Y delta = 0:

    e_wall = exp(-pi gamma_n / sqrt(4Y - gamma_n^2)),  t_c,wall = 2 pi / sqrt(4Y - gamma_n^2).

Two LAMMPS 22Jul2025 quirks, measured here (tests/test_physics.py):
* wall/gran hooke with gamma_n = 0 returns NaN forces (it divides gamma_t by
  gamma_n internally), so its gamma_n^L is floored at WALL_GAMMA_N_FLOOR, which
  changes e_wall by about 1e-14 (fix selfprop/walls takes gamma_n = 0 as it is);
* the tangential wall damping carries no contact-radius factor for hooke walls
  (measured for R = 0.5 and 1.5), so no correction is applied.

The drive F_i = m a v_i/|v_i| is ``fix selfprop a`` (mass taken per atom), or
``fix propel/self velocity m*a`` (a force, so the mass enters). Its two variants pass
the scene's numbers through unchanged: ``drive.noise`` is the rotational diffusion
coefficient D_r of ``fix selfprop ... noise D_r seed S`` (1/time in either unit system),
``drive.density_c_star``, ``drive.density_rc`` and ``drive.density_every`` are
``density C_star rc R_c every K`` (a packing fraction, a length and a number of steps).

The data file's density column: LAMMPS 22Jul2025 ``read_data`` gives a sphere-style
atom the mass density * (4/3) pi r^3 even in 2D (measured, tests/test_initial.py), so
density = m / ((4/3) pi R^3) makes every disk weigh m.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from selfprop.scene import Scene, resolve_dt, tc_undamped

#: largest Coulomb coefficient pair gran/hooke accepts: friction off in effect
XMU_MAX = 1.0e4
#: smallest gamma_n given to wall/gran hooke (zero gives NaN in this LAMMPS)
WALL_GAMMA_N_FLOOR = 1.0e-12


def restitution_pair(Y: float, gamma_n: float) -> float:
    """Normal restitution of a binary disk-disk collision (0 when overdamped)."""
    w2 = 2.0 * Y - gamma_n**2
    return math.exp(-math.pi * gamma_n / math.sqrt(w2)) if w2 > 0 else 0.0


def contact_time_pair(Y: float, gamma_n: float) -> float:
    """Duration of a binary disk-disk contact (inf when overdamped)."""
    w2 = 2.0 * Y - gamma_n**2
    return math.pi / math.sqrt(w2) if w2 > 0 else math.inf


def restitution_wall(Y: float, gamma_n: float) -> float:
    """Normal restitution of a disk hitting an immovable wall."""
    w2 = Y - 0.25 * gamma_n**2
    return math.exp(-0.5 * gamma_n * math.pi / math.sqrt(w2)) if w2 > 0 else 0.0


def contact_time_wall(Y: float, gamma_n: float) -> float:
    """Duration of a disk-wall contact."""
    w2 = Y - 0.25 * gamma_n**2
    return math.pi / math.sqrt(w2) if w2 > 0 else math.inf


def gamma_at_fixed_restitution(gamma: float, Y: float, Y_new: float) -> float:
    """The damping rate that keeps the restitution of pairs and walls when the stiffness
    goes from Y to Y_new. Both e depend on (Y, gamma) only through gamma/sqrt(Y)
    (docs/model.md, "The stiffness"), so gamma scales as sqrt(Y_new/Y); the contact
    times scale as 1/sqrt(Y_new/Y)."""
    return gamma * math.sqrt(Y_new / Y)


@dataclass(frozen=True)
class LammpsParams:
    """Every LAMMPS number a deck needs, derived from one scene."""

    # disks
    N: int
    diameter: float
    density: float  # data-file density: m / ((4/3) pi R^3), see the module docstring
    mass: float
    # box
    xlo: float
    xhi: float
    ylo: float
    yhi: float
    boundary: str
    walls: bool
    # pair gran/hooke
    kn: float
    gamman: float
    gammat: float
    xmu: float
    dampflag: int
    # the wall fix, selfprop/walls or wall/gran hooke (meaningful when walls)
    wall_fix: str
    wall_kn: float
    wall_gamman: float
    wall_gammat: float
    wall_dampflag: int
    # drive
    accel: float
    drive_force: float
    # integration
    dt: float
    n_equil: int
    n_measure: int
    # analytic references
    tc_undamped: float
    tc_pair: float
    tc_wall: float
    e_pair: float
    e_wall: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def wall_dissipation(scene: Scene) -> tuple[float, float]:
    """(gamma_n, gamma_s) of the walls: the contact's, or zero for elastic walls."""
    if scene.box.walls == "dissipative":
        return scene.contact.gn, scene.contact.gs
    return 0.0, 0.0


def to_lammps(scene: Scene) -> LammpsParams:
    """Derive the LAMMPS settings of a validated scene."""
    R, m = scene.disks.R, scene.disks.m
    Y, gn, gs = scene.contact.Y, scene.contact.gn, scene.contact.gs
    wgn, wgs = wall_dissipation(scene)
    walls = not scene.box.periodic
    dt = resolve_dt(scene)
    return LammpsParams(
        N=scene.N,
        diameter=2.0 * R,
        density=m / (4.0 / 3.0 * math.pi * R**3),
        mass=m,
        xlo=0.0,
        xhi=scene.box.lx,
        ylo=0.0,
        yhi=scene.box.ly,
        boundary="f f p" if walls else "p p p",
        walls=walls,
        kn=Y * m,
        gamman=2.0 * gn,
        gammat=2.0 * gs,
        xmu=XMU_MAX,
        dampflag=1 if gs > 0 else 0,
        wall_fix=scene.box.wall_fix,
        wall_kn=Y * m,
        wall_gamman=max(wgn, WALL_GAMMA_N_FLOOR) if scene.box.wall_fix == "wall/gran" else wgn,
        wall_gammat=wgs,
        wall_dampflag=1 if wgs > 0 else 0,
        accel=scene.drive.a,
        drive_force=m * scene.drive.a,
        dt=dt,
        n_equil=round(scene.run.t_equil / dt),
        n_measure=round(scene.run.t_measure / dt),
        tc_undamped=tc_undamped(Y),
        tc_pair=contact_time_pair(Y, gn),
        tc_wall=contact_time_wall(Y, wgn),
        e_pair=restitution_pair(Y, gn),
        e_wall=restitution_wall(Y, wgn),
    )
