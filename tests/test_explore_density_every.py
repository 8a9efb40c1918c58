"""workflows/studies/explore_density_every.py: the density drive's observables against its update period."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pytest

from selfprop.workflows.studies import explore_density_every as ede

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def test_common_scene_is_the_example_file() -> None:
    with open(EXAMPLES / "drives-scene.toml", "rb") as fh:
        assert ede.COMMON_SCENE == tomllib.load(fh)


def test_table_shifts_from_the_first_period() -> None:
    energies = {(1, 1): 10.0, (1, 2): 12.0, (100, 1): 13.0, (100, 2): 15.0}
    rows = [{"phase": "gas", "every": k, "seed": s, "steady": s == 1, "E": e, "abs_M": 1.0, "abs_order": 0.1,
             "f_mean": 0.5} for (k, s), e in energies.items()]
    first, second = ede.table(rows)
    assert (first["every"], first["n"], first["n_steady"], first["E"], first["E_err"]) == (1, 2, 1, 11.0, 1.0)
    assert "E_shift_pct" not in first
    assert second["E_shift_pct"] == pytest.approx(100 * 3 / 11)
    assert second["E_shift_sigma"] == pytest.approx(3 / math.sqrt(2))
    assert "| gas | 100 | 1 of 2 | 14 ± 1 (+27.3 %, +2.1 σ)" in ede.markdown([first, second])


def test_runs_carry_the_mean_factor(tmp_path: Path) -> None:
    """Two periods, two seeds, a few time units: every run has its mean f, which the
    density drive holds below 1 (C* = 0.7 at C = 0.45 gives f of about 0.5)."""
    rows = ede.run_all(tmp_path, [1, 50], [1, 2], t_equil=0.5, t_measure=1.0)
    assert [(r["phase"], r["every"], r["seed"]) for r in rows] == [
        (p, k, s) for p in ede.PHASES for k in (1, 50) for s in (1, 2)]
    assert all(0.2 < r["f_mean"] < 0.9 and r["E"] > 0 for r in rows)
    assert (tmp_path / "gas-K50-s2" / "fmean.txt").is_file()
