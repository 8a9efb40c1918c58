"""The verdict on a measured window (analysis/verdict.py): drift, sampling and energy balance,
on synthetic series whose answer is known and on the run of issue 13 that never got steady."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.signal import lfilter

from selfprop.analysis.phase import state_equation, steady_selection
from selfprop.analysis.verdict import DRIFT_Z, MIN_AUTOCORR_TIMES, judge, judge_table
from selfprop.cli import main


def ar1(tau: float, n: int, seed: int, sd: float = 1.0) -> np.ndarray:
    """A stationary AR(1) series of integrated autocorrelation time tau (in samples)."""
    phi = (2 * tau - 1) / (2 * tau + 1)
    e = np.random.default_rng(seed).standard_normal(n) * sd * math.sqrt(1 - phi * phi)
    e[0] = e[0] / math.sqrt(1 - phi * phi)
    return lfilter([1.0], [1.0, -phi], e)


def closed_window(n: int, seed: int, dt: float = 0.035) -> dict[str, np.ndarray]:
    """E fluctuating about 2000, and powers whose tallies close the balance exactly:
    over each interval, (P_in - P_diss) dt is the change of E."""
    t = dt * np.arange(n)
    E = 2000.0 + ar1(5.0, n, seed, sd=20.0)
    p_diss = 300.0 + ar1(2.0, n, seed + 1, sd=10.0)
    p_in = p_diss.copy()
    p_in[1:] += np.diff(E) / dt
    return {"time": t, "E": E, "P_in": p_in, "P_diss": p_diss,
            "M": ar1(3.0, n, seed + 2, sd=30.0), "order": ar1(3.0, n, seed + 3, sd=0.05)}


def series_of(w: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {k: v for k, v in w.items() if k != "time"}


def test_a_long_stationary_window_is_steady() -> None:
    w = closed_window(40_000, seed=1)  # 8000 tau of E
    v = judge(w["time"], series_of(w))
    assert v.steady, v.warnings
    assert v.warnings == () and v.failed == ()


def test_a_drifting_energy_is_named_with_its_thirds() -> None:
    w = closed_window(20_000, seed=2)
    w["E"] = w["E"] + np.linspace(0.0, 60.0, w["E"].size)  # +60 over the window: 3 sd of E
    v = judge(w["time"], {"E": w["E"], "order": w["order"]})
    # the trend also lengthens E's apparent autocorrelation time: sampling:E may fail too
    assert not v.steady and v.failed[0] == "drift:E" and not any(f.endswith(":order") for f in v.failed)
    text = v.warnings[0]
    assert text.startswith("E drifts: first third 20")
    # the thirds' means differ by 2/3 of the ramp (40), their errors are about 1.3 each
    first, last = (float(x.split(" +- ")[0]) for x in text.split("third ")[1:])
    assert last - first == pytest.approx(40.0, abs=5.0)
    sigma = float(text.split("(")[1].split(" sigma")[0])
    assert sigma > 4 * DRIFT_Z


def test_a_short_stationary_window_fails_on_sampling_only() -> None:
    x = ar1(20.0, 200, seed=3)  # 10 autocorrelation times: flagged in 98 % of such windows
    v = judge(np.arange(x.size), {"order": x})
    assert not v.steady and v.failed == ("sampling:order",)
    assert "order: the window holds" in v.warnings[0]
    times = float(v.warnings[0].split("holds ")[1].split(" ")[0])
    assert times < MIN_AUTOCORR_TIMES


def test_stationary_windows_at_the_sampling_threshold_rarely_drift() -> None:
    """The drift test's false alarms at the shortest window the sampling test passes."""
    tau = 10.0
    n = int(1.2 * MIN_AUTOCORR_TIMES * tau / 0.85)  # tau_hat is about 0.85 tau there
    alarms = sum("drift:x" in judge(np.arange(n), {"x": ar1(tau, n, seed=s)}).failed for s in range(300))
    assert alarms <= 6  # documented: about 0.3 % per observable (docs/measurement.md)


def test_the_balance_of_an_exactly_closed_window_holds_and_a_leak_does_not() -> None:
    w = closed_window(40_000, seed=4)
    assert "balance" not in judge(w["time"], series_of(w)).failed
    leak = {**series_of(w), "P_diss": w["P_diss"] * 0.97}  # 3 % of the dissipation not tallied
    v = judge(w["time"], leak)
    assert v.failed == ("balance",)
    resid = float(v.warnings[0].split("dE/dt = ")[1].split(" ")[0])
    assert resid == pytest.approx(0.03 * 300.0, rel=0.05)


def test_judge_table_reads_selfprop_columns() -> None:
    w = closed_window(40_000, seed=5)
    df = pd.DataFrame({"time": w["time"], "E": w["E"], "M": w["M"], "order": w["order"],
                       "P_in_avg": w["P_in"], "P_diss_avg": w["P_diss"] * 0.9})
    v = judge_table(df)
    assert v.failed == ("balance",)
    assert judge_table(df.iloc[:8]).failed == ("sampling",)


REPRO = """
name = "too_short"
[box]
L = 13.0
walls = "dissipative"
[disks]
N = 100
seed = 7
[contact]
Y = 1.0e5
gamma = 1.0
[drive]
a = 1.0
[run]
t_equil = 2.0
t_measure = 3.0
"""


def test_a_run_that_heats_up_through_its_window_is_not_steady(tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    """Issue 13's case: 100 disks in a box of side 13 start cold and heat up over the whole
    window (E from about 650 to 840); the window also holds about 9 autocorrelation times."""
    scene = tmp_path / "short.toml"
    scene.write_text(REPRO)
    assert main(["run", str(scene), "-o", str(tmp_path / "run")]) == 0
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["steady"] is False
    assert "drift:E" in s["failed"] and "sampling:E" in s["failed"] and "balance" not in s["failed"]
    drift = next(w for w in s["warnings"] if w.startswith("E drifts"))
    first, last = (float(x.split(" +- ")[0]) for x in drift.split("third ")[1:])
    assert last - first > 100.0
    err = capsys.readouterr().err
    assert "selfprop: warning: E drifts: first third" in err and "autocorrelation times" in err


def test_fits_use_steady_windows_and_say_what_they_left_out() -> None:
    C = np.array([0.2, 0.3, 0.4, 0.5, 0.6, 0.7])
    En = 2.0 * (1 / C - 1 / 0.85)
    En[-1] *= 3.0  # a window still heating up, not steady
    t = pd.DataFrame({"C": C, "En": En, "En_err": 0.01 * En, "a": 1.0, "phase": "disordered",
                      "steady": [True] * 5 + [False], "failed": [[]] * 5 + [["drift:E", "sampling:E"]]})
    fit = state_equation(t)
    assert fit.C0 == pytest.approx(0.85, rel=1e-9) and fit.n_runs == 5
    assert fit.n_excluded == 1 and fit.steady_only
    assert fit.excluded == "1 of 6 windows not steady (drift:E 1, sampling:E 1)"
    # too few steady rows: every row is used, and the fit says so
    sel = steady_selection(t.assign(steady=[True] + [False] * 5, failed=[[]] + [["sampling:E"]] * 5), 3)
    assert not sel.steady_only and len(sel.rows) == 6 and "every window used" in sel.excluded


def test_calibration_ratios_are_exact_on_handmade_summaries() -> None:
    from selfprop.workflows.studies.calibration import seed_ratios, sem_of_length

    runs = [{"E": e, "E_err": 1.0, "order": o, "order_err": 0.01} for e, o in ((10.0, 0.7), (12.0, -0.7), (14.0, 0.7))]
    t = seed_ratios(runs, ("E", "order"), fold_order=True).set_index("quantity")
    assert t.loc["E", "across_sd"] == pytest.approx(2.0) and t.loc["E", "ratio_within_over_across"] == 0.5
    assert t.loc["order", "across_sd"] == pytest.approx(0.0, abs=1e-12)  # folded: the sense is chance
    # the reference error of the thermo measurement is the exact AR(1) one on a long series
    tau, n = 5.0, 500
    phi = (2 * tau - 1) / (2 * tau + 1)
    k = np.arange(1, n)
    exact = math.sqrt(1 / n * (1 + 2 * np.sum((1 - k / n) * phi**k)))
    assert sem_of_length(ar1(tau, 400_000, seed=6), n) == pytest.approx(exact, rel=0.03)
