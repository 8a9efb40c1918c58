"""The measurement window of a run and the phase it is in.

Transient rule (documented, used by ``selfprop analyze``): samples before ``t_equil`` are
discarded (the study measures after about ten time units; a selfprop run dir gives its
scene's ``run.t_equil``), then MSER-5 (:func:`~selfprop.analysis.stats.mser_truncation`)
is applied to the energy E and to the order parameter, and the later of the two cuts
wins, since a vortex can keep building up after E has settled. MSER only searches the
first half of what is left, so a drift never eats the whole series.

Phase rule: from the signed time average of the order parameter
``<order> +- err``, err the calibrated error of
:func:`~selfprop.analysis.stats.mean_with_error`, which its calibration already inflates
where the window is short (4-fold at 9 autocorrelation times; +- 2 err covers 87 % of
AR(1) windows of 3 autocorrelation times, 92 % of 5 and 93-95 % from 10, docs/measurement.md),

* ``vortex`` when ``|<order>| - Z err > ORDER_THRESHOLD``,
* ``disordered`` when ``|<order>| + Z err < ORDER_THRESHOLD``,
* ``undetermined`` otherwise, or when the window holds fewer than ``MIN_INDEPENDENT``
  independent samples (n / 2 tau),

with ``ORDER_THRESHOLD = 0.25`` and ``Z = 2``. The phase is decided whenever the data
decide it, steady window or not (:func:`decide_phase`): a window whose order parameter
drifts gets the phase of both its thirds where they agree (a vortex still tightening is a
vortex), and stays ``undetermined`` where they do not (a vortex forming or dissolving
inside the window); ``phase_note`` says why a phase is undetermined. The threshold sits between the two
populations our runs show: a disordered gas fluctuates about 0 with a spread of order
1/sqrt(N) (0.07 at N = 129; L = 15, C = 0.45, a = 1, gamma = 1 gives <order> =
0.04 +- 0.01), while a vortex turns most of the disks' motion into rotation
(L = 15, C = 0.45, a = 5, gamma = 11 gives -0.70 +- 0.006, a run that
tests/analysis/test_analysis_cli.py repeats). Runs with fewer than
about (2 / 0.25)^2 = 64 disks cannot be classified this way, as their noise reaches the
threshold. The signed average is used, not <|order|>: a vortex keeps its sense of
rotation, and a run whose vortex reverses has a large autocorrelation time and so comes
out undetermined rather than ordered.

Where the phase rule applies: the systems it was made for, N self-driven disks in a fixed
2D box closed by walls on all four sides, where a vortex turns about the box centre. The
phase is ``not applicable`` (and the summary's ``phase_note`` says why) when what the
files say rules that out (:func:`phase_rule_exclusions`):

* N changes between dump frames (``fix pour``, ``fix evaporate``, lost atoms), or the
  box does (``fix deform``, a shrink-wrapped edge);
* an edge of the box is not a wall: periodic (``p``; the order parameter is measured
  about the box centre, which a periodic box does not single out) or shrink-wrapped
  (``s``, ``m``: the box follows the outermost disk, as in a pile poured under gravity);
* the log shows an external field (``fix gravity``), which makes a settling pile, not a
  gas or a vortex.

A run whose files say none of this (a thermo table alone) is classified.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from selfprop.analysis.stats import Estimate, autocorr_times, mser_truncation

ORDER_THRESHOLD = 0.25
Z = 2.0
MIN_INDEPENDENT = 5.0
#: relaxation times (tau_slow) the relaxed part must hold for :func:`transient_end` to call
#: the transient ended: the drift test's own minimum (analysis/verdict.py DRIFT_MIN_TIMES)
RELAXED_TIMES = 10.0
PHASES = ("disordered", "vortex", "undetermined", "not applicable")
NOT_APPLICABLE = "not applicable"


def phase_rule_exclusions(*, n_changes: bool = False, box_changes: bool = False,
                          boundary: Sequence[str] | None = None, field: str | None = None) -> list[str]:
    """Why the phase rule does not apply to a run (the list above); empty when it does.

    ``boundary``: LAMMPS's flags of the x and y edges (``("ff", "ff")`` for walls);
    ``field``: an external force the run's log shows, e.g. ``"fix gravity"``."""
    why = []
    if n_changes:
        why.append("N changes between frames")
    if box_changes:
        why.append("the box changes between frames")
    if boundary is not None and tuple(boundary[:2]) != ("ff", "ff"):
        kinds = {"p": "periodic", "s": "shrink-wrapped", "m": "shrink-wrapped"}
        open_edges = sorted({kinds.get(c, c) for b in boundary[:2] for c in b if c != "f"})
        why.append(f"the box is not closed by walls (boundary {' '.join(boundary[:2])}: {', '.join(open_edges)})")
    if field is not None:
        why.append(f"an external field ({field})")
    return why


def measurement_start(time: ArrayLike, series: Mapping[str, ArrayLike], t_equil: float = 0.0) -> int:
    """Index of the first sample of the measurement window (the transient rule above).

    ``series`` holds the signals whose transients count (E and order); missing or all-NaN
    ones are skipped. Returns len(time) when nothing is left after t_equil.
    """
    t = np.asarray(time, dtype=float)
    first = int(np.searchsorted(t, t_equil - 1e-9 * max(1.0, abs(t_equil)), side="left"))
    cut = 0
    for x in series.values():
        a = np.asarray(x, dtype=float)[first:]
        if a.size < 8 or not np.all(np.isfinite(a)):
            continue
        cut = max(cut, mser_truncation(a))
    return first + cut


@dataclass(frozen=True)
class Transient:
    """Where a series' transient ends (:func:`transient_end`).

    ``index``/``time``: the first sample of the relaxed part; ``tau``: the relaxation time
    (tau_slow) of the relaxed part, in the units of ``time``; ``in_taus``: how many of
    them the transient lasted; ``n_eff``: the independent samples left; ``series``: the
    series whose cut was the latest; ``ended``: whether the data say the transient is over
    (``reason`` says why not)."""

    index: int
    time: float
    tau: float
    in_taus: float
    n_eff: float
    series: str
    ended: bool
    reason: str


def _equilibration(x: np.ndarray, candidates: np.ndarray) -> tuple[int, float, float]:
    """(t0, n_eff, tau_slow) of the candidate cut that leaves the most independent samples."""
    best = (0, -1.0, 0.5)
    for t0 in candidates:
        rest = x[int(t0):]
        if rest.size < 4 or np.ptp(rest) == 0.0:
            continue
        tau, slow = autocorr_times(rest)
        n_eff = rest.size / (2.0 * tau)
        if n_eff > best[1]:
            best = (int(t0), n_eff, slow)
    return best


def transient_end(time: ArrayLike, series: Mapping[str, ArrayLike], *, max_fraction: float = 0.5,
                  grid: int = 100) -> Transient:
    """The end of the transient of a running series: the cut t0 that leaves the most
    effectively independent samples, (n - t0) / (2 tau(x[t0:])) (Chodera 2016, pymbar's
    ``detect_equilibration``, with tau of :func:`~selfprop.analysis.stats.autocorr_times`,
    which is pymbar's statistical inefficiency / 2: on the same grid the two cut at the same
    sample, tests/analysis/test_adaptive.py). A transient biases the early samples, so
    keeping them lengthens tau more than it adds samples. Each series of ``series`` is cut
    on about ``grid`` candidates (every ``step``-th sample) within its first
    ``max_fraction``, and the latest cut wins (a
    vortex can keep forming after E has settled). The transient is over (``ended``) when
    the cut lies inside the searched part rather than at its end, and the relaxed part
    holds at least ``RELAXED_TIMES`` of its relaxation times: otherwise the series is still
    relaxing, or too short to tell."""
    t = np.asarray(time, dtype=float)
    if not 0.0 < max_fraction <= 1.0:
        raise ValueError(f"max_fraction = {max_fraction} must lie in (0, 1]: the share of the series searched")
    if t.size < 8 or not series:
        return Transient(0, float(t[0]) if t.size else float("nan"), float("nan"), 0.0, 0.0, "", False,
                         f"{t.size} samples: too few to tell a transient from the state")
    last = int(max_fraction * (t.size - 1))
    # every step-th sample, as pymbar's nskip
    candidates = np.arange(0, last + 1, max(1, (last + 1) // grid))
    cut, n_eff, slow, who = 0, np.inf, 0.5, ""
    for name, x in series.items():
        a = np.asarray(x, dtype=float)
        if a.shape != t.shape:
            raise ValueError(f"series {name!r} has {a.size} samples for {t.size} times")
        if not np.all(np.isfinite(a)):
            continue
        t0, ne, sl = _equilibration(a, candidates)
        if ne < 0:
            continue
        if not who or t0 > cut or (t0 == cut and ne < n_eff):
            cut, n_eff, slow, who = t0, ne, sl, name
    if not who:
        return Transient(0, float(t[0]), float("nan"), 0.0, 0.0, "", False, "no series with any spread to cut")
    dt = float(t[-1] - t[0]) / (t.size - 1)
    tau_t = slow * dt
    in_taus = float(t[cut] - t[0]) / tau_t if tau_t > 0 else 0.0
    held = (t.size - cut) / slow
    if cut >= candidates[-1] and candidates[-1] > 0:
        ended, why = False, (f"{who} is still relaxing: the best cut is the last one searched "
                             f"(t = {t[cut]:.4g}, {max_fraction:g} of the series): run longer")
    elif held < RELAXED_TIMES:
        ended, why = False, (f"the relaxed part holds {held:.3g} relaxation times of {who}, fewer than the "
                             f"{RELAXED_TIMES:g} that tell a relaxed state: run longer")
    else:
        ended, why = True, ""
    return Transient(cut, float(t[cut]), tau_t, in_taus, float(n_eff), who, ended, why)


def clear_side(order: float, err: float, threshold: float = ORDER_THRESHOLD, z: float = Z) -> str | None:
    """The rule itself on a finite <order> and error: ``vortex`` when |<order>| exceeds the
    threshold by z sigma, ``disordered`` when it stays below by as much, None between."""
    m = abs(order)
    if m - z * err > threshold:
        return "vortex"
    if m + z * err < threshold:
        return "disordered"
    return None


def classify_phase(order: Estimate, threshold: float = ORDER_THRESHOLD, z: float = Z,
                   err_factor: float = 1.0) -> str:
    """``disordered``, ``vortex`` or ``undetermined`` from <order> and its error (rule above),
    the error multiplied by ``err_factor`` (the factor by which it may read low)."""
    return decide_phase(order, threshold, z, err_factor=err_factor)[0]


def decide_phase(order: Estimate, threshold: float = ORDER_THRESHOLD, z: float = Z, *, err_factor: float = 1.0,
                 thirds: tuple[Estimate, Estimate] | None = None) -> tuple[str, str]:
    """(phase, note): the rule above on <order>, its error multiplied by ``err_factor``
    (1 in the summaries: the calibrated error is inflated on short windows already; a
    caller that wants the bound of the window's ``err_factor`` as well passes it); the
    note says why a phase is undetermined ('' when decided). ``thirds``, the estimates of
    the first and last thirds of a window whose order parameter drifts: the phase both
    agree on, 'undetermined' where they do not."""
    if not 0.0 < threshold < 1.0:
        raise ValueError(f"threshold = {threshold} must lie in (0, 1); the documented value is {ORDER_THRESHOLD}")
    if not np.isfinite(order.mean) or not np.isfinite(order.err):
        return "undetermined", "the order parameter has no finite mean and error"
    if order.n_eff < MIN_INDEPENDENT:
        return "undetermined", (f"the window holds {order.n_eff:.2g} independent samples of the order parameter, "
                                f"fewer than the {MIN_INDEPENDENT:g} the phase rule needs: measure longer")
    factor = err_factor if np.isfinite(err_factor) and err_factor > 1.0 else 1.0
    inflated = f" (x {factor:.2g}: the window is short)" if factor > 1.0 else ""
    if thirds is not None:
        sides = [clear_side(t.mean, t.err * factor, threshold, z) for t in thirds]
        if sides[0] is not None and sides[0] == sides[1]:
            return sides[0], ""
        return "undetermined", (f"the order parameter drifts from {thirds[0].mean:.3g} +- {thirds[0].err:.2g} "
                                f"(first third) to {thirds[1].mean:.3g} +- {thirds[1].err:.2g} (last third), "
                                f"not clearly on one side of the threshold {threshold:g} in both")
    side = clear_side(order.mean, order.err * factor, threshold, z)
    if side is not None:
        return side, ""
    return "undetermined", (f"|<order>| = {abs(order.mean):.3g} +- {order.err * factor:.2g}{inflated} lies within "
                            f"{z:g} errors of the threshold {threshold:g}")
