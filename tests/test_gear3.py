"""fix gear3 (third-order Gear predictor-corrector) against exact solutions, and its
per-atom history across runs, restart files and MPI exchanges."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from selfprop.deck import render_deck, write_deck
from selfprop.engine import open_lammps, run_lmp
from selfprop.scene import Scene, scene_from_dict, tc_undamped
from selfprop.workflows.studies.accuracy_config import FULL
from selfprop.workflows.studies.collisions import measure_collisions

Array = np.ndarray


def _run(commands: str, directory: Path) -> tuple[Array, Array]:
    """Run LAMMPS commands in-process in directory; final (x, v) sorted by atom id."""
    lmp = open_lammps(log=directory / "log.lammps")
    cwd = os.getcwd()
    os.chdir(directory)
    try:
        lmp.commands_string(commands)
        n = int(lmp.extract_global("nlocal"))
        ids = np.array(lmp.numpy.extract_atom("id")[:n])
        x = np.array(lmp.numpy.extract_atom("x")[:n, :2])
        v = np.array(lmp.numpy.extract_atom("v")[:n, :2])
    finally:
        lmp.close()
        os.chdir(cwd)
    order = np.argsort(ids)
    return x[order], v[order]


def _one_atom(integrator: str, dt: float, n: int, before: str = "", after: str = "") -> str:
    """One disk of mass 1 at the origin moving at (1, 0); fixes before/after the integrator."""
    fix = "gear3" if integrator == "gear3" else "nve"
    return f"""
units lj
dimension 2
atom_style sphere
boundary p p p
region box block -10 10 -10 10 -0.5 0.5
create_box 1 box
create_atoms 1 single 0.0 0.0 0.0
set atom 1 diameter 1.0
set atom 1 mass 1.0
velocity all set 1.0 0.0 0.0
pair_style zero 1.0
pair_coeff * *
{before}
fix integ all {fix}
{after}
fix plane all enforce2d
timestep {dt!r}
thermo 0
run {n}
"""


def _oscillator_error(integrator: str, k: int, gamma_v: float, tmp: Path, periods: float = 2.0) -> float:
    """|x - x_exact| / amplitude for x'' = -x - gamma_v x', x(0) = 0, v(0) = 1 (m = 1)."""
    n = round(periods * k)
    dt = 2 * math.pi / k
    fixes = "fix spring all spring/self 1.0\n"
    if gamma_v:
        fixes += f"fix drag all viscous {gamma_v!r}\n"
    d = tmp / f"osc-{integrator}-{k}-{gamma_v}"
    d.mkdir()
    x, _ = _run(_one_atom(integrator, dt, n, fixes), d)
    t = n * dt
    g = gamma_v / 2
    wd = math.sqrt(1.0 - g * g)
    exact = math.exp(-g * t) * math.sin(wd * t) / wd
    return abs(float(x[0, 0]) - exact) * wd


def _orders(errs: list[float]) -> list[float]:
    return [math.log2(errs[i] / errs[i + 1]) for i in range(len(errs) - 1)]


def test_harmonic_oscillator_error_order(tmp_path: Path) -> None:
    """Undamped: Verlet is second order; gear3 is at least third order (measured: 4.0,
    the linear oscillator's phase error cancels to one order more). Orders from
    k = 20, 40, 80 steps per period, where roundoff is 1e-9 of the errors."""
    ks = [20, 40, 80]
    verlet = [_oscillator_error("verlet", k, 0.0, tmp_path) for k in ks]
    gear = [_oscillator_error("gear3", k, 0.0, tmp_path) for k in ks]
    for p in _orders(verlet):
        assert 1.9 < p < 2.1
    for p in _orders(gear):
        assert p > 3.0
    assert all(g < v / 10 for g, v in zip(gear, verlet, strict=True))


def test_damped_oscillator_error_order(tmp_path: Path) -> None:
    """Velocity-dependent force (fix viscous): Verlet drops to first order, because LAMMPS
    evaluates the drag with the half-step velocity; gear3 evaluates it with the predicted
    velocity and stays near third order (measured 2.9-3.0 at these k)."""
    ks = [20, 40, 80]
    verlet = [_oscillator_error("verlet", k, 0.5, tmp_path, periods=1.0) for k in ks]
    gear = [_oscillator_error("gear3", k, 0.5, tmp_path, periods=1.0) for k in ks]
    for p in _orders(verlet):
        assert 0.8 < p < 1.3
    for p in _orders(gear):
        assert p > 2.5
    assert all(g < v / 10 for g, v in zip(gear, verlet, strict=True))


@pytest.mark.parametrize(("rate_dt", "stable"), [(0.5, True), (0.6, False)])
def test_drag_stability_limit(tmp_path: Path, rate_dt: float, stable: bool) -> None:
    """A pure drag v' = -lambda v (fix viscous): gear3's corrector, built for forces that
    depend on positions, is stable only for lambda dt < 0.54 (measured; Verlet: 2). This is
    the origin of selfprop.scene.GEAR3_MAX_DAMPING_STEP."""
    _, v = _run(_one_atom("gear3", rate_dt, 60, before="fix drag all viscous 1.0"), tmp_path)
    speed = float(np.hypot(*v[0]))
    if stable:
        assert speed < 1e-3
    else:
        assert speed > 1.0, "grew instead of decaying"


def test_driven_free_disk_is_exact(tmp_path: Path) -> None:
    """A free disk under the drive F = m a v/|v| moves with constant acceleration along v,
    which a 4-value Gear method integrates exactly, provided its history starts from the
    full force. fix selfprop is defined *after* fix gear3 here (as in the deck), so this
    fails if gear3 took its initial acceleration before every fix had added its force."""
    a, dt, n = 5.0, 1e-3, 1000
    x, v = _run(_one_atom("gear3", dt, n, after=f"fix drive all selfprop {a!r}"), tmp_path)
    t = n * dt
    assert abs(v[0, 0] - (1.0 + a * t)) < 1e-11
    assert abs(x[0, 0] - (t + 0.5 * a * t * t)) < 1e-11


def _collision_rows(integrator: str, ks: list[int], gamma: float, tmp: Path) -> pd.DataFrame:
    rows = []
    for k in ks:
        rows += measure_collisions(integrator, k, gamma, tmp / f"{integrator}-{k}-{gamma}", FULL)
    return pd.DataFrame(rows)


def test_damped_collision_converges_to_exact(tmp_path: Path) -> None:
    """Binary collisions (gamma = 11, pair and wall, 64 start phases) against the analytic
    e and t_c of selfprop.mapping. The contact time converges at third order with gear3
    (measured 3.1-3.2) and first order with Verlet; the phase-averaged restitution of
    both is within 1e-4 at k >= 50 (its floor, ~2e-6, is the 64-phase sampling of an
    error that jumps by 2*gamma*dt where the contact end crosses a step)."""
    ks = [50, 100, 200]
    out = {}
    for integ in ("verlet", "gear3"):
        df = _collision_rows(integ, ks, 11.0, tmp_path)
        bias = df.groupby(["k", "kind"])[["err_e", "err_tc"]].mean().abs()
        out[integ] = bias
        assert (bias["err_e"] < 1e-4).all(), bias
    tc_gear, tc_verlet = (
        [float(x) for x in out[integ]["err_tc"].xs("pair", level="kind").reindex(ks).to_numpy()]
        for integ in ("gear3", "verlet")
    )
    assert all(p > 2.7 for p in _orders(tc_gear)), tc_gear
    assert all(0.8 < p < 1.3 for p in _orders(tc_verlet)), tc_verlet
    assert all(g < v / 100 for g, v in zip(tc_gear, tc_verlet, strict=True))


def test_collision_trajectory_matches_exact(tmp_path: Path) -> None:
    """The overlap of a head-on pair, step by step, against
    delta(t) = (w/omega) exp(-gamma t) sin(omega t) (w = 2, the approach speed). At first
    touch the dashpot force jumps to 2 gamma w between two steps, which no step-based
    integrator resolves: that costs a position error of order 2 gamma w dt^2 (2.5e-8
    here, 6e-6 of the peak overlap; measured 4.5e-8). The bound is four times that."""
    Y, gamma, R, k = 1.0e5, 5.0, 0.5, 200
    dt = tc_undamped(Y) / k
    t0 = 3.5 * dt
    gap = 2.0 * t0
    scene = scene_from_dict({
        "name": "pair", "box": {"L": 20.0},
        "disks": {"positions": [[10 - R - gap / 2, 10.0], [10 + R + gap / 2, 10.0]],
                  "velocities": [[1.0, 0.0], [-1.0, 0.0]]},
        "contact": {"Y": Y, "gamma": gamma}, "drive": {"a": 0.0},
        "run": {"dt": f"tc/{k}", "t_equil": 0.0, "t_measure": dt, "integrator": "gear3",
                "thermo_every": 1, "sample_every": 1},
    })
    deck = write_deck(scene, tmp_path)
    head = deck.input.read_text().split("\ntimestep")[0]
    omega = math.sqrt(2 * Y - gamma**2)
    lmp = open_lammps(log=tmp_path / "steps.log")
    cwd = os.getcwd()
    os.chdir(tmp_path)
    worst = 0.0
    try:
        lmp.commands_string(head + f"\ntimestep {dt!r}\nthermo 0\nrun 0\n")
        for n in range(1, k + 10):
            lmp.command("run 1 pre no post no")
            x = lmp.numpy.extract_atom("x")
            t = n * dt - t0
            if 0 < t < math.pi / omega:
                delta = 2 * R - (x[1, 0] - x[0, 0])
                exact = 2.0 * math.exp(-gamma * t) * math.sin(omega * t) / omega
                worst = max(worst, abs(delta - exact))
    finally:
        lmp.close()
        os.chdir(cwd)
    assert worst < 4 * (2 * gamma * 2.0) * dt**2


# ----------------------------------------------------------------- history
def _gas(integrator: str = "gear3", N: int = 60, T: float = 1.0) -> Scene:
    # 60 disks in L = 10 (C = 0.47): contacts at any instant, so gear3's third
    # derivative is nonzero when a run is split (in free flight it is 0 and trivially rebuilt)
    return scene_from_dict({
        "name": "gas", "box": {"L": 10.0}, "disks": {"N": N, "seed": 3},
        "contact": {"gamma": 2.0}, "drive": {"a": 5.0},
        "run": {"dt": "tc/50", "t_equil": 0.0, "t_measure": T, "integrator": integrator},
    })


def test_history_kept_across_runs_and_restarts(tmp_path: Path) -> None:
    scene = _gas()
    deck = write_deck(scene, tmp_path)
    n = deck.params.n_measure // 2 * 2
    half = n // 2
    x_one, v_one = _run(render_deck(scene, deck.params, n_steps=n), tmp_path)
    x_two, v_two = _run(render_deck(scene, deck.params, n_steps=half) + f"run {half}\n", tmp_path)
    _run(render_deck(scene, deck.params, n_steps=half) + "write_restart half.restart\n", tmp_path)
    x_rst, v_rst = _run(render_deck(scene, deck.params, n_steps=half, restart_file="half.restart"), tmp_path)
    # a new fix instance forgets the history: the test must be able to see that
    fresh = render_deck(scene, deck.params, n_steps=half) + f"unfix integrate\nfix integrate all gear3\nrun {half}\n"
    x_new, _ = _run(fresh, tmp_path)
    # same operations in the same order: identical up to the order of force sums after a re-sort
    assert np.abs(x_two - x_one).max() < 1e-12 and np.abs(v_two - v_one).max() < 1e-10
    assert np.abs(x_rst - x_one).max() < 1e-12 and np.abs(v_rst - v_one).max() < 1e-10
    assert np.abs(x_new - x_one).max() > 1e-8


def _final_dump(directory: Path) -> Array:
    rows = (directory / "final.dump").read_text().splitlines()[9:]
    a = np.array([r.split() for r in rows], dtype=float)
    return a[np.argsort(a[:, 0])]


@pytest.mark.mpi
def test_history_follows_atoms_across_ranks(tmp_path: Path) -> None:
    """2 ranks (the box split at x = L/2) against 1 rank: disks that cross the boundary
    carry their derivatives with them, so the trajectories agree to 1e-10 (observed: bit
    for bit; chaos would amplify any lost history far beyond that in this run)."""
    scene = _gas(N=40, T=2.0)
    finals = {}
    for ranks in (1, 2):
        d = tmp_path / f"np{ranks}"
        deck = write_deck(scene, d)
        text = render_deck(scene, deck.params) + (
            "write_dump all custom final.dump id x y vx vy modify format float %.17g sort id\n")
        (d / "final.lmp").write_text(text)
        run_lmp(d, "final.lmp", np_ranks=ranks)
        finals[ranks] = _final_dump(d)
        if ranks == 2:
            assert "2 by 1 by 1 MPI processor grid" in (d / "log.lammps").read_text()
    x0 = np.array([[float(t) for t in line.split()[4:6]] for line in
                   (tmp_path / "np1" / "data.lmp").read_text().split("Atoms # sphere")[1]
                   .split("Velocities")[0].strip().splitlines()])
    crossed = int(np.sum((x0[:, 0] < 5.0) != (finals[1][:, 1] < 5.0)))
    assert crossed >= 5, "too few disks crossed the processor boundary for the test to mean anything"
    assert np.abs(finals[1][:, 1:] - finals[2][:, 1:]).max() < 1e-10


def test_gear3_rejects_arguments(tmp_path: Path) -> None:
    text = _one_atom("gear3", 1e-3, 1).replace("fix integ all gear3", "fix integ all gear3 0.5")
    with pytest.raises(Exception, match="Fix gear3 takes no arguments"):
        _run(text, tmp_path)
