"""Whether a measured window is a steady state whose averages and error bars can be trusted.

:func:`judge` applies three tests to the window (the rows after the transient rule of
:mod:`selfprop.analysis.steady`) and returns a :class:`Verdict`: ``steady`` and one plain
sentence per failed test. ``selfprop run``, sweep steps and ``selfprop analyze`` call
:func:`judge_table` on their window; the fits and phase rules of the sweeps use only
steady windows (analysis/phase.py).

* **drift**: the means of the window's first and last thirds, each with its
  autocorrelation-corrected error, differ by more than ``DRIFT_Z`` standard errors of their
  difference. The middle third keeps the two nearly independent. On stationary AR(1)
  series of 50 autocorrelation times the test fires on 0.5-0.9 % of series per
  observable, 3-5 % at 20-30 (the thirds' own error bars read low there); a run heating
  up for the whole window fires it at 5-10 sigma (docs/measurement.md).
* **sampling**: the window holds at least ``MIN_AUTOCORR_TIMES`` integrated autocorrelation
  times (n / tau_hat, tau_hat as estimated from the window, as the error bar is) of each
  observable. Shorter windows give error bars biased low: the autocorrelation sum is cut
  short, and the mean subtraction eats the slow part of the fluctuations. Measured on AR(1)
  series of known tau and on the thermo series of long runs (docs/measurement.md), the
  error bar is 0.5 of the true standard error at n / tau_hat = 20, 0.65 at 25, and within
  15 % from 50 on. From 50 the bias is clearly below the error bar's own scatter (25 %).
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
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from selfprop.analysis.balance import balance_of
from selfprop.analysis.stats import mean_with_error
from selfprop.analysis.steady import Z

#: first vs last third: the difference of their means, in standard errors, that counts as drift
DRIFT_Z = 4.0
#: integrated autocorrelation times (n / tau_hat) a window must hold for its error bar to be
#: biased low by at most about 15 %, below its own scatter (docs/measurement.md, "Error bars against n/τ")
MIN_AUTOCORR_TIMES = 50.0
#: energy-balance residual allowed, relative to the injected power, beyond Z standard errors
BALANCE_TOL = 0.01
#: the thermo columns judged, and the name each gets in a warning
TABLE_SERIES = {"E": "E", "M": "M", "|M|": "M", "order": "order", "P_in": "P_in_avg", "P_diss": "P_diss_avg"}
#: fewer samples than this leave no thirds to compare
MIN_SAMPLES = 12


@dataclass(frozen=True)
class Verdict:
    """``steady`` when every test passed; ``warnings`` one sentence per failed test,
    ``failed`` the matching ``test:observable`` tags (``drift:E``, ``sampling:order``, ``balance``)."""

    steady: bool
    warnings: tuple[str, ...]
    failed: tuple[str, ...]

    def to_dict(self) -> dict[str, object]:
        return {"steady": self.steady, "warnings": list(self.warnings), "failed": list(self.failed)}


def _g(x: float) -> str:
    return f"{x:.4g}"


def _e(x: float) -> str:
    return f"{x:.2g}"


def drift_warning(name: str, x: np.ndarray) -> str | None:
    """The drift test on one series (module docstring); None when it passes."""
    k = x.size // 3
    if k < 2:
        return None
    first, last = mean_with_error(x[:k]), mean_with_error(x[-k:])
    diff = last.mean - first.mean
    sigma = math.hypot(first.err, last.err)
    scale = max(abs(first.mean), abs(last.mean), 1e-300)
    if sigma == 0.0:
        if abs(diff) <= 1e-12 * scale:
            return None
        z = math.inf
    else:
        z = abs(diff) / sigma
    if z <= DRIFT_Z:
        return None
    return (f"{name} drifts: first third {_g(first.mean)} +- {_e(first.err)}, last third {_g(last.mean)} +- "
            f"{_e(last.err)} ({z:.1f} sigma)")


def sampling_warning(name: str, x: np.ndarray) -> str | None:
    """The sampling test on one series (module docstring); None when it passes."""
    if np.ptp(x) == 0.0:
        return None  # a constant (P_in of an undriven run): exact, no error bar to trust
    est = mean_with_error(x)
    times = est.n / est.tau
    if times >= MIN_AUTOCORR_TIMES:
        return None
    return (f"{name}: the window holds {times:.3g} autocorrelation times ({est.n} samples, tau = {_g(est.tau)} "
            f"samples), fewer than the {MIN_AUTOCORR_TIMES:g} its error bar needs (it reads low): measure longer")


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


def judge(time: ArrayLike, series: Mapping[str, ArrayLike], *, energy: str = "E", power_in: str = "P_in",
          power_out: str = "P_diss") -> Verdict:
    """The verdict on one window: ``series`` maps an observable's name (as the warnings
    say it) to its samples at ``time``; the balance test runs when the series named
    ``energy``, ``power_in`` and ``power_out`` are all there."""
    t = np.asarray(time, dtype=float)
    warnings: list[str] = []
    failed: list[str] = []
    if t.size < MIN_SAMPLES:
        return Verdict(False, (f"the window holds {t.size} samples, fewer than the {MIN_SAMPLES} the tests need: "
                               "measure longer",), ("sampling",))
    arrays = {name: np.asarray(x, dtype=float) for name, x in series.items()}
    for name, x in arrays.items():
        if x.shape != t.shape:
            raise ValueError(f"series {name!r} has {x.size} samples for {t.size} times")
        if not np.all(np.isfinite(x)):
            warnings.append(f"{name} is not finite in the window: the run blew up or the table is damaged")
            failed.append(f"finite:{name}")
    finite = {k: x for k, x in arrays.items() if f"finite:{k}" not in failed}
    for test, check in (("drift", drift_warning), ("sampling", sampling_warning)):
        for name, x in finite.items():
            w = check(name, x)
            if w is not None:
                warnings.append(w)
                failed.append(f"{test}:{name}")
    if all(k in finite for k in (energy, power_in, power_out)):
        w = balance_warning(t, finite[energy], finite[power_in], finite[power_out])
        if w is not None:
            warnings.append(w)
            failed.append("balance")
    return Verdict(not failed, tuple(warnings), tuple(failed))


def judge_table(window: pd.DataFrame) -> Verdict:
    """:func:`judge` on the rows of a thermo table with selfprop's column names
    (:data:`TABLE_SERIES`; missing columns are not judged)."""
    tcol = "time" if "time" in window else "step"
    series = {}
    for name, col in TABLE_SERIES.items():
        if col in window:
            x = window[col].to_numpy(float)
            series[name] = np.abs(x) if name.startswith("|") else x
    return judge(window[tcol].to_numpy(float), series)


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
