"""The study's results from sweep tables: phases, gamma_c, the state equation, scaling laws.

Inputs are the per-step rows of :func:`selfprop.workflows.sweep.run_sweep` (one row per
run with ``order``, ``order_err``, ``E``, ``E_err``, ``N``, ``C``, ``L``, ``a``,
``gamma``, ``direction``, ``chain``). Everything here is a pure function of such tables.

Rows carry the verdict of their window (``steady``, ``failed``: analysis/verdict.py). The
fits (state equation, gamma_c of a leg, hence the scaling law) use the steady rows only and
record how many they left out and why (``n_excluded``, ``excluded``). Where too few steady
rows are left to fit at all, they fit every row and say so (``steady_only = False``): a
number from windows that are not steady is never given without that mark.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import pandas as pd

from selfprop.analysis.seeds import aggregate
from selfprop.analysis.steady import ORDER_THRESHOLD, clear_side
from selfprop.analysis.verdict import exclusion_note, steady_flags

#: The phase rule of analysis/steady.py: vortex when |<order>| exceeds the threshold by
#: Z standard errors, disordered when it stays below by as much (one rule, one place).
VORTEX_THRESHOLD = ORDER_THRESHOLD


def clear_phase(order: float | None, order_err: float | None, threshold: float = VORTEX_THRESHOLD) -> str | None:
    """'vortex' or 'disordered' where |<order>| lies beyond the threshold by Z sigma
    (analysis/steady.py's rule), None where it does not or the order is not finite."""
    if order is None or not np.isfinite(order):
        return None
    return clear_side(order, order_err if order_err is not None and np.isfinite(order_err) else 0.0, threshold)


def phase_of(order: float, order_err: float, threshold: float = VORTEX_THRESHOLD) -> str:
    """The phase of a run from its signed <order> and error (analysis/steady.py's rule).

    A sweep must put every step on one side of gamma_c, so a step the rule leaves
    undetermined (|<order>| within Z sigma of the threshold) is assigned by its mean;
    only a non-finite order stays 'undetermined' (the one vocabulary: analysis/steady.py's)."""
    if not np.isfinite(order):
        return "undetermined"
    clear = clear_phase(order, order_err, threshold)
    if clear is not None:
        return clear
    return "vortex" if abs(order) > threshold else "disordered"


def _tags(cell: object) -> tuple[str, ...]:
    """The tags of a ``failed`` or ``too_short`` cell (a list, or nothing in older tables)."""
    return tuple(str(t) for t in cell) if isinstance(cell, list | tuple | np.ndarray) else ()


@dataclass(frozen=True)
class Selection:
    """The rows a fit uses, and what it says about the rows it left out."""

    rows: pd.DataFrame
    n_excluded: int
    excluded: str  # 'k of n windows not steady (reasons)', '' when none
    steady_only: bool  # False: too few steady rows, every row was used


def steady_selection(table: pd.DataFrame, minimum: int,
                     spans: tuple[Callable[[pd.DataFrame], bool], str] | None = None) -> Selection:
    """The steady rows of ``table`` when at least ``minimum`` of them are and (``spans``:
    a test and what it asks) they still span what the fit needs, else every row
    (``steady_only = False``). Tables without a ``steady`` column (older sweeps) count as
    steady; within one, only ``True`` does (a window too short to judge, ``None``, has not
    earned it: analysis/verdict.py). A fit over two steady steps on one side of a crossing,
    or over one packing fraction, would quote a number the steady windows cannot give."""
    if "steady" not in table or not len(table):
        return Selection(table, 0, "", True)
    ok = steady_flags(table["steady"])
    none = pd.Series([[]] * len(table), index=table.index)
    tags = zip(table.get("failed", none), table.get("too_short", none), strict=True)
    failed = [() if good else (*_tags(f), *_tags(s)) or ("not steady",) for good, (f, s) in zip(ok, tags, strict=True)]
    note = exclusion_note(failed)
    if int(ok.sum()) >= minimum and (spans is None or spans[0](table[ok])):
        return Selection(table[ok], int((~ok).sum()), note, True)
    why = "too few steady to fit" if int(ok.sum()) < minimum or spans is None else f"the steady ones {spans[1]}"
    return Selection(table, 0, f"{note}: {why}, every window used" if note else "", False)


def add_phases(table: pd.DataFrame, threshold: float = VORTEX_THRESHOLD) -> pd.DataFrame:
    """The ``phase`` column by :func:`phase_of`. Steps that are not steady keep a phase, as
    a sweep must put every step on one side of gamma_c; their ``steady`` column stays beside
    it, and the fits below leave them out."""
    t = table.copy()
    t["phase"] = [phase_of(o, e, threshold) for o, e in zip(t["order"], t["order_err"], strict=True)]
    return t


@dataclass(frozen=True)
class Transition:
    L: float
    C: float
    a: float
    Y: float
    direction: str
    gamma_c: float
    gamma_c_err: float
    bracket: tuple[float, float]
    found: bool  # False: no change of phase inside the swept range (gamma_c is a bound)
    method: str = "crossing"  # "sigmoid" (fit over the leg) or "crossing" (bracketing steps)
    bound: str = ""  # when not found: "above" (gamma_c > gamma_c field) or "below" (<)
    gamma_c_first: float = math.nan  # where |<order>| first crosses the threshold along the leg
    n_excluded: int = 0  # steps of the leg left out as not steady
    excluded: str = ""  # how many and why (analysis/phase.py docstring)
    steady_only: bool = True
    seed: int | None = None  # the chain's disks.seed where the sweep has a seed grid axis

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _both_phases(rows: pd.DataFrame, threshold: float) -> bool:
    """Whether ``rows`` hold a vortex and a disordered step: a crossing to locate."""
    phases = {phase_of(abs(o), e, threshold) for o, e in zip(rows["order"], rows["order_err"], strict=True)}
    return {"vortex", "disordered"} <= phases


def transition(steps: pd.DataFrame, direction: str, threshold: float = VORTEX_THRESHOLD) -> Transition | None:
    """gamma_c along one direction of one chain.

    Up: raising gamma, the vortex appears; down: lowering it, the vortex goes. Near
    gamma_c a small system is intermittent (the vortex forms, breaks up, forms again), so
    where |<order>| first crosses the threshold is itself a random variable whose spread
    the bracketing steps do not show. gamma_c is therefore taken from a fit of a logistic
    curve lo + (hi - lo) / (1 + exp(-(gamma - g_m) / w)) to |<order>| over the whole leg
    (weights 1/err^2, covariance scaled by max(chi2/dof, 1), so the scatter of
    intermittent steps widens the error): gamma_c is where the fitted curve crosses the
    threshold, its error the propagated fit error, the step width / sqrt(12) and the
    distance to the first crossing, in quadrature. Where the fit fails
    or does not cross, gamma_c falls back to the linear interpolation between the two
    steps that bracket the first crossing (``method = "crossing"``).
    """
    s = steps[steps["direction"] == direction].sort_values("gamma", ascending=direction == "up")
    if direction == "down":
        # the down leg starts from the top state of the up leg, include it as its start
        top = steps[steps["direction"] == "up"].sort_values("gamma").tail(1)
        s = pd.concat([top, s])
    if len(s) < 2:
        return None
    sel = steady_selection(s, 2, (lambda r: _both_phases(r, threshold), "lie on one side of the crossing"))
    s = sel.rows
    g = s["gamma"].to_numpy(float)
    o = np.abs(s["order"].to_numpy(float))
    oe = s["order_err"].to_numpy(float)
    phases = [phase_of(x, e, threshold) for x, e in zip(o, oe, strict=True)]
    target = "vortex" if direction == "up" else "disordered"
    first = s.iloc[0]
    meta: dict[str, Any] = {"L": float(first["L"]), "C": float(first["C"]), "a": float(first["a"]),
            "Y": float(first.get("Y", math.nan)), "direction": direction,
            "n_excluded": sel.n_excluded, "excluded": sel.excluded, "steady_only": sel.steady_only,
            "seed": _seed_of(first)}
    idx = next((i for i, p in enumerate(phases) if p == target), None)
    if idx is None or idx == 0:
        # no transition inside the range: the range end as a bound, and on which side
        edge = float(g[-1] if idx is None else g[0])
        up = direction == "up"
        # up, never a vortex: above the top; up, a vortex from the start: below the bottom;
        # down, the vortex never went: below the bottom; down, none to lose: above the top
        bound = "above" if (up and idx is None) or (not up and idx == 0) else "below"
        edge = float(g.max() if bound == "above" else g.min())
        return Transition(**meta, gamma_c=edge, gamma_c_err=math.nan, bracket=(edge, edge), found=False,
                          bound=bound)
    g0, g1, o0, o1 = g[idx - 1], g[idx], o[idx - 1], o[idx]
    width = abs(g1 - g0)
    if o1 != o0:
        f = float(np.clip((threshold - o0) / (o1 - o0), 0.0, 1.0))
    else:
        f = 0.5
    gc = g0 + f * (g1 - g0)
    # d gc / d o0 and d gc / d o1 of the linear interpolation
    if o1 != o0:
        d0 = (g1 - g0) * (threshold - o1) / (o1 - o0) ** 2
        d1 = -(g1 - g0) * (threshold - o0) / (o1 - o0) ** 2
        stat = math.hypot(d0 * oe[idx - 1], d1 * oe[idx])
    else:
        stat = width / 2
    err = math.hypot(width / math.sqrt(12.0), min(stat, width / 2))
    bracket = (float(g0), float(g1))
    fit = _sigmoid_crossing(g, o, oe, threshold)
    if fit is not None:
        gfit, efit = fit
        step = float(np.median(np.abs(np.diff(np.sort(g)))))
        # where the leg first crossed and where the fitted curve crosses differ by the
        # intermittency of that leg: a systematic part of the error
        err_fit = math.sqrt(efit**2 + (step / math.sqrt(12.0)) ** 2 + (gfit - gc) ** 2)
        return Transition(**meta, gamma_c=gfit, gamma_c_err=err_fit,
                          bracket=bracket, found=True, method="sigmoid", gamma_c_first=float(gc))
    return Transition(**meta, gamma_c=float(gc), gamma_c_err=float(err), bracket=bracket, found=True,
                      gamma_c_first=float(gc))


def _logistic(x: np.ndarray, lo: float, hi: float, gm: float, w: float) -> np.ndarray:
    return lo + (hi - lo) / (1.0 + np.exp(-(x - gm) / w))


def _sigmoid_crossing(g: np.ndarray, o: np.ndarray, oe: np.ndarray, threshold: float) -> tuple[float, float] | None:
    """Where a logistic fit of |<order>|(gamma) crosses the threshold, and its error."""
    import warnings

    from scipy.optimize import OptimizeWarning, curve_fit

    if len(g) < 5:
        return None
    order = np.argsort(g)
    x, y = g[order], o[order]
    # a step's error bar is floored at 0.02: |<order>| of a gas is not known better than that
    sig = np.maximum(oe[order], 0.02)
    span = float(x[-1] - x[0])
    p0 = [float(min(y.min(), threshold * 0.5)), float(max(y.max(), threshold * 1.5)),
          float(x[np.argmin(np.abs(y - threshold))]), span / 10]
    bounds = ([0.0, threshold, float(x[0]), span / 200], [threshold, 1.0, float(x[-1]), span])
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", OptimizeWarning)
            popt, pcov = curve_fit(_logistic, x, y, p0=p0, sigma=sig, absolute_sigma=True, bounds=bounds,
                                   maxfev=20000)
    except (RuntimeError, ValueError):
        return None
    # scatter beyond the error bars (intermittent steps) widens the error; never narrows it
    chi2 = float(np.sum(((y - _logistic(x, *popt)) / sig) ** 2)) / max(len(x) - 4, 1)
    pcov = pcov * max(chi2, 1.0)
    lo, hi = float(popt[0]), float(popt[1])
    if not (lo < threshold < hi) or not np.all(np.isfinite(pcov)):
        return None

    def crossing(p: np.ndarray) -> float:
        return float(p[2] + p[3] * math.log((threshold - p[0]) / (p[1] - threshold)))

    gc = crossing(popt)
    if not x[0] <= gc <= x[-1]:
        return None
    # delta method with a numerical gradient
    grad = np.zeros(4)
    for k in range(4):
        h = 1e-6 * max(abs(popt[k]), 1e-3)
        up, dn = popt.copy(), popt.copy()
        up[k] += h
        dn[k] -= h
        try:
            grad[k] = (crossing(up) - crossing(dn)) / (2 * h)
        except ValueError:
            return None
    var = float(grad @ pcov @ grad)
    # a fit that cannot place gamma_c within a quarter of the leg says nothing the
    # bracketing steps do not
    if not math.isfinite(var) or var < 0 or math.sqrt(var) > span / 4:
        return None
    return gc, math.sqrt(var)


def _seed_of(row: pd.Series) -> int | None:
    """The seed of a sweep row: its ``grid_seed`` column (a disks.seed grid axis), if any."""
    v = row.get("grid_seed")
    return int(v) if v is not None and isinstance(v, int | float | np.integer | np.floating) and np.isfinite(v) \
        else None


def transitions(table: pd.DataFrame, threshold: float = VORTEX_THRESHOLD) -> list[Transition]:
    """gamma_c of every chain and leg (one chain, one seed: :func:`transition`)."""
    out = []
    for _, chain in table.groupby("chain", sort=False):
        for direction in ("up", "down"):
            if (chain["direction"] == direction).any():
                t = transition(chain, direction, threshold)
                if t is not None:
                    out.append(t)
    return out


@dataclass(frozen=True)
class EnsembleTransition:
    """gamma_c of one (L, C, a, Y, direction) over the chains that differ only in their seed.

    ``gamma_c`` is the mean of the chains' gamma_c, ``gamma_c_seed_err`` their standard
    deviation / sqrt(n) (what the intermittency and the initial state do to gamma_c),
    ``gamma_c_fit_err`` the mean of the chains' own errors (:func:`transition`), and
    ``ratio`` = spread / gamma_c_fit_err (1 when the chains' errors hold). ``gamma_c_err``,
    what the figure and the scaling law use, is the seed error, floored at
    gamma_c_fit_err / sqrt(n) (three chains can agree by chance); from one chain, its fit error.

    ``found`` only when every chain found its transition inside the swept range; when some
    did not, the ensemble is a bound (``bound`` as :class:`Transition`: gamma_c is the
    range end) and ``gamma_c_found_mean`` gives the mean over the chains that found one."""

    L: float
    C: float
    a: float
    Y: float
    direction: str
    gamma_c: float
    gamma_c_err: float
    gamma_c_seed_err: float
    gamma_c_fit_err: float
    ratio: float
    n_seeds: int
    n_found: int
    found: bool
    bracket: tuple[float, float]  # the widest of the chains' brackets
    bound: str = ""
    gamma_c_found_mean: float = math.nan
    seeds: tuple[int | None, ...] = ()
    gamma_c_seeds: tuple[float, ...] = ()  # each chain's gamma_c (a bound where it found none)
    method: str = "ensemble"
    n_excluded: int = 0
    excluded: str = ""
    steady_only: bool = True

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def ensemble_transition(chains: list[Transition]) -> EnsembleTransition:
    """Aggregate the transitions of one leg over chains that differ only in their seed."""
    if not chains:
        raise ValueError("no transitions to aggregate")
    first = chains[0]
    key = (first.L, first.C, first.a, first.Y, first.direction)
    if any((t.L, t.C, t.a, t.Y, t.direction) != key for t in chains):
        raise ValueError(f"transitions of different (L, C, a, Y, direction) in one ensemble: {key}")
    found = [t for t in chains if t.found]
    n, nf = len(chains), len(found)
    # the one aggregation over seeds (workflows/ensemble.py), over the chains that found one
    stats = aggregate([{"gamma_c": t.gamma_c, "gamma_c_err": t.gamma_c_err} for t in found], ("gamma_c",)) \
        ["gamma_c"] if nf else {"mean": math.nan, "seed_err": math.nan, "within_err": math.nan, "ratio": math.nan}
    mean, seed_err, fit = stats["mean"], stats["seed_err"], stats["within_err"]
    common: dict[str, Any] = {
        "L": first.L, "C": first.C, "a": first.a, "Y": first.Y, "direction": first.direction,
        "gamma_c_seed_err": seed_err, "gamma_c_fit_err": fit, "ratio": stats["ratio"], "n_seeds": n, "n_found": nf,
        "bracket": (min(t.bracket[0] for t in chains), max(t.bracket[1] for t in chains)),
        "gamma_c_found_mean": mean, "seeds": tuple(t.seed for t in chains),
        "gamma_c_seeds": tuple(t.gamma_c for t in chains),
        "n_excluded": sum(t.n_excluded for t in chains),
        "excluded": "; ".join(dict.fromkeys(t.excluded for t in chains if t.excluded)),
        "steady_only": all(t.steady_only for t in chains),
    }
    if nf == n:
        err = max(seed_err, fit / math.sqrt(n)) if nf >= 2 else fit
        return EnsembleTransition(**common, gamma_c=mean, gamma_c_err=err, found=True)
    missing = [t for t in chains if not t.found]
    # the side most chains without a transition lie on; the range end on that side
    sides = [t.bound for t in missing]
    bound = max(set(sides), key=sides.count)
    edge = max(t.gamma_c for t in missing) if bound == "above" else min(t.gamma_c for t in missing)
    return EnsembleTransition(**common, gamma_c=edge, gamma_c_err=math.nan, found=False, bound=bound)


def _grid_cols_without_seed(table: pd.DataFrame) -> list[str]:
    """The grid columns that name a sweep point, but for its seed: what a seed ensemble shares."""
    return sorted(c for c in table.columns if c.startswith("grid_") and c != "grid_seed")


def ensemble_transitions(table: pd.DataFrame, threshold: float = VORTEX_THRESHOLD) -> list[EnsembleTransition]:
    """:func:`ensemble_transition` of every leg: the chains of ``table`` grouped by their
    grid point without the seed (``grid_*`` columns other than ``grid_seed``) and by
    (L, C, a, Y, direction). A table without a seed axis gives one chain per ensemble."""
    grid_cols = _grid_cols_without_seed(table)
    groups: dict[tuple[Any, ...], list[Transition]] = {}
    for _, chain in table.groupby("chain", sort=False):
        row = chain.iloc[0]
        point = tuple((c, repr(row[c])) for c in grid_cols if not (isinstance(row[c], float) and math.isnan(row[c])))
        for t in transitions(chain, threshold):
            groups.setdefault((point, t.L, t.C, t.a, t.Y, t.direction), []).append(t)
    return [ensemble_transition(ts) for ts in groups.values()]


#: what :func:`seed_means` averages over seeds (the vortex's sense of rotation is chance,
#: so the order parameter counts by its modulus there: ``abs_order``)
SEED_MEAN_QUANTITIES = ("E", "En", "abs_M", "M", "order", "abs_order")


def seed_means(table: pd.DataFrame, quantities: Sequence[str] = SEED_MEAN_QUANTITIES) -> pd.DataFrame:
    """One row per (grid point without the seed, direction, gamma): each quantity's mean over
    the seeds that ran that step, with ``<q>_err`` the across-seed standard error where two
    or more did (``<q>_within_err`` the mean within-run error beside it, ``<q>_spread`` the
    seeds' standard deviation and ``<q>_ratio`` spread / within, as selfprop.workflows.ensemble's
    aggregate gives them; with one seed ``<q>_err`` stays the within-run error). The
    reproduction's windows are too short for a calibrated within-run error (its verdict is
    None there, docs/measurement.md), so this is the error a reproduction quotes for E.
    ``n_seeds`` counts the seeds of the step and ``complete`` says whether every seed of the
    point ran it (the coarse grid: yes; a refined value, which only the seeds whose bracket
    held it visit: usually not). ``phase`` is the seeds' common phase, or "mixed" where they
    disagree; ``steady`` holds when every window was steady. ``table`` needs ``phase``
    (:func:`add_phases`)."""
    t = table.copy()
    t["abs_order"] = t["order"].abs()
    t["abs_order_err"] = t["order_err"]
    keys = [*_grid_cols_without_seed(t), "L", "C", "a", "Y", "direction"]
    t["_gamma"] = t["gamma"].round(9)
    # the chains (seeds) of each row's point; transform, as NaN grid values are no index keys
    t["_seeds"] = t.groupby(keys, dropna=False)["chain"].transform("nunique") if "chain" in t else 1
    rows = []
    for k, g in t.groupby([*keys, "_gamma"], sort=False, dropna=False):
        cols = [c for c in (*quantities, *(f"{q}_err" for q in quantities), "steady") if c in g]
        stats = aggregate(g[cols].to_dict("records"), quantities)
        rec: dict[str, Any] = dict(zip([*keys, "gamma"], tuple(k), strict=True))
        for q in quantities:
            s = stats[q]
            rec[q] = s["mean"]
            rec[f"{q}_within_err"] = s["within_err"]
            rec[f"{q}_err"] = s["seed_err"] if s["n"] >= 2 else s["within_err"]
            rec[f"{q}_spread"], rec[f"{q}_ratio"] = s["spread"], s["ratio"]
        n = len(g)
        phases = set(g["phase"])
        rec["phase"] = phases.pop() if len(phases) == 1 else "mixed"
        rec["n_seeds"] = n
        rec["complete"] = bool(n >= g["_seeds"].iloc[0])
        rec["steady"] = bool(stats["steady"])
        rec["N"] = g["N"].iloc[0] if "N" in g else math.nan
        rows.append(rec)
    return pd.DataFrame(rows)


@dataclass(frozen=True)
class StateEquation:
    """En = E gamma / (N m a) = A (1/C - k) fitted over disordered runs; C0 = 1/k."""

    slope: float
    slope_err: float
    intercept: float
    intercept_err: float
    k: float
    C0: float
    C0_err: float
    n_runs: int
    chi2_dof: float
    C0_stat: float = math.nan  # bootstrap over runs
    C0_sys: float = math.nan  # jackknife over packing fractions (the fitted range)
    n_excluded: int = 0  # disordered runs left out as not steady
    excluded: str = ""
    steady_only: bool = True
    p_value: float = math.nan  # of chi2 (floored errors) with n_runs - 2 degrees of freedom

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _wfit(x: np.ndarray, y: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    A = np.column_stack([x, np.ones_like(x)])
    W = np.sqrt(w)
    coef, *_ = np.linalg.lstsq(A * W[:, None], y * W, rcond=None)
    resid = (y - A @ coef) * W
    dof = max(len(x) - 2, 1)
    chi2 = float(resid @ resid) / dof
    cov = np.linalg.inv((A * w[:, None]).T @ A) * max(chi2, 1.0)
    return coef, cov, chi2


#: below this packing fraction the mean free path approaches the box size (L = 15-25) and
#: wall collisions, which the kinetic argument leaves out, take over: fig2 at C = 0.1
STATE_EQUATION_C_MIN = 0.15


#: a fit whose chi2 has a smaller p-value than this does not describe the points within
#: their errors: Fig. 2 then shows the residuals, and the report says where they deviate
P_MISFIT = 0.01


def state_equation_rows(table: pd.DataFrame, c_min: float = STATE_EQUATION_C_MIN) -> Selection:
    """The runs the state equation is fitted over: disordered, C >= c_min, steady where enough are."""
    t = table[(table["phase"] == "disordered") & (table["a"] > 0) & (table["C"] >= c_min)]
    t = t[np.isfinite(t["En"]) & np.isfinite(t["En_err"])]
    # the same run reached through two sweeps (equal physics, equal result) counts once
    key = [c for c in ("L", "C", "a", "Y", "gamma", "direction", "index", "E") if c in t]
    t = t.drop_duplicates(subset=key)
    # the fit and its jackknife over packing fractions need three of them (C on the grid:
    # boxes of one nominal C differ in the last digits)
    return steady_selection(t, 3, (lambda r: r["C"].round(2).nunique() >= min(3, t["C"].round(2).nunique()),
                                   "cover fewer than three packing fractions"))


#: the relative floor of the state equation's errors (:func:`state_equation_errors`)
STATE_EQUATION_ERR_FLOOR = 0.02


def state_equation_errors(rows: pd.DataFrame) -> np.ndarray:
    """The errors the fit weights En by. Relative scatter between a, gamma, L at one C
    exceeds the statistical errors, so they are floored at 2 % of En; the floor also lies
    above the scatter of En across seeds, which the within-run errors of the reproduction's
    gas windows underestimate (the reproduction reports both: ``En_seed_scatter``)."""
    return np.maximum(rows["En_err"].to_numpy(float), STATE_EQUATION_ERR_FLOOR * np.abs(rows["En"].to_numpy(float)))


def state_equation(table: pd.DataFrame, n_boot: int = 2000, seed: int = 12345,
                   c_min: float = STATE_EQUATION_C_MIN) -> StateEquation:
    """Weighted straight-line fit of En against 1/C over the disordered runs with C >= c_min.
    C0's error combines a bootstrap over chains with a jackknife over the packing fractions."""
    sel = state_equation_rows(table, c_min)
    t = sel.rows
    if len(t) < 3 or t["C"].nunique() < 2:
        raise ValueError(f"state equation needs disordered runs at >= 2 packing fractions (have {len(t)} runs)")
    x = 1.0 / t["C"].to_numpy(float)
    y = t["En"].to_numpy(float)
    w = 1.0 / state_equation_errors(t) ** 2
    coef, cov, chi2 = _wfit(x, y, w)
    A, B = float(coef[0]), float(coef[1])
    rng = np.random.default_rng(seed)
    # resample whole chains: the steps of one chain continue each other and are correlated
    groups = t["chain"].to_numpy() if "chain" in t else np.arange(len(t))
    members = [np.flatnonzero(groups == g) for g in pd.unique(groups)]
    boots = []
    for _ in range(n_boot):
        pick = rng.integers(0, len(members), len(members))
        idx = np.concatenate([members[k] for k in pick])
        if np.unique(x[idx]).size < 2:
            continue
        c, _, _ = _wfit(x[idx], y[idx], w[idx])
        if c[1] != 0:
            boots.append(-c[0] / c[1])
    C0 = -A / B if B != 0 else math.nan
    C0_stat = float(np.std(boots, ddof=1)) if len(boots) > 10 else math.nan
    # the line is an approximation (chi2/dof >> 1): dropping one packing fraction at a
    # time (jackknife over C) measures how much C0 depends on the range fitted
    cs = np.unique(x)
    jack = []
    if cs.size >= 3:
        for c in cs:
            keep = x != c
            cj, _, _ = _wfit(x[keep], y[keep], w[keep])
            if cj[1] != 0:
                jack.append(-cj[0] / cj[1])
    n = len(jack)
    C0_sys = float(math.sqrt((n - 1) / n * np.sum((np.array(jack) - np.mean(jack)) ** 2))) if n >= 3 else 0.0
    C0_err = math.hypot(C0_stat, C0_sys)
    from scipy.stats import chi2 as chi2_dist

    dof = max(len(t) - 2, 1)
    p = float(chi2_dist.sf(chi2 * dof, dof))
    return StateEquation(A, math.sqrt(cov[0, 0]), B, math.sqrt(cov[1, 1]), -B / A, C0, C0_err, len(t), chi2,
                         C0_stat, C0_sys, sel.n_excluded, sel.excluded, sel.steady_only, p)


def state_equation_ranges(table: pd.DataFrame, n_boot: int = 400) -> list[dict[str, Any]]:
    """The straight line fitted over C up to each upper end of the grid (three packing
    fractions at least): C0, its error and chi2/dof against the range, which shows where the
    line holds and how far C0 moves with the range fitted."""
    rows = state_equation_rows(table).rows
    grid = sorted(rows["C"].round(2).unique())
    out = []
    for c_max in grid[2:]:
        try:
            fit = state_equation(table[table["C"].round(2) <= c_max], n_boot=n_boot)
        except ValueError:
            continue
        out.append({"C_max": float(c_max), "C0": fit.C0, "C0_err": fit.C0_err, "chi2_dof": fit.chi2_dof,
                    "p_value": fit.p_value, "n_runs": fit.n_runs})
    return out


def line_range(ranges: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The widest range of :func:`state_equation_ranges` over which the line describes its
    points within their errors (p-value of chi2 >= P_MISFIT); None where none does."""
    good = [r for r in ranges if math.isfinite(r["p_value"]) and r["p_value"] >= P_MISFIT]
    return max(good, key=lambda r: r["C_max"]) if good else None


def henderson_g(C: np.ndarray | float) -> np.ndarray:
    """The pair correlation at contact of hard disks at packing fraction C (Henderson 1975):
    g(2R) = (1 - 7C/16) / (1 - C)^2."""
    c = np.asarray(C, dtype=float)
    return (1.0 - 7.0 * c / 16.0) / (1.0 - c) ** 2


def enskog_fit(table: pd.DataFrame) -> dict[str, Any]:
    """The kinetic theory with the collision rate enhanced by the pair correlation at contact
    (Enskog): the mean free path goes as R / (C g(2R)), so En = A / (C g(C)) with
    Henderson's g, one parameter, over the same runs and errors as the straight line.
    chi2/dof of both over the whole range, to say which describes En(1/C)."""
    t = state_equation_rows(table).rows
    if len(t) < 3:
        return {"n_runs": len(t), "A": math.nan, "A_err": math.nan, "chi2_dof": math.nan, "line_chi2_dof": math.nan}
    C = t["C"].to_numpy(float)
    y = t["En"].to_numpy(float)
    w = 1.0 / state_equation_errors(t) ** 2
    f = 1.0 / (C * henderson_g(C))
    A = float(np.sum(w * y * f) / np.sum(w * f * f))
    chi2 = float(np.sum(w * (y - A * f) ** 2)) / max(len(t) - 1, 1)
    A_err = float(math.sqrt(max(chi2, 1.0) / np.sum(w * f * f)))
    _, _, line_chi2 = _wfit(1.0 / C, y, w)
    return {"n_runs": len(t), "A": A, "A_err": A_err, "chi2_dof": chi2, "line_chi2_dof": line_chi2,
            "C_range": [float(C.min()), float(C.max())]}


def state_equation_residuals(table: pd.DataFrame, fit: StateEquation,
                             c_min: float = STATE_EQUATION_C_MIN) -> pd.DataFrame:
    """The fitted runs with the line's value and the pull (En - line) / err of each, in the
    errors the fit used."""
    t = state_equation_rows(table, c_min).rows.copy()
    t["En_fit"] = fit.slope / t["C"] + fit.intercept
    t["En_fit_err"] = state_equation_errors(t)
    t["pull"] = (t["En"] - t["En_fit"]) / t["En_fit_err"]
    return t


def loglog_slope(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Slope of log y against log x with its standard error."""
    lx, ly = np.log(np.asarray(x, float)), np.log(np.asarray(y, float))
    if len(lx) < 3:
        return math.nan, math.nan
    A = np.column_stack([lx, np.ones_like(lx)])
    coef, *_ = np.linalg.lstsq(A, ly, rcond=None)
    resid = ly - A @ coef
    s2 = float(resid @ resid) / max(len(lx) - 2, 1)
    cov = np.linalg.inv(A.T @ A) * s2
    return float(coef[0]), float(math.sqrt(cov[0, 0]))


@dataclass(frozen=True)
class ScalingLaw:
    """gamma_c = K L^alpha C^beta a^delta, fitted in logs over found transitions."""

    direction: str
    K: float
    alpha: float
    alpha_err: float
    beta: float
    beta_err: float
    delta: float
    delta_err: float
    n: int
    rms_log_residual: float
    n_excluded: int = 0  # sweep steps the transitions left out as not steady
    steady_only: bool = True  # False: some transition was fitted over windows that are not steady

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def scaling_law(trans: Sequence[Transition | EnsembleTransition], direction: str = "up") -> ScalingLaw | None:
    rows = [t for t in trans if t.direction == direction and t.found and np.isfinite(t.gamma_c_err)]
    if len(rows) < 3:
        return None
    L = np.array([t.L for t in rows])
    C = np.array([t.C for t in rows])
    a = np.array([t.a for t in rows])
    g = np.array([t.gamma_c for t in rows])
    ge = np.array([t.gamma_c_err for t in rows])
    cols = [np.ones(len(rows))]
    names = ["K"]
    for arr, nm in ((L, "alpha"), (C, "beta"), (a, "delta")):
        if np.unique(arr).size > 1:
            cols.append(np.log(arr))
            names.append(nm)
    X = np.column_stack(cols)
    if len(rows) <= X.shape[1]:
        return None
    y = np.log(g)
    w = 1.0 / np.maximum(ge / g, 0.02) ** 2
    Wh = np.sqrt(w)
    coef, *_ = np.linalg.lstsq(X * Wh[:, None], y * Wh, rcond=None)
    resid = y - X @ coef
    dof = len(rows) - X.shape[1]
    chi2 = float((resid * Wh) @ (resid * Wh)) / dof
    cov = np.linalg.inv((X * w[:, None]).T @ X) * max(chi2, 1.0)
    vals = dict.fromkeys(("alpha", "beta", "delta"), 0.0)
    errs = dict.fromkeys(("alpha", "beta", "delta"), math.nan)
    for i, nm in enumerate(names[1:], start=1):
        vals[nm] = float(coef[i])
        errs[nm] = float(math.sqrt(cov[i, i]))
    return ScalingLaw(direction, float(math.exp(coef[0])), vals["alpha"], errs["alpha"], vals["beta"], errs["beta"],
                      vals["delta"], errs["delta"], len(rows), float(math.sqrt(np.mean(resid**2))),
                      sum(t.n_excluded for t in rows), all(t.steady_only for t in rows))


def gamma_c_error(t: Any) -> float:
    """The error of a transition's gamma_c: the ensemble (seed) error where the transition
    carries one, else the error of its own fit. Takes a Transition or its dict."""
    get = t.get if isinstance(t, dict) else (lambda k, d=None: getattr(t, k, d))
    for k in ("gamma_c_seed_err", "gamma_c_err"):
        v = get(k)
        if v is not None and math.isfinite(float(v)):
            return float(v)
    return math.nan


def bound_text(t: dict[str, Any]) -> str:
    """A gamma_c that is a bound (``found`` false) as the half line it lies on: '> 11' when
    no vortex formed (or none was lost) inside the swept range, '< 1' when it lies below."""
    return f"{'>' if t.get('bound') == 'above' else '<'} {t['gamma_c']:g}"


#: grid values closer than this (relative) are one grid point: the realised C of a
#: chain differs from its nominal one by the rounding of N (0.199 for 0.2)
GRID_RTOL = 0.02


def grid_value(x: float, grid: list[float]) -> float:
    """The point of ``grid`` that ``x`` realises (within GRID_RTOL), else ``x`` itself."""
    for g in grid:
        if abs(x - g) <= GRID_RTOL * abs(g):
            return g
    return x


def grid_of(values: list[float]) -> list[float]:
    """The distinct grid points among ``values`` (values within GRID_RTOL are one)."""
    out: list[float] = []
    for v in sorted(values):
        if not out or abs(v - out[-1]) > GRID_RTOL * abs(out[-1]):
            out.append(v)
    return out


SCALING_VARS = ("L", "C", "a")


@dataclass(frozen=True)
class LocalExponent:
    """d ln gamma_c / d ln x between neighbouring grid values x1 < x2 of one parameter
    (``var``: L, C or a), the others fixed (their values in L, C, a; the varied one is nan)."""

    var: str
    direction: str
    L: float
    C: float
    a: float
    x1: float
    x2: float
    exponent: float
    exponent_err: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def local_exponents(trans: Sequence[Transition | EnsembleTransition], var: str,
                    direction: str = "up") -> list[LocalExponent]:
    """The log-log slope of gamma_c between each pair of neighbouring grid values of ``var``
    at fixed other parameters, with the errors of both gamma_c propagated. Bounds (gamma_c
    outside the swept range) and transitions without an error give none."""
    if var not in SCALING_VARS:
        raise ValueError(f"var {var!r}: use one of {', '.join(SCALING_VARS)}")
    rows = [t for t in trans if t.direction == direction and t.found and gamma_c_error(t) > 0]
    grids = {v: grid_of([getattr(t, v) for t in rows]) for v in SCALING_VARS}
    others = [v for v in SCALING_VARS if v != var]
    groups: dict[tuple[float, ...], dict[float, list[Transition | EnsembleTransition]]] = {}
    for t in rows:
        key = (*(grid_value(getattr(t, v), grids[v]) for v in others), t.Y)
        groups.setdefault(key, {}).setdefault(grid_value(getattr(t, var), grids[var]), []).append(t)
    out = []
    for key, points in groups.items():
        # chains of several seeds at one grid point: their mean, with the larger of the
        # mean error / sqrt(n) and the seeds' standard error
        pts = []
        for x, ts in sorted(points.items()):
            g = np.array([t.gamma_c for t in ts])
            ge = np.array([gamma_c_error(t) for t in ts])
            sem = float(np.std(g, ddof=1) / math.sqrt(len(g))) if len(g) > 1 else 0.0
            pts.append((x, float(g.mean()), max(float(ge.mean()) / math.sqrt(len(g)), sem)))
        for (x1, g1, e1), (x2, g2, e2) in itertools.pairwise(pts):
            lx = math.log(x2 / x1)
            e = (math.log(g2) - math.log(g1)) / lx
            err = math.hypot(e1 / g1, e2 / g2) / abs(lx)
            fixed = dict(zip(others, key[:2], strict=True))
            out.append(LocalExponent(var, direction, fixed.get("L", math.nan), fixed.get("C", math.nan),
                                     fixed.get("a", math.nan), x1, x2, e, err))
    return sorted(out, key=lambda e: (e.L, e.C, e.a, e.x1))


@dataclass(frozen=True)
class ExponentRange:
    """The widest run of neighbouring grid intervals of ``var`` over which the local
    exponents, pooled over the other parameters (weighted mean, error scaled by
    max(chi2/dof, 1)), agree within 2 sigma from one interval to the next."""

    var: str
    direction: str
    lo: float
    hi: float
    exponents: list[tuple[float, float, float, float]]  # (x1, x2, pooled exponent, error) per interval
    n_intervals: int  # intervals inside [lo, hi]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def constant_exponent_range(exps: list[LocalExponent], z: float = 2.0) -> ExponentRange | None:
    """Where a power law in ``var`` is consistent with the local exponents; None when
    there are none (one grid value, or no two found transitions at neighbouring ones)."""
    if not exps:
        return None
    by: dict[tuple[float, float], list[LocalExponent]] = {}
    for e in exps:
        by.setdefault((e.x1, e.x2), []).append(e)
    pooled = []
    for (x1, x2), es in sorted(by.items()):
        v = np.array([e.exponent for e in es])
        w = 1.0 / np.maximum(np.array([e.exponent_err for e in es]), 1e-12) ** 2
        m = float(np.sum(w * v) / np.sum(w))
        chi2 = float(np.sum(w * (v - m) ** 2)) / max(len(v) - 1, 1)
        pooled.append((x1, x2, m, float(math.sqrt(max(chi2, 1.0) / np.sum(w)))))
    best = (0, 0)
    start = 0
    for i in range(1, len(pooled) + 1):
        ends = i == len(pooled)
        if not ends:
            (_, b2, m0, e0), (c1, _, m1, e1) = pooled[i - 1], pooled[i]
            agree = b2 == c1 and abs(m1 - m0) <= z * math.hypot(e0, e1)
        if ends or not agree:
            if i - start > best[1] - best[0]:
                best = (start, i)
            start = i
    inside = pooled[best[0]:best[1]]
    return ExponentRange(exps[0].var, exps[0].direction, inside[0][0], inside[-1][1], pooled, len(inside))


@dataclass(frozen=True)
class RangedScalingLaw:
    """The scaling law fitted over the transitions inside the ranges of L and C where the
    local exponents are constant (``ranges``: var -> ExponentRange dict, None where the
    variable has no local exponent and is not restricted)."""

    law: ScalingLaw | None
    ranges: dict[str, dict[str, Any] | None]
    n_left_out: int  # found transitions outside the ranges

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = dict(self.law.to_dict()) if self.law else {}
        d["ranges"] = self.ranges
        d["n_left_out"] = self.n_left_out
        return d


def scaling_law_in_range(trans: Sequence[Transition | EnsembleTransition], direction: str = "up",
                         variables: tuple[str, ...] = ("L", "C")) -> RangedScalingLaw:
    """:func:`scaling_law` over the range of each of ``variables`` where consecutive local
    exponents agree within 2 sigma (:func:`constant_exponent_range`)."""
    found = [t for t in trans if t.direction == direction and t.found]
    ranges: dict[str, ExponentRange | None] = {
        v: constant_exponent_range(local_exponents(trans, v, direction)) for v in variables}
    grids = {v: grid_of([getattr(t, v) for t in found]) for v in variables}

    def inside(t: Transition | EnsembleTransition) -> bool:
        for v, r in ranges.items():
            x = grid_value(getattr(t, v), grids[v])
            if r is not None and not r.lo <= x <= r.hi:
                return False
        return True

    kept = [t for t in found if inside(t)]
    return RangedScalingLaw(scaling_law(kept, direction), {v: r.to_dict() if r else None for v, r in ranges.items()},
                            len(found) - len(kept))
