"""Statistics across the runs of a seed ensemble: K runs of one scene that differ only in
``disks.seed``.

A run's quoted error (``E_err``, from the autocorrelation of its own time series) says
how far its mean would move in a longer run of the same trajectory; whether it also
says how far another trajectory's mean lies is what an ensemble measures. For K run
summaries, :func:`aggregate` gives, for each quantity, the across-seed mean, the spread
(std, ddof = 1), the standard error of the mean ``seed_err`` = spread / sqrt(K), the mean
within-run error ``within_err``, and ``ratio`` = spread / within_err: 1 when the
within-run errors hold, above 1 when runs differ by more than their own errors say.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

#: what an ensemble reports by default: the energy, |M| and the order parameter
QUANTITIES = ("E", "abs_M", "order")


def _number(x: Any) -> float:
    return float(x) if isinstance(x, int | float) and not isinstance(x, bool) else math.nan


def aggregate(summaries: Sequence[Mapping[str, Any]], quantities: Sequence[str] = QUANTITIES) -> dict[str, Any]:
    """Across-run statistics of ``summaries`` (run summaries, one per seed): per quantity
    ``mean``, ``spread``, ``seed_err``, ``within_err``, ``ratio``, ``n`` (runs with a
    finite value; the spread and what follows from it need two), and the verdict of the
    windows: ``steady`` (every run's window), ``n_not_steady``, ``not_steady`` (their
    positions), ``warnings`` and ``failed`` (each with the number of runs that gave it),
    ``phases`` (count per phase)."""
    k = len(summaries)
    if k < 1:
        raise ValueError("an ensemble needs at least one run")
    out: dict[str, Any] = {"n_runs": k}
    for q in quantities:
        vals = np.array([_number(s.get(q)) for s in summaries])
        errs = np.array([_number(s.get(f"{q}_err")) for s in summaries])
        ok = np.isfinite(vals)
        n = int(ok.sum())
        mean = float(np.mean(vals[ok])) if n else math.nan
        spread = float(np.std(vals[ok], ddof=1)) if n >= 2 else math.nan
        fe = errs[ok & np.isfinite(errs)]
        within = float(np.mean(fe)) if fe.size else math.nan
        out[q] = {"mean": mean, "spread": spread, "seed_err": spread / math.sqrt(n) if n >= 2 else math.nan,
                  "within_err": within, "ratio": spread / within if within > 0 else math.nan, "n": n}
    not_steady = [i for i, s in enumerate(summaries) if not s.get("steady", True)]
    out["steady"] = not not_steady
    out["n_not_steady"] = len(not_steady)
    out["not_steady"] = not_steady
    for key in ("warnings", "failed"):
        c: Counter[str] = Counter(str(w) for s in summaries for w in (s.get(key) or []))
        out[key] = [{"text": w, "runs": n} for w, n in sorted(c.items())]
    out["phases"] = dict(sorted(Counter(str(s.get("phase", "undetermined")) for s in summaries).items()))
    return out
