"""Hard cases that must stay numerically sound, and the stability guards around them.

Every hard case asserts: no NaN in the thermo output, no lost disk (LAMMPS's own count at
the end of the run), the largest overlap below a bound stated with the case, and the energy
balance E(end) - E(0) = int (P_in - P_diss) dt within a stated tolerance. The powers are
sampled every step (run.sample_every = 1), so the balance is exact bookkeeping and its
residual is the integrator's own energy error, not sampling noise.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from selfprop.analysis.balance import energy_balance
from selfprop.analysis.stats import mean_with_error
from selfprop.deck import write_deck
from selfprop.engine import parse_log, run_inprocess, run_lmp
from selfprop.errors import RunError, SceneError
from selfprop.guards import GuardTripped, preflight, tripped
from selfprop.scene import Scene, scene_from_dict
from selfprop.workflows.runs import run_scene

Y = 1.0e5
GAMMA_CRIT = math.sqrt(2 * Y)


def _scene(name: str, **sections: dict[str, Any]) -> Scene:
    data: dict[str, Any] = {"name": name, "run": {"t_equil": 0.0, "sample_every": 1, "thermo_every": 100}}
    for key, values in sections.items():
        data.setdefault(key, {}).update(values)
    return scene_from_dict(data)


def _final_atoms(run_dir: Path) -> int:
    counts = re.findall(r"Loop time of .* with (\d+) atoms", (run_dir / "log.lammps").read_text())
    assert counts, "the run did not finish"
    return int(counts[-1])


def _run_healthy(scene: Scene, run_dir: Path, *, overlap_bound: float, balance_tol: float | None,
                 np_ranks: int = 1) -> tuple[pd.DataFrame, dict[str, Any]]:
    summary = run_scene(scene, run_dir, np_ranks=np_ranks)
    df = parse_log(run_dir / "log.lammps")
    assert np.isfinite(df.to_numpy(dtype=float)).all(), "NaN or inf in the thermo output"
    assert _final_atoms(run_dir) == scene.N, "a disk was lost"
    assert df["max_overlap"].max() < overlap_bound
    if balance_tol is not None:
        residual = energy_balance(df).residual
        assert abs(residual) < balance_tol, f"energy balance residual {residual:.3g}"
    return df, summary


# ------------------------------------------------------------------ dense packings
# Initial speeds are 1, so the hardest initial collision is head-on at relative speed 2:
# overlap 2/sqrt(2Y) = 0.009 R. Chains of simultaneous contacts in a jammed packing add
# up to a few of those (measured 0.020 R square, 0.024 R triangular): bound 0.05 R.
# Balance: measured 9e-4 and 7e-4; tolerance 1 %, the accuracy target of docs/accuracy.md.
def test_dense_square_packing(tmp_path: Path) -> None:
    scene = _scene("square078", box={"L": 10.0}, disks={"C": 0.78, "init": "square"}, drive={"a": 1.0},
                   run={"t_measure": 10.0})
    assert scene.C > 0.775
    _run_healthy(scene, tmp_path, overlap_bound=0.05, balance_tol=0.01)


def test_dense_triangular_packing(tmp_path: Path) -> None:
    scene = _scene("tri085", box={"L": 14.0}, disks={"C": 0.85, "init": "triangular"}, drive={"a": 1.0},
                   run={"t_measure": 10.0})
    assert scene.C > 0.849
    _run_healthy(scene, tmp_path, overlap_bound=0.05, balance_tol=0.01)


# ------------------------------------------------------- near critical damping
@pytest.mark.parametrize(("integrator", "balance_tol"), [("verlet", 0.05), ("gear3", 0.01)])
def test_just_below_critical_damping(tmp_path: Path, integrator: str, balance_tol: float) -> None:
    """gamma = 0.95 sqrt(2Y) (e = 7e-5): 2 gamma dt = 0.12 at dt = tc/50. Verlet applies
    the dashpot with the half-step velocity, an energy error of first order in gamma dt:
    measured 3.2 % at tc/50 and 1.5 % at tc/100, hence 5 %; gear3 uses the predicted
    velocity (measured 0.05 %, tolerance 1 %). Overlaps: measured 0.033 R, bound 0.1 R."""
    scene = _scene("critdamp", box={"L": 10.0}, disks={"C": 0.3}, contact={"gamma": 0.95 * GAMMA_CRIT},
                   drive={"a": 5.0}, run={"t_measure": 10.0, "integrator": integrator, "dt": "tc/50"})
    _run_healthy(scene, tmp_path, overlap_bound=0.1, balance_tol=balance_tol)


# ---------------------------------------------------------------- strong drive
def test_strong_drive_holds_the_overlap_bound(tmp_path: Path) -> None:
    """a = 50, gamma = 5: speeds ~15, the largest overlap 0.30 R (measured) stays below the
    guard's documented bound, run.overlap_limit = 0.5 R, at the default dt rule; balance
    measured 3e-4 (tolerance 1 %)."""
    scene = _scene("a50", box={"L": 10.0}, disks={"C": 0.45}, contact={"gamma": 5.0}, drive={"a": 50.0},
                   run={"t_measure": 5.0})
    df, _ = _run_healthy(scene, tmp_path, overlap_bound=scene.run.overlap_limit, balance_tol=0.01)
    assert df["max_overlap"].max() > 0.1, "the drive did not make this a hard case"


def test_strong_drive_on_soft_disks_is_stopped_by_the_guard(tmp_path: Path) -> None:
    """a = 50 with gamma = 1 overlaps beyond 0.5 R at Y = 1e5: the run stops at once with a
    GuardTripped that names the cause, the step and the run directory, outputs kept."""
    scene = _scene("a50soft", box={"L": 10.0}, disks={"C": 0.45}, contact={"gamma": 1.0},
                   drive={"a": 50.0}, run={"t_measure": 5.0, "sample_every": 10})
    with pytest.raises(GuardTripped) as info:
        run_scene(scene, tmp_path)
    err = info.value
    assert err.cause == "overlap beyond limit"
    assert err.step is not None and err.step > 0
    assert err.value is not None and err.value > scene.run.overlap_limit
    assert str(tmp_path) in str(err) and f"step {err.step}" in str(err) and "raise contact.Y" in str(err)
    assert (tmp_path / "FAILED").exists() and (tmp_path / "thermo.csv").exists()
    kept = pd.read_csv(tmp_path / "thermo.csv")
    # the guard runs before thermo output, so the last row printed is at most one thermo
    # interval before the step that tripped, and that step is a guard step
    assert 0 < err.step - int(kept["step"].iloc[-1]) <= scene.run.thermo_every
    assert err.step % scene.run.sample_every == 0


# -------------------------------------------------------------- special starts
def test_all_disks_at_rest_stay_at_rest(tmp_path: Path) -> None:
    """|v| = 0 has no direction: with rest = "none" the drive leaves such a disk alone."""
    scene = _scene("rest", box={"L": 10.0}, disks={"C": 0.3, "init_velocity": "rest"}, drive={"a": 5.0},
                   run={"t_measure": 1.0})
    df, _ = _run_healthy(scene, tmp_path, overlap_bound=1e-12, balance_tol=None)
    assert (df["E"] == 0.0).all() and (df["P_in"] == 0.0).all()


def test_all_disks_at_rest_start_with_random_pushes(tmp_path: Path) -> None:
    """rest = "random": a disk at rest is pushed in a random direction and the gas heats
    up. Overlaps: the a = 5, gamma = 1 gas reaches 0.19 R here (0.22 R at L = 15), bound
    0.35 R; balance measured 7e-4, tolerance 1 %."""
    scene = _scene("rest_random", box={"L": 10.0}, disks={"C": 0.3, "init_velocity": "rest"},
                   drive={"a": 5.0, "rest": "random"}, run={"t_measure": 5.0})
    df, _ = _run_healthy(scene, tmp_path, overlap_bound=0.35, balance_tol=0.01)
    assert df["E"].iloc[-1] > 100 * scene.N


def test_all_disks_with_identical_velocities(tmp_path: Path) -> None:
    """A square lattice moving as one block at (1, 0): it hits the wall all at once.
    Overlaps measured 0.076 R, bound 0.15 R; balance measured 2e-3, tolerance 1 %."""
    scene = _scene("uniform", box={"L": 10.0}, disks={"C": 0.6, "init_velocity": "uniform"},
                   drive={"a": 1.0}, run={"t_measure": 10.0})
    _run_healthy(scene, tmp_path, overlap_bound=0.15, balance_tol=0.01)


def test_disks_starting_in_contact_with_walls_and_corners(tmp_path: Path) -> None:
    """Corner disks touch two walls, edge disks one wall (one of them also a neighbour),
    all moving into the walls; the validation accepts exact contact (distance = R)."""
    L, R = 5.0, 0.5
    s = 1 / math.sqrt(2)
    positions = [[R, R], [L - R, R], [R, L - R], [L - R, L - R],
                 [L / 2, R], [L / 2 - 2 * R, R], [R, L / 2], [L - R, L / 2], [L / 2, L - R], [L / 2, L / 2]]
    velocities = [[-s, -s], [s, -s], [-s, s], [s, s],
                  [0.0, -1.0], [0.0, -1.0], [-1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]
    scene = _scene("walls", box={"L": L}, disks={"positions": positions, "velocities": velocities},
                   drive={"a": 5.0, "rest": "random"}, run={"t_measure": 5.0})
    # the drive reaches speeds ~15 in 5 time units in this small box: head-on at relative
    # speed 30 overlaps 30/sqrt(2Y) = 0.13 R; measured 0.14 R, bound 0.25 R; balance
    # measured 4e-4, tolerance 1 %
    _run_healthy(scene, tmp_path, overlap_bound=0.25, balance_tol=0.01)


# ----------------------------------------------------------------- long runs
@pytest.mark.slow
def test_one_million_steps(tmp_path: Path) -> None:
    """10 disks, 10^6 steps (140 time units): bounded energy, no drift between the two
    halves beyond their fluctuations, balance within 2 % (measured 6e-4)."""
    steps = 1_000_000
    dt = math.pi / math.sqrt(2 * Y) / 50
    scene = _scene("long", box={"L": 5.0}, disks={"C": 0.3}, contact={"gamma": 2.0}, drive={"a": 5.0},
                   run={"t_measure": steps * dt, "thermo_every": 1000, "dt": "tc/50"})
    df, _ = _run_healthy(scene, tmp_path, overlap_bound=0.3, balance_tol=0.02)
    assert int(df["step"].iloc[-1]) == steps
    steady = df[df["time"] > 10.0]["E"].to_numpy()
    half = len(steady) // 2
    first, second = mean_with_error(steady[:half]), mean_with_error(steady[half:])
    assert steady.max() < 3 * steady.mean()
    assert abs(first.mean - second.mean) < 4 * math.hypot(first.err, second.err)


@pytest.mark.slow
@pytest.mark.mpi
def test_same_state_point_on_one_and_two_ranks(tmp_path: Path) -> None:
    """L = 15, C = 0.45, a = 5, gamma = 2 on 1 and 2 MPI ranks. The two runs agree step for
    step until roundoff, amplified by the collisions, separates them (observed after ~8
    time units); after the transient (E still grows until t ~ 8, hence t_equil = 10) their
    E and <|M|> agree within 3 combined standard errors."""
    scene = _scene("ranks", box={"L": 15.0}, disks={"C": 0.45, "seed": 11}, contact={"gamma": 2.0},
                   drive={"a": 5.0}, run={"t_equil": 10.0, "t_measure": 20.0, "sample_every": 10})
    summaries, tables = [], []
    for ranks in (1, 2):
        df, summary = _run_healthy(scene, tmp_path / f"np{ranks}", overlap_bound=0.3, balance_tol=None,
                                   np_ranks=ranks)
        summaries.append(summary)
        tables.append(df)
    first = tables[0]["E"].to_numpy()[:20]
    assert np.array_equal(first, tables[1]["E"].to_numpy()[:20]), "1 and 2 ranks differ from the start"
    one, two = summaries
    for q in ("E", "abs_M"):
        assert abs(one[q] - two[q]) < 3 * math.hypot(one[f"{q}_err"], two[f"{q}_err"]), q


# ------------------------------------------------------------- pre-run guards
def _pair(**run: Any) -> dict[str, Any]:
    return {"name": "pair", "box": {"L": 10.0},
            "disks": {"positions": [[4.0, 5.0], [6.0, 5.0]], "velocities": [[1.0, 0.0], [-1.0, 0.0]]},
            "run": run}


def test_dt_above_tc_over_5_is_refused_with_the_number_and_the_fix() -> None:
    with pytest.raises(SceneError, match=r"run\.dt = 'tc/4'.*above tc/5 = 0\.001405.*smaller dt"):
        scene_from_dict(_pair(dt="tc/4"))
    scene_from_dict(_pair(dt="tc/4", allow_large_dt=True))


def test_unresolved_damping_time_is_refused() -> None:
    data = _pair(dt="tc/10")
    data["contact"] = {"gamma": 400.0}
    with pytest.raises(SceneError, match=r"2\*gamma(_[ns])?\*dt = 0\.562 exceeds 0\.5.*use dt <= 0\.000625"):
        scene_from_dict(data)


def test_overdamped_contacts_are_refused() -> None:
    data = _pair()
    data["contact"] = {"gamma": GAMMA_CRIT}
    with pytest.raises(SceneError, match=r"critical damping sqrt\(2Y\) = 447\.2.*raise Y"):
        scene_from_dict(data)


@pytest.mark.parametrize(("positions", "what"), [
    ([[4.0, 5.0], [4.9, 5.0]], "overlaps disk 0"),
    ([[0.4, 5.0], [6.0, 5.0]], "overlaps a wall"),
])
def test_initial_overlaps_are_refused(positions: list[list[float]], what: str) -> None:
    data = _pair()
    data["disks"]["positions"] = positions
    with pytest.raises(SceneError, match=what):
        scene_from_dict(data)


def test_initial_speed_too_fast_for_the_stiffness_is_refused() -> None:
    data = _pair()
    data["disks"]["velocities"] = [[150.0, 0.0], [-150.0, 0.0]]
    scene = scene_from_dict(data)
    # 300 / sqrt(2Y) = 0.67 = 1.34 R > 0.5 R; Y needed = 2 (150 / 0.25)^2 = 7.2e5
    with pytest.raises(SceneError, match=r"overlap 1\.34 R.*raise Y to at least 7\.2e\+05"):
        preflight(scene)


def test_gear3_damping_bound_is_checked_before_the_run() -> None:
    """gear3 near critical damping at dt = tc/30: 2 gamma dt = 0.19 is fine for Verlet
    (bound 0.5) but beyond gear3's 0.12 (a dense packing then blows up its energy balance)."""
    data = _pair(dt="tc/30", integrator="gear3")
    data["contact"] = {"gamma": 0.95 * GAMMA_CRIT}
    with pytest.raises(SceneError, match=r"2\*gamma\*dt = 0\.199 exceeds 0\.12.*use dt <= 0\.0001412"):
        scene_from_dict(data)
    data["run"]["integrator"] = "verlet"
    preflight(scene_from_dict(data))


# ------------------------------------------------------------ during-run guards
def test_lost_disk_is_reported_with_its_step(tmp_path: Path) -> None:
    data = _pair(t_equil=0.0, t_measure=0.05)
    data["disks"]["velocities"] = [[-1.0e4, 0.0], [0.0, 0.0]]
    data["disks"]["positions"] = [[0.6, 5.0], [6.0, 5.0]]
    scene = scene_from_dict(data)
    # selfprop run refuses this before LAMMPS starts; the deck run by hand shows the guard
    with pytest.raises(SceneError, match=r"overlap 89\.4 R"):
        run_scene(scene, tmp_path)
    write_deck(scene, tmp_path)
    with pytest.raises(RunError) as info:
        run_lmp(tmp_path)
    err = tripped(info.value, tmp_path)
    assert err is not None and err.cause == "disk left the box" and err.step == 10
    assert "1 of 2 disks left" in str(err) and str(tmp_path) in str(err)


def test_non_finite_energy_is_reported_with_its_step(tmp_path: Path) -> None:
    scene = scene_from_dict(_pair(t_equil=0.0, t_measure=0.05))
    write_deck(scene, tmp_path)

    def poison(lmp: Any) -> None:
        lmp.numpy.extract_atom("v")[0, 0] = np.nan

    with pytest.raises(RunError) as info:
        run_inprocess(tmp_path, callback=poison)
    err = tripped(info.value, tmp_path)
    assert err is not None and err.cause == "non-finite energy" and err.step == scene.run.sample_every
    assert "log.lammps" in str(err)


def test_lammps_native_failures_are_classified(tmp_path: Path) -> None:
    lost = tripped(RunError("LAMMPS failed: ERROR: Lost atoms: original 40 current 39 (src/thermo.cpp:1)"))
    assert lost is not None and lost.cause == "disk left the box" and "1 of 40" in str(lost)
    nan = tripped(RunError("ERROR: Non-numeric atom coords - simulation unstable (src/domain.cpp:1)"))
    assert nan is not None and nan.cause == "non-finite energy"
    assert tripped(RunError("ERROR: Unknown fix style foo")) is None
