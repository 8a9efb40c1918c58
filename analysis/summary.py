"""The summary of a run: the measuring window of its time series and the averages over
it, one schema for ``selfprop run``, resumed runs, sweep steps and (its averages)
``selfprop analyze``."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from selfprop.analysis.balance import energy_balance
from selfprop.analysis.stats import Estimate, mean_with_error
from selfprop.analysis.steady import NOT_APPLICABLE, decide_phase, measurement_start, phase_rule_exclusions
from selfprop.analysis.verdict import TABLE_SERIES, judge_table
from selfprop.rundir import finite_or_null
from selfprop.scene import Scene

#: quantities averaged over the window, and the thermo column each comes from: the series the
#: verdict judges (every average is judged, analysis/verdict.py)
OBSERVABLES = TABLE_SERIES


def steady_state(df: pd.DataFrame, t_equil: float) -> pd.DataFrame:
    """Rows of the measurement window: the transient rule of analysis/steady.py (after
    t_equil, and after the later MSER-5 cut of E and of the order parameter), the one
    rule that ``selfprop analyze`` applies too."""
    series = {k: df[k].to_numpy() for k in ("E", "order") if k in df}
    return df.iloc[measurement_start(df["time"].to_numpy(), series, t_equil):]


def window_averages(window: pd.DataFrame) -> dict[str, Any]:
    """The averages of a measuring window, with ``_err`` and ``_tau`` (non-finite samples
    left out), its verdict (analysis/verdict.py: ``steady``, ``steady_note``, ``warnings``,
    ``failed``, ``too_short``, ``err_factor``), the phase (analysis/steady.py's
    :func:`decide_phase`, with ``phase_note`` where it is undetermined) and the energy balance:
    what ``selfprop run``, sweep steps and ``selfprop analyze`` report under the same names. ``balance_residual`` is
    (injected - dissipated - (E_end - E_start)) / throughput over the window
    (selfprop.analysis.balance.Balance), NaN where the window cannot give it."""
    out: dict[str, Any] = {}
    order: tuple[np.ndarray, Estimate] | None = None
    for name, col in OBSERVABLES.items():
        if col not in window:
            continue
        x = window[col].to_numpy(float)
        x = x[np.isfinite(x)]
        if x.size == 0:
            continue
        est = mean_with_error(np.abs(x) if name.startswith("abs_") else x)
        out[name], out[f"{name}_err"], out[f"{name}_tau"] = est.mean, est.err, est.tau
        if name == "order":
            order = x, est
    verdict = judge_table(window, OBSERVABLES)
    out.update(verdict.to_dict())
    # decided whenever the data decide it; a drifting order parameter by its two thirds
    note = "the window has no order parameter"
    out["phase"] = "undetermined"
    if order is not None:
        x, est = order
        k = x.size // 3
        thirds = (mean_with_error(x[:k]), mean_with_error(x[-k:])) if "drift:order" in verdict.failed else None
        out["phase"], note = decide_phase(est, thirds=thirds)
    if note:
        out["phase_note"] = note
    balance = math.nan
    if len(window) >= 2 and {"time", "P_in_avg", "P_diss_avg", "E"} <= set(window):
        balance = energy_balance(window).residual
    out["balance_residual"] = balance
    return out


def summarize(df: pd.DataFrame, scene: Scene) -> dict[str, Any]:
    """The summary of a run's thermo table, for ``selfprop run``, sweep steps and resumed runs.

    ``balance_residual`` is the energy balance over the measuring window,
    (injected - dissipated - (E_end - E_start)) / throughput (selfprop.analysis.balance.Balance):
    0 for an exact integration of a steady state. The phase follows analysis/steady.py.
    Quantities a run cannot define (an error from one sample) are null, with the reason
    in ``null_reasons``: summary.json is strict JSON."""
    ss = steady_state(df, scene.run.t_equil)
    n = len(ss)
    out: dict[str, Any] = {
        "N": scene.N,
        "C": scene.C,
        "L": scene.box.lx,
        "gamma": scene.contact.gn,
        "a": scene.drive.a,
        "Y": scene.contact.Y,
        "t_start": float(ss["time"].iloc[0]) if n else float("nan"),
        "t_end": float(df["time"].iloc[-1]),
        "n_samples": n,
    }
    out.update(window_averages(ss))
    # the scene's boundary, as LAMMPS's flags: the phase rule's own test of where it applies,
    # so that `selfprop run` and `selfprop analyze` give a periodic box the same phase
    why_not = phase_rule_exclusions(boundary=("pp", "pp") if scene.box.periodic else ("ff", "ff"))
    if why_not:
        out["phase"], out["phase_note"] = NOT_APPLICABLE, "; ".join(why_not)
    if "max_overlap" in df:
        out["max_overlap"] = float(df["max_overlap"].max())
    if scene.drive.a > 0 and "E" in out:
        out["En"] = out["E"] * scene.contact.gn / (scene.N * scene.disks.m * scene.drive.a)
        out["En_err"] = out["E_err"] * scene.contact.gn / (scene.N * scene.disks.m * scene.drive.a)
    few = f"the measuring window holds {n} thermo row{'s' if n != 1 else ''}, too few for it"
    out = finite_or_null(out, {"balance_residual": f"{few}, or no injected or dissipated energy",
                               "*": few})
    if out.get("steady", False) is None:
        # every null of summary.json has its reason: a verdict too short to judge, or with nothing judged
        out.setdefault("null_reasons", {})["steady"] = out.get("steady_note", "")
    return out
