"""The measurement window of a run and the phase it is in.

Transient rule (documented, used by ``selfprop analyze``): samples before ``t_equil`` are
discarded (the study measures after about ten time units; a selfprop run dir gives its
scene's ``run.t_equil``), then MSER-5 (:func:`~selfprop.analysis.stats.mser_truncation`)
is applied to the energy E and to the order parameter, and the later of the two cuts
wins, since a vortex can keep building up after E has settled. MSER only searches the
first half of what is left, so a drift never eats the whole series.

Phase rule: from the signed time average of the order parameter
``<order> +- err`` (err from the integrated autocorrelation time),

* ``vortex`` when ``|<order>| - Z err > ORDER_THRESHOLD``,
* ``disordered`` when ``|<order>| + Z err < ORDER_THRESHOLD``,
* ``undetermined`` otherwise, or when the window holds fewer than ``MIN_INDEPENDENT``
  independent samples (n / 2 tau),

with ``ORDER_THRESHOLD = 0.25`` and ``Z = 2``. The threshold sits between the two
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

import numpy as np
from numpy.typing import ArrayLike

from selfprop.analysis.stats import Estimate, mser_truncation

ORDER_THRESHOLD = 0.25
Z = 2.0
MIN_INDEPENDENT = 5.0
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


def clear_side(order: float, err: float, threshold: float = ORDER_THRESHOLD, z: float = Z) -> str | None:
    """The rule itself on a finite <order> and error: ``vortex`` when |<order>| exceeds the
    threshold by z sigma, ``disordered`` when it stays below by as much, None between."""
    m = abs(order)
    if m - z * err > threshold:
        return "vortex"
    if m + z * err < threshold:
        return "disordered"
    return None


def classify_phase(order: Estimate, threshold: float = ORDER_THRESHOLD, z: float = Z) -> str:
    """``disordered``, ``vortex`` or ``undetermined`` from <order> and its error (rule above)."""
    if not 0.0 < threshold < 1.0:
        raise ValueError(f"threshold = {threshold} must lie in (0, 1); the documented value is {ORDER_THRESHOLD}")
    if not np.isfinite(order.mean) or not np.isfinite(order.err) or order.n_eff < MIN_INDEPENDENT:
        return "undetermined"
    return clear_side(order.mean, order.err, threshold, z) or "undetermined"
