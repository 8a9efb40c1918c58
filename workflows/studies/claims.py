"""The study's claims, each with its measured value and a verdict computed from the data.

:func:`claims` reads the numbers of a reproduction's report (report.json) and returns one
row per claim of the 1995 study: the statement, the value measured here with its error,
the verdict (``confirmed``, ``refuted`` or ``not resolved``, with the reason) and the
figure that shows it. A claim is confirmed when the data agree with it beyond their
errors, refuted when they disagree beyond them, and not resolved when the grid of the
reproduction cannot decide (too few points, a bound instead of a value, errors too
wide). Every threshold is a constant of this module.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from selfprop.analysis.phase import gamma_c_error

CONFIRMED, REFUTED, UNRESOLVED = "confirmed", "refuted", "not resolved"
#: agreement and disagreement, in combined standard errors
Z_AGREE, Z_REFUTE = 2.0, 3.0
#: the study's state-equation result
C0_STUDY, C0_STUDY_ERR = 0.82, 0.01
#: a slope of log E against log gamma counts as -1 within this much beyond its errors: the
#: study's E ~ a/gamma is a scaling statement, not a measurement to the percent
SLOPE_TOLERANCE = 0.1
#: the scaling exponents of gamma_c ~ 1/(L^2 C^2), within this much beyond their errors
EXPONENT_TOLERANCE = 0.3
#: a straight line whose chi2/dof exceeds this does not describe the state equation's points
CHI2_DOF_MAX = 5.0
#: where the study puts the minimum of the transition lines
C_MIN_STUDY = 0.6
C_MIN_TOLERANCE = 0.1


def _num(x: Any) -> float:
    return float(x) if isinstance(x, int | float) and not isinstance(x, bool) and x is not None else math.nan


def _pm(x: float, e: float, nd: int = 2) -> str:
    if not math.isfinite(x):
        return "n/a"
    return f"{x:.{nd}f} ± {e:.{nd}f}" if math.isfinite(e) else f"{x:.{nd}f}"


def _row(claim: str, statement: str, measured: str, verdict: str, reason: str, figure: str,
         protocol: str = "") -> dict[str, Any]:
    return {"claim": claim, "statement": statement, "measured": measured, "verdict": verdict, "reason": reason,
            "figure": figure, "protocol": protocol}


def energy_scaling(r: dict[str, Any]) -> dict[str, Any]:
    """E ~ a/gamma in the gas: the log-log slope of E(gamma) over the disordered up steps, per a."""
    slopes = [s for s in r.get("E_gamma_loglog_slope", []) if s.get("n", 0) >= 3 and math.isfinite(_num(s["slope"]))]
    measured = "; ".join(f"a = {s['a']:g}: {_pm(_num(s['slope']), _num(s['slope_err']))}" for s in slopes)
    statement = "E is proportional to a/gamma in the disordered phase (log-log slope of E(gamma) = -1)"
    if not slopes:
        return _row("E ~ a/gamma", statement, "n/a", UNRESOLVED, "fewer than three disordered steps on any leg",
                    "fig1")
    off = [abs(_num(s["slope"]) + 1.0) - Z_AGREE * _num(s["slope_err"]) for s in slopes]
    bad = [s for s, o in zip(slopes, off, strict=True) if o > SLOPE_TOLERANCE]
    if bad:
        return _row("E ~ a/gamma", statement, measured, REFUTED,
                    f"the slope at a = {', '.join(format(s['a'], 'g') for s in bad)} differs from -1 by more than "
                    f"{SLOPE_TOLERANCE:g} beyond 2 sigma", "fig1")
    return _row("E ~ a/gamma", statement, measured, CONFIRMED,
                f"every slope ({len(slopes)} values of a) is -1 within {SLOPE_TOLERANCE:g} beyond 2 sigma", "fig1")


def state_equation(r: dict[str, Any]) -> dict[str, Any]:
    """The straight line En = A(1/C - k) and its zero C0 = 1/k against the study's 0.82 ± 0.01:
    C0 from the widest range of C over which the line describes its points (where the
    report gives that range), else from the fit over every run; beside it the Enskog form
    with Henderson's g over the whole range."""
    se = r.get("state_equation") or {}
    lr = r.get("state_equation_line_range")
    en = r.get("state_equation_enskog") or {}
    statement = f"En falls on one straight line in 1/C; C0 = {C0_STUDY:g} ± {C0_STUDY_ERR:g}"
    enskog = (f"; Enskog-Henderson chi2/dof = {_num(en.get('chi2_dof')):.3g} against the line's "
              f"{_num(en.get('line_chi2_dof')):.3g} over C = {en['C_range'][0]:.2g}-{en['C_range'][1]:.2g}"
              if en.get("C_range") else "")
    if lr is not None:
        c0, err, chi2 = _num(lr["C0"]), _num(lr["C0_err"]), _num(lr["chi2_dof"])
        every = _pm(_num(r.get("C0")), _num(r.get("C0_err")), 3)
        measured = (f"C0 = {_pm(c0, err, 3)} over C <= {lr['C_max']:g}, where the line holds (chi2/dof = "
                    f"{chi2:.3g}, {lr['n_runs']} runs); over every run {every}, chi2/dof = "
                    f"{_num(se.get('chi2_dof')):.3g}" + enskog)
    else:
        c0, err, chi2 = _num(r.get("C0")), _num(r.get("C0_err")), _num(se.get("chi2_dof"))
        measured = f"C0 = {_pm(c0, err, 3)}, chi2/dof = {chi2:.3g} over {se.get('n_runs', 0)} runs" + enskog
    if not math.isfinite(c0) or not math.isfinite(err):
        return _row("state equation", statement, measured, UNRESOLVED, "no fit of the state equation", "fig2")
    if lr is None and math.isfinite(chi2) and chi2 > CHI2_DOF_MAX:
        return _row("state equation", statement, measured, REFUTED,
                    f"the straight line describes no range of three packing fractions (chi2/dof = {chi2:.3g} over "
                    "all)", "fig2")
    z = abs(c0 - C0_STUDY) / math.hypot(err, C0_STUDY_ERR)
    where = f" over C <= {lr['C_max']:g}" if lr is not None else ""
    if z <= Z_AGREE:
        return _row("state equation", statement, measured, CONFIRMED,
                    f"the line holds{where}, and its C0 agrees with the study's ({z:.1f} sigma)", "fig2")
    if z > Z_REFUTE:
        return _row("state equation", statement, measured, REFUTED,
                    f"the line holds{where}, but its C0 differs from the study's by {z:.1f} sigma", "fig2")
    return _row("state equation", statement, measured, UNRESOLVED, f"C0{where} lies {z:.1f} sigma from the study's",
                "fig2")


def _trend_row(claim: str, statement: str, res: dict[str, Any] | None, unit: str, figure: str,
               protocol: str) -> dict[str, Any]:
    """A trend tallied over comparisons (workflows/studies/report.py ``_count``)."""
    if not res:
        return _row(claim, statement, "n/a", UNRESOLVED, f"no pair of {unit} to compare", figure, protocol)
    h, f, u = len(res["holds"]), len(res["fails"]), len(res["undecided"])
    h2, f2 = res["n_holds_2sigma"], res["n_fails_2sigma"]
    measured = f"holds in {h} of {h + f + u} {unit} ({h2} beyond 2 sigma), fails in {f} ({f2} beyond 2 sigma)"
    if h + f + u == 0:
        return _row(claim, statement, measured, UNRESOLVED, f"no pair of {unit} to compare", figure, protocol)
    if f2 == 0 and h2 > 0 and h2 >= f:
        return _row(claim, statement, measured, CONFIRMED, "no comparison fails beyond 2 sigma", figure, protocol)
    if f2 > h2:
        return _row(claim, statement, measured, REFUTED, "more comparisons fail than hold beyond 2 sigma", figure,
                    protocol)
    return _row(claim, statement, measured, UNRESOLVED,
                "the errors are too wide to tell" if h2 + f2 == 0 else "comparisons fail and hold beyond 2 sigma",
                figure, protocol)


def independence_of_a(gamma_c: Sequence[dict[str, Any]], protocol: str) -> dict[str, Any]:
    """gamma_c at the same (L, C, leg) for different a: equal within the errors."""
    statement = "gamma_c does not depend on a (for a between 0.1 and 1)"
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for t in gamma_c:
        if t.get("found"):
            groups.setdefault((round(t["L"], 6), round(t["C"], 6), t["direction"]), []).append(t)
    pulls = []
    for ts in groups.values():
        for p, q in itertools.combinations(sorted(ts, key=lambda t: t["a"]), 2):
            err = math.hypot(gamma_c_error(p), gamma_c_error(q))
            if math.isfinite(err) and err > 0:
                pulls.append((p["gamma_c"] - q["gamma_c"]) / err)
    if not pulls:
        return _row("gamma_c independent of a", statement, "n/a", UNRESOLVED,
                    "no (L, C, leg) has a transition found at two values of a", "fig6", protocol)
    z = np.abs(pulls)
    measured = f"{len(z)} pairs of a: |difference| / error median {np.median(z):.2f}, largest {z.max():.2f}"
    if z.max() <= Z_AGREE:
        return _row("gamma_c independent of a", statement, measured, CONFIRMED,
                    f"every pair agrees within {Z_AGREE:g} sigma", "fig6", protocol)
    if np.mean(z > Z_REFUTE) > 0.5:
        return _row("gamma_c independent of a", statement, measured, REFUTED,
                    f"most pairs differ by more than {Z_REFUTE:g} sigma", "fig6", protocol)
    return _row("gamma_c independent of a", statement, measured, UNRESOLVED,
                f"{int(np.sum(z > Z_AGREE))} of {len(z)} pairs differ by more than {Z_AGREE:g} sigma", "fig6",
                protocol)


def minimum_in_C(gamma_c: Sequence[dict[str, Any]], *, rng: np.random.Generator | None = None) -> list[dict[str, Any]]:
    """Where gamma_c(C) has its minimum on each (L, a, leg): a parabola through the lowest
    found point and its two neighbours in C, its vertex C_min, with an error from the
    gamma_c errors (Monte Carlo). Only interior minima: one at the grid's edge is no minimum
    the grid resolves."""
    rng = rng or np.random.default_rng(1)
    out = []
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for t in gamma_c:
        groups.setdefault((round(t["L"], 6), round(t["a"], 6), t["direction"]), []).append(t)
    for (L, a, direction), ts in sorted(groups.items()):
        ts = sorted(ts, key=lambda t: t["C"])
        found = [t for t in ts if t.get("found")]
        if len(found) < 3:
            continue
        i = int(np.argmin([t["gamma_c"] for t in found]))
        if i == 0 or i == len(found) - 1:
            out.append({"L": L, "a": a, "direction": direction, "C_min": math.nan, "C_min_err": math.nan,
                        "edge": True, "C_lowest": found[i]["C"]})
            continue
        three = found[i - 1:i + 2]
        c = np.array([t["C"] for t in three])
        g = np.array([t["gamma_c"] for t in three])
        e = np.array([gamma_c_error(t) for t in three])
        e = np.where(np.isfinite(e), e, 0.0)

        def vertex(y: np.ndarray, c: np.ndarray = c) -> float:
            A, B, _ = np.polyfit(c, y, 2)
            return float(-B / (2 * A)) if A > 0 else math.nan

        draws = np.array([vertex(g + rng.standard_normal(3) * e) for _ in range(400)])
        draws = draws[np.isfinite(draws) & (draws > c[0]) & (draws < c[-1])]
        out.append({"L": L, "a": a, "direction": direction, "C_min": vertex(g),
                    "C_min_err": float(np.std(draws)) if draws.size > 10 else math.nan, "edge": False,
                    "C_lowest": found[i]["C"]})
    return out


def _slope(x: np.ndarray, y: np.ndarray, e: np.ndarray) -> tuple[float, float]:
    w = 1.0 / np.maximum(e, 1e-12) ** 2
    X = np.vstack([np.ones_like(x), x]).T
    cov = np.linalg.inv(X.T @ (X * w[:, None]))
    beta = cov @ X.T @ (w * y)
    return float(beta[1]), float(math.sqrt(cov[1, 1]))


def minimum_claim(mins: Sequence[dict[str, Any]], protocol: str) -> dict[str, Any]:
    statement = (f"the transition lines have a minimum at C close to {C_MIN_STUDY:g}, increasing slightly with L")
    inner = [m for m in mins if not m["edge"] and math.isfinite(m["C_min"]) and math.isfinite(m["C_min_err"])]
    if not inner:
        why = "no (L, a, leg) has a minimum inside its C grid" if mins else "fewer than three found C on every line"
        return _row("minimum near C = 0.6", statement, "n/a", UNRESOLVED, why, "fig6", protocol)
    by_L: dict[float, list[dict[str, Any]]] = {}
    for m in inner:
        by_L.setdefault(m["L"], []).append(m)
    parts = []
    Ls, cs, es = [], [], []
    for L, ms in sorted(by_L.items()):
        w = np.array([1 / m["C_min_err"] ** 2 for m in ms])
        c = float(np.sum(w * [m["C_min"] for m in ms]) / w.sum())
        e = float(1 / math.sqrt(w.sum()))
        Ls.append(L)
        cs.append(c)
        es.append(e)
        parts.append(f"L = {L:g}: C_min = {_pm(c, e, 3)}")
    measured = "; ".join(parts)
    near = all(abs(c - C_MIN_STUDY) <= C_MIN_TOLERANCE + Z_AGREE * e for c, e in zip(cs, es, strict=True))
    if not near:
        return _row("minimum near C = 0.6", statement, measured, REFUTED,
                    f"a minimum lies farther than {C_MIN_TOLERANCE:g} from C = {C_MIN_STUDY:g} beyond 2 sigma",
                    "fig6", protocol)
    if len(Ls) < 2:
        return _row("minimum near C = 0.6", statement, measured, UNRESOLVED,
                    "the minimum is near 0.6, but at one box size only: its motion with L is not measured", "fig6",
                    protocol)
    s, se = _slope(np.array(Ls), np.array(cs), np.array(es))
    measured += f"; dC_min/dL = {_pm(s, se, 4)}"
    if s - Z_AGREE * se > 0:
        return _row("minimum near C = 0.6", statement, measured, CONFIRMED,
                    "near 0.6 at every L, and moving up with L beyond 2 sigma", "fig6", protocol)
    if s + Z_AGREE * se < 0:
        return _row("minimum near C = 0.6", statement, measured, REFUTED,
                    "near 0.6, but moving down with L beyond 2 sigma", "fig6", protocol)
    return _row("minimum near C = 0.6", statement, measured, UNRESOLVED,
                "near 0.6 at every L; its motion with L is within 2 sigma of none", "fig6", protocol)


def scaling(r: dict[str, Any], protocol: str) -> dict[str, Any]:
    """gamma_c ~ 1/(L^2 C^2): the exponents of the law fitted where the local exponents are constant."""
    statement = "gamma_c ~ 1/(L^2 C^2) for C < 0.6"
    # fitted over C < 0.6 where the report gives that fit (the study's range), else over every C
    dilute = "scaling_law_dilute" in r
    laws = {d: law for d, law in (r.get("scaling_law_dilute" if dilute else "scaling_law") or {}).items() if law}
    if not laws:
        return _row("gamma_c ~ 1/(L^2 C^2)", statement, "n/a", UNRESOLVED,
                    "no range of constant local exponents to fit the law over", "fig7", protocol)
    parts, verdicts = [], []
    ranges = r.get("scaling_law_dilute_ranges" if dilute else "scaling_law_ranges") or {}
    for d, law in sorted(laws.items()):
        a, ae, b, be = (_num(law.get(k)) for k in ("alpha", "alpha_err", "beta", "beta_err"))
        rng = ranges.get(d) or {}
        where = ", ".join(f"{k} {v['lo']:.3g}-{v['hi']:.3g}" for k, v in rng.items() if isinstance(v, dict)) \
            if isinstance(rng, dict) else ""
        parts.append(f"{d}: alpha = {_pm(a, ae)}, beta = {_pm(b, be)}" + (f" ({where})" if where else ""))
        off = max(abs(a + 2) - Z_AGREE * ae, abs(b + 2) - Z_AGREE * be)
        verdicts.append(off)
    measured = "; ".join(parts)
    if all(math.isfinite(v) and v <= EXPONENT_TOLERANCE for v in verdicts):
        return _row("gamma_c ~ 1/(L^2 C^2)", statement, measured, CONFIRMED,
                    f"both exponents are -2 within {EXPONENT_TOLERANCE:g} beyond 2 sigma", "fig7", protocol)
    if any(math.isfinite(v) and v > EXPONENT_TOLERANCE for v in verdicts):
        return _row("gamma_c ~ 1/(L^2 C^2)", statement, measured, REFUTED,
                    f"an exponent differs from -2 by more than {EXPONENT_TOLERANCE:g} beyond 2 sigma", "fig7",
                    protocol)
    return _row("gamma_c ~ 1/(L^2 C^2)", statement, measured, UNRESOLVED, "an exponent has no error", "fig7",
                protocol)


def wall_density(r: dict[str, Any]) -> dict[str, Any]:
    """The vortex denser at the walls: C within four radii of the walls against C at the centre,
    in the vortex snapshot (and in the gas one, for contrast)."""
    statement = "the vortex is denser near the walls than at the centre"
    snaps = {s.get("phase"): s for s in r.get("snapshots") or [] if "C_wall" in s and "C_centre" in s}
    v = snaps.get("vortex")
    if v is None:
        return _row("vortex denser at the walls", statement, "n/a", UNRESOLVED,
                    "no vortex snapshot with a density profile", "fig5")
    diff = _num(v["C_wall"]) - _num(v["C_centre"])
    err = math.hypot(_num(v.get("C_wall_err")), _num(v.get("C_centre_err")))
    measured = (f"vortex: C_wall = {_pm(_num(v['C_wall']), _num(v.get('C_wall_err')), 3)}, "
                f"C_centre = {_pm(_num(v['C_centre']), _num(v.get('C_centre_err')), 3)}")
    gas = snaps.get("disordered")
    if gas is not None:
        measured += (f"; gas: C_wall = {_pm(_num(gas['C_wall']), _num(gas.get('C_wall_err')), 3)}, "
                     f"C_centre = {_pm(_num(gas['C_centre']), _num(gas.get('C_centre_err')), 3)}")
    if not (math.isfinite(diff) and math.isfinite(err) and err > 0):
        return _row("vortex denser at the walls", statement, measured, UNRESOLVED, "no error on the densities",
                    "fig5")
    z = diff / err
    if z > Z_AGREE:
        return _row("vortex denser at the walls", statement, measured, CONFIRMED,
                    f"denser at the walls by {z:.1f} sigma", "fig5")
    if z < -Z_AGREE:
        return _row("vortex denser at the walls", statement, measured, REFUTED,
                    f"denser at the centre by {-z:.1f} sigma", "fig5")
    return _row("vortex denser at the walls", statement, measured, UNRESOLVED,
                f"the difference is {z:.1f} sigma", "fig5")


Trends = Callable[[list[dict[str, Any]]], dict[str, dict[str, Any]]]


def claims(r: dict[str, Any], trends: Trends) -> list[dict[str, Any]]:
    """One row per claim of the study, from a reproduction's report (module docstring).
    ``trends``: the report's trend tallies of a list of gamma_c records."""
    protocol = _protocol(r)
    tr = r.get("trends") or trends(r["gamma_c"])
    return [
        energy_scaling(r),
        state_equation(r),
        _trend_row("hysteresis", "gamma_c on the up leg lies above gamma_c on the down leg", tr.get("hysteresis"),
                   "(L, C, a) points", "fig6", protocol),
        wall_density(r),
        independence_of_a(r["gamma_c"], protocol),
        _trend_row("larger box, lower gamma_c", "the larger the box, the lower gamma_c", tr.get("box_size"),
                   "neighbouring box sizes", "fig6", protocol),
        minimum_claim(r.get("C_min") or minimum_in_C(r["gamma_c"]), protocol),
        scaling(r, protocol),
    ]


def _protocol(r: dict[str, Any]) -> str:
    p = r.get("parameters") or {}
    ph = (p.get("sweeps") or {}).get("phase") or {}
    refine = ph.get("refine") or []
    how = "until steady (at most {:g})".format(p["t_max"]) if p.get("until_steady") else \
        f"{p.get('t_equil', 0):g} + {p.get('t_measure', 0):g} time units"
    walk = (f"each leg's bracket walked in steps of {refine[0]:g} (a fine ramp there) and refined to "
            f"{min(refine):g}" if refine else "no refinement")
    return f"gamma steps of {p.get('gamma_step') or 'n/a'}, {walk}, each step {how}, the mean over the seeds"
