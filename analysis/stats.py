"""Steady-state statistics of correlated time series.

* :func:`autocorr_times` -- the integrated autocorrelation time by the initial positive
  sequence (the autocorrelation summed up to its first value <= 0: pymbar's
  ``statistical_inefficiency`` / 2), and the decay time of its correlated part;
* :func:`mean_with_error` -- the mean and its *calibrated* standard error;
* :func:`integrated_autocorr_time` -- Sokal's self-consistent window (c = 5; emcee's
  ``integrated_time`` is the same rule with c = 10), kept as a reference;
* :func:`blocking_error` -- Flyvbjerg-Petersen blocking, an independent estimate;
* :func:`mser_truncation` -- the transient to discard (MSER-5, White 1997);
* :func:`error_uncertainty` -- the relative uncertainty of an error bar of a Sokal window.

**The error bar.** A window of n samples, variance s^2, integrated autocorrelation time
tau (in samples) gives the textbook error sqrt(2 tau s^2 / n). It reads low on short
windows: the mean subtraction eats the slow part of the fluctuations and the sum of the
autocorrelation stops early, and since tau is itself estimated the pulls have tails
heavier than a Gaussian's. :func:`mean_with_error` therefore multiplies the correlated
part of the variance of the mean by a factor calibrated on AR(1) series of known tau,

    err^2 = s^2 / n * [1 + (2 tau - 1) (1 + (CAL_R0 / times)^2)],   times = n / tau_slow,

with ``tau_slow`` the decay time of the correlated part (:func:`autocorr_times`; tau for
a single exponential, the slow mode's time for a series whose faster part is noise or a
quicker mode, as the kinetic energy and the injected power of the gas). The constant
``CAL_R0`` makes the rms pull (mean - truth) / err equal to 1 on AR(1) series (the fit
runs from ``CAL_MIN_TIMES`` = 10 up; shorter windows get the factor at 10): 0.93-1.08
from 10 autocorrelation times up, where the uncalibrated error's is 1.73 at 10 and 1.33 at
20. Measured on windows cut from long stationary runs of the gas and the vortex
(docs/measurement.md; ``python -m selfprop.workflows.studies.calibration``): the rms pull
lies within 0.8-1.3 from 20 autocorrelation times of the window's slowest series up
(conservative for the gas's dissipated power, 0.5-0.75). Windows shorter than
``ERR_TIMES`` = 25 may read low by up to ``ERR_TIMES / times``, the ``err_factor`` every
:class:`Estimate` carries.

All take 1-D arrays and return plain floats; none assumes a sampling interval.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import ArrayLike

#: the calibration of the error bar (module docstring): the correlated part of the variance
#: of the mean is multiplied by 1 + (CAL_R0 / times)^2 (fitted on AR(1) series, docs/measurement.md)
CAL_R0 = 34.8
#: the shortest window (n / tau_slow) the calibration is fitted on; shorter ones get its factor
CAL_MIN_TIMES = 10.0
#: autocorrelation times (n / tau_slow) from which the calibrated error bar is right (rms pull
#: 0.8-1.25 on real runs); below, it may read low by up to ERR_TIMES / times
ERR_TIMES = 25.0
#: the lags pymbar's initial positive sequence always sums, whatever their sign
MINTIME = 3


@dataclass(frozen=True)
class Estimate:
    """A time average with its calibrated standard error and the data behind it.

    ``err_factor`` (>= 1) is the factor by which ``err`` may read low: 1 from
    ``ERR_TIMES`` autocorrelation times up, ``ERR_TIMES / times`` below."""

    mean: float
    err: float
    tau: float  # integrated autocorrelation time, in samples
    n: int  # number of samples averaged
    tau_slow: float = math.nan  # decay time of the correlated part, in samples (tau where not given)
    err_factor: float = 1.0

    @property
    def n_eff(self) -> float:
        return self.n / max(2.0 * self.tau, 1.0)

    @property
    def times(self) -> float:
        """How many autocorrelation times the window holds, n / tau_slow."""
        slow = self.tau if not math.isfinite(self.tau_slow) else max(self.tau_slow, self.tau)
        return self.n / max(slow, 0.5)

    def to_dict(self) -> dict[str, float]:
        return {**asdict(self), "n_eff": self.n_eff, "times": self.times}


def _as_1d(x: ArrayLike) -> np.ndarray:
    a = np.asarray(x, dtype=float).ravel()
    if a.size == 0:
        raise ValueError("empty series: nothing to average (is the measurement window empty?)")
    if not np.all(np.isfinite(a)):
        raise ValueError("series contains NaN or inf: the run blew up or the table is damaged")
    return a


def autocorrelation(x: ArrayLike) -> np.ndarray:
    """Normalised autocorrelation function rho(k), k = 0..n-1 (FFT, biased estimator)."""
    a = _as_1d(x)
    n = a.size
    d = a - a.mean()
    var = float(d @ d) / n
    if var == 0.0:
        out = np.zeros(n)
        out[0] = 1.0
        return out
    f = np.fft.rfft(d, n=2 * n)
    acf = np.fft.irfft(f * np.conj(f))[:n] / n
    return acf / var


def integrated_autocorr_time(x: ArrayLike, c: float = 5.0) -> float:
    """tau = 1/2 + sum_{k>=1} rho(k) with the smallest window M >= c tau (Sokal).

    tau = 1/2 for uncorrelated data; the standard error of the mean is
    sqrt(2 tau var / n).
    """
    rho = autocorrelation(x)
    n = rho.size
    if n < 2:
        return 0.5
    taus = np.cumsum(rho) - 0.5
    for m in range(1, n):
        if m >= c * taus[m]:
            return float(max(taus[m], 0.5))
    return float(max(taus[-1], 0.5))


def autocorr_times(x: ArrayLike, mintime: int = MINTIME) -> tuple[float, float]:
    """(tau, tau_slow) of a series, in samples.

    tau = 1/2 + sum_{k=1}^{K-1} rho(k), K the first lag beyond ``mintime`` where the
    (biased, FFT) autocorrelation rho is <= 0: the initial positive sequence, as pymbar's
    ``statistical_inefficiency`` (g = 2 tau). It keeps summing while a slow mode carries
    the correlation, where Sokal's window c tau stops once the fast part has decayed
    (the kinetic energy of the gas: 12 samples by Sokal's rule, 25 by this one, against
    about 30 from 4000 time units). tau >= 1/2 (white noise), as pymbar's g >= 1.

    tau_slow = sum k rho(k) / sum rho(k) over the same lags 1..K-1, the mean lag of the
    correlation: the decay time 1 / (1 - phi) for a single exponential phi^k (about tau),
    the slow mode's time where a slow mode carries the correlation on top of faster parts
    or noise (the gas's kinetic energy and injected power, whose slow part is the energy's
    mode: their tau reads 25 samples, their tau_slow 90, as E's). The sum below counts for
    at least 2 / sqrt(n), twice its noise, so that white noise keeps tau_slow near tau;
    tau <= tau_slow <= n."""
    a = _as_1d(x)
    n = a.size
    if n < 2:
        return 0.5, 0.5
    rho = autocorrelation(a)
    k = np.arange(n)
    stop = np.flatnonzero((rho <= 0.0) & (k > mintime))
    end = int(stop[0]) if stop.size else n
    tau = max(0.5 + float(rho[1:end].sum()), 0.5)
    lags = np.arange(1, end)
    corr = max(float(rho[1:end].sum()), 2.0 / math.sqrt(n))
    mean_lag = float(lags @ rho[1:end]) / corr
    return tau, min(max(mean_lag, tau), float(n))


def calibrated_variance(var: float, n: int, tau: float, tau_slow: float) -> float:
    """The variance of the mean of n samples of variance ``var`` (module docstring)."""
    # the factor is fitted from CAL_MIN_TIMES up: below, it is held there, not extrapolated
    times = max(n / max(tau_slow, tau, 0.5), CAL_MIN_TIMES)
    return var / n * (1.0 + (2.0 * tau - 1.0) * (1.0 + (CAL_R0 / times) ** 2))


def err_factor(times: float) -> float:
    """The factor by which a calibrated error bar may read low, at ``times`` = n / tau_slow
    autocorrelation times: 1 from ERR_TIMES up (module docstring)."""
    return max(1.0, ERR_TIMES / times) if times > 0 else math.inf


def mean_with_error(x: ArrayLike) -> Estimate:
    """The mean of a series and its calibrated standard error (module docstring)."""
    a = _as_1d(x)
    n = a.size
    if n == 1:
        return Estimate(float(a[0]), math.nan, 0.5, 1, 0.5, math.inf)
    var = float(a.var(ddof=1))
    if var == 0.0:
        return Estimate(float(a[0]), 0.0, 0.5, n, 0.5, 1.0)
    tau, slow = autocorr_times(a)
    est = Estimate(float(a.mean()), math.sqrt(calibrated_variance(var, n, tau, slow)), tau, n, slow)
    return Estimate(est.mean, est.err, tau, n, slow, err_factor(est.times))


def raw_error(x: ArrayLike) -> float:
    """The uncalibrated error sqrt(2 tau var / n), tau by :func:`autocorr_times`: what
    :func:`mean_with_error` corrects (kept for the calibration)."""
    a = _as_1d(x)
    if a.size < 2:
        return math.nan
    tau, _ = autocorr_times(a)
    return math.sqrt(2.0 * tau * float(a.var(ddof=1)) / a.size)


def error_uncertainty(tau: float, n: int, c: float = 5.0) -> float:
    """Relative standard deviation of the error bar sqrt(2 tau var / n) of :func:`mean_with_error`.

    Madras & Sokal (1988): var(tau_hat) ~ 2 (2 W + 1) tau^2 / n for the window W ~ c tau,
    and the error bar goes as sqrt(tau), so its relative scatter is half that of tau_hat.
    """
    if n <= 0:
        raise ValueError(f"n = {n} samples: need at least one")
    window = max(c * tau, 1.0)
    return 0.5 * math.sqrt(2.0 * (2.0 * window + 1.0) / n)


def blocking_error(x: ArrayLike) -> tuple[float, list[float]]:
    """Standard error of the mean by Flyvbjerg-Petersen blocking.

    Returns the estimate at the first plateau (the error stops growing within its own
    uncertainty) and the sequence of errors per blocking level.
    """
    a = _as_1d(x)
    errs: list[float] = []
    sig: list[float] = []
    while a.size >= 4:
        n = a.size
        e = math.sqrt(float(a.var(ddof=1)) / n)
        errs.append(e)
        sig.append(e / math.sqrt(2.0 * (n - 1)))
        m = n // 2
        a = 0.5 * (a[: 2 * m : 2] + a[1 : 2 * m : 2])
    if not errs:
        return math.nan, errs
    for i in range(len(errs) - 1):
        if errs[i + 1] - errs[i] < sig[i + 1]:
            return errs[i + 1], errs
    return errs[-1], errs


def mser_truncation(x: ArrayLike, batch: int = 5, max_fraction: float = 0.5) -> int:
    """Number of leading samples to discard (MSER-5).

    The series is averaged in batches of ``batch``; the truncation d minimises the
    marginal standard error var(x[d:]) / (n - d). Only the first ``max_fraction`` of
    the series is searched, so a trend never truncates everything.
    """
    a = _as_1d(x)
    nb = a.size // batch
    if nb < 4:
        return 0
    b = a[: nb * batch].reshape(nb, batch).mean(axis=1)
    best_d, best = 0, math.inf
    for d in range(int(nb * max_fraction) + 1):
        rest = b[d:]
        if rest.size < 2:
            break
        score = float(rest.var()) / rest.size
        if score < best:
            best, best_d = score, d
    return best_d * batch
