"""The four drivers of the drive F = m a v/|v| -- fix selfprop, fix propel/self velocity
(F = m a), fix addforce with atom-style variables, and a Python fix external callback --
give the same physics.

The mass is 1.7 and a = 2 on purpose: with m = a = 1 every driver multiplies by one
and a wrong mass factor (propel/self takes a force, not an acceleration) would pass.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from simhelpers import read_dump, run_scene_dict

from selfprop.layout import DUMP_NAME
from selfprop.scene import DRIVERS, resolve_dt, scene_from_dict

SMALL = {
    "box": {"L": 7.0, "walls": "dissipative"},
    "disks": {"N": 20, "m": 1.7, "seed": 3},
    "contact": {"gamma": 2.0},
    "drive": {"a": 2.0},
    "run": {"t_equil": 0.0, "t_measure": 0.3, "thermo_every": 50, "sample_every": 10},
}


def with_driver(data: dict[str, Any], driver: str) -> dict[str, Any]:
    return {**data, "drive": {**data["drive"], "driver": driver}}


def test_drivers_follow_the_same_trajectory_at_short_times(tmp_path: Path) -> None:
    """0.3 time units (2100 steps, a few collisions): the same positions from all four.
    They differ only in rounding order of m a v/|v| (1e-16), which the few collisions of
    this run amplify far less than to 1e-9 of L; a wrong factor would move disks by ~0.1."""
    n_steps = round(0.3 / resolve_dt(scene_from_dict(SMALL)))
    final = {}
    for driver in DRIVERS:
        data = with_driver(SMALL, driver)
        data["output"] = {"dump_every": n_steps, "dump_fields": ["id", "x", "y", "z", "vx", "vy", "vz"]}
        run = run_scene_dict(data, tmp_path / driver)
        steps, c = read_dump(run.directory / DUMP_NAME)
        assert steps[-1] == n_steps
        final[driver] = np.stack([c["x"][-1], c["y"][-1], c["vx"][-1], c["vy"][-1]], axis=-1)
        assert run.thermo["n_contacts"].sum() + run.thermo["n_wall_contacts"].sum() > 0
    # the drive did work: speeds grew from the initial 1 (a t = 0.6 without collisions)
    assert np.hypot(final["selfprop"][:, 2], final["selfprop"][:, 3]).mean() > 1.2
    for driver in DRIVERS[1:]:
        np.testing.assert_allclose(final[driver][:, :2], final["selfprop"][:, :2], rtol=0, atol=1e-9 * 7.0,
                                   err_msg=driver)
        np.testing.assert_allclose(final[driver][:, 2:], final["selfprop"][:, 2:], rtol=0, atol=1e-9,
                                   err_msg=driver)


GAS = {
    "box": {"L": 15.0, "walls": "dissipative"},
    "disks": {"C": 0.45, "m": 1.7, "seed": 7},
    "contact": {"gamma": 2.0},
    "drive": {"a": 2.0},
    "run": {"t_equil": 5.0, "t_measure": 40.0},
}


@pytest.mark.slow
def test_drivers_agree_on_steady_state_energy(tmp_path: Path) -> None:
    """Steady-state E of the examples/gas.toml-like gas (129 disks, L = 15, C = 0.45) from
    each driver (seed 7) against the distribution of fix selfprop's runs over six seeds,
    within 3 run-to-run standard deviations. Each driver's own power tally balances the
    dissipation to 2 %.

    Why the seeds: a run's E_err (integrated autocorrelation time) misses the slow
    fluctuations of this gas. Over ten seeds E scatters by 32 from run to run while the
    runs' E_err have a median of 13 (docs/benchmarks.md). addforce (rounding in its
    atom-style variables) follows a trajectory of its own after a few thousand steps, so
    its E is one more sample of that distribution, and a per-run E_err would judge it
    unfairly. The other drivers follow selfprop's trajectory."""
    ensemble = {}
    for seed in range(2, 8):  # GAS's seed 7 among them
        data = {**GAS, "disks": {**GAS["disks"], "seed": seed}}
        ensemble[seed] = run_scene_dict(data, tmp_path / f"selfprop-seed{seed}").summary
    energies = np.array([s["E"] for s in ensemble.values()])
    spread = float(energies.std(ddof=1))
    # a driven, dissipative gas scatters, but by a few per cent at most
    assert 1e-3 * energies.mean() < spread < 0.05 * energies.mean()
    summaries = {"selfprop": ensemble[GAS["disks"]["seed"]]}
    for driver in DRIVERS[1:]:
        summaries[driver] = run_scene_dict(with_driver(GAS, driver), tmp_path / driver).summary
    assert summaries["selfprop"]["abs_order"] < 0.3  # disordered gas
    for driver, s in summaries.items():
        assert abs(s["balance_residual"]) < 0.02, driver
        bound = 3 * spread * math.sqrt(1 + 1 / len(energies))
        assert abs(s["E"] - energies.mean()) <= bound, (driver, s["E"], energies.mean(), spread)
        # a sound error bar: a few per cent of E, not zero and not everything
        assert 1e-4 * s["E"] < s["E_err"] < 0.05 * s["E"], driver
