"""report.md of ``selfprop reproduce``: the text around the figures, from report.json's numbers.

Every sentence that states a trend is computed from the tables it describes: the
``*_trend`` helpers count the comparisons where a trend holds, where it fails (naming
them) and where the data cannot decide, and the sentence says which, including when the
data do not support the trend at all.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np

from selfprop.analysis.phase import P_MISFIT, bound_text, gamma_c_error, grid_of, grid_value

#: a difference counts as established when it exceeds this many combined standard errors
Z_TREND = 2.0


def _f(x: Any, nd: int = 3) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def _g(x: float) -> str:
    return f"{x:.3g}"


def _interval(t: dict[str, Any]) -> tuple[float, float]:
    """Where gamma_c lies: the value, or the half line beyond the swept range for a bound."""
    g = float(t["gamma_c"])
    if t["found"]:
        return g, g
    return (g, math.inf) if t.get("bound") == "above" else (-math.inf, g)


def _err(t: dict[str, Any]) -> float:
    e = gamma_c_error(t)
    return e if math.isfinite(e) else 0.0


def compare_lower(lo: dict[str, Any], hi: dict[str, Any]) -> tuple[str, bool]:
    """Whether gamma_c of ``lo`` lies below that of ``hi``: 'holds', 'fails' or 'undecided'
    (both beyond the range on one side, or equal), and whether by more than Z_TREND sigma."""
    a0, a1 = _interval(lo)
    b0, b1 = _interval(hi)
    err = math.hypot(_err(lo), _err(hi))
    if a1 < b0:
        return "holds", b0 - a1 > Z_TREND * err
    if a0 > b1:
        return "fails", a0 - b1 > Z_TREND * err
    return "undecided", False


def _count(pairs: list[tuple[dict[str, Any], dict[str, Any], str]]) -> dict[str, Any]:
    """Tally (expected lower, expected higher, label) comparisons."""
    res: dict[str, Any] = {"holds": [], "fails": [], "undecided": [], "n_holds_2sigma": 0, "n_fails_2sigma": 0}
    for lo, hi, label in pairs:
        verdict, significant = compare_lower(lo, hi)
        res[verdict].append(label)
        if significant:
            res[f"n_{verdict}_2sigma"] += 1
    res["n"] = len(res["holds"]) + len(res["fails"])
    res["n_holds"], res["n_fails"] = len(res["holds"]), len(res["fails"])
    return res


def _keyed(gamma_c: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The records with C snapped to its grid point (the realised C of a chain differs
    from the nominal one by the rounding of N)."""
    grid = grid_of([t["C"] for t in gamma_c])
    return [{**t, "Cg": grid_value(t["C"], grid)} for t in gamma_c]


def hysteresis_trend(gamma_c: list[dict[str, Any]]) -> dict[str, Any]:
    """Per (L, C, a, Y) with both legs: does the down-sweep gamma_c lie below the up-sweep one?"""
    legs: dict[tuple[float, ...], dict[str, dict[str, Any]]] = {}
    for t in _keyed(gamma_c):
        legs.setdefault((t["L"], t["Cg"], t["a"], t.get("Y", math.nan)), {})[t["direction"]] = t
    pairs = [(d["down"], d["up"], f"L = {k[0]:g}, C = {_g(k[1])}, a = {k[2]:g}")
             for k, d in sorted(legs.items()) if "up" in d and "down" in d]
    return _count(pairs)


def _neighbour_trend(gamma_c: list[dict[str, Any]], var: str, fixed: tuple[str, ...]) -> dict[str, Any]:
    """Between neighbouring values of ``var`` at fixed others and direction: does the
    larger value have the lower gamma_c?"""
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for t in _keyed(gamma_c):
        groups.setdefault((*(t[k] for k in fixed), t["direction"]), []).append(t)
    pairs = []
    for key, ts in sorted(groups.items()):
        ts = sorted(ts, key=lambda t: t[var])
        head = ", ".join(f"{k.rstrip('g')} = {_g(v)}" for k, v in zip(fixed, key, strict=False)) + f", {key[-1]}"
        name = var.rstrip("g")
        for small, large in itertools.pairwise(ts):
            if small[var] != large[var]:
                pairs.append((large, small, f"{head}: {name} = {_g(small[var])} to {_g(large[var])}"))
    return _count(pairs)


def size_trend(gamma_c: list[dict[str, Any]]) -> dict[str, Any]:
    """Neighbouring box sizes at fixed C, a, direction: does the larger box have the lower gamma_c?"""
    return _neighbour_trend(gamma_c, "L", ("Cg", "a"))


def packing_trend(gamma_c: list[dict[str, Any]]) -> dict[str, Any]:
    """Neighbouring packing fractions at fixed L, a, direction: does the denser one have the lower gamma_c?"""
    return _neighbour_trend(gamma_c, "Cg", ("L", "a"))


def trends(gamma_c: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    return {"hysteresis": hysteresis_trend(gamma_c), "box_size": size_trend(gamma_c),
            "packing": packing_trend(gamma_c)}


def trend_sentence(res: dict[str, Any], unit: str, holds: str, fails: str, claim: str) -> str:
    """'In k of n {unit} {holds}, j of them by more than 2 sigma; in m {fails} (which).' and
    what that says about ``claim``."""
    n, k, m = res["n"], res["n_holds"], res["n_fails"]
    und = res["undecided"]
    beyond = f"gamma_c lies beyond the swept range on the same side in both ({'; '.join(und)})"
    if n == 0:
        if und:
            return (f"None of the {len(und)} {unit} can be compared: {beyond}. The data say nothing about "
                    f"whether {claim}.")
        return f"There are no {unit} to compare. The data say nothing about whether {claim}."
    more = f" {len(und)} more cannot be compared: {beyond}." if und else ""
    s = f"In {k} of {n} {unit} {holds}"
    if k:
        s += f", {res['n_holds_2sigma']} of them by more than {Z_TREND:g} sigma"
    s += f"; in {m} {fails} ({'; '.join(res['fails'])})." if m else f"; in none {fails}."
    s += more
    if k <= m:
        s += f" The data do not support that {claim}."
    elif res["n_holds_2sigma"] == 0:
        s += f" No difference exceeds {Z_TREND:g} sigma: the data do not establish that {claim}."
    elif res["n_fails_2sigma"]:
        s += f" {res['n_fails_2sigma']} of the exceptions exceed {Z_TREND:g} sigma."
    return s


def hysteresis_sentence(res: dict[str, Any], unit: str = "(L, C, a) points") -> str:
    return trend_sentence(res, unit, "the down-sweep gamma_c lies below the up-sweep one (hysteresis)",
                          "it lies above", "the vortex survives the down-sweep below the gamma where it formed")


def size_sentence(res: dict[str, Any]) -> str:
    return trend_sentence(res, "pairs of neighbouring box sizes (same C, a and leg)",
                          "the larger box has the lower gamma_c", "it has the higher one",
                          "larger boxes turn into a vortex at smaller dissipation")


def packing_sentence(res: dict[str, Any]) -> str:
    return trend_sentence(res, "pairs of neighbouring packing fractions (same L, a and leg)",
                          "the denser system has the lower gamma_c", "it has the higher one",
                          "denser systems turn into a vortex at smaller dissipation")


def slope_sentence(slopes: list[dict[str, Any]], expected: float = -1.0) -> str:
    """Whether the log-log slopes of E(gamma) in the gas agree with gamma^-1."""
    ok, off, few = [], [], []
    for s in slopes:
        if not math.isfinite(s["slope"]) or not math.isfinite(s["slope_err"]):
            few.append(f"{s['a']:g}")
        elif abs(s["slope"] - expected) <= Z_TREND * s["slope_err"]:
            ok.append(f"{s['a']:g}")
        else:
            z = abs(s["slope"] - expected) / s["slope_err"] if s["slope_err"] > 0 else math.inf
            off.append(f"a = {s['a']:g} ({_f(s['slope'])} ± {_f(s['slope_err'])}, {z:.1f} sigma away)")
    parts = []
    if ok:
        parts.append(f"consistent with E ∝ gamma^{expected:g} within {Z_TREND:g} sigma at a = {', '.join(ok)}")
    if off:
        parts.append(f"more than {Z_TREND:g} sigma from {expected:g} at {'; '.join(off)}")
    text = "On the disordered up legs the log-log slope of E(gamma) is " + ", and ".join(parts) + "." if parts else ""
    if few:
        text += f" Too few disordered steps (fewer than 3) for a slope at a = {', '.join(few)}."
    return text.strip()


def seed_error_sentence(n_seeds: int | None, ratio: dict[str, Any] | None) -> str:
    """What fig1's points and bars are, and how the seed error of E compares with the
    within-run one there (report["E_error_ratio"])."""
    if not n_seeds or n_seeds < 2:
        return "Each point is one chain's step; its bar is the within-run error (2 sigma)."
    text = (f"Each point is the mean of the {n_seeds} seeds' steps at a gamma of the coarse grid, its bar 2 sigma "
            "of the seed scatter (standard error of the mean)")
    parts = [f"{r['median']:.2g} times (median; {r['min']:.2g}-{r['max']:.2g} over {r['n']} points) the error the "
             f"within-run errors predict in the {'gas' if phase == 'disordered' else 'vortex'}"
             for phase, r in (ratio or {}).items()]
    return text + (": " + ", and ".join(parts) if parts else "") + "."


def floor_sentence(sc: dict[str, Any] | None) -> str:
    """How the state equation's error floor compares with the seed scatter of En."""
    if not sc:
        return ""
    f, med, mx = 100 * sc["floor"], 100 * sc["median"], 100 * sc["max"]
    rel = "above" if sc["floor"] >= sc["max"] else ("above the median of" if sc["floor"] >= sc["median"] else "below")
    return (f"The errors are floored at {f:g} % of En, {rel} the scatter of En across seeds at the disordered steps "
            f"that several seeds ran ({med:.2g} % median, {mx:.2g} % largest, over {sc['n']} points).")


def collapse_sentence(spread: list[dict[str, Any]]) -> str:
    if not spread:
        return "At no gamma are two values of a disordered on the up leg: the collapse of E/a cannot be checked."
    lo = min(spread, key=lambda s: s["ratio"])
    hi = max(spread, key=lambda s: s["ratio"])
    a_all = sorted({a for s in spread for a in s["a"]})
    return (f"Divided by a, the disordered up-leg branches (a = {', '.join(f'{a:g}' for a in a_all)}) lie within a "
            f"factor {hi['ratio']:.2f} of each other at gamma = {hi['gamma']:g} (the widest spread, largest over "
            f"smallest E/a) and {lo['ratio']:.2f} at gamma = {lo['gamma']:g} (the narrowest), over "
            f"{len(spread)} values of gamma.")


def state_sentence(se: dict[str, Any], by_c: list[dict[str, Any]]) -> str:
    dof = max(se["n_runs"] - 2, 1)
    p = se.get("p_value", math.nan)
    head = f"chi2/dof = {_f(se['chi2_dof'], 2)} over {dof} degrees of freedom, p = {p:.2g}"
    if not math.isfinite(p) or p >= P_MISFIT:
        return (f"The En of the {se['n_runs']} fitted disordered runs are consistent with one straight line in "
                f"1/C within their errors ({head}).")
    s = (f"The En of the {se['n_runs']} fitted disordered runs do not fall on one straight line in 1/C within "
         f"their errors ({head} < {P_MISFIT:g}; residuals in the lower panel of Fig. 2).")
    dev = [c for c in by_c if c["n_above"] or c["n_below"]]
    if dev:
        cs = [c["C"] for c in dev]
        s += (f" Residuals beyond 2 sigma lie at C = {_g(min(cs))}–{_g(max(cs))}: " + "; ".join(
            f"C = {_g(c['C'])}: {c['n_above']} of {c['n']} runs above the line, {c['n_below']} below"
            for c in dev) + ".")
        inside = [c for c in by_c if not (c["n_above"] or c["n_below"])]
        if inside:
            s += f" At C = {', '.join(_g(c['C']) for c in inside)} every run lies within 2 sigma."
    return s


def moment_sentence(m: dict[str, Any] | None) -> str:
    if not m:
        return ""
    s = (f"At a = {m['a']:g}, <M> lies within 2 sigma of zero in {m['n_disordered_zero']} of "
         f"{m['n_disordered']} disordered steps")
    if m["n_vortex"]:
        s += (f" and beyond it in {m['n_vortex_nonzero']} of {m['n_vortex']} vortex steps "
              f"({m['n_vortex_positive']} positive, {m['n_vortex_negative']} negative); "
              f"{m['n_vortex_steady']} of the {m['n_vortex']} vortex windows are steady (analysis/verdict.py).")
    else:
        s += "; no step is a vortex."
    return s


def _steady_cell(t: dict[str, Any]) -> str:
    if not t.get("steady_only", True):
        return "no: too few steady steps to locate it, fit over all"
    n = t.get("n_excluded", 0)
    return f"{n} not steady left out" if n else "yes"


def _range_text(ranges: dict[str, Any] | None) -> str:
    if not ranges:
        return "the whole grid"
    parts = []
    for v, r in ranges.items():
        if r is None:
            parts.append(f"every {v} (no local exponent in {v})")
        else:
            parts.append(f"{v} = {_g(r['lo'])}–{_g(r['hi'])} ({r['n_intervals']} of {len(r['exponents'])} "
                         f"intervals)")
    return ", ".join(parts)


def _law_line(direction: str, law: dict[str, Any] | None, extra: str = "") -> str:
    if law is None:
        return f"- {direction}: too few transitions to fit{extra}"
    return (f"- {direction}: K = {law['K']:.3g}, alpha = {_f(law['alpha'], 2)} ± {_f(law['alpha_err'], 2)}, "
            f"beta = {_f(law['beta'], 2)} ± {_f(law['beta_err'], 2)}, delta = {_f(law['delta'], 2)} ± "
            f"{_f(law['delta_err'], 2)} ({law['n']} transitions, rms log residual "
            f"{_f(law['rms_log_residual'], 3)}{'' if law.get('steady_only', True) else '; not steady'}){extra}")


def _on(records: list[dict[str, Any]], point: dict[str, Any] | None) -> list[dict[str, Any]]:
    """The records at one (L, C) of the grid."""
    if not point:
        return []
    grid = grid_of([t["C"] for t in records] + [point["C"]])
    c = grid_value(point["C"], grid)
    return [t for t in records if t["L"] == point["L"] and grid_value(t["C"], grid) == c]


def protocol_sentence(p: dict[str, Any]) -> str:
    """The gamma grids and seeds of a plan's parameters, sweep by sweep where they differ."""
    parts = []
    for name, sw in p.get("sweeps", {}).items():
        vals = sw.get("values") or []
        if len(vals) < 3:
            continue
        steps = np.diff(np.asarray(vals, dtype=float))
        grid = (f"gamma {vals[0]:g} to {vals[-1]:g} in steps of {steps[0]:g}" if np.allclose(steps, steps[0])
                else f"gamma at {', '.join(f'{v:g}' for v in vals)}")
        refine = sw.get("refine") or []
        seeds = sw.get("grid", {}).get("disks.seed")
        if refine:
            grid += f", refined near each transition in steps of {', '.join(f'{x:g}' for x in refine)}"
            if seeds and len(seeds) > 1:
                grid += " until the grid adds less than the seeds' scatter"
        if sw.get("settle"):
            grid += f", each leg ending {sw['settle']} clear steps past its transition"
        grid += f", seeds {', '.join(str(x) for x in seeds)}" if seeds else ", one seed"
        parts.append(f"{name}: {grid} ({sw.get('direction', 'up').replace('_', ' then ')})")
    return "; ".join(parts) if parts else "no gamma sweep"


def ratio_sentence(gamma_c: list[dict[str, Any]]) -> str:
    """How the seeds' spread compares with the chains' fit errors, counted over the points."""
    r = np.array([t["ratio"] for t in gamma_c if t.get("n_seeds", 1) > 1 and np.isfinite(t.get("ratio", np.nan))])
    if not r.size:
        return ""
    over = int(np.sum(r > 1.5))
    return (f"Over {r.size} points the spread/fit ratio has median {np.median(r):.2f} (from {r.min():.2f} to "
            f"{r.max():.2f}); in {over} it exceeds 1.5, where a single chain's fit error would understate the "
            "uncertainty.")


def gamma_c_table(records: list[dict[str, Any]]) -> list[str]:
    """A markdown table of gamma_c records, ensembles or single chains, one row each."""
    lines = ["| L | C | a | direction | gamma_c | ± | seed err | fit err | spread/fit | seeds (found) | bracket "
             "| steady |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for t in sorted(records, key=lambda t: (t["a"], t["L"], t["C"], t["direction"] != "up")):
        gc = _f(t["gamma_c"], 2) if t["found"] else bound_text(t)
        lo, hi = sorted(t["bracket"])
        seeds = f"{t['n_seeds']} ({t['n_found']})" if "n_seeds" in t else "1"
        lines.append(f"| {t['L']:g} | {t['C']:.3f} | {t['a']:g} | {t['direction']} | {gc} | "
                     f"{_f(gamma_c_error(t), 2)} | {_f(t.get('gamma_c_seed_err'), 2)} | "
                     f"{_f(t.get('gamma_c_fit_err', t.get('gamma_c_err')), 2)} | {_f(t.get('ratio'), 2)} | {seeds} | "
                     f"{lo:g}–{hi:g} | {_steady_cell(t)} |")
    return lines


def state_range_lines(ranges: list[dict[str, Any]], holds: dict[str, Any] | None,
                      enskog: dict[str, Any] | None) -> list[str]:
    """C0 against the upper end of the fitted range, where the line holds, and the Enskog form."""
    if not ranges:
        return []
    out = ["The line fitted up to each upper end of C (how far C0 moves with the range, and where the line "
           "describes its points: p-value of chi2 >= 0.01):", "",
           "| C up to | C0 | chi2/dof | runs |", "|---|---|---|---|"]
    out += [f"| {x['C_max']:g} | {_f(x['C0'])} ± {_f(x['C0_err'])} | {_f(x['chi2_dof'], 2)} | {x['n_runs']} |"
            for x in ranges]
    out += ["", (f"The line holds up to C = {holds['C_max']:g}: C0 = {_f(holds['C0'])} ± {_f(holds['C0_err'])}."
                 if holds else "The line describes no range of three packing fractions within its errors.")]
    if enskog and math.isfinite(enskog.get("chi2_dof", math.nan)):
        out += ["", f"The Enskog form En = A/(C g(C)), g Henderson's pair correlation of hard disks at contact "
                f"(1 - 7C/16)/(1 - C)^2, one parameter over the same {enskog['n_runs']} runs: A = "
                f"{_f(enskog['A'], 2)} ± {_f(enskog['A_err'], 2)}, chi2/dof = {_f(enskog['chi2_dof'], 2)}, against "
                f"{_f(enskog['line_chi2_dof'], 2)} for the straight line: the "
                + ("straight line" if enskog["line_chi2_dof"] <= enskog["chi2_dof"] else "Enskog form")
                + " describes En(1/C) better over this range."]
    return [*out, ""]


def claims_table(rows: list[dict[str, Any]]) -> list[str]:
    """The study's claims first (workflows/studies/claims.py): statement, value, verdict, figure."""
    if not rows:
        return []
    out = ["## The study's claims", "",
           "Each claim of the 1995 study, the value this reproduction measures, and the verdict the data give "
           "(confirmed or refuted beyond the errors, or not resolved at this resolution, with the reason). The "
           "sections after the table hold the detail.", "",
           "| claim | the study | measured | verdict | figure |", "|---|---|---|---|---|"]
    for c in rows:
        cell = lambda x: str(x).replace("|", "\\|")  # noqa: E731
        out.append(f"| {cell(c['claim'])} | {cell(c['statement'])} | {cell(c['measured'])} | "
                   f"**{c['verdict']}**: {cell(c['reason'])} | [{c['figure']}]({c['figure']}.png) |")
    protocols = sorted({c["protocol"] for c in rows if c.get("protocol")})
    if protocols:
        out += ["", "gamma_c comes from: " + "; ".join(protocols) + "."]
    return [*out, ""]


def report_markdown(r: dict[str, Any]) -> str:
    p = r["parameters"]
    se = r["state_equation"]
    tr = r.get("trends") or trends(r["gamma_c"])
    hp = r.get("hysteresis_point")
    where = f" (L = {hp['L']:g}, C = {_g(hp['C'])})" if hp else ""
    lines = [
        f"# Reproduction report ({p['mode']})",
        "",
        *claims_table(r.get("claims") or []),
        "Limon Duparcmeur, Herrmann & Troadec, J. Phys. I France 5, 1119 (1995), reproduced with selfprop "
        f"{r['versions']['selfprop']} on LAMMPS {r['versions']['lammps']}. Wall time of this call: "
        f"{r['wall_time_s']:.0f} s; the {r['n_runs']} runs took {r['runs_wall_time_s']:.0f} s of LAMMPS time in all "
        f"({r['reused_steps']} of them reused from earlier calls)"
        + (f"; {r['n_settled_steps_skipped']} steps past a settled transition were left out and "
           f"{r['n_refinement_legs_stopped']} legs stopped refining where the seeds' scatter exceeded the grid's "
           "share of the error" if "n_settled_steps_skipped" in r else "") + ".",
        "",
        f"Protocol: Y = {p['Y']:g}, dt = {p['dt']}, each gamma step {p['t_equil']:g} time units of transient "
        f"then {p['t_measure']:g} of measurement, continuing from the previous step's state; "
        + protocol_sentence(p) + "; a run is a vortex "
        f"when |<order>| exceeds {p['vortex_threshold']} by 2 sigma (order = sum r x v / sum |r||v|).",
        "",
        f"## Figure 1: energy against dissipation{where}",
        "![fig1](fig1.png)",
        "",
        "Filled markers are vortex steps, open ones disordered"
        + (", grey ones steps whose seeds differ in phase. " if r.get("hysteresis_seeds", 1) > 1 else ". ")
        + seed_error_sentence(r.get("hysteresis_seeds"), r.get("E_error_ratio")) + " "
        + slope_sentence(r["E_gamma_loglog_slope"]),
        "",
        f"Hysteresis on this chain{where}: " + hysteresis_sentence(
            hysteresis_trend(_on(r.get("gamma_c_hysteresis", r["gamma_c"]), hp)), "values of a") if hp else "",
        "",
        collapse_sentence(r.get("E_over_a", [])),
        "",
        "| a | log-log slope of E(gamma), disordered, up | runs | not steady |",
        "|---|---|---|---|",
    ]
    for s in r["E_gamma_loglog_slope"]:
        lines.append(f"| {s['a']:g} | {_f(s['slope'])} ± {_f(s['slope_err'])} | {s['n']} | "
                     f"{s.get('n_not_steady', 'n/a')} |")
    if r.get("gamma_c_hysteresis"):
        n = r.get("hysteresis_seeds") or 1
        lines += ["", f"gamma_c of these chains ({'one seed each' if n < 2 else f'the mean over {n} seeds'}, "
                  "the gamma grid of the hysteresis sweep):", "",
                  *gamma_c_table(r["gamma_c_hysteresis"])]
    excl = ""
    if not se.get("steady_only", True):
        excl = f" Too few steady windows: fitted over every window ({se.get('excluded', '')}), not steady."
    elif se.get("n_excluded"):
        excl = f" Left out as not steady: {se['excluded']}."
    lines += [
        "",
        "## Figure 2: the state equation",
        "![fig2](fig2.png)",
        "",
        "Normalised energies En = E·gamma/(N·a) of the disordered runs against 1/C, fitted with a straight line "
        "En = A(1/C - k); its zero gives the packing fraction C0 = 1/k. "
        + state_sentence(se, r.get("state_equation_residuals", [])) + " " + floor_sentence(r.get("En_seed_scatter")),
        "",
        f"Fit over {se['n_runs']} runs: slope A = {_f(se['slope'])} ± {_f(se['slope_err'])}, intercept "
        f"{_f(se['intercept'])} ± {_f(se['intercept_err'])}, k = {_f(se['k'])}, "
        f"**C0 = {_f(r['C0'])} ± {_f(r['C0_err'])}** (bootstrap over runs {_f(se['C0_stat'])} and jackknife over "
        f"the packing fractions {_f(se['C0_sys'])}, in quadrature), chi2/dof = {_f(se['chi2_dof'], 2)}.{excl}",
        "",
        *state_range_lines(r.get("state_equation_ranges") or [], r.get("state_equation_line_range"),
                           r.get("state_equation_enskog")),
        "## Figure 3: kinetic momentum",
        "![fig3](fig3.png)",
        "",
        moment_sentence(r.get("moment")),
        "",
    ]
    if r.get("snapshots"):
        lines += ["## Figures 4 and 5: snapshots", "![fig4](fig4.png) ![fig5](fig5.png)", ""]
        for s in r["snapshots"]:
            size = f"N = {int(s['N'])}, L = {s['L']:g}, a = {s['a']:g}, " if "N" in s else ""
            st = "" if "steady" not in s else ("; steady window" if s["steady"] else "; window not steady")
            lines.append(f"- {size}gamma = {s['gamma']:g}: <order> = {_f(s['order'])} ± {_f(s['order_err'])}, "
                         f"phase {s['phase']}{st}")
        lines.append("")
    seed_err = any("gamma_c_seed_err" in t for t in r["gamma_c"])
    lines += [
        "## Figure 6: phase diagram",
        "![fig6](fig6.png)",
        "",
        "gamma_c separates the gas (small gamma) from the vortex (large gamma). " + size_sentence(tr["box_size"]),
        "",
        packing_sentence(tr["packing"]),
        "",
        hysteresis_sentence(tr["hysteresis"]),
        "",
        "Each chain's gamma_c is where a logistic fit of |<order>| over its leg crosses the threshold, or the "
        "interpolated first crossing where the fit fails. "
        + ("A point's gamma_c is the mean over its seeds; ± is the seed error (their standard deviation / "
           "sqrt(n), floored at the mean fit error / sqrt(n)), beside the seed error alone and the chains' own fit "
           "error; 'spread/fit' near 1 says the fit errors hold. " + ratio_sentence(r["gamma_c"])
           if seed_err else "± is the error of the leg's fit."),
        "",
        *gamma_c_table(r["gamma_c"]),
    ]
    lines += ["", "## Figure 7: local exponents of gamma_c", "![fig7](fig7.png)", "",
              "d ln gamma_c / d ln x between neighbouring grid values of x (C at fixed L and a; L at fixed C and a), "
              "from the found transitions of the phase sweep, errors of both gamma_c propagated.", "",
              "| x | direction | fixed | interval | exponent | ± |", "|---|---|---|---|---|---|"]
    for var, by_dir in r.get("local_exponents", {}).items():
        fixed = "L" if var == "C" else "C"
        for direction, es in by_dir.items():
            for e in es:
                lines.append(f"| {var} | {direction} | {fixed} = {_g(e[fixed])}, a = {e['a']:g} | "
                             f"{_g(e['x1'])}–{_g(e['x2'])} | {_f(e['exponent'], 2)} | {_f(e['exponent_err'], 2)} |")
    lines += ["", "Scaling law gamma_c = K L^alpha C^beta a^delta (weighted fit in logs), fitted only where the local "
              "exponents are constant: over the widest run of neighbouring intervals whose exponents (pooled over "
              "the other parameters) agree within 2 sigma from one to the next.", ""]
    ranges = r.get("scaling_law_ranges", {})
    for direction, law in r["scaling_law"].items():
        rng = ranges.get(direction)
        lines.append(_law_line(direction, law, f"; fitted over {_range_text(rng)}" if law and rng else ""))
    full = r.get("scaling_law_full_range")
    if full:
        lines += ["", "The same law over every found transition, for comparison:", ""]
        lines += [_law_line(d, law) for d, law in full.items()]
    sp = r.get("stiffness_point")
    title = (f" (L = {sp['L']:g}, C = {_g(sp['C'])}, a = {sp['a']:g})" if sp else "")
    lines += ["", f"## Sensitivity to the stiffness Y{title}", "",
              "| Y | gamma_c up | gamma_c down | slope of log E(log gamma) | E at gamma = 1 | C0 (state sweep only) "
              "| not steady |",
              "|---|---|---|---|---|---|---|"]

    def gcell(s: dict[str, Any], k: str) -> str:
        v = s.get(k)
        return "none in range" if v is None else f"{v:.2f} ± {s.get(k + '_err') or 0:.2f}"

    for s in r["stiffness_sensitivity"]:
        lines.append(f"| {s['Y']:g} | {gcell(s, 'gamma_c_up')} | {gcell(s, 'gamma_c_down')} | "
                     f"{_f(s['E_gamma_slope'], 2)} ± {_f(s['E_gamma_slope_err'], 2)} | {s['E_at_gamma1']:.4g} | "
                     f"{_f(s.get('C0'))} ± {_f(s.get('C0_err'))} | {s.get('n_not_steady', 'n/a')} |")
    lines += ["", "## Cost", ""]
    for k, v in r["cost_breakdown_s"].items():
        lines.append(f"- {k}: {v:.1f} s")
    if r["failures"]:
        lines += ["", "## Failed runs", ""] + [f"- {f['sweep']} {f['dir']}: {f['error']}" for f in r["failures"]]
    lines.append("")
    return "\n".join(lines)
