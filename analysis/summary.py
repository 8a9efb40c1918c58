"""The summary of a run: the measuring window of its time series and the averages over
it, one schema for ``selfprop run``, resumed runs, sweep steps and (its averages)
``selfprop analyze``.

A summary is derived from a finished run's files (thermo.parquet, scene.json, run.json)
and written beside them as summary.json, with two identities: the run's (``identity``,
the physics) and the analysis's own (``analysis``, :func:`analysis_hash`: the sources of
this module and of everything it imports). A summary whose analysis identity is not the
current one is recomputed from the run's files (:func:`current_summary`), without
LAMMPS: a changed analysis rule re-analyses, and nothing else does.
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path
from typing import Any, TypedDict, cast

import numpy as np
import pandas as pd

from selfprop.analysis.balance import energy_balance
from selfprop.analysis.stats import Estimate, mean_with_error
from selfprop.analysis.steady import (
    NOT_APPLICABLE,
    decide_phase,
    measurement_start,
    phase_rule_exclusions,
    transient_end,
)
from selfprop.analysis.verdict import TABLE_SERIES, judge_table, needs_more, table_series
from selfprop.files import finite_or_null, write_json
from selfprop.layout import SUMMARY, THERMO_TABLES
from selfprop.provenance import source_hash
from selfprop.scene import Scene

log = logging.getLogger(__name__)

#: the summary's code identity is the import closure of this module
ANALYSIS_MODULES = (__name__,)
#: what a run's record (run.json) passes on to its summary as it is
RECORD_FIELDS = ("wall_time_s", "np", "resumed", "t_offset")

#: quantities averaged over the window, and the thermo column each comes from: the series the
#: verdict judges (every average is judged, analysis/verdict.py)
OBSERVABLES = TABLE_SERIES


class Measured(TypedDict):
    """How a run measured until steady went (:func:`measurement_of`)."""

    t_run: float
    t_max: float
    stopped: str
    reason: str
    extensions: int


class Summary(TypedDict, total=False):
    """summary.json: one schema for every run, sweep step and analysed run (written and read
    by this module). Each observable of :data:`OBSERVABLES` comes as ``X``, ``X_err`` and
    ``X_tau``; a number a run cannot define is null, with its reason in ``null_reasons``."""

    # the scene's numbers, and the window
    N: int
    C: float
    L: float
    gamma: float
    a: float
    Y: float
    t_start: float | None
    t_end: float
    n_samples: int
    # the averages
    E: float | None
    E_err: float | None
    E_tau: float | None
    KE: float | None
    KE_err: float | None
    KE_tau: float | None
    E_el: float | None
    E_el_err: float | None
    E_el_tau: float | None
    M: float | None
    M_err: float | None
    M_tau: float | None
    abs_M: float | None
    abs_M_err: float | None
    abs_M_tau: float | None
    order: float | None
    order_err: float | None
    order_tau: float | None
    abs_order: float | None
    abs_order_err: float | None
    abs_order_tau: float | None
    P_in: float | None
    P_in_err: float | None
    P_in_tau: float | None
    P_diss: float | None
    P_diss_err: float | None
    P_diss_tau: float | None
    n_contacts: float | None
    n_contacts_err: float | None
    n_contacts_tau: float | None
    En: float | None
    En_err: float | None
    max_overlap: float
    balance_residual: float | None
    # the verdict (analysis/verdict.py) and the phase (analysis/steady.py)
    steady: bool | None
    steady_note: str
    warnings: list[str]
    failed: list[str]
    too_short: list[str]
    judged: list[str]
    err_factor: float
    autocorr_times: float | None
    phase: str
    phase_note: str
    null_reasons: dict[str, str]
    measured: Measured
    # the run's record (run.json) and both identities
    identity: str | None
    analysis: str
    wall_time_s: float
    np: int
    resumed: list[dict[str, Any]]
    t_offset: float
    # a sweep step's place in its chain, and the refined leg it belongs to (workflows/refine.py)
    index: int
    direction: str
    value: float
    refine_step: float
    refine_chain: str
    refine_folder: str
    # a run LAMMPS stopped with an ERROR (analysis/pipeline.py)
    crashed: bool
    crash: str


def measuring_window(df: pd.DataFrame, scene: Scene) -> pd.DataFrame:
    """The rows a run's averages are taken over. A run measured until steady cuts its
    transient where the data say it ended (analysis/steady.py :func:`transient_end`, on E
    and the order parameter), not before t_equil; a fixed run applies :func:`steady_state`."""
    if not scene.run.until_steady:
        return steady_state(df, scene.run.t_equil)
    after = df[df["time"] >= scene.run.t_equil - 1e-9 * max(1.0, scene.run.t_equil)]
    series = {k: after[k].to_numpy(float) for k in ("E", "order") if k in after}
    cut = transient_end(after["time"].to_numpy(float), series) if len(after) and series else None
    return after.iloc[cut.index:] if cut is not None else after


def measure_more(df: pd.DataFrame, scene: Scene) -> tuple[bool, float, str]:
    """Whether a run measured until steady has earned its verdict, and if not roughly how
    much longer to measure and why (analysis/verdict.py :func:`needs_more`, on the window
    and the series the summary averages and judges)."""
    window = measuring_window(df, scene)
    if len(window) < 2:
        return False, scene.run.t_measure, "the measuring window holds fewer than two thermo rows"
    return needs_more(window["time"].to_numpy(float), table_series(window, OBSERVABLES))


def measurement_of(df: pd.DataFrame, scene: Scene, extensions: int) -> Measured:
    """How long a run measured until steady ran, and why it stopped: ``steady`` (the window
    earned its verdict), ``cap`` (it reached run.t_max first) or ``no help`` (measuring
    longer cannot mend what failed), with the reason; ``extensions``: the chunks it was
    extended by."""
    enough, _, reason = measure_more(df, scene)
    t_run = float(df["time"].iloc[-1]) if len(df) else 0.0
    stopped = "steady" if enough else ("cap" if t_run >= scene.run.t_max * (1 - 1e-9) else "no help")
    return Measured(t_run=t_run, t_max=scene.run.t_max, stopped=stopped, reason=reason, extensions=extensions)


def steady_state(df: pd.DataFrame, t_equil: float) -> pd.DataFrame:
    """Rows of the measurement window: the transient rule of analysis/steady.py (after
    t_equil, and after the later MSER-5 cut of E and of the order parameter), the one
    rule that ``selfprop analyze`` applies too."""
    series = {k: df[k].to_numpy() for k in ("E", "order") if k in df}
    return df.iloc[measurement_start(df["time"].to_numpy(), series, t_equil):]


#: the power averages (fix ave/time over each thermo interval), and why they can be missing
POWER_COLUMNS = ("P_in_avg", "P_diss_avg")
NO_POWER_AVERAGE = ("the measuring window holds no complete power average (one thermo interval): LAMMPS prints "
                    "0 for P_in and P_diss before its first average ends")


def averaged_power_rows(window: pd.DataFrame, driven: bool) -> np.ndarray:
    """The rows of ``window`` whose power averages are averages: fix ave/time prints 0
    until its first interval ends (the first row of a run, of a resumed run), which in a
    driven run is no value of P_in (a moving disk is pushed), so those rows are left out.
    In an undriven run a zero is a value (nothing pushes)."""
    if not driven or "P_in_avg" not in window:
        return np.ones(len(window), dtype=bool)
    return window["P_in_avg"].to_numpy(float) != 0.0


def window_averages(window: pd.DataFrame, *, driven: bool = False) -> dict[str, Any]:
    """The averages of a measuring window, with ``_err`` and ``_tau`` (non-finite samples
    left out), its verdict (analysis/verdict.py: ``steady``, ``steady_note``, ``warnings``,
    ``failed``, ``too_short``, ``err_factor``), the phase (analysis/steady.py's
    :func:`decide_phase`, with ``phase_note`` where it is undetermined) and the energy balance:
    what ``selfprop run``, sweep steps and ``selfprop analyze`` report under the same names. ``balance_residual`` is
    (injected - dissipated - (E_end - E_start)) / throughput over the window
    (selfprop.analysis.balance.Balance), NaN where the window cannot give it. ``driven``: the
    run has a drive, so a power average of exactly 0 is one not yet computed
    (:func:`averaged_power_rows`); P_in and P_diss are NaN when no row has one."""
    out: dict[str, Any] = {}
    order: tuple[np.ndarray, Estimate] | None = None
    averaged = averaged_power_rows(window, driven)
    for name, col in OBSERVABLES.items():
        if col not in window:
            continue
        x = window[col].to_numpy(float)
        if col in POWER_COLUMNS:
            x = x[averaged]
            if x.size == 0:  # a driven window shorter than one averaging interval
                out[name] = out[f"{name}_err"] = out[f"{name}_tau"] = math.nan
                continue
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


def summarize(df: pd.DataFrame, scene: Scene) -> Summary:
    """The summary of a run's thermo table, for ``selfprop run``, sweep steps and resumed runs.

    ``balance_residual`` is the energy balance over the measuring window,
    (injected - dissipated - (E_end - E_start)) / throughput (selfprop.analysis.balance.Balance):
    0 for an exact integration of a steady state. The phase follows analysis/steady.py.
    Quantities a run cannot define (an error from one sample) are null, with the reason
    in ``null_reasons``: summary.json is strict JSON."""
    ss = measuring_window(df, scene)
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
    out.update(window_averages(ss, driven=scene.drive.a > 0))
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
    no_power = {k: NO_POWER_AVERAGE for k in ("P_in", "P_in_err", "P_in_tau", "P_diss", "P_diss_err", "P_diss_tau")}
    out = finite_or_null(out, {"balance_residual": f"{few}, or no injected or dissipated energy",
                               **(no_power if "P_in" in out and not math.isfinite(out["P_in"]) else {}), "*": few})
    if out.get("steady", False) is None:
        # every null of summary.json has its reason: a verdict too short to judge, or with nothing judged
        out.setdefault("null_reasons", {})["steady"] = out.get("steady_note", "")
    return out


def analysis_hash() -> str:
    """The analysis's identity: the sources of this module and of everything it imports."""
    return source_hash(ANALYSIS_MODULES)


def summary_of_run(df: pd.DataFrame, scene: Scene, record: dict[str, Any]) -> Summary:
    """The summary of a finished run, from its thermo table, its scene and its record
    (run.json): :func:`summarize` over the rows (their clock shifted to start at 0 when the
    run continued another, ``t_offset``), the record's fields, and both identities."""
    t_offset = record.get("t_offset")
    rows = df.assign(time=df["time"] - t_offset) if t_offset is not None else df
    out: dict[str, Any] = dict(summarize(rows, scene))
    if scene.run.until_steady:
        out["measured"] = measurement_of(rows, scene, len(record.get("extended", [])))
    out.update({k: record[k] for k in RECORD_FIELDS if k in record})
    out.update(record.get("extra") or {})
    out["identity"] = record.get("identity")
    out["analysis"] = analysis_hash()
    return cast(Summary, out)


def load_summary(directory: str | Path) -> Summary | None:
    """summary.json of a run directory as written (None when missing or unreadable)."""
    try:
        data = json.loads((Path(directory) / SUMMARY).read_text())
    except (OSError, ValueError):
        return None
    return cast(Summary, data) if isinstance(data, dict) else None


def write_summary(directory: str | Path, summary: Summary) -> None:
    write_json(Path(directory) / SUMMARY, dict(summary))


def is_current(summary: Summary | None, record: dict[str, Any]) -> bool:
    """Whether a run's summary.json is the current analysis of the run ``record`` describes."""
    return summary is not None and summary.get("identity") == record.get("identity") \
        and summary.get("analysis") == analysis_hash()


def current_summary(directory: str | Path, scene: Scene, record: dict[str, Any]) -> tuple[Summary, bool]:
    """The summary of the finished run in ``directory`` (``record``: its run.json) under
    the current analysis, and whether it had to be derived now: a summary of another run
    or of another analysis, or none (a run killed after its record), is recomputed from
    thermo.parquet and written."""
    d = Path(directory)
    summary = load_summary(d)
    if summary is not None and is_current(summary, record):
        return summary, False
    summary = summary_of_run(pd.read_parquet(d / THERMO_TABLES[0]), scene, record)
    write_summary(d, summary)
    log.debug("%s: summary derived from its files (analysis %s)", d, summary["analysis"])
    return summary, True
