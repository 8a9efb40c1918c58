"""The primitives of adaptive measurement and the phase rule on any window, against the
references the statistics follow: pymbar's timeseries (statistical inefficiency, equilibration
detection) and emcee's autocorrelation time, on synthetic series of known answer."""

from __future__ import annotations

import logging
import math

import numpy as np
import pandas as pd
import pytest
from scipy.signal import lfilter

from selfprop.analysis.stats import Estimate, autocorr_times, integrated_autocorr_time, mean_with_error
from selfprop.analysis.steady import ORDER_THRESHOLD, classify_phase, decide_phase, transient_end
from selfprop.analysis.summary import window_averages


@pytest.fixture(autouse=True)
def _quiet_pymbar() -> None:
    # pymbar logs a banner about JAX on import; nothing else here logs
    logging.getLogger("pymbar").setLevel(logging.ERROR)


def ar1(phi: float, n: int, seed: int) -> np.ndarray:
    e = np.random.default_rng(seed).standard_normal(n)
    e[0] /= math.sqrt(1 - phi * phi)
    return lfilter([1.0], [1.0, -phi], e)


@pytest.mark.parametrize("phi", [0.0, 0.5, 0.9, 0.98])
def test_tau_is_pymbars_statistical_inefficiency_over_two(phi: float) -> None:
    from pymbar import timeseries

    x = ar1(phi, 5000, seed=int(phi * 100))
    assert autocorr_times(x)[0] == pytest.approx(timeseries.statistical_inefficiency(x, mintime=3) / 2, rel=1e-9)


def test_sokals_window_at_c_10_is_emceess_integrated_time() -> None:
    import emcee

    x = ar1(0.9, 20_000, seed=3)
    # emcee's tau is 1 + 2 sum rho = 2 tau_sokal, and its window M >= c tau_emcee
    assert emcee.autocorr.integrated_time(x, c=5, quiet=True)[0] == pytest.approx(
        2 * integrated_autocorr_time(x, c=10), rel=1e-9)


def test_tau_slow_finds_the_slow_mode_under_noise() -> None:
    """White noise with 70 % of the variance over an AR(1) of decay time 1 / (1 - phi) = 50:
    tau reads the diluted integral, tau_slow the slow mode."""
    rng = np.random.default_rng(4)
    phi = 0.98
    slow = ar1(phi, 200_000, seed=5) * math.sqrt(1 - phi * phi)
    x = math.sqrt(0.7) * rng.standard_normal(slow.size) + math.sqrt(0.3) * slow
    tau, tau_slow = autocorr_times(x)
    assert tau == pytest.approx(0.7 * 0.5 + 0.3 * (1 + phi) / (2 * (1 - phi)), rel=0.15)
    # the mean lag of the summed correlation: the slow mode's time, read high by the noisy
    # tail the sum keeps until it first turns negative
    assert 0.8 / (1 - phi) < tau_slow < 1.6 / (1 - phi) and tau_slow > 2.5 * tau
    w = autocorr_times(rng.standard_normal(20_000))
    assert w[0] < 0.6 and w[1] < 3.0  # white noise: no slow mode invented


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_transient_end_cuts_where_pymbar_does(seed: int) -> None:
    from pymbar import timeseries

    t = np.arange(3000) * 0.1
    y = ar1(0.9, 3000, seed=seed) + 20 * np.exp(-t / 20)
    ours = transient_end(t, {"E": y}, max_fraction=1.0, grid=100)
    t0 = timeseries.detect_equilibration(y, fast=False, nskip=30)[0]
    assert ours.index == int(t0)
    # what is left of the transient is below the noise of the relaxed part's mean
    rest = mean_with_error(y[ours.index:])
    assert 20 * float(np.mean(np.exp(-t[ours.index:] / 20))) < 2 * rest.err
    assert ours.ended and ours.series == "E" and ours.in_taus > 10


def test_transient_end_says_when_a_series_is_still_relaxing() -> None:
    t = np.arange(400) * 0.1
    y = ar1(0.9, 400, seed=7) + 20 * np.exp(-t / 50)  # decays over the whole series
    cut = transient_end(t, {"E": y, "order": ar1(0.5, 400, seed=8)})
    assert not cut.ended and "still relaxing" in cut.reason and cut.series == "E"
    flat = transient_end(np.arange(5.0), {"E": np.arange(5.0)})
    assert not flat.ended and "too few" in flat.reason


def est(mean: float, err: float, n: int = 2000, tau: float = 10.0) -> Estimate:
    return Estimate(mean, err, tau, n)


def test_the_readme_vortex_is_a_vortex() -> None:
    """examples/vortex-snapshot.toml: order = -0.815 +- 0.002, printed 'undetermined' before
    issue 23 as its window was not steady; the data decide it, short window or not."""
    assert ORDER_THRESHOLD == 0.25
    assert decide_phase(est(-0.815, 0.002)) == ("vortex", "")
    assert classify_phase(est(-0.815, 0.002), err_factor=4.0) == "vortex"
    assert decide_phase(est(0.02, 0.01), err_factor=2.0)[0] == "disordered"


def test_undetermined_only_where_the_data_cannot_tell_and_the_note_says_why() -> None:
    phase, note = decide_phase(est(0.26, 0.01))
    assert phase == "undetermined" and "within 2 errors of the threshold 0.25" in note
    phase, note = decide_phase(est(0.35, 0.03), err_factor=2.0)  # 3.3 sigma, but 1.7 once inflated
    assert phase == "undetermined" and "the window is short" in note
    assert decide_phase(est(0.6, 0.01, n=8, tau=2.0))[0] == "undetermined"
    # a drifting order parameter: its thirds decide
    assert decide_phase(est(-0.7, 0.01), thirds=(est(-0.66, 0.01), est(-0.74, 0.01)))[0] == "vortex"
    phase, note = decide_phase(est(-0.4, 0.01), thirds=(est(-0.05, 0.01), est(-0.75, 0.01)))
    assert phase == "undetermined" and "drifts from" in note


def test_a_short_window_gets_its_phase_and_says_it_is_too_short() -> None:
    """A vortex window of 5 autocorrelation times: steady = None, phase = vortex."""
    n = 300
    order = -0.8 + 0.01 * ar1(0.97, n, seed=9)
    df = pd.DataFrame({"time": np.arange(n) * 0.035, "order": order, "M": 3000 * order})
    out = window_averages(df)
    assert out["steady"] is None and out["phase"] == "vortex" and "phase_note" not in out
    assert out["err_factor"] > 1.0 and out["steady_note"].startswith("too short")
    gas = window_averages(df.assign(order=0.01 * ar1(0.97, n, seed=10)))
    assert gas["phase"] == "disordered"
