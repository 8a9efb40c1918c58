"""Initial states: RSA, lattices, explicit states, velocities, and the data file as
LAMMPS reads it (mass m in 2D)."""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.spatial import cKDTree

from selfprop.deck import write_deck
from selfprop.engine import open_lammps
from selfprop.errors import SceneError
from selfprop.initial import make_state, rsa_positions
from selfprop.layout import DATA_NAME
from selfprop.packing import square_capacity, square_positions, triangular_capacity, triangular_positions
from selfprop.scene import scene_from_dict

R = 0.5


def scene(**disks: Any) -> Any:
    box = {"L": disks.pop("L", 15.0), "walls": disks.pop("walls", "dissipative")}
    return scene_from_dict({"box": box, "disks": {"seed": 11, **disks}})


def assert_valid_packing(pos: np.ndarray, lx: float, ly: float, *, periodic: bool = False, tol: float = 1e-9) -> None:
    """No two disks closer than 2R (minimum image when periodic); centres >= R from walls."""
    assert np.all(np.isfinite(pos))
    if periodic:
        assert np.all((pos >= 0) & (pos < (lx, ly)))
        tree = cKDTree(pos, boxsize=(lx, ly))
    else:
        assert pos[:, 0].min() >= R - tol and pos[:, 0].max() <= lx - R + tol
        assert pos[:, 1].min() >= R - tol and pos[:, 1].max() <= ly - R + tol
        tree = cKDTree(pos)
    assert len(tree.query_pairs(2 * R * (1 - tol))) == 0


def naive_rsa(n: int, lx: float, ly: float, rng: np.random.Generator) -> np.ndarray:
    """Textbook RSA with walls, one candidate at a time, on the same candidate stream."""
    placed: list[np.ndarray] = []
    while len(placed) < n:
        u = rng.random((1, 2))[0]
        c = np.array([R + (lx - 2 * R) * u[0], R + (ly - 2 * R) * u[1]])
        if all(np.sum((p - c) ** 2) >= (2 * R) ** 2 for p in placed):
            placed.append(c)
    return np.array(placed)


# ------------------------------------------------------------------------ RSA
@pytest.mark.parametrize("periodic", [False, True], ids=["walls", "periodic"])
@pytest.mark.parametrize(("lx", "ly", "C"), [(15.0, 15.0, 0.45), (20.0, 8.0, 0.5), (6.0, 6.0, 0.3)])
def test_rsa_no_overlaps_inside_walls(periodic: bool, lx: float, ly: float, C: float) -> None:
    n = round(C * lx * ly / (math.pi * R * R))
    pos = rsa_positions(n, lx, ly, R, np.random.default_rng(5), periodic=periodic)
    assert pos.shape == (n, 2)
    assert_valid_packing(pos, lx, ly, periodic=periodic)


def test_rsa_is_exactly_sequential() -> None:
    """Batching changes nothing: the result is candidate-by-candidate RSA on the same stream."""
    n, L = 70, 12.0  # C = 0.38: many candidates rejected, many within-batch conflicts
    fast = rsa_positions(n, L, L, R, np.random.default_rng(3))
    slow = naive_rsa(n, L, L, np.random.default_rng(3))
    np.testing.assert_array_equal(fast, slow)


def test_rsa_seeded() -> None:
    a = rsa_positions(200, 20.0, 20.0, R, np.random.default_rng(9))
    b = rsa_positions(200, 20.0, 20.0, R, np.random.default_rng(9))
    c = rsa_positions(200, 20.0, 20.0, R, np.random.default_rng(10))
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_rsa_1e5_disks() -> None:
    n, C = 100_000, 0.45
    L = math.sqrt(n * math.pi * R * R / C)
    t0 = time.perf_counter()
    pos = rsa_positions(n, L, L, R, np.random.default_rng(1))
    print(f"RSA of {n} disks at C = {C} in L = {L:.1f}: {time.perf_counter() - t0:.2f} s")
    assert pos.shape == (n, 2)
    assert_valid_packing(pos, L, L)
    # uniform: each quadrant holds a quarter of the disks (binomial sd ~ 140)
    q = np.histogram2d(pos[:, 0], pos[:, 1], bins=2, range=[[0, L], [0, L]])[0]
    assert np.all(np.abs(q - n / 4) < 1000)


def test_rsa_out_of_reach_fails_clearly() -> None:
    # walls lower RSA's reach in small boxes: C = 0.5 is not reachable in L = 5
    with pytest.raises(SceneError) as info:
        make_state(scene(L=5.0, C=0.5, init="rsa"))
    msg = str(info.value)
    assert msg.startswith("disks.C = ") and "out of RSA's reach" in msg and 'init = "square"' in msg
    assert "\n" not in msg


def test_rsa_reaches_its_offered_limit_in_a_large_box() -> None:
    s = scene(L=40.0, C=0.52, init="rsa")
    assert_valid_packing(make_state(s).positions, 40.0, 40.0)


# ------------------------------------------------------------------- lattices
@pytest.mark.parametrize("L", [15.0, 25.0])
def test_square_lattice_reaches_pi_over_4(L: float) -> None:
    n = square_capacity(L, L, R)
    assert n == int(L) ** 2
    s = scene(L=L, N=n, init="square")
    assert s.C == pytest.approx(math.pi / 4)
    pos = make_state(s).positions
    assert_valid_packing(pos, L, L)
    d, _ = cKDTree(pos).query(pos, k=2)
    np.testing.assert_allclose(d[:, 1], 2 * R)  # disks touch: a full lattice
    with pytest.raises(SceneError, match=r"cannot exceed pi/4"):
        scene(L=L, N=n + 1, init="square")
    with pytest.raises(SceneError, match=rf"more than the {n} disks"):
        scene(L=L + 0.5, N=n + 1, init="square")
    with pytest.raises(SceneError, match=rf"exceeds the {int(L)} x {int(L)} = {n} sites"):
        square_positions(n + 1, L, L, R)


def test_square_lattice_at_C_06_is_spread_out() -> None:
    pos = make_state(scene(C=0.6, init="square")).positions
    assert_valid_packing(pos, 15.0, 15.0)
    d, _ = cKDTree(pos).query(pos, k=2)
    assert d[:, 1].min() > 1.05 * 2 * R  # no initial contacts


def test_square_lattice_in_a_rectangle() -> None:
    # 100 disks fit a 10.5 x 10 box as 10 x 10; a layout by aspect ratio alone would pick 11 columns
    pos = square_positions(100, 10.5, 10.0, R)
    assert_valid_packing(pos, 10.5, 10.0)


@pytest.mark.parametrize(("L", "cap"), [(15.0, 238), (25.0, 686)])
def test_triangular_lattice_limit_in_a_box(L: float, cap: int) -> None:
    assert triangular_capacity(L, L, R) == cap
    pos = make_state(scene(L=L, N=cap, init="triangular")).positions
    assert_valid_packing(pos, L, L)
    with pytest.raises(SceneError, match=rf"more than the {cap} disks"):
        scene(L=L, N=cap + 1, init="triangular")
    with pytest.raises(SceneError, match=rf"exceeds the {cap} disks"):
        triangular_positions(cap + 1, L, L, R)


def test_triangular_lattice_approaches_0907() -> None:
    L = 60.0
    n = triangular_capacity(L, L, R)
    assert n * math.pi * R * R / L**2 > 0.88
    pos = triangular_positions(n, L, L, R)
    assert_valid_packing(pos, L, L)
    # a triangular lattice: interior disks have six nearest neighbours
    d, _ = cKDTree(pos).query(pos, k=8)
    near = np.sum(d[:, 1:] < 1.02 * d[:, 1:2], axis=1)
    assert np.median(near) == 6


def test_triangular_lattice_is_nearly_equilateral() -> None:
    pos = make_state(scene(C=0.7, init="triangular")).positions
    assert_valid_packing(pos, 15.0, 15.0)
    d, _ = cKDTree(pos).query(pos, k=7)
    # equal distances to the neighbours of adjacent rows and of the own row, within 10 %
    assert d[:, 1:3].max() / d[:, 1].min() < 1.1


# ------------------------------------------------------------------ velocities
def test_random_velocities_nonzero_and_isotropic() -> None:
    st = make_state(scene(C=0.45, init_speed=2.0))
    speed = np.linalg.norm(st.velocities, axis=1)
    np.testing.assert_allclose(speed, 2.0)
    phi = np.arctan2(st.velocities[:, 1], st.velocities[:, 0])
    # 129 random directions: the mean unit vector is ~1/sqrt(129) long
    assert np.hypot(np.cos(phi).mean(), np.sin(phi).mean()) < 0.3
    assert len(np.unique(np.round(phi, 6))) == len(phi)


def test_states_are_seeded() -> None:
    a, b = make_state(scene(C=0.45)), make_state(scene(C=0.45))
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.velocities, b.velocities)
    c = make_state(scene(C=0.45, seed=12))
    assert not np.allclose(a.positions, c.positions)
    assert not np.allclose(a.velocities, c.velocities)
    # lattices are deterministic, their velocities still seeded
    d, e = make_state(scene(C=0.6, seed=1)), make_state(scene(C=0.6, seed=2))
    np.testing.assert_array_equal(d.positions, e.positions)
    assert not np.allclose(d.velocities, e.velocities)


def test_rest_and_uniform_velocities() -> None:
    assert not make_state(scene(C=0.3, init_velocity="rest")).velocities.any()
    v = make_state(scene(C=0.3, init_velocity="uniform", init_speed=0.5)).velocities
    np.testing.assert_array_equal(v, np.tile([0.5, 0.0], (len(v), 1)))


@pytest.mark.parametrize(("box", "C"), [
    ((30.0, 15.0), 0.45),  # RSA, aspect 2
    ((45.0, 15.0), 0.45),  # aspect 3
    ((15.0, 15.0), 0.45),  # a square: its halves are 7.5 x 15
    ((15.0, 30.0), 0.785),  # a tall box on a full (mirror-symmetric) square lattice: the halves lie along y
])
def test_two_vortices_two_opposite_centres_no_net_rotation(box: tuple[float, float], C: float) -> None:
    from selfprop.analysis import observables as ob
    from selfprop.analysis.pipeline import grid_shape
    from selfprop.analysis.vortices import find_vortices

    lx, ly = box
    st = make_state(scene_from_dict({"box": {"Lx": lx, "Ly": ly},
                                     "disks": {"C": C, "seed": 3, "init_velocity": "two_vortices"}}))
    shape = grid_shape(lx, ly, R)
    found = find_vortices(ob.velocity_field(st.positions, st.velocities, box, shape))
    cell = max(lx / shape[0], ly / shape[1])
    # counter-clockwise about the centre of the half nearer the origin, clockwise about the other
    along_x = lx >= ly
    lo = (0.25 * lx, 0.5 * ly) if along_x else (0.5 * lx, 0.25 * ly)
    hi = (0.75 * lx, 0.5 * ly) if along_x else (0.5 * lx, 0.75 * ly)
    assert sorted(v.sense for v in found) == [-1, 1]
    for v in found:
        want = lo if v.sense == 1 else hi
        assert math.hypot(v.x - want[0], v.y - want[1]) < 0.5 * cell, (v, want)
    # the speed on the circle of radius half a half's shorter side is init_speed (1)
    r0 = 0.5 * min(0.5 * max(lx, ly), min(lx, ly))
    arm = st.positions - np.where((st.positions[:, 0 if along_x else 1] < 0.5 * max(lx, ly))[:, None],
                                  np.asarray(lo), np.asarray(hi))
    np.testing.assert_allclose(np.hypot(*st.velocities.T), np.hypot(*arm.T) / r0, rtol=1e-12)
    # the two angular momenta about the box centre cancel: exactly on a lattice, to the
    # noise of N random positions in RSA (order_parameter_noise is about 1/sqrt(N))
    centre = (0.5 * lx, 0.5 * ly)
    order = ob.order_parameter(st.positions, st.velocities, centre)
    if C >= 0.5:
        assert abs(order) < 1e-12
    else:
        assert abs(order) < 3 * ob.order_parameter_noise(st.positions, st.velocities, centre)


def test_two_vortices_refused_in_a_periodic_box() -> None:
    with pytest.raises(SceneError, match=r"disks\.init_velocity.*two_vortices.*needs walls"):
        scene(C=0.3, walls="periodic", init_velocity="two_vortices")


# ------------------------------------------------------------- explicit states
def test_explicit_state_kept_as_given() -> None:
    pos = [[1.0, 1.0], [2.0, 1.0], [5.5, 7.25]]  # the first two touch: allowed
    vel = [[1.0, 0.0], [0.0, -1.0], [0.3, 0.4]]
    st = make_state(scene(positions=pos, velocities=vel))
    np.testing.assert_array_equal(st.positions, pos)
    np.testing.assert_array_equal(st.velocities, vel)


@pytest.mark.parametrize(("pos", "key", "problem"), [
    ([[1.0, 1.0], [1.9, 1.0]], "disks.positions[1]", "overlaps disk 0"),
    ([[3.0, 3.0], [14.7, 3.0]], "disks.positions[1]", "overlaps a wall"),
])
def test_explicit_overlaps_rejected(pos: list[list[float]], key: str, problem: str) -> None:
    with pytest.raises(SceneError) as info:
        scene(positions=pos)
    assert str(info.value).startswith(f"{key} = ") and problem in str(info.value)


def test_explicit_periodic_minimum_image() -> None:
    with pytest.raises(SceneError, match="overlaps disk 0"):
        scene(positions=[[0.2, 5.0], [14.9, 5.0]], walls="periodic")
    scene(positions=[[0.2, 5.0], [14.2, 5.0]], walls="periodic")


# -------------------------------------------------- data file as LAMMPS reads it
def read_back(directory: Path) -> dict[str, np.ndarray]:
    cwd = os.getcwd()
    os.chdir(directory)
    lmp = open_lammps()
    try:
        lmp.commands_string("units lj\ndimension 2\natom_style sphere\nboundary f f p\n"
                            f"read_data {DATA_NAME}")
        n = lmp.get_natoms()
        order = np.argsort(lmp.numpy.extract_atom("id")[:n])
        out = {k: np.array(lmp.numpy.extract_atom(k)[:n])[order] for k in ("rmass", "radius", "x", "v")}
        out["dimension"] = np.array(lmp.extract_setting("dimension"))
        return out
    finally:
        lmp.close()
        os.chdir(cwd)


@pytest.mark.parametrize(("disks", "m"), [
    ({"C": 0.45}, 1.0),
    ({"C": 0.45}, 2.5),
    ({"C": 0.6, "init": "square"}, 1.0),
    ({"C": 0.6, "init": "square"}, 0.3),
    ({"C": 0.8, "init": "triangular"}, 4.0),
    ({"positions": [[2.0, 2.0], [3.0, 2.0], [8.0, 9.0]], "velocities": [[1, 0], [0, 1], [-1, -1]]}, 1.0),
], ids=["rsa", "rsa-m2.5", "square-0.6", "square-m0.3", "triangular-0.8", "explicit"])
def test_data_file_gives_mass_m_in_2d(tmp_path: Path, disks: dict[str, Any], m: float) -> None:
    s = scene(m=m, **disks)
    write_deck(s, tmp_path)
    got = read_back(tmp_path)
    st = make_state(s)
    assert int(got["dimension"]) == 2
    assert len(got["rmass"]) == s.N
    np.testing.assert_allclose(got["rmass"], m, rtol=1e-14)
    np.testing.assert_allclose(got["radius"], R, rtol=1e-15)
    np.testing.assert_allclose(got["x"][:, :2], st.positions, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(got["x"][:, 2], 0.0)
    np.testing.assert_allclose(got["v"][:, :2], st.velocities, rtol=0, atol=1e-14)
