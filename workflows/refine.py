"""Adaptive refinement of the gamma grid near each transition.

A chain's coarse pass runs its continuation values (gamma up, then down). Where a leg
crosses the phase threshold (analysis/phase.py :func:`transition`: the two steps that
bracket its first crossing), a *refined leg* runs the values strictly inside that
bracket at the chain's first refinement step (0.5, say), and the next level refines the
new, narrower bracket at the next step (0.25), and so on (``Chain.refine``). A refined
leg is an ordinary chain of run directories (RunDir, reused on a rerun): it starts from
the restart file of the nearest finished state on its leg, the step at the low end of
the bracket for an up leg (the high end for a down leg), and each of its steps continues
from the one before, as a finer grid would from there on. Its steps are
``chains/<label>-refined-<direction>-<hash>/NNN-<direction>-<gamma>`` directories beside
the coarse chains (the label is its chain's, workflows/chain.py); the hash names the step it
starts from and its values. When that starting step was run again in
this call, the refined leg runs again too (its start state is new).

Refinement stops where the grid no longer adds to the error the seeds already have
(:func:`settled_by_seeds`): for the chains of one point that differ only in their seed,
a leg's gamma_c (each seed's fit over its leg) scatters over the seeds by s, and the
grid's share of one seed's error is w / sqrt(12) (w the bracket width). Once that share
is below s / 2 it adds less than 12 % to the ensemble's error in quadrature, and halving
w again would not shorten the error bar: those legs keep their bracket. A point of one
seed refines to the last level. The first level always runs: the coarse pass's crossing is
not only coarse but biased, as its large steps spend less time above gamma_c than a fine
ramp does before the vortex forms (up legs 0 to 1.6 above the ramp's gamma_c at 30-unit
steps, workflows/studies/paths.py), and the seeds' scatter says nothing of a bias they share.

The refined steps join their chain's rows (``chain`` = the coarse chain's identity) with
``refine_step`` (0 for the coarse pass) and ``refine_chain`` (the refined leg's
identity; its ``index`` counts within the refined leg), so that ``transition`` fits the
leg over the coarse and the refined points together.
"""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from selfprop.analysis.phase import VORTEX_THRESHOLD, Transition, transition
from selfprop.analysis.summary import Summary
from selfprop.provenance import identity
from selfprop.scene import scene_from_dict, set_dotted
from selfprop.workflows.chain import RESTART_NAME, Chain, ChainResult, Step, chain_dirname, chain_label
from selfprop.workflows.executor import execute_chains

#: values closer than this are one value (the grids are multiples of 2^-k)
_EPS = 1e-9


@dataclass(frozen=True)
class Known:
    """A finished step of a leg: where its end state is, and whether it was made now."""

    step_identity: str
    restart: Path
    fresh: bool


@dataclass
class Refined:
    """The outcome of a refined pass: the coarse results with the refined rows merged in,
    and the refined legs that ran (for costs and failures)."""

    results: list[ChainResult]
    legs: list[Chain] = field(default_factory=list)
    leg_results: list[ChainResult] = field(default_factory=list)
    #: legs left at a coarser bracket by :func:`settled_by_seeds`: (chain, direction, level)
    settled: list[tuple[str, str, int]] = field(default_factory=list)


def inside(lo_end: float, hi_end: float, step: float, direction: str) -> list[float]:
    """The values strictly inside the bracket from ``lo_end`` (the leg's last state on the
    old side) towards ``hi_end`` at ``step``, in the order the leg visits them."""
    sign = 1.0 if direction == "up" else -1.0
    out: list[float] = []
    k = 1
    while True:
        v = round(lo_end + sign * k * step, 9)
        if sign * (hi_end - v) <= _EPS:
            return out
        out.append(v)
        k += 1


def _table(summaries: Sequence[Mapping[str, Any]]) -> pd.DataFrame:
    """The steps as :func:`transition` reads them, without their verdicts: where to refine
    is where the leg's phase changes, and every step has a phase whether its window is
    steady or not (a fit over the few steady steps of a long-step sweep jumped between
    them and refined far outside the crossing). The gamma_c quoted afterwards still comes
    from the steady-only rule of analysis/phase.py."""
    return pd.DataFrame([{k: s.get(k) for k in ("gamma", "value", "order", "order_err", "direction", "L", "C",
                                                "a", "Y")} for s in summaries])


def _point_without_seed(chain: Chain) -> str:
    """What a chain's seeds share: its first scene but for the seed and the name (which
    holds the sweep's label). Chains of two sweeps run together whose grid points differ
    only in the seed (a seed axis over two base scenes) are two points, not one."""
    scene = chain.steps[0].scene.to_dict()
    scene.pop("name", None)
    scene.get("disks", {}).pop("seed", None)
    return json.dumps(scene, sort_keys=True, default=str)


def crossings(summaries: Sequence[Mapping[str, Any]], threshold: float = VORTEX_THRESHOLD) -> dict[str, Transition]:
    """The transitions a chain's legs found (by direction), over its steps so far: what the
    refinement brackets and what :func:`settled_by_seeds` compares across seeds. Each is a
    fit, so a level computes them once per chain for both."""
    if not summaries:
        return {}
    t = _table(summaries)
    out = {}
    for direction in ("up", "down"):
        if not (t["direction"] == direction).any():
            continue
        tr = transition(t, direction, threshold)
        if tr is not None and tr.found:
            out[direction] = tr
    return out


def settled_by_seeds(chains: list[Chain], found: dict[str, dict[str, Transition]]) -> set[tuple[str, str]]:
    """(chain identity, direction) of the legs whose seeds' gamma_c scatter by more than
    twice the grid's share of the error (module docstring): refining them further would
    not shorten the seed ensemble's error. ``found``: :func:`crossings` of each chain; only
    legs that found their transition count, and a point needs two such seeds."""
    groups: dict[tuple[Any, ...], list[tuple[str, tuple[float, float], float]]] = {}
    for c in chains:
        for direction, tr in found.get(c.identity, {}).items():
            groups.setdefault((_point_without_seed(c), direction), []).append((c.identity, tr.bracket, tr.gamma_c))
    out: set[tuple[str, str]] = set()
    for (_, direction), legs in groups.items():
        if len(legs) < 2:
            continue
        width = max(abs(b - a) for _, (a, b), _ in legs)
        spread = statistics.stdev(g for _, _, g in legs)
        if width / math.sqrt(12.0) < spread / 2:
            out |= {(cid, direction) for cid, _, _ in legs}
    return out


def settled_at(level: int, chains: list[Chain], found: dict[str, dict[str, Transition]]) -> set[tuple[str, str]]:
    """:func:`settled_by_seeds` before refinement level ``level``; never before the first,
    which walks the coarse bracket as a fine ramp would (module docstring)."""
    return settled_by_seeds(chains, found) if level > 0 else set()


def refined_legs(chain: Chain, found: dict[str, Transition], known: dict[tuple[str, float], Known],
                 step: float, skip: frozenset[str] = frozenset()) -> list[Chain]:
    """The refined legs of one chain at ``step``: one per leg whose bracket (``found``, the
    chain's :func:`crossings`) holds a value at that step, but for the directions in
    ``skip``. ``known`` maps (direction, value) of every finished step of the chain (coarse
    and refined) to its end state."""
    if chain.key != "contact.gamma":
        raise ValueError(f"refinement brackets a transition in contact.gamma, not {chain.key}")
    legs = []
    for direction in ("up", "down"):
        tr = found.get(direction)
        if direction in skip or tr is None:
            continue
        start_value, end_value = tr.bracket
        values = inside(start_value, end_value, step, direction)
        if not values:
            continue
        start = known.get((direction, round(start_value, 9)))
        if start is None and direction == "down":  # the down leg starts from the up leg's top state
            start = known.get(("up", round(start_value, 9)))
        if start is None:
            continue
        seq = [(direction, v) for v in values]
        rid = identity({"refine_of": start.step_identity, "key": chain.key, "seq": seq})
        base = json.loads(json.dumps(chain.steps[0].scene.to_dict()))
        steps = []
        for i, (d, v) in enumerate(seq):
            sd = json.loads(json.dumps(base))
            set_dotted(sd, chain.key, v)
            sd["name"] = f"{chain.steps[0].scene.name}-refined-{d}-{v:g}"
            steps.append(Step(i, d, v, scene_from_dict(sd), f"{rid}-{i:03d}"))
        folder = chain_dirname(f"{chain_label(chain.steps[0].scene, chain.point)}-refined-{direction}", rid)
        legs.append(Chain(rid, chain.point, steps, chain.directory.parent / folder, chain.np_ranks, chain.key,
                          restart_in=start.restart, stale=start.fresh))
    return legs


def _known_of(chain: Chain, result: ChainResult) -> dict[tuple[str, float], Known]:
    """The finished steps of a chain (its reused steps are a prefix: once one runs again,
    every later one does). A settled leg leaves steps out, so summaries are matched to
    their steps by index."""
    out = {}
    by_index = {st.index: st for st in chain.steps}
    for i, summary in enumerate(result.summaries):
        st = by_index[int(summary["index"])]
        fresh = chain.stale or i >= result.reused
        out[(st.direction, round(float(st.value), 9))] = Known(st.identity, chain.directory / st.dirname / RESTART_NAME,
                                                              fresh)
    return out


def run_refined(chains: list[Chain], *, force: bool = False, workers: int | None = None,
                scheduler: str | None = None, progress: bool = True,
                on_result: Callable[[ChainResult], None] | None = None,
                threshold: float = VORTEX_THRESHOLD) -> Refined:
    """Run the chains, then each chain's refinement levels (``Chain.refine``) one after
    another, every level's legs of all chains together. Results in input order, the
    refined rows merged into their chain's summaries."""
    coarse = execute_chains(chains, force=force, workers=workers, scheduler=scheduler, progress=progress,
                            on_result=on_result)
    merged = {r.identity: r for r in coarse}
    for r in coarse:
        r.summaries = [Summary(**s, refine_step=0.0) for s in r.summaries]
    known = {c.identity: _known_of(c, merged[c.identity]) for c in chains}
    out = Refined(coarse)
    depth = max((len(c.refine) for c in chains), default=0)
    settled: set[tuple[str, str]] = set()
    # the sweep's PLAN (selfprop status) lists the coarse chains and every level's legs
    planned = list(chains)
    for level in range(depth):
        legs: list[Chain] = []
        parent: dict[str, Chain] = {}
        live = [c for c in chains if level < len(c.refine) and merged[c.identity].failure is None]
        found = {c.identity: crossings(merged[c.identity].summaries, threshold) for c in live}
        now = settled_at(level, live, found)
        out.settled += [(cid, d, level) for cid, d in sorted(now - settled)]
        settled |= now
        for c in live:
            skip = frozenset(d for cid, d in settled if cid == c.identity)
            for leg in refined_legs(c, found[c.identity], known[c.identity], c.refine[level], skip):
                legs.append(leg)
                parent[leg.identity] = c
        if not legs:
            break
        planned += legs
        results = execute_chains(legs, force=force, workers=workers, scheduler=scheduler, progress=progress,
                                 on_result=on_result, plan=planned)
        for leg, res in zip(legs, results, strict=True):
            c = parent[leg.identity]
            owner = merged[c.identity]
            step = c.refine[level]
            owner.summaries += [{**s, "refine_step": step, "refine_chain": leg.identity,
                                 "refine_folder": leg.directory.name} for s in res.summaries]
            owner.reused += res.reused
            owner.wall_time_s += res.wall_time_s
            if res.failure is not None and owner.failure is None:
                owner.failure, owner.failed_dir = f"refined leg {leg.identity}: {res.failure}", res.failed_dir
            known[c.identity].update(_known_of(leg, res))
        out.legs += legs
        out.leg_results += results
    return out
