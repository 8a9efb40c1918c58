"""Parameter sweeps with a continuation axis (the study's hysteresis protocol).

A sweep is a base scene, grid axes (any scene keys: C, L, a, seed, ...) and one
continuation axis, usually ``contact.gamma``: along it each step starts from the state
the previous step left (through a LAMMPS restart file), first raised, then lowered.

Identity and resumption (after signac): a *chain* (one grid point, all its steps) is
named by the hash of its base scene, its continuation values and the physics code
version; a *step* by the chain's name and its position. A step is done when its
``summary.json`` exists (written atomically, last) together with its restart file, so
rerunning a sweep skips completed steps and resumes a chain after its last completed
step. ``force=True`` redoes everything.

Each step directory is a complete LAMMPS run: ``lmp -in in.lmp`` there reproduces it
from the previous step's restart file.
"""

from __future__ import annotations

import contextlib
import ctypes
import itertools
import json
import math
import os
import re
import shutil
import signal
import sys
import threading
import time
import tomllib
import traceback
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import pandas as pd

from selfprop.analysis.phase import clear_phase
from selfprop.errors import RunError, SceneError, read_input
from selfprop.files import write_frame, write_json
from selfprop.guards import preflight
from selfprop.run import check_scene, run_in
from selfprop.rundir import DECK_NAME, FINAL_RESTART, RunDir, code_hash, identity, locked, physics_of
from selfprop.scene import (
    Scene,
    _integer,
    _number,
    check_name,
    check_value,
    key_type,
    list_element_error,
    load_scene,
    name_from_file,
    scene_from_dict,
    set_dotted,
)

RESTART_NAME = FINAL_RESTART
DIRECTIONS = ("up", "down", "up_down")


#: the chains' code identity (kept for callers of the old name)
physics_version = code_hash


# ---------------------------------------------------------------------- spec
@dataclass
class SweepSpec:
    name: str
    base: dict[str, Any]
    grid: dict[str, list[Any]] = field(default_factory=dict)
    key: str = "contact.gamma"
    values: list[Any] = field(default_factory=list)
    direction: str = "up_down"
    #: refinement steps of the continuation near each transition, coarsest first
    #: (workflows/refine.py); empty: the values only
    refine: list[float] = field(default_factory=list)
    #: end a leg once this many steps in a row lie clearly on the far side of its
    #: transition (:func:`settled`); 0: every step runs
    settle: int = 0

    def grid_points(self) -> list[dict[str, Any]]:
        keys = list(self.grid)
        return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(self.grid[k] for k in keys))]

    def sequence(self) -> list[tuple[str, float]]:
        """(direction, value) of every step of a chain."""
        # typed as their key (integers stay integers); a value given twice is one step, not two runs of it
        vals = sorted(set(self.values))
        if self.direction == "up":
            return [("up", v) for v in vals]
        if self.direction == "down":
            return [("down", v) for v in reversed(vals)]
        return [("up", v) for v in vals] + [("down", v) for v in reversed(vals[:-1])]


#: most steps of one chain, and most runs of one sweep, accepted from a sweep file
MAX_CHAIN_STEPS = 10_000
MAX_SWEEP_RUNS = 100_000


def _values(cont: dict[str, Any], key: str) -> list[Any]:
    """The continuation values, typed as the scene key they set (integers for integer
    keys), each through the scene's own type check."""
    integer = key_type(key).removesuffix(" | None") == "int"
    number: Callable[[str, Any], Any] = (
        (lambda k, v: _integer(k, v)) if integer else (lambda k, v: _number(k, v))
    )
    if "values" in cont:
        vals = cont["values"]
        if not isinstance(vals, list) or not vals:
            raise SceneError("continuation.values", vals, "must be a non-empty list of numbers",
                             "write values = [1, 2, 3]")
        if len(vals) > MAX_CHAIN_STEPS:
            raise SceneError("continuation.values", f"<{len(vals)} values>", f"holds more than {MAX_CHAIN_STEPS}",
                             "sweep fewer values")
        try:
            return [number("continuation.values", v) if integer else float(number("continuation.values", v))
                    for v in vals]
        except SceneError as exc:
            raise list_element_error(exc, "values") from None
    missing = [k for k in ("start", "stop", "step") if k not in cont]
    if missing:
        raise SceneError("continuation", cont, f"has neither values nor {missing[0]}",
                         "give values = [...] or start, stop and step")
    start, stop, step = (number(f"continuation.{k}", cont[k]) for k in ("start", "stop", "step"))
    if step <= 0 or stop < start:
        raise SceneError("continuation.step", step, "must be > 0 with stop >= start",
                         "e.g. start = 1, stop = 11, step = 0.5")
    count = (stop - start) / step + 1
    if count > MAX_CHAIN_STEPS:
        raise SceneError("continuation.step", cont["step"],
                         f"gives {count:.3g} steps from {start:g} to {stop:g}, more than {MAX_CHAIN_STEPS} per chain",
                         f"use step >= {(stop - start) / (MAX_CHAIN_STEPS - 1):.3g}")
    if integer:
        return list(range(start, stop + 1, step))
    n = math.floor((stop - start) / step + 1e-9) + 1
    return [round(start + i * step, 12) for i in range(n)]


def sweep_from_dict(data: dict[str, Any], base_dir: Path | None = None) -> SweepSpec:
    known = {"name", "base", "grid", "continuation"}
    for k in data:
        if k not in known:
            raise SceneError(k, data[k], "is not a sweep key", f"valid keys: {', '.join(sorted(known))}")
    # step names (name, grid labels, values) reach deck comments like scene names
    name = check_name("name", data.get("name", "sweep"))
    base = data.get("base")
    if isinstance(base, str):
        path = (base_dir or Path.cwd()) / base
        read_input(path)  # a FIFO would block load_scene, bad UTF-8 would escape it
        base_scene = load_scene(path)
        base_dict = base_scene.to_dict()
    elif isinstance(base, dict):
        base_dict = dict(base)
        base_dict.setdefault("name", name)
        base_scene = scene_from_dict(base_dict)
    else:
        raise SceneError("base", base, "is missing", "give base = \"scene.toml\" or a [base] table of scene sections")
    grid = data.get("grid", {})
    if not isinstance(grid, dict):
        raise SceneError("grid", grid, "must be a table", 'write [grid] "drive.a" = [1, 5]')
    points = 1
    for key, vals in grid.items():
        if not isinstance(vals, list) or not vals:
            raise SceneError(f"grid.{key}", vals, "must be a non-empty list", f'write "{key}" = [value1, value2]')
        set_dotted({}, key, vals[0])
        for v in vals:
            check_value(key, v, f"grid.{key}")
            if isinstance(v, str):
                check_name(f"grid.{key}", v)  # it becomes part of the step names
        points *= len(vals)
    cont = data.get("continuation", {})
    if not isinstance(cont, dict):
        raise SceneError("continuation", cont, "must be a table", "write [continuation] key = ... values = [...]")
    unknown = set(cont) - {"key", "values", "start", "stop", "step", "direction", "refine", "settle"}
    if unknown:
        k = sorted(unknown)[0]
        raise SceneError(f"continuation.{k}", cont[k], "is not a continuation key",
                         "valid: key, values, start, stop, step, direction, refine, settle")
    key = cont.get("key", "contact.gamma")
    if not isinstance(key, str):
        raise SceneError("continuation.key", key, "must be a string", 'write key = "contact.gamma"')
    try:
        set_dotted({}, key, 0.0)
    except SceneError as exc:
        raise SceneError("continuation.key", key, "names no scene key", exc.fix) from None
    if key_type(key).removesuffix(" | None") not in ("float", "int", "float | str"):
        raise SceneError("continuation.key", key, "is not a numeric scene key", 'continue along e.g. "contact.gamma"')
    refine = _refine_steps(cont.get("refine", []), key)
    settle = _settle_steps(cont.get("settle", 0), key)
    cont = {k: v for k, v in cont.items() if k not in ("refine", "settle")}
    direction = cont.get("direction", "up_down")
    if direction not in DIRECTIONS:
        raise SceneError("continuation.direction", direction, "is not allowed", f"use one of {', '.join(DIRECTIONS)}")
    if cont:
        values = _values(cont, key)
    elif _get(base_scene.to_dict(), key) is None:  # gamma_n and gamma_s given instead
        raise SceneError("continuation", cont, f"is missing, and the base scene gives no {key}",
                         "give [continuation] key and values")
    else:
        values = [float(_get(base_scene.to_dict(), key))]
    spec = SweepSpec(name=name, base=base_dict, grid=grid, key=key, values=values, direction=direction,
                     refine=refine, settle=settle)
    runs = points * len(spec.sequence())
    if runs > MAX_SWEEP_RUNS:
        raise SceneError("grid", f"<{points} points>", f"gives {runs} runs with the continuation's "
                         f"{len(spec.sequence())} steps, more than {MAX_SWEEP_RUNS}", "sweep fewer values")
    return spec


def _settle_steps(value: Any, key: str) -> int:
    """``continuation.settle``: end a leg after this many clearly settled steps (0: off)."""
    value = _integer("continuation.settle", value, minimum=0, maximum=MAX_CHAIN_STEPS)
    if value and key != "contact.gamma":
        raise SceneError("continuation.settle", value, f"ends a leg past a transition in contact.gamma, not {key}",
                         'continue along "contact.gamma", or leave settle out')
    return value


def _refine_steps(value: Any, key: str) -> list[float]:
    """``continuation.refine``: the refinement steps near each transition, coarsest first
    (workflows/refine.py), e.g. [0.5, 0.25]."""
    if value == []:
        return []
    if key != "contact.gamma":
        raise SceneError("continuation.refine", value, f"refines a transition in contact.gamma, not {key}",
                         'continue along "contact.gamma", or leave refine out')
    if not isinstance(value, list):
        raise SceneError("continuation.refine", value, "must be a list of steps", "write refine = [0.5, 0.25]")
    steps = [float(_number("continuation.refine", v)) for v in value]
    if any(x <= 0 for x in steps) or any(b >= a for a, b in itertools.pairwise(steps)):
        raise SceneError("continuation.refine", value, "must be steps > 0, each finer than the one before",
                         "write refine = [0.5, 0.25]")
    if len(steps) > 8:
        raise SceneError("continuation.refine", f"<{len(steps)} steps>", "holds more than 8 levels",
                         "refine in fewer levels")
    return steps


def _get(d: dict[str, Any], key: str) -> Any:
    sec, name = key.split(".")
    return d.get(sec, {}).get(name)


def load_sweep(path: str | Path) -> SweepSpec:
    p = Path(path)
    try:
        data = tomllib.loads(read_input(p, "sweep file", "sweep"))
    except tomllib.TOMLDecodeError as exc:
        raise SceneError("sweep file", str(p), f"is not valid TOML ({exc})", "fix the syntax at that line") from None
    data.setdefault("name", name_from_file(p))
    return sweep_from_dict(data, p.parent)


# ---------------------------------------------------------------------- tasks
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
        chains[cid] = Chain(cid, point, steps, root / "chains" / cid, np_ranks, spec.key,
                            refine=tuple(spec.refine), settle=spec.settle)
    return list(chains.values())


# -------------------------------------------------------------------- running
_PLAIN_PATH = re.compile(r"[A-Za-z0-9_./+-]+")


def step_rundir(step: Step, directory: Path) -> RunDir:
    return RunDir(directory, step.identity, needs=(RESTART_NAME,))


def run_step(step: Step, directory: Path, restart_in: Path | None, *, np_ranks: int = 1) -> dict[str, Any]:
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
                  summary_extra={"index": step.index, "direction": step.direction, "value": step.value})


@dataclass
class ChainResult:
    identity: str
    point: dict[str, Any]
    summaries: list[dict[str, Any]]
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
            "chain": chain.identity, "point": chain.point, "steps": [s.dirname for s in chain.steps],
            "done": len(res.summaries), "reused": res.reused, "failure": res.failure,
            "failed_dir": res.failed_dir, "skipped": [chain.steps[i].dirname for i in res.skipped]})
        return res


def _run_chain_locked(chain: Chain, force: bool, t0: float, on_step: OnStep | None = None) -> ChainResult:
    if force:
        for d in chain.directory.iterdir():
            if d.is_dir():
                shutil.rmtree(d)
    prev: Path | None = chain.restart_in
    out: list[dict[str, Any]] = []
    reused = 0
    rerun = chain.stale
    skipped: set[int] = set()
    for step in chain.steps:
        if step.index in skipped:
            continue
        d = chain.directory / step.dirname
        # once a step is run again, the later ones continue from a new restart file
        done = None if rerun else step_rundir(step, d).finished()
        if done is not None:
            out.append(done)
            reused += 1
            if on_step:
                on_step(chain.identity, step.index, True)
        else:
            rerun = True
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


def settled(leg: list[dict[str, Any]], direction: str, n: int) -> bool:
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


def _run_chain_safely(chain: Chain, force: bool, on_step: OnStep | None = None) -> ChainResult:
    try:
        return run_chain(chain, force, on_step)
    except Exception as exc:  # a worker must always answer, whatever broke
        return ChainResult(chain.identity, chain.point, [], 0, f"{type(exc).__name__}: {exc}\n"
                           + traceback.format_exc(limit=3), str(chain.directory))


class SweepProgress:
    """Progress of a sweep on stderr (selfprop.progress.Bar): one tick per step, with an
    ETA from the cost (:func:`step_cost`) of the steps run so far and of those left;
    reused steps cost nothing and leave the rate alone."""

    def __init__(self, chains: list[Chain], *, enabled: bool = True, stream: Any = None,
                 plain_every: float | None = None) -> None:
        from selfprop.progress import PLAIN_EVERY_S, Bar

        self.cost = {(c.identity, s.index): step_cost(s.scene) for c in chains for s in c.steps}
        self.steps = {c.identity: [s.index for s in c.steps] for c in chains}
        self.ticked: set[tuple[str, int]] = set()
        self.left = sum(self.cost.values())
        self.ran = 0.0
        self.failed = 0
        self.t0 = time.perf_counter()
        self.enabled = enabled
        self._lock = threading.Lock()
        self.bar = Bar(len(self.cost), "sweep", "steps", stream=stream,
                       plain_every=PLAIN_EVERY_S if plain_every is None else plain_every) if enabled else None

    def step(self, chain: str, index: int, reused: bool) -> None:
        """A step ended (from any worker; a tick that arrives twice counts once)."""
        with self._lock:
            key = (chain, index)
            if key in self.ticked or key not in self.cost:
                return
            self.ticked.add(key)
            self.left -= self.cost[key]
            if not reused:
                self.ran += self.cost[key]
            self._show()

    def chain(self, result: ChainResult) -> None:
        """A chain ended: its steps not ticked yet (after a failure, or from a dask
        cluster, which sends no step ticks) end with it."""
        for index in self.steps.get(result.identity, []):
            self.step(result.identity, index, True)
        with self._lock:
            self.failed += result.failure is not None
            self._show()

    def _show(self) -> None:
        if self.bar is None:
            return
        from selfprop.progress import duration, eta

        text = [f"{self.failed} chain{'s' if self.failed != 1 else ''} failed"] if self.failed else []
        left = eta(time.perf_counter() - self.t0, self.ran, self.left)
        if left == left and self.left > 0:
            text.append(f"ETA {duration(left)}")
        self.bar.update(len(self.ticked), ", ".join(text))

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


#: the step ticks of a pool worker go to the sweep through this queue (set by _init_worker)
_TICKS: Any = None


def _init_worker(parent: int, ticks: Any) -> None:
    global _TICKS
    _TICKS = ticks
    _die_with_parent(parent)


def _tick_to_parent(chain: str, index: int, reused: bool) -> None:
    _TICKS.put((chain, index, reused))


def _run_chain_in_worker(chain: Chain, force: bool) -> ChainResult:
    return _run_chain_safely(chain, force, _tick_to_parent if _TICKS is not None else None)


def _die_with_parent(parent: int) -> None:
    """Pool workers end with the sweep: a worker outliving a killed sweep would go on
    writing its chain and then wait forever for work (Linux; elsewhere the chain lock
    still keeps a new sweep off its chain)."""
    if sys.platform.startswith("linux"):
        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
        if os.getppid() != parent:  # the parent was gone before the call
            os._exit(1)


def _iter_results(chains: list[Chain], force: bool, workers: int, scheduler: str | None,
                  on_step: OnStep | None = None) -> Iterator[ChainResult]:
    if scheduler:
        from dask.distributed import Client
        from dask.distributed import as_completed as dask_completed

        with Client(scheduler) as client:
            futs = [client.submit(_run_chain_safely, c, force, pure=False) for c in chains]
            for fut in dask_completed(futs):
                yield fut.result()
        return
    if workers <= 1 or len(chains) <= 1:
        for c in chains:
            yield _run_chain_safely(c, force, on_step)
        return
    ctx = get_context("spawn")
    # a queue reaches the workers only as they start (initargs), not with each task
    ticks = ctx.Queue() if on_step else None

    def drain() -> None:
        assert ticks is not None and on_step is not None
        while (item := ticks.get()) is not None:
            on_step(*item)

    reader = threading.Thread(target=drain, name="selfprop-sweep-ticks", daemon=True) if ticks else None
    if reader:
        reader.start()
    try:
        with ProcessPoolExecutor(max_workers=min(workers, len(chains)), mp_context=ctx,
                                 initializer=_init_worker, initargs=(os.getpid(), ticks)) as pool:
            futures: list[Future[ChainResult]] = [pool.submit(_run_chain_in_worker, c, force) for c in chains]
            for f in as_completed(futures):
                yield f.result()
    finally:
        if ticks is not None and reader is not None:
            ticks.put(None)
            reader.join()


@dataclass
class SweepResult:
    table: pd.DataFrame
    failures: list[ChainResult]
    chains: list[ChainResult]
    wall_time_s: float


def execute_chains(chains: list[Chain], *, force: bool = False, workers: int | None = None,
                   scheduler: str | None = None, progress: bool = True,
                   on_result: Callable[[ChainResult], None] | None = None,
                   plan: list[Chain] | None = None) -> list[ChainResult]:
    """Run chains on a local process pool (or a dask cluster); results in input order.
    The costliest chains (disks x steps) start first, which balances the pool. ``plan``:
    every chain of the sweep call, for its PLAN file, when these are only some (the
    refined legs of one level, workflows/refine.py)."""
    import os

    if workers is None:
        np_ranks = max((c.np_ranks for c in chains), default=1)
        workers = max(1, (os.cpu_count() or 1) // np_ranks)
    order = {c.identity: i for i, c in enumerate(chains)}
    by_cost = sorted(chains, key=lambda c: -sum(step_cost(s.scene) for s in c.steps))
    write_plan(plan if plan is not None else chains)
    bar = SweepProgress(chains, enabled=progress)
    results: list[ChainResult] = []
    try:
        for res in _iter_results(by_cost, force, workers, scheduler, bar.step if progress else None):
            results.append(res)
            bar.chain(res)
            if on_result:
                on_result(res)
    finally:
        bar.close()
    results.sort(key=lambda r: order[r.identity])
    return results


#: the chains and steps a sweep directory is to hold, written as a sweep starts (selfprop status)
PLAN = "sweep-plan.json"


def write_plan(chains: list[Chain]) -> None:
    """PLAN in each sweep directory the chains live in (ROOT/chains/ID): what status
    compares the step directories with while the sweep runs, or after it was killed."""
    roots: dict[Path, list[Chain]] = {}
    for c in chains:
        roots.setdefault(c.directory.parent.parent, []).append(c)
    for root, cs in roots.items():
        root.mkdir(parents=True, exist_ok=True)
        write_json(root / PLAN, {"chains": [{"chain": c.identity, "point": c.point,
                                             "steps": [s.dirname for s in c.steps]} for c in cs]})


def collect(results: list[ChainResult], root: Path, name: str, wall_time_s: float) -> SweepResult:
    """One row per step into ROOT/sweep.parquet and .csv (``path``: the step's run directory,
    relative to ROOT: the reproduction collects each of its sweeps beside the chains they
    share, ``../chains/ID/STEP``); failures into sweep.json."""
    rows = []
    for res in results:
        point = {f"grid_{k.split('.')[-1]}": v for k, v in res.point.items()}
        chain_dir = Path(res.directory) if res.directory else root / "chains" / res.identity
        for s in res.summaries:
            step = chain_dir / step_dirname(s["index"], s["direction"], s["value"])
            path = Path(os.path.relpath(step.absolute(), root.absolute())).as_posix()
            rows.append({"chain": res.identity, "path": path, **point, **s})
    table = pd.DataFrame(rows)
    for fname in ("sweep.parquet", "sweep.csv"):
        write_frame(table, root / fname)
    failures = [r for r in results if r.failure is not None]
    write_json(root / "sweep.json", {
        "name": name, "chains": len(results), "steps": len(table),
        "failures": [{"chain": f.identity, "point": f.point, "dir": f.failed_dir, "error": f.failure}
                     for f in failures],
        "reused_steps": int(sum(r.reused for r in results)), "code_hash": code_hash(),
        "wall_time_s": wall_time_s,
    })
    return SweepResult(table, failures, results, wall_time_s)


def run_sweep(spec: SweepSpec, root: str | Path, *, force: bool = False, workers: int | None = None,
              scheduler: str | None = None, np_ranks: int = 1, progress: bool = True,
              on_result: Callable[[ChainResult], None] | None = None) -> SweepResult:
    """Run every chain of a sweep; collect one row per step into sweep.parquet/csv."""
    root = Path(root)
    chains = build_chains(spec, root, np_ranks)
    # a second sweep into this directory is refused at once (not queued): both would
    # write sweep.parquet, and waiting could hang a batch job for hours
    from selfprop.workflows.refine import run_refined

    with locked(root, "-o", "sweep"):
        t0 = time.perf_counter()
        done = run_refined(chains, force=force, workers=workers, scheduler=scheduler, progress=progress,
                           on_result=on_result)
        return collect(done.results, root, spec.name, time.perf_counter() - t0)



def summary_table(root: str | Path) -> pd.DataFrame:
    """The step table a sweep wrote (sweep.parquet)."""
    return pd.read_parquet(Path(root) / "sweep.parquet")
