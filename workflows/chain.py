"""Chains: the steps of one grid point of a sweep along its continuation axis, each a
complete LAMMPS run that starts from its predecessor's restart file.

Identity and resumption (after signac): a *chain* (one grid point, all its steps) is
named by the hash of its base scene, its continuation values and the run's code (the
physics only: selfprop.provenance); a *step* by the chain's name and its position. A step
is done when its run.json exists (written atomically, last) together with its restart
file, so rerunning a sweep skips completed steps and resumes a chain after its last
completed step; a step whose summary is stale or missing gets it re-derived from its
files, without LAMMPS (selfprop.workflows.runs). ``force=True`` redoes everything.

Each step directory is a complete LAMMPS run: ``lmp -in in.lmp`` there reproduces it
from the previous step's restart file.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import re
import shutil
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from selfprop.analysis.phase import clear_phase
from selfprop.analysis.summary import Summary
from selfprop.errors import RunError, SceneError
from selfprop.files import write_json
from selfprop.guards import preflight
from selfprop.layout import DECK_NAME, FINAL_RESTART
from selfprop.provenance import identity, physics_of
from selfprop.rundir import RunDir, locked, run_files
from selfprop.scene import Scene, scene_from_dict, set_dotted
from selfprop.simulate import check_scene
from selfprop.workflows.runs import finished_summary, run_in
from selfprop.workflows.spec import SweepSpec

RESTART_NAME = FINAL_RESTART
log = logging.getLogger(__name__)


@dataclass
class Step:
    index: int
    direction: str
    value: float
    scene: Scene
    identity: str

    @property
    def dirname(self) -> str:
        return step_dirname(self.index, self.direction, self.value)


def step_dirname(index: int, direction: str, value: float) -> str:
    """The directory of a step in its chain's directory."""
    return f"{index:03d}-{direction}-{value:g}"


#: the study's parameters that name every chain's folder, taken from its first scene
_LABEL_KEYS = ("box.L", "disks.C", "drive.a", "disks.seed")
_LABEL_CHARS = re.compile(r"[^A-Za-z0-9.+_]+")


def _label_value(v: Any) -> str:
    text = f"{v:g}" if isinstance(v, float) else str(v)
    return _LABEL_CHARS.sub("_", text)


def chain_label(scene: Scene, point: dict[str, Any]) -> str:
    """A readable name for a chain, from its first scene and grid point: L, C, a and the
    seed (``L15-C0.45-a1-seed1``, ``L30x15-...`` for a rectangle), then every other grid
    axis by the last part of its key (``Y30000``, ``noise0.01``). Readable, not unique:
    :func:`chain_dirname` appends the identity."""
    lx, ly = scene.box.lx, scene.box.ly
    parts = [f"L{_label_value(lx)}" if lx == ly else f"L{_label_value(lx)}x{_label_value(ly)}",
             f"C{scene.C:.3g}", f"a{_label_value(scene.drive.a)}", f"seed{scene.disks.seed}"]
    parts += [f"{k.split('.')[-1]}{_label_value(v)}" for k, v in point.items() if k not in _LABEL_KEYS]
    return "-".join(parts)


def chain_dirname(label: str, identity_: str) -> str:
    """A chain's folder: its label, then its identity (chain.json and the sweep table's
    ``chain`` column hold it too). Two chains share a folder only if they share the
    identity, that is, only if they are the same chain, however their labels collide;
    the name depends on nothing but the chain, so a rerun, or another sweep that holds
    the same chain, finds the same folder."""
    return f"{label}-{identity_}"


def step_cost(scene: Scene) -> float:
    """The relative cost of a step (disks x simulated time), for ordering the chains and
    for the ETA: the time step hardly changes along a sweep's axes."""
    return scene.N * (scene.run.t_equil + scene.run.t_measure)


@dataclass
class Chain:
    identity: str
    point: dict[str, Any]
    steps: list[Step]
    directory: Path
    np_ranks: int = 1
    key: str = "contact.gamma"  # the continuation key
    #: the restart file the first step continues from (None: the initial state); a refined
    #: leg (workflows/refine.py) starts from a step of another chain
    restart_in: Path | None = None
    #: the state restart_in holds was made in this call: every step runs again
    stale: bool = False
    refine: tuple[float, ...] = ()  # SweepSpec.refine
    settle: int = 0  # SweepSpec.settle


#: what a continuation may not change along a chain: each step starts from its
#: predecessor's restart file, which fixes the disks, the box and the state
_CONTINUATION_FIXED = ("box", "disks")


def _check_continuation(spec: SweepSpec, scenes: list[Scene]) -> None:
    if spec.key in spec.grid:
        raise SceneError(f"grid.{spec.key}", spec.grid[spec.key], "is the continuation key too: the steps would "
                         "run at the continuation values and be labelled with the grid's",
                         "give it either as a grid axis or as continuation.key, not both")
    first = scenes[0]
    for sc in scenes[1:]:
        changed = [f"[{sec}]" for sec in _CONTINUATION_FIXED if getattr(sc, sec) != getattr(first, sec)]
        if sc.N != first.N:
            changed.append("N")
        if changed:
            raise SceneError("continuation.key", spec.key, f"changes {' and '.join(changed)} along a chain, which "
                             "each step takes from its predecessor's restart file (the disks, the box, the state)",
                             "continue along a key of [contact], [drive] or [run]; put this one in [grid]")


def build_chains(spec: SweepSpec, root: Path, np_ranks: int = 1) -> list[Chain]:
    """Every scene of the sweep, validated before anything runs; grid points that give the
    same chain are run once."""
    chains: dict[str, Chain] = {}
    seq = spec.sequence()
    for point in spec.grid_points():
        base = json.loads(json.dumps(spec.base))
        for k, v in point.items():
            set_dotted(base, k, v)
        scenes = []
        for direction, value in seq:
            d = json.loads(json.dumps(base))
            set_dotted(d, spec.key, value)
            label = "_".join(f"{k.split('.')[-1]}{v}" for k, v in point.items())
            d["name"] = f"{spec.name}-{label}-{direction}-{value:g}" if label else f"{spec.name}-{direction}-{value:g}"
            try:
                scenes.append(scene_from_dict(d))
            except SceneError as exc:
                raise SceneError(exc.key, exc.value, f"(grid point {point}, {spec.key} = {value}) {exc.problem}",
                                 exc.fix) from None
        _check_continuation(spec, scenes)
        # the validated first scene, defaults filled in (a changed default is a changed chain)
        cid = identity({"base": physics_of(scenes[0]), "key": spec.key, "seq": seq,
                        **({"settle": spec.settle} if spec.settle else {})})
        if cid in chains:
            continue
        steps = [Step(i, direction, value, scene, f"{cid}-{i:03d}")
                 for i, ((direction, value), scene) in enumerate(zip(seq, scenes, strict=True))]
        # the first step starts from the initial state: check it as selfprop run would
        preflight(steps[0].scene)
        for st in steps:
            check_scene(st.scene, np_ranks, "run this sweep with --np 1, or pick another drive.driver")
        folder = chain_dirname(chain_label(scenes[0], point), cid)
        chains[cid] = Chain(cid, point, steps, root / "chains" / folder, np_ranks, spec.key,
                            refine=tuple(spec.refine), settle=spec.settle)
    return list(chains.values())


# -------------------------------------------------------------------- running
_PLAIN_PATH = re.compile(r"[A-Za-z0-9_./+-]+")


def step_rundir(step: Step, directory: Path) -> RunDir:
    return RunDir(directory, step.identity, needs=(RESTART_NAME,),
                  writes=run_files(step.scene, final_restart=True, csv=False))


def run_step(step: Step, directory: Path, restart_in: Path | None, *, np_ranks: int = 1) -> Summary:
    """One step of a chain: a complete run that starts from restart_in (or the data file)
    and ends with the restart file its successor starts from."""
    rel = None if restart_in is None else os.path.relpath(restart_in, directory)
    # it reaches the deck's read_restart line unquoted: chain hashes, step names, numbers
    if rel is not None and not _PLAIN_PATH.fullmatch(rel):
        raise SceneError("restart file", rel, "holds characters a deck line cannot take",
                         "give the sweep a directory whose path is plain")
    return run_in(step_rundir(step, directory), step.scene, np_ranks=np_ranks, reuse=True, restart_in=rel,
                  final_restart=RESTART_NAME, csv=False, command=f"lmp -in {DECK_NAME}",
                  scene_extra={"continues_from": rel}, relative_time=True,
                  record_extra={"index": step.index, "direction": step.direction, "value": step.value})


@dataclass
class ChainResult:
    identity: str
    point: dict[str, Any]
    summaries: list[Summary]
    reused: int
    failure: str | None = None
    failed_dir: str | None = None
    wall_time_s: float = 0.0
    #: the chain's directory (ROOT/chains/ID of the sweep that built the chain)
    directory: str = ""
    #: indices of the steps a settled leg left out (:func:`settled`)
    skipped: list[int] = field(default_factory=list)


#: called after each step of a chain: (chain identity, step index, whether it was reused)
OnStep = Callable[[str, int, bool], None]
#: what a chain's directory records of the last sweep that ran it (selfprop status reads it)
CHAIN_RECORD = "chain.json"


def run_chain(chain: Chain, force: bool = False, on_step: OnStep | None = None) -> ChainResult:
    """Run (or resume) one chain; a failing step ends the chain and is reported."""
    t0 = time.perf_counter()
    # two processes on one chain (a new sweep and a worker of a killed one) would write
    # the same step directories
    with contextlib.ExitStack() as held:
        try:
            held.enter_context(locked(chain.directory, "chain", "sweep"))
        except SceneError:  # only the chain's own lock: any other refusal is the step's to report
            return ChainResult(chain.identity, chain.point, [], 0, "the chain is being run by another process",
                               str(chain.directory), time.perf_counter() - t0)
        res = _run_chain_locked(chain, force, t0, on_step)
        res.directory = str(chain.directory)
        write_json(chain.directory / CHAIN_RECORD, {
            "chain": chain.identity, "folder": chain.directory.name, "point": chain.point,
            "steps": [s.dirname for s in chain.steps],
            "done": len(res.summaries), "reused": res.reused, "failure": res.failure,
            "failed_dir": res.failed_dir, "skipped": [chain.steps[i].dirname for i in res.skipped]})
        return res


def _run_chain_locked(chain: Chain, force: bool, t0: float, on_step: OnStep | None = None) -> ChainResult:
    if force:
        for d in chain.directory.iterdir():
            if d.is_dir():
                shutil.rmtree(d)
    prev: Path | None = chain.restart_in
    out: list[Summary] = []
    reused = 0
    rerun = chain.stale
    skipped: set[int] = set()
    for step in chain.steps:
        if step.index in skipped:
            continue
        d = chain.directory / step.dirname
        # once a step is run again, the later ones continue from a new restart file
        done = None if rerun else finished_summary(step_rundir(step, d), step.scene)
        if done is not None:
            log.debug("chain %s: step %s finished already, reused", chain.directory.name, step.dirname)
            out.append(done)
            reused += 1
            if on_step:
                on_step(chain.identity, step.index, True)
        else:
            rerun = True
            log.debug("chain %s: step %s runs, from %s", chain.directory.name, step.dirname, prev or "its data file")
            try:
                out.append(run_step(step, d, prev, np_ranks=chain.np_ranks))
            except (RunError, OSError) as exc:
                return ChainResult(chain.identity, chain.point, out, reused, str(exc), str(d),
                                   time.perf_counter() - t0)
            if on_step:
                on_step(chain.identity, step.index, False)
        prev = d / RESTART_NAME
        if chain.settle and settled([r for r in out if r["direction"] == step.direction], step.direction,
                                    chain.settle):
            skipped |= _left_out(chain.steps, step)
    return ChainResult(chain.identity, chain.point, out, reused, wall_time_s=time.perf_counter() - t0,
                       skipped=sorted(skipped))


def settled(leg: Sequence[Mapping[str, Any]], direction: str, n: int) -> bool:
    """Whether a leg (its steps so far, in order) has crossed its transition, the vortex
    appearing (up) or going (down), and its last ``n`` steps all lie clearly on the new
    side: |<order>| beyond the threshold by Z sigma (analysis/steady.py's rule, which leaves
    a step within Z sigma undetermined). The steps further along that leg would only
    repeat the settled phase; a step near gamma_c, intermittent, is never clear enough."""
    target = "vortex" if direction == "up" else "disordered"
    phases = [clear_phase(r.get("order"), r.get("order_err")) for r in leg]
    first = next((i for i, p in enumerate(phases) if p == target), None)
    if first is None or len(phases) < n:
        return False
    # a crossing: a step before the first one on the new side, or (down) the up leg's top
    crossed = first > 0 or direction == "down"
    return crossed and all(p == target for p in phases[-n:])


def _left_out(steps: list[Step], at: Step) -> set[int]:
    """The steps a leg settled at ``at`` leaves out: the rest of its leg, and for an up
    leg the down steps at or above ``at``'s value (the down leg starts from ``at``)."""
    out = {s.index for s in steps if s.index > at.index and s.direction == at.direction}
    if at.direction == "up":
        out |= {s.index for s in steps if s.direction == "down" and float(s.value) >= float(at.value) - 1e-9}
    return out


def run_chain_safely(chain: Chain, force: bool, on_step: OnStep | None = None) -> ChainResult:
    try:
        return run_chain(chain, force, on_step)
    except Exception as exc:  # a worker must always answer, whatever broke
        return ChainResult(chain.identity, chain.point, [], 0, f"{type(exc).__name__}: {exc}\n"
                           + traceback.format_exc(limit=3), str(chain.directory))
