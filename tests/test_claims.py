"""The claims table (workflows/studies/claims.py) on reports of known outcome: each verdict
is the one the numbers give."""

from __future__ import annotations

import math
from typing import Any

import pytest

from selfprop.workflows.studies.claims import (
    CONFIRMED,
    REFUTED,
    UNRESOLVED,
    claims,
    energy_scaling,
    independence_of_a,
    minimum_claim,
    minimum_in_C,
    scaling,
    state_equation,
    wall_density,
)
from selfprop.workflows.studies.report import claims_table, trends


def t(L: float, C: float, a: float, direction: str, g: float, err: float = 0.1, found: bool = True) -> dict[str, Any]:
    return {"L": L, "C": C, "a": a, "Y": 1e5, "direction": direction, "gamma_c": g, "gamma_c_err": err,
            "gamma_c_seed_err": err, "found": found, "bound": "" if found else "above", "n_seeds": 3,
            "n_found": 3 if found else 0}


def lines(rule: Any) -> list[dict[str, Any]]:
    """gamma_c(C) of three boxes with a minimum at C_min(L), both legs, a = 0.1 and 1 equal."""
    out = []
    for L in (15.0, 20.0, 25.0):
        c_min = 0.55 + 0.002 * (L - 15)
        for C in (0.45, 0.5, 0.55, 0.6, 0.65, 0.7):
            for a in (0.1, 1.0):
                g = rule(L, C, c_min)
                out += [t(L, C, a, "up", g + 0.5), t(L, C, a, "down", g)]
    return out


def test_the_verdicts_of_a_study_that_holds() -> None:
    gc = lines(lambda L, C, cm: 4000.0 / L**2 * (1.0 + 40.0 * (C - cm) ** 2))
    r = {"E_gamma_loglog_slope": [{"a": 1.0, "slope": -0.98, "slope_err": 0.02, "n": 6},
                                  {"a": 5.0, "slope": -1.04, "slope_err": 0.03, "n": 4}],
         "state_equation": {"chi2_dof": 1.4, "n_runs": 40}, "C0": 0.83, "C0_err": 0.01,
         "snapshots": [{"phase": "vortex", "C_wall": 0.62, "C_wall_err": 0.01, "C_centre": 0.41,
                        "C_centre_err": 0.02}],
         "gamma_c": gc, "scaling_law": {"up": {"alpha": -2.05, "alpha_err": 0.05, "beta": -1.9, "beta_err": 0.1}},
         "parameters": {"t_equil": 10, "t_measure": 20, "gamma_step": 2.0, "sweeps": {"phase": {"refine": [0.25]}}}}
    rows = {c["claim"]: c for c in claims(r, trends)}
    assert {k: v["verdict"] for k, v in rows.items()} == {
        "E ~ a/gamma": CONFIRMED, "state equation": CONFIRMED, "hysteresis": CONFIRMED,
        "vortex denser at the walls": CONFIRMED, "gamma_c independent of a": CONFIRMED,
        "larger box, lower gamma_c": CONFIRMED, "minimum near C = 0.6": CONFIRMED, "gamma_c ~ 1/(L^2 C^2)": CONFIRMED}
    mins = minimum_in_C(gc)
    assert all(not m["edge"] for m in mins)
    for m in mins:  # the vertex of the parabola through the points about the lowest: C_min itself
        assert m["C_min"] == pytest.approx(0.55 + 0.002 * (m["L"] - 15), abs=1e-9)
    md = report_markdown_head(r, rows)
    assert md.index("## The study's claims") < md.index("## Figure 1")


def report_markdown_head(r: dict[str, Any], rows: dict[str, dict[str, Any]]) -> str:
    return "\n".join(claims_table(list(rows.values()))) + "\n## Figure 1"


def test_the_verdicts_of_a_study_that_fails() -> None:
    assert energy_scaling({"E_gamma_loglog_slope": [{"a": 1.0, "slope": -0.6, "slope_err": 0.02, "n": 5}]})[
        "verdict"] == REFUTED
    assert state_equation({"state_equation": {"chi2_dof": 42.0, "n_runs": 100}, "C0": 0.87, "C0_err": 0.013})[
        "verdict"] == REFUTED  # the line does not describe the points
    assert state_equation({"state_equation": {"chi2_dof": 1.0, "n_runs": 9}, "C0": 0.878, "C0_err": 0.092})[
        "verdict"] == CONFIRMED  # wide, but consistent
    assert state_equation({"state_equation": {"chi2_dof": 1.0, "n_runs": 9}, "C0": 0.90, "C0_err": 0.01})[
        "verdict"] == REFUTED
    assert wall_density({"snapshots": [{"phase": "vortex", "C_wall": 0.40, "C_wall_err": 0.01,
                                        "C_centre": 0.60, "C_centre_err": 0.01}]})["verdict"] == REFUTED
    # gamma_c depends on a: refuted
    dep = [t(15, 0.45, 0.1, "up", 4.0), t(15, 0.45, 1.0, "up", 6.0), t(20, 0.45, 0.1, "up", 3.0),
           t(20, 0.45, 1.0, "up", 5.0)]
    assert independence_of_a(dep, "")["verdict"] == REFUTED
    assert scaling({"scaling_law": {"up": {"alpha": -1.0, "alpha_err": 0.05, "beta": -2.0, "beta_err": 0.05}}},
                   "")["verdict"] == REFUTED


def test_what_a_grid_cannot_decide_is_not_resolved() -> None:
    # one a, one L: nothing to compare
    one = [t(15, C, 1.0, d, 5.0 + C) for C in (0.3, 0.45, 0.75) for d in ("up", "down")]
    assert independence_of_a(one, "")["verdict"] == UNRESOLVED
    # the lowest gamma_c at the grid's edge: no minimum resolved
    edge = minimum_in_C([t(15, C, 1.0, "up", 10 - 10 * C) for C in (0.3, 0.45, 0.6)])
    assert edge and edge[0]["edge"] and math.isnan(edge[0]["C_min"])
    assert minimum_claim(edge, "")["verdict"] == UNRESOLVED
    # a minimum at one box size: near 0.6, but its motion with L is not measured
    single = minimum_in_C([t(15, C, 1.0, "up", 5 + 40 * (C - 0.6) ** 2, 0.05) for C in (0.45, 0.6, 0.75)])
    row = minimum_claim(single, "")
    assert row["verdict"] == UNRESOLVED and "one box size" in row["reason"]
    assert energy_scaling({"E_gamma_loglog_slope": [{"a": 1.0, "slope": -1.0, "slope_err": 0.1, "n": 2}]})[
        "verdict"] == UNRESOLVED
    assert wall_density({"snapshots": []})["verdict"] == UNRESOLVED
    assert scaling({"scaling_law": {"up": None}}, "")["verdict"] == UNRESOLVED


def test_the_state_equation_over_its_range_and_the_enskog_form() -> None:
    """A state equation that is a straight line up to C = 0.45 and bends above: the widest
    range where the line holds is C <= 0.45 with its C0; En following Henderson's Enskog
    form exactly is fitted by it with chi2/dof ~ 0."""
    import pandas as pd

    from selfprop.analysis.phase import enskog_fit, henderson_g, line_range, state_equation_ranges

    rows = []
    for k, C in enumerate((0.15, 0.25, 0.35, 0.45, 0.6, 0.7)):
        line = 10.0 * (1 / C - 1 / 0.82)
        en = line if C <= 0.45 else line * (1 + 4 * (C - 0.45))  # bends above 0.45
        for j in range(4):
            rows.append({"phase": "disordered", "a": 1.0, "C": C, "En": en * (1 + 0.004 * (j - 1.5)), "En_err": 0.5,
                         "L": 15.0, "Y": 1e5, "gamma": 1.0 + j, "direction": "up", "index": j, "E": k * 10 + j,
                         "chain": f"c{k}-{j}", "steady": True})
    t = pd.DataFrame(rows)
    ranges = state_equation_ranges(t, n_boot=50)
    holds = line_range(ranges)
    assert holds is not None and holds["C_max"] == 0.45 and holds["C0"] == pytest.approx(0.82, abs=0.01)
    assert ranges[-1]["p_value"] < 0.01  # over the whole range the line fails
    g = 3.0 / (t["C"] * henderson_g(t["C"]))
    fit = enskog_fit(t.assign(En=g, E=range(len(t))))
    assert fit["A"] == pytest.approx(3.0, rel=1e-6) and fit["chi2_dof"] < 1e-6
