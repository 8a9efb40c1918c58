"""``fix selfprop a ... density C_star rc R_c``: the modulus is m a max(0, 1 - C_i/C_star),
C_i the packing fraction of disk i's neighbours (centres within R_c, itself excluded).

Disks without an integrator keep their velocities and positions, so the fix's force on
each is the formula's value for a lattice that does not move.
"""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np
import pytest
from test_fix import add_disks, by_id, head

PAIR = "pair_style gran/hooke 1000.0 NULL 5.0 5.0 10000.0 1\npair_coeff * *\nneighbor 0.3 bin\n"


def _forces(lmp: Any, disks: list[dict[str, Any]], drive: str, L: float = 30.0, comm: float = 0.0,
            steps: int = 0) -> np.ndarray:
    lmp.commands_string(head(L=L))
    add_disks(lmp, disks)
    lmp.commands_string(PAIR + (f"comm_modify cutoff {comm!r}\n" if comm else "") + f"fix drive all selfprop {drive}")
    lmp.command(f"run {steps}")
    return by_id(lmp, "f")


@pytest.mark.parametrize("every", ["", " every 10"])
def test_isolated_disk_feels_a(lmp_instance: Any, every: str) -> None:
    """Also 13 steps into a run with every 10, on the factor held since step 10; the
    fix's vector[3] sums the factors (1 for the lone disk)."""
    steps = 13 if every else 0
    f = _forces(lmp_instance, [{"x": (15.0, 15.0), "v": (0.6, 0.8), "m": 2.0}], "1.5 density 0.5 rc 3.0" + every,
                comm=4.0, steps=steps)
    np.testing.assert_allclose(f[0, :2], [2.0 * 1.5 * 0.6, 2.0 * 1.5 * 0.8], rtol=1e-15)
    assert lmp_instance.extract_fix("drive", 0, 1, 2) == 1.0


def hexagonal(spacing: float, n: int, centre: tuple[float, float]) -> list[dict[str, Any]]:
    """Disks of radius 0.5 on a triangular lattice about centre, the first at the centre."""
    pts = [(centre[0] + spacing * (i + 0.5 * j), centre[1] + spacing * math.sqrt(3) / 2 * j)
           for j in range(-n, n + 1) for i in range(-n, n + 1)]
    pts.sort(key=lambda p: math.hypot(p[0] - centre[0], p[1] - centre[1]))
    return [{"x": p, "v": (1.0, 0.0)} for p in pts]


@pytest.mark.parametrize(("rc", "shells"), [
    (1.5, 6),  # the 6 nearest at 1.2
    (2.5, 18),  # and the 6 at 1.2 sqrt 3 = 2.08 and the 6 at 2.4
])
@pytest.mark.parametrize(("every", "steps"), [("", 0), (" every 7", 0), (" every 7", 9)])
def test_disk_in_a_lattice_feels_the_formula(lmp_instance: Any, rc: float, shells: int, every: str,
                                             steps: int) -> None:
    """The centre of a triangular lattice of spacing 1.2: C = shells * 0.25 / rc^2, force
    m a (1 - C/C_star); the ghost cutoff is raised above rc + skin as the fix asks. With
    every 7 the same at the first update (step 0) and on the factor held since step 7."""
    c_star, a = 0.9, 2.0
    f = _forces(lmp_instance, hexagonal(1.2, 6, (15.0, 15.0)), f"{a} density {c_star} rc {rc}{every}", comm=rc + 0.5,
                steps=steps)
    expect = a * (1.0 - shells * 0.25 / rc**2 / c_star)
    assert f[0, 0] == pytest.approx(expect, rel=1e-14) and f[0, 1] == 0.0


@pytest.mark.parametrize("every", ["", " every 7"])
def test_every_disk_of_a_polydisperse_packing_feels_the_formula(lmp_instance: Any, every: str) -> None:
    """A jittered lattice of radii 0.3-0.55, none touching, across the periodic edges: each
    disk's force is m a (1 - C_i/C_star) along v, C_i summed here over the minimum images.
    Unequal radii tell r_i^2 from r_j^2, so with every 7 (a half list, each pair added to
    both disks) a pair given to the wrong disk or counted twice or not at all would show."""
    rng = np.random.default_rng(11)
    L, rc, c_star, a = 30.0, 2.5, 0.9, 2.0
    pos = np.array([(1.0 + 1.2 * i, 1.0 + 1.2 * j) for i in range(24) for j in range(24)])
    pos += rng.uniform(-0.05, 0.05, pos.shape)
    radii = rng.uniform(0.3, 0.55, len(pos))
    vel = rng.normal(size=pos.shape)
    mass = rng.uniform(0.5, 2.0, len(pos))
    disks = [{"x": p, "v": v, "r": r, "m": m} for p, v, r, m in zip(pos, vel, radii, mass, strict=True)]
    f = _forces(lmp_instance, disks, f"{a} density {c_star} rc {rc}{every}", L=L, comm=rc + 0.5)
    d = pos[:, None, :] - pos[None, :, :]
    d -= L * np.round(d / L)
    r = np.hypot(d[..., 0], d[..., 1]) + np.diag(np.full(len(pos), np.inf))
    assert (r > radii[:, None] + radii[None, :]).all()  # no contact force
    near = r < rc
    c = near @ radii**2 / rc**2
    assert 0.1 < c.min() and c.max() < c_star  # every factor between 0 and 1
    expect = (mass * a * (1.0 - c / c_star))[:, None] * vel / np.hypot(vel[:, 0], vel[:, 1])[:, None]
    np.testing.assert_allclose(f[:, :2], expect, rtol=1e-12, atol=0)


def test_factor_is_held_until_a_multiple_of_every(lmp_instance: Any) -> None:
    """every 5: the lattice's centre keeps the factor of step 0 after its 6 nearest
    neighbours are deleted at step 2, through the setup of a run started there and steps
    3-4 (the schedule follows the step number, not the run), and takes the emptier value
    at step 5."""
    lmp, c_star, a, rc = lmp_instance, 0.9, 2.0, 2.5
    _forces(lmp, hexagonal(1.2, 6, (15.0, 15.0)), f"{a} density {c_star} rc {rc} every 5", comm=rc + 0.5, steps=2)
    lmp.commands_string("group near id 2:7\ndelete_atoms group near compress no")
    full, emptier = (a * (1.0 - n * 0.25 / rc**2 / c_star) for n in (18, 12))
    for steps, expect in ((0, full), (2, full), (1, emptier)):
        lmp.command(f"run {steps}")
        assert by_id(lmp, "f")[0, 0] == pytest.approx(expect, rel=1e-14), lmp.get_thermo("step")


def test_packing_above_c_star_stops_the_drive(lmp_instance: Any) -> None:
    f = _forces(lmp_instance, hexagonal(1.2, 6, (15.0, 15.0)), "2.0 density 0.5 rc 1.5", comm=2.0)
    assert f[0, 0] == 0.0  # C = 0.667 > C_star


def test_ghost_cutoff_too_small_is_refused(lmp_instance: Any) -> None:
    message = "rc 3 + skin 0.3 exceeds the ghost cutoff 1.3: use comm_modify cutoff 3.3"
    with pytest.raises(Exception, match=re.escape(message)):
        _forces(lmp_instance, hexagonal(1.2, 2, (15.0, 15.0)), "2.0 density 0.5 rc 3.0")


@pytest.mark.parametrize(("command", "message"), [
    ("fix d all selfprop 1.0 density 0 rc 2", "Fix selfprop density C_star must be > 0, got 0"),
    ("fix d all selfprop 1.0 density 0.5 rc -2", "Fix selfprop density rc must be > 0, got -2"),
    ("fix d all selfprop 1.0 density 0.5 r 2", "Fix selfprop density 0.5 needs rc RC next, got r"),
    ("fix d all selfprop 1.0 density 0.5", "Illegal fix selfprop density command: missing argument"),
    ("fix d all selfprop 1.0 density 0.5 rc 2 every 0", "Fix selfprop density every K must be >= 1, got 0"),
    ("fix d all selfprop 1.0 density 0.5 rc 2 every", "Illegal fix selfprop density every command: missing argument"),
])
def test_bad_density_arguments(lmp_instance: Any, command: str, message: str) -> None:
    lmp_instance.commands_string(head())
    lmp_instance.command("create_atoms 1 single 5 5 0")
    with pytest.raises(Exception, match=r"ERROR: ") as info:
        lmp_instance.command(command)
    assert message in str(info.value)


@pytest.mark.mpi
@pytest.mark.parametrize("every", ["", " every 7"])
def test_two_ranks_give_the_same_forces_as_one(tmp_path: Any, every: str) -> None:
    """A jittered lattice across the cut at x = 15, neighbours counted through ghosts:
    the same forces and positions on 1 and 2 ranks after 200 steps of contacts (the pair
    forces are summed in another order: within 1e-9 of the largest value); with every 7
    the held factors migrate with their disks."""
    from simhelpers import read_dump, run_deck

    deck = _jammed_deck(f"density 0.8 rc 2.5{every}", "run 200", processors="* 1 1")
    run_deck(deck, tmp_path / "np1")
    assert "2 by 1 by 1 MPI processor grid" in run_deck(deck, tmp_path / "np2", np_ranks=2)
    _, a = read_dump(tmp_path / "np1" / "end.txt")
    _, b = read_dump(tmp_path / "np2" / "end.txt")
    for key in ("fx", "fy", "x", "y"):
        np.testing.assert_allclose(b[key], a[key], rtol=0, atol=1e-9 * np.abs(a[key]).max(), err_msg=key)


def test_disk_created_off_the_schedule_gets_a_factor_at_once(lmp_instance: Any) -> None:
    """every 5: a lone disk created at step 2 is driven with f = 1 from the setup of the
    next run, before the next update (a disk without a held factor gets one at once)."""
    lmp, rc = lmp_instance, 2.5
    _forces(lmp, hexagonal(1.2, 4, (10.0, 10.0)), f"2.0 density 0.9 rc {rc} every 5", comm=rc + 0.5, steps=2)
    n = lmp.get_natoms()
    lmp.commands_string(f"create_atoms 1 single 25.0 25.0 0\nset atom {n + 1} vx 0.0 vy 1.0 vz 0 mass 1.0")
    lmp.command("run 0")
    assert by_id(lmp, "f")[n].tolist()[:2] == [0.0, 2.0]


def _jammed_deck(drive: str, tail: str, read: str = "", processors: str = "") -> str:
    """A jittered lattice at C = 0.52 with random velocities, contacts and the drive; read
    (a restart file) replaces the lattice; processors, the rank grid (e.g. "* 1 1")."""
    rng = np.random.default_rng(4)
    top = head(L=30.0)
    if processors:
        top = top.replace("units           lj", f"units           lj\nprocessors      {processors}")
    lines = [top if not read else top.split("region")[0] + f"read_restart    {read}"]
    k = 0
    for i in range(24 if not read else 0):
        for j in range(24):
            k += 1
            x, y = 1.0 + 1.2 * i + rng.uniform(-0.05, 0.05), 1.0 + 1.2 * j + rng.uniform(-0.05, 0.05)
            vx, vy = (float(c) for c in rng.normal(size=2))
            lines.append(f"create_atoms 1 single {x!r} {y!r} 0")
            lines.append(f"set atom {k} vx {vx!r} vy {vy!r} vz 0 mass 1.0")
    lines.append(PAIR + f"""comm_modify cutoff 3.0
fix integrate all nve
fix drive all selfprop 2.0 {drive}
fix plane all enforce2d
timestep 0.002
{tail}
write_dump all custom end.txt id x y vx vy fx fy modify sort id format float %.17g
""")
    return "\n".join(lines)


def _final(directory: Any) -> dict[str, np.ndarray]:
    from simhelpers import read_dump

    return read_dump(directory / "end.txt")[1]


@pytest.mark.parametrize("drive", ["density 0.8 rc 2.5 every 7", "noise 2.0 seed 31 density 0.8 rc 2.5 every 7"])
def test_restart_off_the_schedule_repeats_the_unsplit_run(tmp_path: Any, drive: str) -> None:
    """1000 steps split at a restart at step 500 (500 = 7 * 71 + 3, between two updates)
    = 500 steps, restart file, 500 more: the same bits, the held factors (and the noise
    angles) read back from the file. The holding acts: every 1 ends elsewhere."""
    from simhelpers import run_deck

    run_deck(_jammed_deck(drive, "run 500\nwrite_restart half.rst\nrun 500"), tmp_path / "whole")
    run_deck(_jammed_deck(drive, "run 500", read=str(tmp_path / "whole" / "half.rst")), tmp_path / "resumed")
    a, b = _final(tmp_path / "whole"), _final(tmp_path / "resumed")
    for key in a:
        assert np.array_equal(a[key], b[key]), key
    run_deck(_jammed_deck(drive.replace("every 7", "every 1"), "run 500\nrun 500"), tmp_path / "every1")
    assert not np.array_equal(a["x"], _final(tmp_path / "every1")["x"])


def test_every_1_is_the_fix_without_every(tmp_path: Any) -> None:
    """every 1 keeps no per-atom state and recomputes each step: the very same trajectory."""
    from simhelpers import run_deck

    run_deck(_jammed_deck("density 0.8 rc 2.5", "run 600"), tmp_path / "plain")
    run_deck(_jammed_deck("density 0.8 rc 2.5 every 1", "run 600"), tmp_path / "every1")
    a, b = _final(tmp_path / "plain"), _final(tmp_path / "every1")
    for key in a:
        assert np.array_equal(a[key], b[key]), key


def test_restart_of_other_options_is_refused(tmp_path: Any) -> None:
    """A file written with density every 7 (one held value per disk), read by a fix with
    noise as well (two values): stopped with the count of each, not read as the angle."""
    from simhelpers import run_deck

    run_deck(_jammed_deck("density 0.8 rc 2.5 every 7", "run 10\nwrite_restart half.rst"), tmp_path / "w")
    with pytest.raises(RuntimeError, match="the restart file keeps 1 per-atom value"):
        run_deck(_jammed_deck("noise 1.0 seed 3 density 0.8 rc 2.5 every 7", "run 10",
                              read=str(tmp_path / "w" / "half.rst")), tmp_path / "r")


@pytest.mark.parametrize("every", ["", " every 5"])
def test_a_disk_that_moves_inside_rc_between_reneighbourings_is_counted(lmp_instance: Any, every: str) -> None:
    """Disk 2 moves from r_c + 0.05 to r_c - 0.05 of disk 1, less than half the skin, so
    LAMMPS does not reneighbour: the fix's list must hold pairs out to r_c + skin (a list
    of cutoff r_c, built while disk 2 was outside, would miss it). Disk 1 stands still, its
    velocity kept (no integrator), so its force is m a f with f = 1 - 0.25 / r_c^2 / C*."""
    lmp = lmp_instance
    rc, c_star, a = 2.0, 0.5, 1.0e-6
    lmp.commands_string(head(L=30.0))
    add_disks(lmp, [{"x": (15.0, 15.0), "v": (0.0, 1.0e-3)}, {"x": (15.0 + rc + 0.05, 15.0), "v": (-1.0, 0.0)}])
    lmp.commands_string(PAIR + f"comm_modify cutoff {rc + 0.5}\ngroup mover id 2\n"
                        "fix mv mover move linear -1.0 0.0 0.0\n"
                        f"fix drive all selfprop {a} density {c_star} rc {rc}{every}\n"
                        "thermo_style custom step nbuild\nthermo 20\nrun 20")
    assert lmp.get_thermo("nbuild") == 0  # the situation this test is about
    x = by_id(lmp, "x")
    assert math.hypot(*(x[1, :2] - x[0, :2])) == pytest.approx(rc - 0.05)
    f = by_id(lmp, "f")
    np.testing.assert_allclose(f[0, 1], a * (1.0 - 0.25 / rc**2 / c_star), rtol=1e-9)
