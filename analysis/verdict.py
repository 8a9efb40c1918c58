"""Whether a measured window is a steady state whose averages and error bars can be trusted.

:func:`judge` applies three tests to every series a window's averages are taken of (the
rows after the transient rule of :mod:`selfprop.analysis.steady`) and returns a
:class:`Verdict`. ``selfprop run``, sweep steps and ``selfprop analyze`` call
:func:`judge_table` on their window, with every column they average (:data:`TABLE_SERIES`,
foreign columns mapped onto those names by ``--column`` included); the fits and phase
rules of the sweeps use only steady windows (analysis/phase.py).

``steady`` has four answers:

* ``True``: every judged series is stationary (no drift), every error bar is calibrated
  (the window holds at least ``MIN_AUTOCORR_TIMES`` autocorrelation times of its slowest
  series) and the energy balance closes;
* ``False``: a test failed: a series drifts, is not finite, or the balance does not close
  (``failed`` names them). A failure wins over a window too short for the other tests;
* ``None``, too short: nothing failed, but the window is too short to judge a drift
  (fewer than ``DRIFT_MIN_TIMES`` autocorrelation times, or ``MIN_SAMPLES`` samples) or to
  calibrate an error bar (fewer than ``MIN_AUTOCORR_TIMES``); ``too_short`` names the
  tests, ``note`` says how much longer to measure, and ``err_factor`` by how much the error
  bars may read low. A window too short to judge is never called drifting;
* ``None``, nothing judged: no series with any spread was given (``note`` says so).

The tests, calibrated on series of known answer (docs/measurement.md; rerun by
``python -m selfprop.workflows.studies.calibration``):

* **drift**: the first and last thirds of the window differ, z = |m_last - m_first| /
  (sqrt(6) err), beyond the two-sided ``DRIFT_ALPHA`` quantile of Student's t with
  nu = n / (2 tau_slow) - 3 degrees of freedom. err is the calibrated error of the whole
  window's mean (:func:`~selfprop.analysis.stats.mean_with_error`) about its least-squares
  parabola, so a drift does not inflate its own yardstick (measured about the mean, the
  statistic saturates at 4/sqrt(6) = 1.6: no drift is ever seen), and a relaxation, which
  curves, does not pass for a slow fluctuation; tau_slow is the longest of the window's
  detrended series, so a series whose slow part is another's mode (the gas's P_in and
  kinetic energy follow E) is held to that mode. Measured on stationary series: at most
  5 % of AR(1) windows per series from 5 autocorrelation times up (1.4 % from 10), at
  most 3 % for every series of the gas and the vortex from 3 up but the gas's kinetic
  energy (7-8 % at 3-5); a linear drift of 20 standard errors of the window's mean is
  seen on 67-90 % of windows (82 % at 5 autocorrelation times), one of 15 on 54-73 %.
* **sampling**: the window holds ``MIN_AUTOCORR_TIMES`` (n / tau_slow) of each series, the
  length from which the calibrated error bars are right (rms pull 0.8-1.25 on real runs).
* **balance**: over the window, the work the drive put in minus the work the dashpots took
  out equals the change of the energy, ``<P_in> - <P_diss> - (E_end - E_start) / T = 0``,
  to ``BALANCE_TOL`` of the throughput (the larger of the injected and dissipated
  power, as ``balance_residual``) beyond ``Z`` of its own standard error (the
  power is sampled every ``sample_every`` steps, so the quadrature has noise). The
  integrator's own bias at the default dt is 0.2-0.4 % (docs/accuracy.md): a larger
  residual means the energy bookkeeping or the integration is broken, not that the run is
  young (a run heating up closes its balance with dE/dt and fails the drift test instead).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike
from scipy.stats import t as student_t

from selfprop.analysis.balance import balance_of
from selfprop.analysis.stats import ERR_TIMES, err_factor, mean_with_error
from selfprop.analysis.steady import Z

#: two-sided probability that the drift test fires on one stationary series, nominal
#: (measured, as tau is estimated on the window: at most 5 % from 5 autocorrelation times
#: up, docs/measurement.md)
DRIFT_ALPHA = 0.0002
#: the trend removed before the drift test's yardstick is measured: a parabola
TREND_ORDER = 2
#: autocorrelation times (n / tau_slow of the detrended window) below which a drift cannot be
#: told from a slow fluctuation: the drift test answers "too short to judge"
DRIFT_MIN_TIMES = 10.0
#: autocorrelation times (n / tau_slow) a window must hold of each series for its error bar to
#: be calibrated (rms pull 0.8-1.3 on the gas and the vortex, docs/measurement.md)
MIN_AUTOCORR_TIMES = ERR_TIMES
#: energy-balance residual allowed, relative to the injected power, beyond Z standard errors
BALANCE_TOL = 0.01
#: the series a window's averages and verdict cover: name -> thermo column (``abs_``: its modulus)
TABLE_SERIES = {
    "E": "E",
    "KE": "KE",
    "E_el": "E_el",
    "M": "M",
    "abs_M": "M",
    "order": "order",
    "abs_order": "order",
    "P_in": "P_in_avg",
    "P_diss": "P_diss_avg",
    "n_contacts": "n_contacts",
}
#: fewer samples than this are too short to judge at all
MIN_SAMPLES = 30


@dataclass(frozen=True)
class Verdict:
    """``steady``: True, False or None (module docstring); ``warnings`` one sentence per
    failed test and per shortfall; ``failed`` the tags of the failed tests (``drift:E``,
    ``finite:order``, ``balance``); ``too_short`` those of the tests the window is too short
    for (``sampling:E``, ``drift``); ``judged`` the series judged; ``note`` why ``steady``
    is None ('' otherwise); ``autocorr_times`` n / tau_slow of the slowest judged series
    and ``err_factor`` the factor by which the window's error bars may read low."""

    steady: bool | None
    warnings: tuple[str, ...]
    failed: tuple[str, ...]
    too_short: tuple[str, ...] = ()
    judged: tuple[str, ...] = ()
    note: str = ""
    autocorr_times: float = math.nan
    err_factor: float = 1.0
    longer: float = 1.0  # how many times longer the window must be for the tests it is too short for

    def to_dict(self) -> dict[str, object]:
        return {"steady": self.steady, "steady_note": self.note, "warnings": list(self.warnings),
                "failed": list(self.failed), "too_short": list(self.too_short), "judged": list(self.judged),
                "autocorr_times": self.autocorr_times, "err_factor": self.err_factor}


def _g(x: float) -> str:
    return f"{x:.4g}"


def _e(x: float) -> str:
    return f"{x:.2g}"


@dataclass(frozen=True)
class Drift:
    """The drift statistic of one series: the thirds' means, the error of each (sqrt(3)
    that of the detrended window's mean), z, and tau_slow of the detrended series."""

    first: float
    last: float
    third_err: float
    z: float
    tau_slow: float


def drift_statistic(x: np.ndarray) -> Drift:
    """z = |m_last - m_first| / (sqrt(6) err) of one series (module docstring)."""
    n = x.size
    k = n // 3
    first, last = float(x[:k].mean()), float(x[-k:].mean())
    # the yardstick is the noise about a parabola: a relaxation curves, and what a straight
    # line leaves of it would read as a slow fluctuation and hide the drift
    s = (np.arange(n) - (n - 1) / 2.0) / max(n, 1)
    basis = np.vander(s, TREND_ORDER + 1)
    coef, *_ = np.linalg.lstsq(basis, x, rcond=None)
    resid = x - basis @ coef
    if np.ptp(resid) <= 1e-12 * max(float(np.max(np.abs(x))), 1e-300):
        # an exact trend (or a constant): no noise to measure a drift against
        z = 0.0 if last == first else math.inf
        return Drift(first, last, 0.0, z, 0.5)
    est = mean_with_error(resid)
    third = math.sqrt(3.0) * est.err
    return Drift(first, last, third, abs(last - first) / (math.sqrt(2.0) * third), max(est.tau_slow, est.tau))


def drift_threshold(n: int, tau_slow: float, alpha: float | None = None) -> float:
    """The z beyond which the drift test fires: Student's t quantile at 1 - alpha / 2
    (``DRIFT_ALPHA`` when None) with n / (2 tau_slow) - 3 degrees of freedom (the window's
    effective independent samples, less the parabola's three)."""
    nu = max(n / (2.0 * max(tau_slow, 0.5)) - (TREND_ORDER + 1), 0.5)
    return float(student_t.ppf(1.0 - (DRIFT_ALPHA if alpha is None else alpha) / 2.0, nu))


def _drift_text(name: str, d: Drift, zc: float) -> str:
    return (f"{name} drifts: first third {_g(d.first)} +- {_e(d.third_err)}, last third {_g(d.last)} +- "
            f"{_e(d.third_err)} ({d.z:.1f} sigma, beyond the {zc:.2g} of a stationary window)")


def drift_warning(name: str, x: np.ndarray, tau_slow: float | None = None) -> str | None:
    """The drift test on one series (module docstring), with the degrees of freedom of
    ``tau_slow`` (the window's longest; the series' own when None); None when it passes or
    the window is too short to judge (see :func:`judge`)."""
    d = drift_statistic(x)
    slow = d.tau_slow if tau_slow is None else max(tau_slow, d.tau_slow)
    if x.size < MIN_SAMPLES or x.size / slow < DRIFT_MIN_TIMES:
        return None
    zc = drift_threshold(x.size, slow)
    return _drift_text(name, d, zc) if d.z > zc else None


def balance_warning(time: np.ndarray, E: np.ndarray, p_in: np.ndarray, p_diss: np.ndarray) -> str | None:
    """The balance test (module docstring), on the integrals of selfprop.analysis.balance.balance_of
    (the one bookkeeping ``balance_residual`` reports too), with the quadrature noise from
    the scatter of the per-interval residuals."""
    dt = np.diff(time)
    if dt.size < 2 or not np.all(dt > 0):
        return None
    b = balance_of(time, E, p_in, p_diss)
    span = float(time[-1] - time[0])
    scale = max(b.injected, b.dissipated) / span
    if scale <= 0.0:
        return None  # no power flows: nothing to balance
    resid = (b.injected - b.dissipated - b.delta_E) / span
    # per interval: what the tallies say went in, minus what E shows arrived
    d = (p_in - p_diss)[1:] - np.diff(E) / dt
    err = mean_with_error(d).err if np.ptp(d) > 0 else 0.0
    if abs(resid) - Z * err <= BALANCE_TOL * scale:
        return None
    return (f"energy balance does not close: P_in - P_diss - dE/dt = {_g(resid)} +- {_e(err)}, "
            f"{abs(resid) / scale:.3g} of the throughput {_g(scale)} (tolerance {BALANCE_TOL:g})")


def _listing(times: Mapping[str, float]) -> str:
    ordered = sorted(times.items(), key=lambda kv: kv[1])
    head, rest = ordered[0], ordered[1:4]
    more = f" ({', '.join(f'{k} {v:.3g}' for k, v in rest)}{', ...' if len(ordered) > 4 else ''})" if rest else ""
    return f"{head[1]:.3g} autocorrelation times of {head[0]}{more}"


def judge(time: ArrayLike, series: Mapping[str, ArrayLike], *, energy: str = "E", power_in: str = "P_in",
          power_out: str = "P_diss") -> Verdict:
    """The verdict on one window (module docstring): ``series`` maps an observable's name
    (as the warnings say it) to its samples at ``time``; the balance test runs when the
    series named ``energy``, ``power_in`` and ``power_out`` are all there."""
    t = np.asarray(time, dtype=float)
    warnings: list[str] = []
    failed: list[str] = []
    short: list[str] = []
    arrays = {name: np.asarray(x, dtype=float) for name, x in series.items()}
    for name, x in arrays.items():
        if x.shape != t.shape:
            raise ValueError(f"series {name!r} has {x.size} samples for {t.size} times")
        if not np.all(np.isfinite(x)):
            warnings.append(f"{name} is not finite in the window: the run blew up or the table is damaged")
            failed.append(f"finite:{name}")
    finite = {k: x for k, x in arrays.items() if f"finite:{k}" not in failed}
    # a constant (P_in of an undriven run) is exact: nothing to judge, no error bar to trust
    judged = {k: x for k, x in finite.items() if x.size and np.ptp(x) > 0.0}
    if not judged:
        if failed:
            return Verdict(False, tuple(warnings), tuple(failed))
        note = "nothing judged: " + ("no series given" if not arrays else "every series is constant")
        return Verdict(None, (note,), (), note=note)
    names = tuple(judged)
    n = t.size
    if n < MIN_SAMPLES:
        why = f"the window holds {n} samples, fewer than the {MIN_SAMPLES} the tests need: measure longer"
        return Verdict(False if failed else None, (*warnings, f"too short to judge: {why}"), tuple(failed),
                       ("sampling",), names, "" if failed else f"too short to judge: {why}", math.nan, math.inf,
                       MIN_SAMPLES / max(n, 1))
    drifts = {k: drift_statistic(x) for k, x in judged.items()}
    # the window's slowest mode sets the degrees of freedom of every series' drift test
    slow = max(d.tau_slow for d in drifts.values())
    shortfalls = []
    if n / slow >= DRIFT_MIN_TIMES:
        zc = drift_threshold(n, slow)
        for k, d in drifts.items():
            if d.z > zc:
                warnings.append(_drift_text(k, d, zc))
                failed.append(f"drift:{k}")
    else:
        short.append("drift")
        shortfalls.append(f"to judge a drift: the window holds {n / slow:.3g} autocorrelation times (detrended), "
                          f"fewer than the {DRIFT_MIN_TIMES:g} that tell a drift from a slow fluctuation")
    times = {k: mean_with_error(x).times for k, x in judged.items()}
    least = min(times.values())
    factor = err_factor(least)
    low = {k: v for k, v in times.items() if v < MIN_AUTOCORR_TIMES}
    if low:
        short += [f"sampling:{k}" for k in low]
        shortfalls.append(f"for calibrated error bars: the window holds {_listing(low)}, fewer than the "
                          f"{MIN_AUTOCORR_TIMES:g} they need (they may read low by up to {factor:.2f} times)")
    longer = max(DRIFT_MIN_TIMES * slow / n if "drift" in short else 1.0, MIN_AUTOCORR_TIMES / least)
    text = f"too short {'; and '.join(shortfalls)}: measure about {longer:.2f} times longer"
    if shortfalls:
        warnings.append(text)
    if all(k in finite for k in (energy, power_in, power_out)):
        w = balance_warning(t, finite[energy], finite[power_in], finite[power_out])
        if w is not None:
            warnings.append(w)
            failed.append("balance")
    steady = False if failed else None if short else True
    return Verdict(steady, tuple(warnings), tuple(failed), tuple(short), names, text if steady is None else "",
                   least, factor, longer if short else 1.0)


def table_series(window: pd.DataFrame, observables: Mapping[str, str] = TABLE_SERIES) -> dict[str, np.ndarray]:
    """The series of ``observables`` (name -> column; ``abs_``: the modulus) that ``window`` has."""
    out = {}
    for name, col in observables.items():
        if col in window:
            x = window[col].to_numpy(float)
            out[name] = np.abs(x) if name.startswith("abs_") else x
    return out


def judge_table(window: pd.DataFrame, observables: Mapping[str, str] = TABLE_SERIES) -> Verdict:
    """:func:`judge` on the rows of a thermo table: every column of ``observables`` it has
    (missing columns are not judged; foreign columns are judged once mapped onto these names)."""
    tcol = "time" if "time" in window else "step"
    return judge(window[tcol].to_numpy(float), table_series(window, observables))


def needs_more(time: ArrayLike, series: Mapping[str, ArrayLike], **names: str) -> tuple[bool, float, str]:
    """(enough, extra_time, reason) for a measuring window: enough when :func:`judge` calls it
    steady, every judged series holding ``MIN_AUTOCORR_TIMES`` autocorrelation times for a
    calibrated error bar and the window long enough to judge a drift. Otherwise extra_time
    is roughly how much longer to measure, in the units of ``time``: from the shortfall in
    autocorrelation times where the window is too short (tau is estimated on the window
    itself, and reads low on short ones: take it as a lower bound and check again), as long
    again where a series drifts (the transient had not ended: cut it again with
    :func:`~selfprop.analysis.steady.transient_end` on the longer series), and NaN where more
    time does not help (the balance does not close, a series is not finite, nothing was
    judged). ``names``: ``energy``, ``power_in``, ``power_out`` as for :func:`judge`."""
    t = np.asarray(time, dtype=float)
    v = judge(t, series, **names)
    span = float(t[-1] - t[0]) if t.size > 1 else 0.0
    if v.steady is True:
        return True, 0.0, f"steady: every judged series holds {v.autocorr_times:.3g} or more autocorrelation times"
    if v.steady is None:
        if not v.judged:
            return False, math.nan, v.note
        return False, (v.longer - 1.0) * span if span > 0 else math.nan, v.note
    if any(f.startswith("drift:") for f in v.failed) and not any(
            f == "balance" or f.startswith("finite:") for f in v.failed):
        drifting = ", ".join(f.split(":", 1)[1] for f in v.failed if f.startswith("drift:"))
        return False, span, (f"{drifting} drift{'s' if ',' not in drifting else ''}: the transient has not ended; "
                             "measure as long again and cut the transient anew")
    return False, math.nan, "; ".join(v.warnings) + ": measuring longer does not mend this"


def is_steady(value: object) -> bool:
    """Whether a table's ``steady`` cell says True: False, None (too short, nothing judged)
    and a missing value all leave a window out of the fits that use steady windows only."""
    return isinstance(value, bool | np.bool_) and bool(value)


def steady_flags(values: Iterable[object]) -> np.ndarray:
    """:func:`is_steady` of each cell of a ``steady`` column."""
    return np.array([is_steady(v) for v in values], dtype=bool)


def exclusion_note(failed: list[tuple[str, ...]]) -> str:
    """'3 of 12 windows not steady (sampling:order 3, drift:E 1)' for the failed tags of
    the windows a consumer left out; '' when none."""
    bad = [f for f in failed if f]
    if not bad:
        return ""
    counts: dict[str, int] = {}
    for tags in bad:
        for tag in tags:
            counts[tag] = counts.get(tag, 0) + 1
    why = ", ".join(f"{k} {v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1]))
    return f"{len(bad)} of {len(failed)} windows not steady ({why})"
