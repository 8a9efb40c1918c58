"""Steady-state statistics on synthetic AR(1) series, whose variance of the mean is known exactly.

x_t = phi x_{t-1} + e_t, e_t ~ N(0, 1), started from the stationary law: var x = 1/(1 - phi^2),
rho(k) = phi^k, tau_int = (1 + phi) / (2 (1 - phi)), and the mean of n samples has
var = var_x / n * [1 + 2 sum_{k=1}^{n-1} (1 - k/n) phi^k].
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import lfilter

from selfprop.analysis.stats import (
    Estimate,
    blocking_error,
    error_uncertainty,
    integrated_autocorr_time,
    mean_with_error,
    mser_truncation,
)
from selfprop.analysis.steady import ORDER_THRESHOLD, classify_phase, measurement_start


def ar1(phi: float, n: int, replicas: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    e = rng.standard_normal((replicas, n))
    e[:, 0] /= math.sqrt(1 - phi * phi)  # stationary from the first sample
    return lfilter([1.0], [1.0, -phi], e, axis=1)


def true_sem(phi: float, n: int) -> float:
    k = np.arange(1, n)
    return math.sqrt(1 / (1 - phi * phi) / n * (1 + 2 * np.sum((1 - k / n) * phi**k)))


def tau_exact(phi: float) -> float:
    return (1 + phi) / (2 * (1 - phi))


def test_the_synthetic_series_has_the_stated_variance_of_the_mean() -> None:
    phi, n, reps = 0.9, 4000, 300
    x = ar1(phi, n, reps, seed=1)
    spread = float(x.mean(axis=1).std(ddof=1))
    assert spread == pytest.approx(true_sem(phi, n), rel=3 / math.sqrt(2 * (reps - 1)))


def test_white_noise_error_is_sigma_over_sqrt_n() -> None:
    x = ar1(0.0, 10_000, 1, seed=2)[0]
    est = mean_with_error(x)
    assert est.tau == pytest.approx(0.5, abs=0.1)
    assert est.err == pytest.approx(1 / math.sqrt(10_000), rel=3 * error_uncertainty(est.tau, est.n))


def test_integrated_autocorrelation_time_of_ar1() -> None:
    phi = 0.9
    x = ar1(phi, 200_000, 1, seed=3)[0]
    tau = integrated_autocorr_time(x)
    # Madras-Sokal: var(tau) = 2 (2 W + 1) tau^2 / n with W ~ 5 tau
    sigma = tau_exact(phi) * math.sqrt(2 * (2 * 5 * tau_exact(phi) + 1) / x.size)
    assert tau == pytest.approx(tau_exact(phi), abs=3 * sigma)


@pytest.mark.parametrize("phi,n", [(0.9, 4000), (0.5, 2000), (0.97, 12_000)])
def test_sokal_error_matches_the_true_standard_error(phi: float, n: int) -> None:
    reps = 150
    x = ar1(phi, n, reps, seed=int(phi * 100) + n)
    truth = true_sem(phi, n)
    ests = [mean_with_error(r) for r in x]
    errs = np.array([e.err for e in ests])
    stated = np.array([error_uncertainty(e.tau, e.n) for e in ests])
    # each error bar lies within its own stated uncertainty of the truth (4 sigma for 150 draws)
    assert np.all(np.abs(errs / truth - 1) < 4 * stated)
    # the stated uncertainty is the real scatter of the error bars, to 25 %
    assert float(np.std(errs / truth, ddof=1)) == pytest.approx(float(np.mean(stated)), rel=0.25)
    # and on average the error bar is right to within its bias (documented: < 3 %) and the noise
    noise = float(np.std(errs, ddof=1)) / math.sqrt(reps)
    assert abs(float(np.mean(errs)) - truth) < 0.03 * truth + 3 * noise
    # the means themselves scatter as the error bars say
    pulls = (np.array([e.mean for e in ests])) / errs
    assert float(np.std(pulls, ddof=1)) == pytest.approx(1.0, abs=0.2)


def test_blocking_error_within_its_own_uncertainty() -> None:
    phi, n, reps = 0.9, 4096, 150
    x = ar1(phi, n, reps, seed=7)
    truth = true_sem(phi, n)
    errs = np.array([blocking_error(r)[0] for r in x])
    rel_scatter = float(np.std(errs / truth, ddof=1))
    # documented: blocking is biased low (about 6 % here) but within its scatter (about 13 %)
    assert abs(float(np.mean(errs)) / truth - 1) < rel_scatter
    assert float(np.mean(errs)) / truth > 0.85


def test_mser_cuts_a_transient_and_leaves_a_stationary_series() -> None:
    phi, n = 0.8, 3000
    x = ar1(phi, n, 40, seed=9)
    sd = 1 / math.sqrt(1 - phi * phi)
    t = np.arange(n)
    decay = 10 * sd * np.exp(-t / 150.0)  # below 0.1 sd after 690 samples
    cuts_drift = np.array([mser_truncation(r + decay) for r in x])
    cuts_flat = np.array([mser_truncation(r) for r in x])
    # what is left of the transient biases the mean by less than two of its error bars
    bias = np.array([decay[c:].mean() for c in cuts_drift])
    sem = np.array([true_sem(phi, n - c) for c in cuts_drift])
    assert np.all(bias < 2 * sem)
    assert float(np.median(cuts_drift)) >= 300  # where the transient is down to 1.4 sd
    assert np.all(cuts_drift <= n // 2)
    assert float(np.median(cuts_flat)) < 0.05 * n


def test_measurement_start_takes_t_equil_and_the_later_cut() -> None:
    n = 2000
    t = np.linspace(0, 20, n)
    rng = np.random.default_rng(4)
    E = 100 + rng.normal(0, 1, n)
    order = rng.normal(0, 0.02, n)
    order[: n // 3] += np.linspace(0.8, 0, n // 3)  # a slower transient in the order parameter only
    i_t = int(np.searchsorted(t, 2.0))
    start = measurement_start(t, {"E": E, "order": order}, t_equil=2.0)
    assert start >= i_t
    assert start >= 0.8 * (n // 3)
    assert measurement_start(t, {"E": E}, t_equil=2.0) < n // 3
    assert measurement_start(t, {"E": E}, t_equil=30.0) == n


def est(mean: float, err: float, n: int = 1000, tau: float = 2.0) -> Estimate:
    return Estimate(mean, err, tau, n)


@pytest.mark.parametrize(
    "estimate,phase",
    [
        (est(0.6, 0.05), "vortex"),
        (est(-0.5, 0.05), "vortex"),  # either sense of rotation
        (est(0.02, 0.03), "disordered"),
        (est(0.2, 0.05), "undetermined"),  # within 2 err of the threshold
        (est(0.6, 0.05, n=8, tau=2.0), "undetermined"),  # 2 independent samples only
        (est(0.6, math.nan), "undetermined"),
    ],
)
def test_phase_rule(estimate: Estimate, phase: str) -> None:
    assert ORDER_THRESHOLD == 0.25
    assert classify_phase(estimate) == phase


def test_phase_rule_rejects_a_threshold_outside_0_1() -> None:
    with pytest.raises(ValueError, match="threshold"):
        classify_phase(est(0.5, 0.1), threshold=1.5)
