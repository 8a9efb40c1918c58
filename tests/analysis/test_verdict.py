"""The verdict on a measured window (analysis/verdict.py): drift, sampling and energy balance,
on synthetic series whose answer is known, on a foreign table whose column decays, and on the
run of issue 13 that never got steady. The rates are those of docs/measurement.md; each
tolerance is three binomial standard deviations of the number of trials."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.signal import lfilter

from selfprop.analysis.phase import state_equation, steady_selection
from selfprop.analysis.verdict import (
    DRIFT_MIN_TIMES,
    MIN_AUTOCORR_TIMES,
    drift_threshold,
    drift_warning,
    judge,
    judge_table,
    needs_more,
    steady_flags,
)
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


def at_most(rate: float, trials: int) -> float:
    """The count a rate of ``rate`` stays under in ``trials`` trials, three binomial sd above."""
    return rate * trials + 3 * math.sqrt(trials * rate * (1 - rate))


def test_a_long_stationary_window_is_steady() -> None:
    w = closed_window(40_000, seed=1)  # 8000 tau of E
    v = judge(w["time"], series_of(w))
    assert v.steady is True, v.warnings
    assert v.warnings == () and v.failed == () and v.too_short == ()
    assert set(v.judged) == {"E", "P_in", "P_diss", "M", "order"} and v.err_factor == 1.0


def test_a_drifting_energy_is_named_with_its_thirds() -> None:
    w = closed_window(20_000, seed=2)
    w["E"] = w["E"] + np.linspace(0.0, 60.0, w["E"].size)  # +60 over the window: 3 sd of E
    v = judge(w["time"], {"E": w["E"], "order": w["order"]})
    assert v.steady is False and v.failed == ("drift:E",)
    text = v.warnings[0]
    assert text.startswith("E drifts: first third 20")
    # the thirds' means differ by 2/3 of the ramp (40); the trend does not widen their errors
    first, last = (float(x.split(" +- ")[0]) for x in text.split("third ")[1:])
    assert last - first == pytest.approx(40.0, abs=5.0)
    sigma = float(text.split("(")[1].split(" sigma")[0])
    assert sigma > 4 * drift_threshold(20_000, 5.0)


def test_a_short_stationary_window_is_too_short_never_drifting() -> None:
    x = ar1(20.0, 200, seed=3)  # 10 autocorrelation times
    v = judge(np.arange(x.size), {"order": x})
    assert v.steady is None and v.failed == ()
    assert "sampling:order" in v.too_short and v.note.startswith("too short")
    assert "autocorrelation times of order" in v.warnings[-1] and "times longer" in v.warnings[-1]
    assert v.autocorr_times < MIN_AUTOCORR_TIMES and v.err_factor > 1.0
    # shorter still: the drift test itself declines (a slow fluctuation looks like a drift)
    y = ar1(40.0, 120, seed=4)
    vy = judge(np.arange(y.size), {"x": y})
    if "drift" in vy.too_short:
        assert vy.steady is None and not vy.failed
    assert judge(np.arange(20), {"x": ar1(2.0, 20, seed=5)}).steady is None  # under MIN_SAMPLES


@pytest.mark.parametrize("tau,times,trials", [(10.0, 5, 400), (10.0, 20, 400), (30.0, 100, 150)])
def test_stationary_ar1_windows_rarely_drift(tau: float, times: int, trials: int) -> None:
    """At most 5 % false alarms per observable from 5 autocorrelation times up
    (docs/measurement.md measures 0-5.1 % at 5, at most 1.4 % from 10)."""
    n = round(times * tau)
    alarms = sum(drift_warning("x", ar1(tau, n, seed=1000 * times + s)) is not None for s in range(trials))
    assert alarms <= at_most(0.05, trials)


def test_a_series_with_two_time_scales_rarely_drifts() -> None:
    """White noise carrying 70 % of the variance and a slow AR(1) the rest (the gas's kinetic
    energy): at 100 tau (30 of the slow mode) the false alarms stay under 5 % (measured 1 %)."""
    rng = np.random.default_rng(7)
    slow = ar1((10.0 - 0.35) / 0.3, 1000 * 200, seed=8).reshape(200, 1000)
    x = math.sqrt(0.7) * rng.standard_normal((200, 1000)) + math.sqrt(0.3) * slow
    alarms = sum(drift_warning("x", s) is not None for s in x)
    assert alarms <= at_most(0.05, 200)


@pytest.mark.parametrize("times,drift,power", [(5, 20, 0.45), (100, 15, 0.55), (100, 20, 0.8)])
def test_the_drift_test_sees_a_steady_drift(times: int, drift: float, power: float) -> None:
    """A linear drift of ``drift`` standard errors of the window's mean from start to end
    is seen on at least ``power`` of the windows (measured: 0.82, 0.62, 0.90)."""
    tau, trials = 10.0, 200
    n = round(times * tau)
    phi = (2 * tau - 1) / (2 * tau + 1)
    k = np.arange(1, n)
    se = math.sqrt(1 / n * (1 + 2 * np.sum((1 - k / n) * phi**k)))
    ramp = drift * se * (np.arange(n) / (n - 1) - 0.5)
    seen = sum(drift_warning("x", ar1(tau, n, seed=77 + s) + ramp) is not None for s in range(trials))
    assert seen >= power * trials - 3 * math.sqrt(trials * power * (1 - power))


@pytest.mark.parametrize("times", [20, 100])
def test_calibrated_error_bars_have_unit_pulls(times: int) -> None:
    """rms of (mean - truth) / err in 0.8-1.25 from 20 autocorrelation times up."""
    from selfprop.analysis.stats import mean_with_error

    tau = 10.0
    n = round(times * tau)
    pulls = [(e.mean / e.err) for e in (mean_with_error(ar1(tau, n, seed=500 + s)) for s in range(400))]
    assert 0.8 <= math.sqrt(float(np.mean(np.square(pulls)))) <= 1.25


def test_nothing_judged_is_null_with_a_reason() -> None:
    t = np.arange(100.0)
    v = judge(t, {})
    assert v.steady is None and v.note == "nothing judged: no series given" and v.warnings == (v.note,)
    u = judge(t, {"P_in": np.zeros(100)})  # an undriven run's injected power: exact, nothing to judge
    assert u.steady is None and u.note.startswith("nothing judged") and u.judged == ()
    assert judge_table(pd.DataFrame({"time": t, "foo": np.arange(100.0)})).steady is None


def test_the_balance_of_an_exactly_closed_window_holds_and_a_leak_does_not() -> None:
    w = closed_window(40_000, seed=4)
    assert "balance" not in judge(w["time"], series_of(w)).failed
    leak = {**series_of(w), "P_diss": w["P_diss"] * 0.97}  # 3 % of the dissipation not tallied
    v = judge(w["time"], leak)
    assert v.failed == ("balance",) and v.steady is False
    resid = float(v.warnings[0].split("dE/dt = ")[1].split(" ")[0])
    assert resid == pytest.approx(0.03 * 300.0, rel=0.05)


def test_judge_table_reads_every_averaged_column() -> None:
    w = closed_window(40_000, seed=5)
    df = pd.DataFrame({"time": w["time"], "E": w["E"], "M": w["M"], "order": w["order"],
                       "P_in_avg": w["P_in"], "P_diss_avg": w["P_diss"] * 0.9,
                       "KE": w["E"] - 50.0, "n_contacts": 9.0 + ar1(0.5, 40_000, seed=9)})
    v = judge_table(df)
    assert v.failed == ("balance",)
    assert {"KE", "n_contacts", "abs_M", "abs_order"} <= set(v.judged)
    short = judge_table(df.iloc[:8])
    assert short.steady is None and short.too_short == ("sampling",) and short.failed == ()


def test_a_foreign_table_whose_column_decays_is_not_steady(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A cooling granular gas, written by hand: no drive, its kinetic energy falls 4-fold in
    the window. Given as KE with --column, it is judged (it was not: issue 23)."""
    rng = np.random.default_rng(11)
    t = np.arange(2000) * 0.05
    ke = 1000.0 / (1.0 + t / 33.0) ** 2 * (1 + 0.02 * rng.standard_normal(t.size))
    pd.DataFrame({"Step": np.arange(2000) * 100, "Time": t, "KinEng": ke}).to_csv(tmp_path / "cooling.csv",
                                                                              index=False)
    assert main(["analyze", str(tmp_path / "cooling.csv"), "-o", str(tmp_path / "out"), "--column", "KE=KinEng"]) == 0
    row = pd.read_parquet(tmp_path / "out" / "summary.parquet").iloc[0]
    assert ke[-1] < ke[0] / 3.5
    assert row["steady"] is False or row["steady"] == False  # noqa: E712 (numpy bool)
    assert "drift:KE" in list(row["failed"]) and "KE" in list(row["judged"])
    assert "KE drifts" in capsys.readouterr().err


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
    window (E from about 650 to 840); the window also holds too few autocorrelation times."""
    scene = tmp_path / "short.toml"
    scene.write_text(REPRO)
    assert main(["run", str(scene), "-o", str(tmp_path / "run")]) == 0
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["steady"] is False
    assert "drift:E" in s["failed"] and "balance" not in s["failed"]
    drift = next(w for w in s["warnings"] if w.startswith("E drifts"))
    first, last = (float(x.split(" +- ")[0]) for x in drift.split("third ")[1:])
    assert last - first > 100.0
    err = capsys.readouterr().err
    assert "selfprop: warning: E drifts: first third" in err and "steady = false" in err


def test_needs_more_says_how_much_longer() -> None:
    tau = 10.0
    long = ar1(tau, 4000, seed=21)
    assert needs_more(np.arange(4000) * 0.1, {"x": long})[:2] == (True, 0.0)
    short = ar1(2 * tau, 100, seed=22)
    enough, extra, why = needs_more(np.arange(100) * 0.1, {"x": short})
    # 5 true tau; a calibrated error needs 25: about 4 times as long again (tau_hat reads low)
    assert not enough and 0.5 * 9.9 < extra < 20 * 9.9 and why.startswith("too short")
    drifting = long + np.linspace(0.0, 3.0, 4000)
    enough, extra, why = needs_more(np.arange(4000) * 0.1, {"x": drifting})
    assert not enough and extra == pytest.approx(399.9) and "transient" in why
    assert math.isnan(needs_more(np.arange(100.0), {})[1])
    assert DRIFT_MIN_TIMES < MIN_AUTOCORR_TIMES


def test_fits_use_steady_windows_and_say_what_they_left_out() -> None:
    C = np.array([0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.65])
    En = 2.0 * (1 / C - 1 / 0.85)
    En[-2] *= 3.0  # a window still heating up, not steady
    t = pd.DataFrame({"C": C, "En": En, "En_err": 0.01 * En, "a": 1.0, "phase": "disordered",
                      "steady": [True] * 5 + [False, None],
                      "failed": [[]] * 5 + [["drift:E"], []], "too_short": [[]] * 5 + [["sampling:E"]] * 2})
    fit = state_equation(t)
    assert fit.C0 == pytest.approx(0.85, rel=1e-9) and fit.n_runs == 5
    assert fit.n_excluded == 2 and fit.steady_only
    assert fit.excluded == "2 of 7 windows not steady (sampling:E 2, drift:E 1)"
    assert list(steady_flags(t["steady"])) == [True] * 5 + [False, False]
    # too few steady rows: every row is used, and the fit says so
    sel = steady_selection(t.assign(steady=[True] + [False] * 6, failed=[[]] + [["sampling:E"]] * 6), 3)
    assert not sel.steady_only and len(sel.rows) == 7 and "every window used" in sel.excluded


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


@pytest.mark.parametrize("example,phase", [("gas", "disordered"), ("vortex-snapshot", "vortex")])
def test_the_readme_examples_as_written_get_their_phases(example: str, phase: str, tmp_path: Path) -> None:
    """examples/gas.toml and examples/vortex-snapshot.toml as written: the data decide their
    phases (the vortex's <order> = -0.815 +- 0.002 printed 'undetermined' before), and,
    measured until steady, their windows earn calibrated error bars (issue 23, item 5)."""
    scene = Path(__file__).resolve().parents[2] / "examples" / f"{example}.toml"
    assert main(["run", str(scene), "-o", str(tmp_path / example)]) == 0
    s = json.loads((tmp_path / example / "summary.json").read_text())
    assert s["phase"] == phase and s["steady"] is True and s["failed"] == [] and s["err_factor"] == 1
    assert s["measured"]["stopped"] == "steady" and s["measured"]["extensions"] >= 1
