"""The calibration study (workflows/studies/calibration.py) on small inputs: its tables have
the rows and columns docs/measurement.md draws from, and its numbers are those of the
library's own estimators."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from selfprop.analysis.stats import CAL_R0, ERR_TIMES
from selfprop.workflows.studies import calibration as cal


def test_the_fitted_constant_is_the_codes() -> None:
    """A small fit lands near CAL_R0 (the full study's fit set it); the pulls it equalises
    are flat in R0 near the minimum, so 25 % is a tight check of the sign and the scale."""
    assert cal.fit_cal_r0(replicas_budget=1e5) == pytest.approx(CAL_R0, rel=0.25)


def test_synthetic_and_power_tables() -> None:
    syn = cal.synthetic_table(ratios=(5, 50), replicas_budget=4e4)
    assert set(syn["process"]) == set(cal.PROCESSES) and len(syn) == 2 * 5
    ar = syn[(syn["process"] == "AR(1)") & (syn["n_over_tau"] == 50)]
    assert ar["pull_rms"].between(0.8, 1.25).all()
    assert (ar["pull_rms_raw"] >= ar["pull_rms"] - 0.05).all()  # the calibration only widens
    short = syn[(syn["process"] == "AR(1)") & (syn["n_over_tau"] == 5)]
    assert (short["err_factor_mean"] > 1.5).all() and (short["steady_true"] < 0.3).all()
    power = cal.power_table(ratios=(100,), drifts=(20,), replicas=60)
    assert power.loc[0, "fires_D20"] > 0.6 and power.loc[0, "fires_D0"] < 0.1


def test_real_windows_on_a_long_stationary_series() -> None:
    rng = np.random.default_rng(1)
    phi = 0.9
    x = np.empty(60_000)
    x[0] = rng.standard_normal() / math.sqrt(1 - phi * phi)
    e = rng.standard_normal(x.size)
    for i in range(1, x.size):
        x[i] = phi * x[i - 1] + e[i]
    t = np.arange(x.size) * 0.035
    rows, verdicts = cal.real_windows(t, {"E": 100 + x, "order": 0.01 * x[::-1].copy()}, ratios=(30, 200))
    assert set(rows["series"]) == {"E", "order"} and set(rows["n_over_tau_sys"]) == {30, 200}
    assert rows["pull_rms"].between(0.6, 1.5).all()
    assert (verdicts.set_index("n_over_tau_sys").loc[200, "steady_true"] > 0.8)
    assert ERR_TIMES < 30 * 1.5


def test_markdown_tables_from_the_csvs(tmp_path: Path) -> None:
    pd.DataFrame([{"fitted_cal_r0": 36.0, "cal_r0_in_code": CAL_R0}]).to_csv(tmp_path / "cal_r0.csv", index=False)
    cal.synthetic_table(ratios=(20,), replicas_budget=2e4).to_csv(tmp_path / "synthetic.csv", index=False)
    cal.power_table(ratios=(20,), drifts=(10,), replicas=20).to_csv(tmp_path / "power.csv", index=False)
    t = np.arange(20_000) * 0.035
    x = np.sin(np.arange(20_000) / 7.0) + np.random.default_rng(2).standard_normal(20_000)
    rows, verdicts = cal.real_windows(t, {"E": x}, ratios=(20,))
    rows.assign(state="gas").to_csv(tmp_path / "real_windows.csv", index=False)
    verdicts.assign(state="gas").to_csv(tmp_path / "real_verdicts.csv", index=False)
    cal.seed_ratios([{"E": 1.0, "E_err": 0.1, "steady": None}, {"E": 1.2, "E_err": 0.1, "steady": True}],
                    ("E",)).assign(state="gas").to_csv(tmp_path / "seed_ratios.csv", index=False)
    text = cal.markdown(tmp_path)
    assert "| series | τ | n/τ |" in text and "| τ | n/τ | windows | D = 0 | D = 10 |" in text
    assert "| state | series | 20 τ |" in text and "| gas | E |" in text
    assert text.count("|---|") >= 6
