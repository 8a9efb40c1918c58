"""workflows/studies/explore_drives.py: hand-made sweep tables into the drives.json records, and the
example sweep files it reads the output of."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from selfprop.analysis.phase import VORTEX_THRESHOLD
from selfprop.workflows.chain import build_chains
from selfprop.workflows.spec import load_sweep
from selfprop.workflows.studies.explore_drives import drive_records, drives_result, write_drives

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
LO, HI, W = 0.05, 0.7, 0.4
GAMMAS = np.arange(1.0, 12.0, 1.0)


def crossing(mid: float) -> float:
    """Where LO + (HI - LO) / (1 + exp(-(g - mid) / W)) crosses the phase threshold."""
    return mid + W * math.log((VORTEX_THRESHOLD - LO) / (HI - VORTEX_THRESHOLD))


def _chain(column: str, value: float, seed: int, up_mid: float | None, down_mid: float,
           unsteady: int = 0) -> list[dict[str, object]]:
    """One chain's rows: |order| a logistic in gamma on each leg (up_mid None: no vortex on
    the way up); the first ``unsteady`` up steps' windows fail the sampling check."""
    rows: list[dict[str, object]] = []
    for direction, gs, mid in (("up", GAMMAS, up_mid), ("down", GAMMAS[-2::-1], down_mid)):
        for i, g in enumerate(gs):
            o = LO if mid is None else LO + (HI - LO) / (1.0 + math.exp(-(g - mid) / W))
            bad = direction == "up" and i < unsteady
            rows.append({"chain": f"{value}-{seed}", column: value, "grid_seed": seed, "L": 15.0, "C": 0.45,
                         "a": 5.0, "Y": 1e5, "gamma": g, "direction": direction, "order": -o, "order_err": 0.01,
                         "steady": not bad, "failed": ["sampling:order"] if bad else []})
    return rows


def _table(column: str, mids: dict[float, list[tuple[float | None, float]]], unsteady: int = 0) -> pd.DataFrame:
    rows = []
    for value, per_seed in mids.items():
        for seed, (up, down) in enumerate(per_seed, start=1):
            rows += _chain(column, value, seed, up, down, unsteady)
    return pd.DataFrame(rows)


NOISE = {0.0: [(5.0, 3.0), (5.5, 3.2), (6.0, 3.4)], 0.03: [(7.0, 4.0), (7.5, 4.0), (None, 4.6)]}
DENSITY = {0.7: [(6.0, 3.0), (6.5, 3.5), (7.0, 4.0)]}


def test_records_are_the_seed_means_and_bounds() -> None:
    recs = drive_records(_table("grid_noise", NOISE, unsteady=2), "grid_noise")
    assert [(r["value"], r["direction"]) for r in recs] == [(0.0, "up"), (0.0, "down"), (0.03, "up"),
                                                           (0.03, "down")]
    up0, down0, up3, down3 = recs
    want = [crossing(m) for m, _ in NOISE[0.0]]
    assert up0["found"] and up0["n_seeds"] == 3
    assert up0["gamma_c"] == pytest.approx(np.mean(want), abs=0.05)
    assert up0["gamma_c_seed_err"] == pytest.approx(np.std(want, ddof=1) / math.sqrt(3), rel=0.1)
    # the way down the vortex lives on below the up leg's gamma_c (the hysteresis)
    assert down0["gamma_c"] == pytest.approx(np.mean([crossing(d) for _, d in NOISE[0.0]]), abs=0.05)
    assert down0["gamma_c"] < up0["gamma_c"]
    # one seed never formed a vortex on the way up: the ensemble is a bound at the range's top
    assert not up3["found"] and up3["bound"] == "above" and up3["gamma_c"] == 11.0
    assert up3["n_found"] == 2 and up3["gamma_c_found_mean"] == pytest.approx(
        np.mean([crossing(7.0), crossing(7.5)]), abs=0.05)
    # nor had it a vortex to lose on the way down: a bound again, from the two others' crossings
    assert not down3["found"] and down3["n_found"] == 2
    # every up leg: 3 chains x 11 steps, 2 windows of each not steady (sampling), left out of the fit
    assert (up0["n_steps"], up0["n_steady"], up0["failed_checks"]) == (33, 27, {"sampling": 6})
    assert up0["n_excluded"] == 6 and up0["steady_only"]


def test_result_takes_the_density_reference_from_the_noise_sweep(tmp_path: Path) -> None:
    noise, density = _table("grid_noise", NOISE), _table("grid_density_c_star", DENSITY)
    res = drives_result(noise, density)
    assert [(r["value"], r["direction"]) for r in res["density"]] == [(0.0, "up"), (0.0, "down"), (0.7, "up"),
                                                                     (0.7, "down")]
    off_up = res["density"][0]
    assert off_up["gamma_c"] == res["noise"][0]["gamma_c"]
    assert res["density"][2]["gamma_c"] == pytest.approx(np.mean([crossing(m) for m, _ in DENSITY[0.7]]), abs=0.05)
    assert res["windows"]["n_steps"] == len(noise) + len(density)
    up = next(d for d in res["shifts"]["density"] if d["direction"] == "up")
    assert up["value"] == 0.7 and up["shift"] == pytest.approx(crossing(6.5) - crossing(5.5), abs=0.05)
    assert up["z"] == pytest.approx(up["shift"] / up["shift_err"])
    # both legs at D_r = 0.03 are bounds: no shift is computed from them
    assert res["shifts"]["noise"] == []
    write_drives(tmp_path, noise, density)
    data = json.loads((tmp_path / "drives.json").read_text())
    assert data["noise"][2]["bound"] == "above"
    assert (tmp_path / "drives.png").stat().st_size > 0
    md = (tmp_path / "drives.md").read_text()
    assert "| 0.03 | up | > 11 (bound; 2 found: " in md and "| off | up |" in md


@pytest.mark.parametrize("name, axis, values", [("noise-gamma-c.toml", "drive.noise", [0.0, 0.01, 0.03]),
                                                ("density-gamma-c.toml", "drive.density_c_star", [0.7])])
def test_example_sweeps_load_and_validate(name: str, axis: str, values: list[float], tmp_path: Path) -> None:
    spec = load_sweep(EXAMPLES / name)
    chains = build_chains(spec, tmp_path)
    assert sorted({c.point[axis] for c in chains}) == values
    assert sorted({c.point["disks.seed"] for c in chains}) == [1, 2, 3]
    s = chains[0].steps[0].scene
    assert (s.box.lx, s.drive.a, s.run.t_equil, s.run.t_measure) == (15.0, 5.0, 10.0, 20.0)
    assert s.C == pytest.approx(0.45, abs=0.01)
    assert [st.value for st in chains[0].steps if st.direction == "up"] == [1.0, 3.0, 5.0, 7.0, 9.0, 11.0]


def test_shift_result_per_packing_fraction(tmp_path: Path) -> None:
    """Two packing fractions, each with its own D_r = 0 reference: the shift at each C is
    its own seeds' mean gamma_c minus that C's reference; where no seed forms the vortex
    the legs are bounds and give no shift; the table and figure are written."""
    from selfprop.workflows.studies.explore_drives import shift_result, shift_table, write_drives

    low = _table("grid_noise", {0.0: [(8.0, 6.0), (8.5, 6.0), (9.0, 6.0)], 0.01: [(None, 7.0)] * 3})
    high = _table("grid_noise", {0.0: [(4.0, 3.0), (4.5, 3.0), (5.0, 3.0)],
                                 0.01: [(6.0, 3.0), (6.5, 3.0), (7.0, 3.0)]})
    res = shift_result({0.6: high, 0.3: low})
    assert [b["C"] for b in res["by_C"]] == [0.3, 0.6]
    low_up = [r for r in res["by_C"][0]["records"] if r["direction"] == "up"]
    assert low_up[0]["found"] and not low_up[1]["found"] and low_up[1]["bound"] == "above"
    # the down legs have no vortex to lose either: both are bounds, so no shift at C = 0.3
    assert res["by_C"][0]["shifts"] == []
    (up_shift,) = [d for d in res["by_C"][1]["shifts"] if d["direction"] == "up"]
    assert up_shift["shift"] == pytest.approx(2.0, abs=1e-6)
    assert "| 0.6 | 0.01 | up |" in shift_table(res)
    out = write_drives(tmp_path, high, _table("grid_density_c_star", DENSITY), shift={0.3: low, 0.6: high},
                       formats=(".png",))
    assert "noise_shift" in json.loads((tmp_path / "drives.json").read_text())
    assert (tmp_path / "noise-shift.png").stat().st_size > 0 and len(out["figures"]) == 2
