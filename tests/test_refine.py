"""Adaptive refinement of the gamma grid (workflows/refine.py): refined legs inside the
coarse bracket, starting from the nearest state of their leg, reused on a rerun."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from selfprop.analysis.phase import transition
from selfprop.errors import SceneError
from selfprop.workflows.chain import ChainResult, build_chains
from selfprop.workflows.refine import (
    _known_of,
    crossings,
    inside,
    refined_legs,
    run_refined,
    settled_at,
    settled_by_seeds,
)
from selfprop.workflows.spec import sweep_from_dict
from selfprop.workflows.sweep import collect

BASE = {
    "box": {"L": 6.0},
    "disks": {"N": 12, "seed": 2},
    "contact": {"Y": 2.0e4, "gamma": 1.0},
    "drive": {"a": 1.0},
    "run": {"t_equil": 0.2, "t_measure": 0.3, "dt": "tc/25", "thermo_every": 50},
}
GAMMAS = [1.0, 3.0, 5.0, 7.0]


def spec(refine: list[float]) -> Any:
    s = sweep_from_dict({"name": "r", "base": json.loads(json.dumps(BASE)),
                         "continuation": {"key": "contact.gamma", "values": GAMMAS}})
    s.refine = refine
    return s


def fake(chain: Any, orders: list[float]) -> list[dict[str, Any]]:
    return [{"index": st.index, "gamma": st.value, "value": st.value, "direction": st.direction, "order": o,
             "order_err": 0.01,
             "L": 6.0, "C": 0.26, "a": 1.0, "Y": 2e4, "steady": True} for st, o in zip(chain.steps, orders,
                                                                                        strict=True)]


def test_inside_a_bracket() -> None:
    assert inside(3.0, 5.0, 0.5, "up") == [3.5, 4.0, 4.5]
    assert inside(5.0, 3.0, 0.5, "down") == [4.5, 4.0, 3.5]
    assert inside(3.5, 4.0, 0.25, "up") == [3.75]
    assert inside(3.0, 3.25, 0.25, "up") == []


def test_refined_legs_lie_inside_the_coarse_bracket_and_move_gamma_c_inside_it(tmp_path: Path) -> None:
    (chain,) = build_chains(spec([0.5]), tmp_path)
    # up 1, 3, 5, 7 then down 5, 3, 1: the vortex appears between 3 and 5 and goes between 3 and 1
    summaries = fake(chain, [0.05, 0.05, 0.6, 0.6, 0.6, 0.5, 0.05])
    result = ChainResult(chain.identity, chain.point, summaries, reused=7)
    legs = {leg.steps[0].direction: leg for leg in refined_legs(chain, crossings(summaries), _known_of(chain, result),
                                                                 0.5)}
    assert [s.value for s in legs["up"].steps] == [3.5, 4.0, 4.5]
    assert [s.value for s in legs["down"].steps] == [2.5, 2.0, 1.5]
    # each starts from the end state of the step at the old side of its bracket
    assert legs["up"].restart_in == chain.directory / "001-up-3" / "restart.end"
    assert legs["down"].restart_in == chain.directory / "005-down-3" / "restart.end"
    assert not legs["up"].stale  # that step was reused: so can the leg be
    assert legs["up"].directory.parent == chain.directory.parent
    # gamma_c of the coarse leg, then with the refined points (the vortex from 4.0 on)
    coarse = transition(pd.DataFrame(summaries), "up")
    refined_rows = [{**summaries[0], "gamma": g, "value": g, "order": o}
                    for g, o in ((3.5, 0.1), (4.0, 0.55), (4.5, 0.6))]
    fine = transition(pd.DataFrame(summaries + refined_rows), "up")
    assert coarse is not None and fine is not None
    assert coarse.bracket == (3.0, 5.0) and fine.bracket == (3.5, 4.0)
    assert coarse.bracket[0] <= fine.gamma_c <= coarse.bracket[1]
    assert fine.gamma_c_first == pytest.approx(3.5 + 0.5 * (0.25 - 0.1) / (0.55 - 0.1))
    # a step run again in this call makes its refined leg run again
    fresh = ChainResult(chain.identity, chain.point, summaries, reused=0)
    assert all(leg.stale for leg in refined_legs(chain, crossings(summaries), _known_of(chain, fresh), 0.5))


def test_refined_sweep_runs_continues_and_is_reused(tmp_path: Path) -> None:
    """A tiny real chain: a threshold between its first |<order>| and a later one makes a
    crossing; two levels refine it, each leg from the state below it, and a rerun reuses all."""
    (chain,) = build_chains(spec([]), tmp_path)
    first = run_refined([chain], workers=1, progress=False).results[0]
    up = [abs(s["order"]) for s in first.summaries if s["direction"] == "up"]
    above = [i for i in range(1, len(up)) if up[i] > up[0]]
    assert above, up  # the seed is chosen so that a later step is more ordered than the first
    threshold = 0.5 * (up[0] + up[above[0]])
    (chain,) = build_chains(spec([1.0, 0.5]), tmp_path)
    done = run_refined([chain], workers=1, progress=False, threshold=threshold)
    res = done.results[0]
    assert res.failure is None and done.legs
    coarse_up = transition(pd.DataFrame(first.summaries), "up", threshold)
    assert coarse_up is not None and coarse_up.found
    lo, hi = sorted(coarse_up.bracket)
    rows = pd.DataFrame(res.summaries)
    refined = rows[rows["refine_step"] > 0]
    assert len(refined) == sum(len(leg.steps) for leg in done.legs)
    up_refined = refined[refined["direction"] == "up"]
    assert len(up_refined) and ((up_refined["gamma"] > lo) & (up_refined["gamma"] < hi)).all()
    # step 1.0 first, then 0.5 inside the narrower bracket
    assert set(np.round(up_refined["refine_step"], 9)) == {1.0, 0.5}
    leg = done.legs[0]
    deck = (leg.directory / leg.steps[0].dirname / "in.lmp").read_text()
    start = Path("..") / ".." / chain.directory.name
    assert f"read_restart    {start}/" in deck
    fine_up = transition(rows, "up", threshold)
    assert fine_up is not None and lo <= fine_up.bracket[0] < fine_up.bracket[1] <= hi
    # selfprop status sees the coarse chain and every level's legs as the sweep's plan
    from selfprop.workflows.status import sweep_status

    st = sweep_status(tmp_path)
    assert len(st.chains) == 1 + len(done.legs)
    assert all(c.planned and c.state in ("done", "reused") for c in st.chains)
    # a rerun reuses the coarse and the refined steps
    again = run_refined([chain], workers=1, progress=False, threshold=threshold)
    assert again.results[0].reused == len(res.summaries)
    table = collect(again.results, tmp_path, "r", 0.0).table
    assert len(table) == len(res.summaries) and (table["chain"] == chain.identity).all()
    # every row's path, a refined step's too (in its leg's readable folder), is its run directory
    assert all((tmp_path / p / "summary.json").is_file() for p in table["path"])
    label = chain.directory.name.removesuffix(f"-{chain.identity}")
    assert leg.directory.name == f"{label}-refined-{leg.steps[0].direction}-{leg.identity}"
    # the step a refined leg starts from runs again: so does the leg (its start state is new)
    assert leg.restart_in is not None
    (leg.restart_in.parent / "run.json").unlink()
    third = run_refined([chain], workers=1, progress=False, threshold=threshold)
    first_leg = next(r for lg, r in zip(third.legs, third.leg_results, strict=True) if lg.identity == leg.identity)
    assert first_leg.reused == 0 and len(first_leg.summaries) == len(leg.steps)


def test_sweep_file_refine_key() -> None:
    from selfprop.errors import SceneError

    d = {"name": "r", "base": json.loads(json.dumps(BASE)),
         "continuation": {"key": "contact.gamma", "values": GAMMAS, "refine": [0.5, 0.25]}}
    assert sweep_from_dict(d).refine == [0.5, 0.25]
    for bad, problem in (([0.25, 0.5], "each finer"), ([0.0], "steps > 0"), (0.5, "must be a list")):
        d["continuation"]["refine"] = bad
        with pytest.raises(SceneError, match=rf"continuation\.refine = .*{problem}"):
            sweep_from_dict(d)
    with pytest.raises(SceneError, match=r"continuation\.refine = .*not drive\.a"):
        sweep_from_dict({"name": "r", "base": json.loads(json.dumps(BASE)),
                         "continuation": {"key": "drive.a", "values": [1.0], "refine": [0.5]}})


def test_refinement_stops_where_the_seeds_scatter_more_than_the_grid(tmp_path: Path) -> None:
    """Three seeds of one point: up-leg gamma_c 3.73, 3.73, 6.6 (the crossings of four-step
    legs) scatter by 1.66, and the grid's share 2 / sqrt(12) = 0.58 is below half that, so
    those legs stop (from the second level on); the down legs, all at 1.73, go on; a point of
    one seed always refines."""
    s = sweep_from_dict({"name": "r", "base": json.loads(json.dumps(BASE)),
                         "grid": {"disks.seed": [1, 2, 3]},
                         "continuation": {"key": "contact.gamma", "values": GAMMAS}})
    chains = build_chains(s, tmp_path)
    low, high = [0.05, 0.05, 0.6, 0.6, 0.6, 0.5, 0.05], [0.05, 0.05, 0.05, 0.3, 0.6, 0.5, 0.05]
    rows = {c.identity: fake(c, o) for c, o in zip(chains, (low, low, high), strict=True)}
    settled = settled_by_seeds(chains, {cid: crossings(r) for cid, r in rows.items()})
    assert settled == {(c.identity, "up") for c in chains}
    # but not before the first level: the coarse crossing is biased, whatever the seeds say
    assert settled_at(0, chains, {cid: crossings(r) for cid, r in rows.items()}) == set()
    assert settled_at(1, chains, {cid: crossings(r) for cid, r in rows.items()}) == settled
    # the same brackets for every seed: nothing scatters, every leg refines
    same = {c.identity: fake(c, low) for c in chains}
    assert settled_by_seeds(chains, {cid: crossings(r) for cid, r in same.items()}) == set()
    assert settled_by_seeds(chains[:1], {cid: crossings(r) for cid, r in rows.items()}) == set()
    (chain,) = chains[2:]
    known = _known_of(chain, ChainResult(chain.identity, chain.point, rows[chain.identity], reused=7))
    legs = refined_legs(chain, crossings(rows[chain.identity]), known, 1.0, skip=frozenset({"up"}))
    assert [leg.steps[0].direction for leg in legs] == ["down"]


def test_seeds_of_two_sweeps_run_together_are_two_points(tmp_path: Path) -> None:
    """Two sweeps with a seed axis alone, over two base scenes (L = 6 and 7), run in one
    pass: their seeds scatter within each sweep as little as the grid, so nothing settles,
    although the chains' grid points, {seed} alone, are the same in both."""
    def seeds(L: float) -> Any:
        base = json.loads(json.dumps(BASE))
        base["box"]["L"] = L
        return sweep_from_dict({"name": f"r{L:g}", "base": base, "grid": {"disks.seed": [1, 2]},
                                "continuation": {"key": "contact.gamma", "values": GAMMAS}})
    small, large = build_chains(seeds(6.0), tmp_path), build_chains(seeds(7.0), tmp_path)
    assert [c.point for c in small] == [c.point for c in large]
    early, late = [0.05, 0.6, 0.6, 0.6, 0.5, 0.3, 0.05], [0.05, 0.05, 0.05, 0.6, 0.5, 0.3, 0.05]
    rows = {**{c.identity: fake(c, early) for c in small}, **{c.identity: fake(c, late) for c in large}}
    found = {cid: crossings(r) for cid, r in rows.items()}
    assert settled_by_seeds(small + large, found) == set()


def test_a_settled_leg_ends_and_the_down_leg_starts_from_where_it_ended(tmp_path: Path, monkeypatch: Any) -> None:
    """settle = 2 on gamma 1..11 (steps of 2): the vortex appears at 5 and is clear at 5 and
    7, so up 9 and 11 and down 9 and 7 are left out, and the down leg continues from up 7;
    it loses the vortex at 3 and is clear at 3 and 1: nothing more to leave out. The
    chain's status owes the 7 steps that run, not 11. Without settle every step runs."""
    from selfprop.workflows import chain as sw
    from selfprop.workflows.status import chain_status

    def order(direction: str, g: float) -> float:
        return 0.7 if (g >= 5 if direction == "up" else g >= 4) else 0.02

    ran: list[tuple[str, float, str | None]] = []

    def fake_run(step: Any, d: Path, prev: Path | None, *, np_ranks: int = 1) -> dict[str, Any]:
        ran.append((step.direction, float(step.value), None if prev is None else prev.parent.name))
        d.mkdir(parents=True, exist_ok=True)
        return {"index": step.index, "direction": step.direction, "value": step.value, "gamma": step.value,
                "order": order(step.direction, float(step.value)), "order_err": 0.01}

    monkeypatch.setattr(sw, "run_step", fake_run)
    s = sweep_from_dict({"name": "r", "base": json.loads(json.dumps(BASE)),
                         "continuation": {"key": "contact.gamma", "start": 1.0, "stop": 11.0, "step": 2.0,
                                          "settle": 2}})
    (chain,) = build_chains(s, tmp_path)
    res = sw.run_chain(chain)
    assert [(d, g) for d, g, _ in ran] == [("up", 1.0), ("up", 3.0), ("up", 5.0), ("up", 7.0),
                                           ("down", 5.0), ("down", 3.0), ("down", 1.0)]
    assert ran[4][2] == chain.steps[3].dirname  # down 5 continues from up 7
    assert [chain.steps[i].value for i in res.skipped] == [9.0, 11.0, 9.0, 7.0]
    st = chain_status(chain.directory, None)
    assert (st.steps, st.done) == (7, 0)  # the fake steps wrote no summary: 7 owed, not 11
    # without settle every step runs
    ran.clear()
    s.settle = 0
    (plain,) = build_chains(s, tmp_path / "plain")
    assert plain.identity != chain.identity
    assert len(sw.run_chain(plain).summaries) == 11 and len(ran) == 11


def test_settled_needs_a_crossing_and_clear_steps() -> None:
    from selfprop.workflows.chain import settled

    def leg(*orders: float) -> list[dict[str, Any]]:
        return [{"order": o, "order_err": 0.02} for o in orders]

    assert settled(leg(0.02, 0.02, 0.7, 0.6), "up", 2)
    assert not settled(leg(0.02, 0.7), "up", 2)  # one clear step
    assert not settled(leg(0.7, 0.7, 0.7), "up", 2)  # a vortex from the start: no crossing
    assert not settled(leg(0.02, 0.7, 0.26, 0.7), "up", 2)  # 0.26 +- 0.02 is not clear
    assert settled(leg(0.6, 0.02, 0.03), "down", 2)
    assert not settled(leg(0.02, 0.03, -0.7), "down", 2)  # the sign is the sense, |order| counts
    assert settled(leg(0.02, 0.03), "down", 2)  # the up leg's top state is the down leg's start
    for bad in (-1, False, 1.5):
        with pytest.raises(SceneError, match="settle"):
            sweep_from_dict({"name": "r", "base": json.loads(json.dumps(BASE)),
                             "continuation": {"key": "contact.gamma", "values": GAMMAS, "settle": bad}})
