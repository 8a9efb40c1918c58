"""The reproduction pipeline: on its smoke plan (tiny boxes, short runs) every figure and
every report key exists; on a small plan whose outcome is known the phases, gamma_c and the
sentences of the report match the tables; the sentence and exponent helpers on hand-made
tables."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pandas as pd
import pytest

from selfprop.analysis.phase import (
    Transition,
    constant_exponent_range,
    local_exponents,
    phase_of,
    scaling_law_in_range,
)
from selfprop.cli import main
from selfprop.workflows.chain import build_chains
from selfprop.workflows.spec import SweepSpec
from selfprop.workflows.studies.report import (
    floor_sentence,
    hysteresis_sentence,
    hysteresis_trend,
    packing_sentence,
    packing_trend,
    seed_error_sentence,
    size_sentence,
    size_trend,
)
from selfprop.workflows.studies.reproduce import (
    Plan,
    base_scene,
    estimate_cost,
    make_plan,
    refined_steps_max,
    reproduce,
)


def test_plans_cover_the_study(tmp_path: Path) -> None:
    """Fig. 6 over C = 0.1 ... 0.8 (quick: 0.3 ... 0.75 at one L), three seeds, both legs,
    refined to 0.25 near each transition; every scene of both plans is valid (RSA only where
    it reaches, the lattice above)."""
    quick, full = make_plan("quick"), make_plan("full")
    for plan, Cmin, Cmax in ((quick, 0.3, 0.75), (full, 0.1, 0.8)):
        legs = [plan.sweeps[n] for n in ("phase", "phase_dense")]
        Cs = sorted(C for sp in legs for C in sp.grid["disks.C"])
        assert Cs[0] <= Cmin and Cs[-1] >= Cmax
        for sp in legs:
            assert len(sp.grid["disks.seed"]) >= 3 and sp.direction == "up_down"
            assert sp.values[0] == 1.0 and sp.values[-1] == 11.0 and sp.refine[-1] <= 0.25
        assert plan.sweeps["phase_dense"].base["disks"]["init"] == "triangular"
        assert all(C < 0.5 for C in plan.sweeps["phase"].grid["disks.C"])
        for name, sp in plan.sweeps.items():
            build_chains(sp, tmp_path / plan.mode / name)  # validates every scene, runs nothing
    # a bracket of 2 walked at 0.5 (3 steps), then halved to 0.25 (1 step): at most 4 per leg
    assert refined_steps_max(quick.sweeps["phase"]) == 2 * 4
    assert refined_steps_max(quick.sweeps["hysteresis"]) == 2 * 4
    # the hysteresis point's chains at the phase diagram's a are the phase diagram's own
    # (one identity, run once), with its seeds; a = 5 adds its own three
    for plan in (quick, full):
        hyst = {c.identity for c in build_chains(plan.sweeps["hysteresis"], tmp_path / "h")}
        phase = {c.identity for c in build_chains(plan.sweeps["phase"], tmp_path / "p")}
        n_a = len(plan.sweeps["phase"].grid["drive.a"])
        assert len(hyst) == 3 * (n_a + 1) and len(hyst & phase) == 3 * n_a
    assert refined_steps_max(quick.sweeps["state"]) == 0
    full_phase = estimate_cost(full, 1.0)["sweeps"]["phase"]
    assert full_phase["atom_steps_refined_max"] == pytest.approx(8 / 11 * full_phase["atom_steps_coarse"])
    assert full.sweeps["phase"].grid["box.L"] == [15.0, 20.0, 25.0]
    assert full.sweeps["phase"].grid["drive.a"] == [0.1, 1.0]
    assert not any(tmp_path.rglob("summary.json"))


def test_smoke_reproduction_writes_figures_and_report(tmp_path: Path) -> None:
    report = reproduce("smoke", tmp_path, progress=False)
    for i in range(1, 8):
        for ext in ("png", "pdf"):
            assert (tmp_path / f"fig{i}.{ext}").stat().st_size > 1000
    # strict JSON: a NaN or Infinity token fails the parse; a null says why
    data = json.loads((tmp_path / "report.json").read_text(),
                      parse_constant=lambda token: pytest.fail(f"report.json holds {token}"))
    for rec in data["gamma_c"]:
        assert all(k in rec.get("null_reasons", {}) for k in ("gamma_c_err", "gamma_c_seed_err", "ratio")
                   if k in rec and rec[k] is None)
    for key in ("C0", "C0_err", "gamma_c", "scaling_law", "parameters", "versions", "wall_time_s",
                "stiffness_sensitivity", "E_gamma_loglog_slope", "local_exponents", "trends", "scaling_law_ranges",
                "state_equation_residuals"):
        assert key in data
    for rec in data["gamma_c"]:
        assert {"L", "C", "a", "direction", "gamma_c", "gamma_c_err", "gamma_c_seed_err", "gamma_c_fit_err",
                "n_seeds"} <= set(rec)
        assert rec["direction"] in ("up", "down")
    # the smoke phase sweep has two seeds per box: one ensemble of two chains per leg
    assert {rec["n_seeds"] for rec in data["gamma_c"] if rec["L"] == 10.0} == {2}
    costs = data["cost_by_sweep"]
    assert set(costs) == {"hysteresis", "phase", "phase_dense", "state", "stiffness", "snapshots"}
    assert sum(c["runs_coarse"] + c["runs_refined"] for c in costs.values()) == data["n_runs"]
    assert data["n_refined_runs"] == sum(c["runs_refined"] for c in costs.values())
    for key in ("Y", "dt", "t_equil", "t_measure", "seeds", "gamma_grid"):
        assert key in data["parameters"]
    md = (tmp_path / "report.md").read_text()
    assert "C0 =" in md and "fig6.png" in md
    # a second call reuses every run
    again = reproduce("smoke", tmp_path, progress=False)
    assert again["C0"] == report["C0"]


def test_cli_reproduce_rejects_unwritable_output(tmp_path: Path, capsys: object) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    assert main(["reproduce", "--quick", "-o", str(blocker / "out")]) == 2


# ------------------------------------------------- sentences from hand-made tables
def _t(L: float, C: float, a: float, direction: str, gamma_c: float, err: float = 0.1, found: bool = True,
       bound: str = "") -> dict[str, Any]:
    return {"L": L, "C": C, "a": a, "Y": 1e5, "direction": direction, "gamma_c": gamma_c, "gamma_c_err": err,
            "found": found, "bound": bound, "bracket": (gamma_c, gamma_c)}


def test_hysteresis_sentence_counts_every_point_where_the_trend_holds() -> None:
    recs = [_t(15, 0.3, 1, "up", 8.0), _t(15, 0.3, 1, "down", 6.0),
            _t(20, 0.3, 1, "up", 5.0), _t(20, 0.3, 1, "down", 4.95)]
    res = hysteresis_trend(recs)
    assert (res["n"], res["n_holds"], res["n_fails"], res["n_holds_2sigma"]) == (2, 2, 0, 1)
    s = hysteresis_sentence(res)
    assert s.startswith("In 2 of 2 (L, C, a) points the down-sweep gamma_c lies below the up-sweep one")
    assert "1 of them by more than 2 sigma; in none it lies above." in s
    assert "do not" not in s


def test_size_sentence_names_the_pairs_where_the_trend_fails() -> None:
    # C = 0.199 and 0.2 are one grid point (the realised C of two boxes)
    recs = [_t(15, 0.199, 1, "up", 9.0), _t(20, 0.2, 1, "up", 6.0), _t(25, 0.2, 1, "up", 7.5),
            _t(15, 0.3, 1, "up", 11.0, found=False, bound="above"), _t(20, 0.3, 1, "up", 5.0),
            _t(15, 0.4, 1, "up", 11.0, found=False, bound="above"),
            _t(20, 0.4, 1, "up", 11.0, found=False, bound="above")]
    res = size_trend(recs)
    # 15 -> 20 at C = 0.2 holds, 20 -> 25 fails, 15 -> 20 at C = 0.3 holds (a bound above the
    # range against a value inside it), at C = 0.4 both are beyond the range
    assert (res["n"], res["n_holds"], res["n_fails"]) == (3, 2, 1)
    assert res["fails"] == ["C = 0.199, a = 1, up: L = 20 to 25"]
    assert len(res["undecided"]) == 1
    s = size_sentence(res)
    assert "In 2 of 3 pairs of neighbouring box sizes" in s
    assert "in 1 it has the higher one (C = 0.199, a = 1, up: L = 20 to 25)" in s
    assert "1 more cannot be compared" in s
    assert "1 of the exceptions exceed 2 sigma" in s


def test_a_trend_that_fails_as_often_as_it_holds_is_not_supported() -> None:
    recs = [_t(15, 0.3, 1, "up", 8.0), _t(15, 0.3, 1, "down", 6.0),
            _t(15, 0.4, 1, "up", 5.0), _t(15, 0.4, 1, "down", 7.0)]
    s = hysteresis_sentence(hysteresis_trend(recs))
    assert "In 1 of 2" in s and "in 1 it lies above (L = 15, C = 0.4, a = 1)" in s
    assert "The data do not support that" in s


def test_sentences_without_pairs_say_the_data_say_nothing() -> None:
    recs = [_t(15, 0.3, 1, "up", 11.0, found=False, bound="above")]
    for res, sentence in ((hysteresis_trend(recs), hysteresis_sentence), (size_trend(recs), size_sentence),
                          (packing_trend(recs), packing_sentence)):
        assert res["n"] == 0
        assert "The data say nothing about whether" in sentence(res)


def test_fig1_and_fig2_error_sentences_say_which_error_and_how_it_compares() -> None:
    """The seed error of fig1 against the within-run one, and fig2's floor against the seed
    scatter of En, as numbers from the report (not fixed text); one seed says so."""
    ratio = {"disordered": {"n": 7, "median": 2.4, "min": 0.54, "max": 8.1}}
    s = seed_error_sentence(3, ratio)
    assert "mean of the 3 seeds" in s and "2.4 times (median; 0.54-8.1 over 7 points)" in s and "gas" in s
    assert "within-run error" in seed_error_sentence(1, None)
    assert "above the median of" in floor_sentence({"n": 28, "median": 0.018, "max": 0.049, "floor": 0.02})
    assert "above the scatter" in floor_sentence({"n": 5, "median": 0.01, "max": 0.015, "floor": 0.02})
    assert "below the scatter" in floor_sentence({"n": 5, "median": 0.03, "max": 0.04, "floor": 0.02})
    assert floor_sentence(None) == ""


def _tr(L: float, C: float, direction: str, gamma_c: float, err: float) -> Transition:
    return Transition(L, C, 1.0, 1e5, direction, gamma_c, err, (gamma_c, gamma_c), True)


def test_local_exponents_of_a_power_law_and_the_range_where_it_holds() -> None:
    # gamma_c = 300 L^-1.5 C^-1 exactly, errors 2 %: every local exponent is the law's
    Ls, Cs = [15.0, 20.0, 25.0], [0.2, 0.3, 0.4, 0.5]
    law = [_tr(L, C, "up", 300 * L**-1.5 / C, 0.02 * 300 * L**-1.5 / C) for L in Ls for C in Cs]
    ec = local_exponents(law, "C", "up")
    assert len(ec) == len(Ls) * (len(Cs) - 1)
    assert all(abs(e.exponent + 1.0) < 1e-9 for e in ec)
    # both gamma_c 2 %: the slope's error is sqrt(2) 0.02 / ln(x2 / x1)
    e0 = next(e for e in ec if e.x1 == 0.2)
    assert abs(e0.exponent_err - math.sqrt(2) * 0.02 / math.log(1.5)) < 1e-9
    assert all(abs(e.exponent + 1.5) < 1e-9 for e in local_exponents(law, "L", "up"))
    r = constant_exponent_range(ec)
    assert r is not None and (r.lo, r.hi, r.n_intervals) == (0.2, 0.5, 3)
    ranged = scaling_law_in_range(law, "up")
    assert ranged.law is not None and ranged.n_left_out == 0
    assert abs(ranged.law.alpha + 1.5) < 1e-6 and abs(ranged.law.beta + 1.0) < 1e-6
    # above C = 0.4 gamma_c stops falling: the exponent of the last interval is 0, far
    # outside 2 sigma of -1, and the law is fitted over C = 0.2-0.4 only
    bent = [_tr(t.L, t.C, "up", 300 * t.L**-1.5 / (0.4 if t.C == 0.5 else t.C), t.gamma_c_err) for t in law]
    r = constant_exponent_range(local_exponents(bent, "C", "up"))
    assert r is not None and (r.lo, r.hi, r.n_intervals) == (0.2, 0.4, 2)
    ranged = scaling_law_in_range(bent, "up")
    assert ranged.n_left_out == len(Ls) and ranged.law is not None and abs(ranged.law.beta + 1.0) < 1e-6
    assert constant_exponent_range(local_exponents(law[:1], "C", "up")) is None


# ------------------------------------------------------- a plan whose outcome is known
def known_plan() -> Plan:
    """The study's box (L = 15, C = 0.45) and a larger one, gamma 1 to 10 in three steps on
    a short protocol: gamma = 1 is a gas, gamma = 10 a vortex at a = 5 (gamma_c about 5 in
    docs/full-run), so each leg of L = 15, C = 0.45 changes phase inside the range."""
    gammas = [1.0, 4.0, 7.0, 10.0]
    plan = Plan("known", gammas)
    b = base_scene(t_equil=5.0, t_measure=10.0)
    plan.sweeps["hysteresis"] = SweepSpec("hysteresis", b, {"drive.a": [1.0, 5.0]}, "contact.gamma", gammas)
    plan.sweeps["phase"] = SweepSpec("phase", b, {"box.L": [15.0, 20.0], "disks.C": [0.3, 0.45], "drive.a": [1.0]},
                                     "contact.gamma", gammas)
    return plan


def _lower(lo: dict[str, Any], hi: dict[str, Any]) -> bool | None:
    """gamma_c of lo below that of hi: True, False, or None where both lie beyond one end."""
    def span(t: dict[str, Any]) -> tuple[float, float]:
        g = t["gamma_c"]
        return (g, g) if t["found"] else ((g, math.inf) if t["bound"] == "above" else (-math.inf, g))
    (a0, a1), (b0, b1) = span(lo), span(hi)
    return True if a1 < b0 else False if a0 > b1 else None


def test_known_plan_phases_gamma_c_and_the_sentences_that_count_them(tmp_path: Path) -> None:
    report = reproduce("known", tmp_path, plan=known_plan(), progress=False, workers=1)
    table = pd.read_parquet(tmp_path / "runs" / "hysteresis" / "sweep.parquet")
    a5 = table[(table["a"] == 5.0) & (table["direction"] == "up")].set_index("gamma")
    for gamma, phase in ((1.0, "disordered"), (10.0, "vortex")):
        order, err = a5.loc[gamma, "order"], a5.loc[gamma, "order_err"]
        assert phase_of(order, err) == phase, (gamma, order, err)
    assert abs(a5.loc[10.0, "order"]) > 0.4

    def keyed(recs: list[dict[str, Any]]) -> dict[tuple[Any, ...], dict[str, Any]]:
        keys = [(t["L"], round(t["C"], 2), t["a"], t["direction"]) for t in recs]
        assert len(keys) == len(set(keys)), keys  # one row per (L, C, a, leg) in each table
        return dict(zip(keys, recs, strict=True))

    # the phase diagram's records, and the hysteresis chains' apart: the L = 15, C = 0.45,
    # a = 1 chain is in both sweeps, run once, and in each table once
    by, hyst = keyed(report["gamma_c"]), keyed(report["gamma_c_hysteresis"])
    keys = list(by)
    assert {(15.0, 0.45, 1.0, "down"), (20.0, 0.3, 1.0, "up")} <= set(by)
    assert {(15.0, 0.45, 5.0, "up"), (15.0, 0.45, 1.0, "up")} <= set(hyst)
    assert hyst[(15.0, 0.45, 1.0, "up")]["gamma_c"] == by[(15.0, 0.45, 1.0, "up")]["gamma_c"]
    for a in (1.0, 5.0):
        up = hyst[(15.0, 0.45, a, "up")]
        assert up["found"] and 1.0 < up["gamma_c"] < 10.0
        assert up["bracket"][0] < up["bracket"][1] and up["bracket"][0] >= 1.0 and up["bracket"][1] <= 10.0

    # the counts of the sentences are the counts of the table
    points = {k[:3] for k in keys}
    verdicts = [_lower(by[(*p, "down")], by[(*p, "up")]) for p in sorted(points)
                if (*p, "up") in by and (*p, "down") in by]
    n, k = sum(v is not None for v in verdicts), sum(v is True for v in verdicts)
    h = report["trends"]["hysteresis"]
    assert (h["n"], h["n_holds"], len(h["undecided"])) == (n, k, verdicts.count(None))
    sizes = [_lower(by[(20.0, C, 1.0, d)], by[(15.0, C, 1.0, d)]) for C in (0.3, 0.45) for d in ("up", "down")]
    s = report["trends"]["box_size"]
    assert (s["n"], s["n_holds"]) == (sum(v is not None for v in sizes), sum(v is True for v in sizes))
    md = (tmp_path / "report.md").read_text()
    assert f"In {k} of {n} (L, C, a) points the down-sweep gamma_c lies below the up-sweep one" in md
    assert f"In {s['n_holds']} of {s['n']} pairs of neighbouring box sizes" in md
    # titles and protocol from the plan, not from the study's defaults
    assert "each gamma step 5 time units of transient then 10 of measurement" in md
    assert "N = 400" not in md
    for name in ("fig6", "fig7"):
        assert (tmp_path / f"{name}.png").stat().st_size > 1000
    assert {"C", "L"} <= set(report["local_exponents"])
