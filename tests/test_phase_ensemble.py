"""gamma_c over seed ensembles (analysis/phase.py ensemble_transitions) on hand-made
sweep tables with exact answers."""

from __future__ import annotations

import math
import statistics

import pandas as pd
import pytest

from selfprop.analysis.phase import (
    add_phases,
    ensemble_transitions,
    scaling_law,
    seed_means,
    transition,
    transitions,
)

GAMMAS = [1.0, 2.0, 3.0, 4.0]


def chain_rows(chain: str, seed: int, up: list[float], down: list[float], C: float = 0.45,
               a: float = 1.0) -> list[dict[str, object]]:
    """One chain's steps: up over GAMMAS, down from the top (four steps: the crossing rule,
    no logistic fit)."""
    rows: list[dict[str, object]] = []
    for direction, gs, orders in (("up", GAMMAS, up), ("down", GAMMAS[-2::-1], down)):
        for g, o in zip(gs, orders, strict=True):
            rows.append({"chain": chain, "grid_seed": seed, "grid_C": C, "grid_a": a, "direction": direction,
                         "gamma": g, "order": o, "order_err": 0.01, "L": 15.0, "C": C, "a": a, "Y": 1e5,
                         "steady": True})
    return rows


def test_gamma_c_is_the_mean_over_seeds_with_its_standard_error() -> None:
    legs = {1: ([0.05, 0.05, 0.45, 0.6], [0.5, 0.05, 0.05]),
            2: ([0.05, 0.15, 0.6, 0.6], [0.6, 0.3, 0.05]),
            3: ([0.05, 0.05, 0.05, 0.6], [0.5, 0.05, 0.05])}
    rows = [r for s, (u, d) in legs.items() for r in chain_rows(f"c{s}", s, u, d)]
    # another packing fraction: its own ensemble, one seed
    rows += chain_rows("other", 1, [0.05, 0.6, 0.6, 0.6], [0.6, 0.6, 0.6], C=0.3)
    table = pd.DataFrame(rows)
    ens = {(e.C, e.direction): e for e in ensemble_transitions(table)}
    assert set(ens) == {(0.45, "up"), (0.45, "down"), (0.3, "up"), (0.3, "down")}
    for direction in ("up", "down"):
        per_chain = [transition(table[table["chain"] == f"c{s}"], direction) for s in legs]
        assert all(t is not None and t.found for t in per_chain)
        g = [t.gamma_c for t in per_chain if t is not None]
        e = ens[(0.45, direction)]
        assert e.n_seeds == 3 and e.n_found == 3 and e.found and e.seeds == (1, 2, 3)
        assert e.gamma_c == pytest.approx(sum(g) / 3, rel=1e-12)
        assert e.gamma_c_seed_err == pytest.approx(statistics.stdev(g) / math.sqrt(3), rel=1e-12)
        fit = sum(t.gamma_c_err for t in per_chain if t is not None) / 3
        assert e.gamma_c_fit_err == pytest.approx(fit, rel=1e-12)
        assert e.gamma_c_err == pytest.approx(max(e.gamma_c_seed_err, fit / math.sqrt(3)), rel=1e-12)
        assert e.ratio == pytest.approx(statistics.stdev(g) / fit, rel=1e-12)
    # up: seeds cross at 2.5, 2 + 0.1/0.45 and 3 + 0.2/0.55
    assert ens[(0.45, "up")].gamma_c == pytest.approx((2.5 + 2 + 0.1 / 0.45 + 3 + 0.2 / 0.55) / 3)
    assert ens[(0.45, "up")].bracket == (2.0, 4.0)
    # one chain: its own gamma_c and fit error, no seed error
    single = ens[(0.3, "up")]
    assert single.n_seeds == 1 and math.isnan(single.gamma_c_seed_err)
    assert single.gamma_c_err == single.gamma_c_fit_err
    assert {"gamma_c", "gamma_c_err", "gamma_c_seed_err", "gamma_c_fit_err", "n_seeds", "found", "bound"} \
        <= set(single.to_dict())


def test_an_ensemble_where_a_seed_finds_no_transition_is_a_bound() -> None:
    rows = chain_rows("a", 1, [0.05, 0.05, 0.45, 0.6], [0.5, 0.05, 0.05])
    rows += chain_rows("b", 2, [0.05, 0.05, 0.05, 0.1], [0.05, 0.05, 0.05])  # never a vortex
    ens = {e.direction: e for e in ensemble_transitions(pd.DataFrame(rows))}
    up = ens["up"]
    assert not up.found and up.bound == "above" and up.gamma_c == 4.0 and up.n_found == 1
    assert up.gamma_c_found_mean == pytest.approx(2.5)
    assert math.isnan(up.gamma_c_err)


def test_transitions_carry_their_seed_and_the_scaling_law_takes_ensembles() -> None:
    rows = []
    for C in (0.3, 0.4, 0.45, 0.5):
        for s in (1, 2):
            rows += chain_rows(f"{C}-{s}", s, [0.05, 0.05 + 0.02 * s, 0.6, 0.6], [0.6, 0.05, 0.05], C=C)
    table = pd.DataFrame(rows)
    assert sorted({t.seed for t in transitions(table)}) == [1, 2]
    law = scaling_law(ensemble_transitions(table), "up")
    assert law is not None and law.n == 4


def test_seed_means_quote_the_scatter_of_the_seeds() -> None:
    """Three seeds at gamma 1 and 2 (up), one seed alone at a refined 1.5: the means, the
    standard error of the seeds (not the within-run errors), which steps every seed ran,
    and 'mixed' where the seeds' phases differ."""
    rows = []
    for seed, (e1, e2) in zip((1, 2, 3), ((100.0, 50.0), (110.0, 52.0), (120.0, 60.0)), strict=True):
        for g, e, o in ((1.0, e1, 0.01), (2.0, e2, 0.6 if seed < 3 else 0.02)):
            rows.append({"chain": f"c{seed}", "grid_seed": seed, "grid_a": 1.0, "direction": "up", "gamma": g,
                         "E": e, "E_err": 1.0, "order": o if seed != 2 else -o, "order_err": 0.01,
                         "L": 15.0, "C": 0.45, "a": 1.0, "Y": 1e5, "steady": True, "N": 129})
    rows.append({**rows[0], "gamma": 1.5, "E": 70.0})
    m = seed_means(add_phases(pd.DataFrame(rows)), ("E", "abs_order")).set_index("gamma")
    assert m.loc[1.0, "E"] == pytest.approx(110.0)
    assert m.loc[1.0, "E_err"] == pytest.approx(10.0 / math.sqrt(3))
    assert m.loc[1.0, "E_within_err"] == pytest.approx(1.0)
    assert m.loc[1.0, "phase"] == "disordered" and m.loc[2.0, "phase"] == "mixed"
    # the vortex's sense is chance: |order| is averaged, not order
    assert m.loc[2.0, "abs_order"] == pytest.approx((0.6 + 0.6 + 0.02) / 3)
    assert list(m["complete"]) == [True, True, False] and m.loc[1.5, "n_seeds"] == 1
    assert m.loc[1.5, "E_err"] == pytest.approx(1.0)  # one seed: its within-run error
