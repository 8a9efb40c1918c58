"""The one executor of the workflows: many independent tasks (a sweep's chains, the
independent scenes of a study) on a local process pool or a dask cluster, the costliest
first, results as they complete.

An independent scene is a task of one run; a chain is a task of many, which reports
each step as it ends (a *tick*) so that the sweep's progress bar moves while a chain runs,
whichever worker runs it. Workers end with the process that started them.
"""

from __future__ import annotations

import ctypes
import functools
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path
from typing import Any, TypeVar

from selfprop import progress as progress_lines
from selfprop.files import write_json
from selfprop.progress import Bar, duration, eta
from selfprop.workflows.chain import Chain, ChainResult, OnStep, run_chain_safely, step_cost

T = TypeVar("T")
R = TypeVar("R")
#: a task: called with the task and the tick callback (None where no tick can travel)
Task = Callable[[T, OnStep | None], R]


def die_with_parent(parent: int) -> None:
    """Pool workers end with the process that started them: a worker outliving a killed
    sweep would go on writing its chain and then wait forever for work (Linux; elsewhere
    the chain lock still keeps a new sweep off its chain)."""
    if sys.platform.startswith("linux"):
        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
        if os.getppid() != parent:  # the parent was gone before the call
            os._exit(1)


#: the ticks of a pool worker go to the parent through this queue (set by _init_worker)
_TICKS: Any = None


def _init_worker(parent: int, ticks: Any) -> None:
    global _TICKS
    _TICKS = ticks
    die_with_parent(parent)


def _tick_to_parent(chain: str, index: int, reused: bool) -> None:
    _TICKS.put((chain, index, reused))


def _in_worker(fn: Task[T, R], task: T) -> R:
    return fn(task, _tick_to_parent if _TICKS is not None else None)


def run_tasks(fn: Task[T, R], tasks: Sequence[T], *, workers: int, scheduler: str | None = None,
              on_tick: OnStep | None = None) -> Iterator[tuple[int, R]]:
    """``fn(task, tick)`` for every task, in the order given (callers put the costliest
    first); yields ``(position, result)`` as each completes. ``workers`` processes of a
    local pool (1: in this process), or the dask cluster at ``scheduler``, which sends no
    ticks. ``fn`` must be picklable (a module-level function, or a partial of one)."""
    if scheduler:
        from dask.distributed import Client
        from dask.distributed import as_completed as dask_completed

        with Client(scheduler) as client:
            futs = {client.submit(fn, t, None, pure=False): i for i, t in enumerate(tasks)}
            for fut in dask_completed(list(futs)):
                yield futs[fut], fut.result()
        return
    if workers <= 1 or len(tasks) <= 1:
        for i, t in enumerate(tasks):
            yield i, fn(t, on_tick)
        return
    ctx = get_context("spawn")
    # a queue reaches the workers only as they start (initargs), not with each task
    ticks = ctx.Queue() if on_tick else None

    def drain() -> None:
        assert ticks is not None and on_tick is not None
        while (item := ticks.get()) is not None:
            on_tick(*item)

    reader = threading.Thread(target=drain, name="selfprop-ticks", daemon=True) if ticks else None
    if reader:
        reader.start()
    try:
        with ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=ctx,
                                 initializer=_init_worker, initargs=(os.getpid(), ticks)) as pool:
            futures: dict[Future[R], int] = {pool.submit(_in_worker, fn, t): i for i, t in enumerate(tasks)}
            for f in as_completed(futures):
                yield futures[f], f.result()
    finally:
        if ticks is not None and reader is not None:
            ticks.put(None)
            reader.join()


def default_workers(np_ranks: int = 1) -> int:
    """One worker per core, each running its LAMMPS on ``np_ranks`` of them."""
    return max(1, (os.cpu_count() or 1) // max(np_ranks, 1))


class SweepProgress:
    """Progress of a sweep on stderr (selfprop.progress.Bar): one tick per step, with an
    ETA from the cost (:func:`step_cost`) of the steps run so far and of those left;
    reused steps cost nothing and leave the rate alone."""

    def __init__(self, chains: list[Chain], *, enabled: bool = True, stream: Any = None,
                 plain_every: float | None = None) -> None:
        self.cost = {(c.identity, s.index): step_cost(s.scene) for c in chains for s in c.steps}
        self.steps = {c.identity: [s.index for s in c.steps] for c in chains}
        self.ticked: set[tuple[str, int]] = set()
        self.left = sum(self.cost.values())
        self.ran = 0.0
        self.failed = 0
        self.t0 = time.perf_counter()
        self.enabled = enabled
        self._lock = threading.Lock()
        every = progress_lines.PLAIN_EVERY_S if plain_every is None else plain_every
        self.bar = Bar(len(self.cost), "sweep", "steps", stream=stream, plain_every=every) if enabled else None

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
        text = [f"{self.failed} chain{'s' if self.failed != 1 else ''} failed"] if self.failed else []
        left = eta(time.perf_counter() - self.t0, self.ran, self.left)
        if left == left and self.left > 0:
            text.append(f"ETA {duration(left)}")
        self.bar.update(len(self.ticked), ", ".join(text))

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _chain_task(chain: Chain, tick: OnStep | None, force: bool) -> ChainResult:
    return run_chain_safely(chain, force, tick)


def execute_chains(chains: list[Chain], *, force: bool = False, workers: int | None = None,
                   scheduler: str | None = None, progress: bool = True,
                   on_result: Callable[[ChainResult], None] | None = None,
                   plan: list[Chain] | None = None) -> list[ChainResult]:
    """Run chains on a local process pool (or a dask cluster); results in input order.
    The costliest chains (disks x steps) start first, which balances the pool. ``plan``:
    every chain of the sweep call, for its PLAN file, when these are only some (the
    refined legs of one level, workflows/refine.py)."""
    if workers is None:
        workers = default_workers(max((c.np_ranks for c in chains), default=1))
    order = {c.identity: i for i, c in enumerate(chains)}
    by_cost = sorted(chains, key=lambda c: -sum(step_cost(s.scene) for s in c.steps))
    write_plan(plan if plan is not None else chains)
    bar = SweepProgress(chains, enabled=progress)
    results: list[ChainResult] = []
    try:
        task = functools.partial(_chain_task, force=force)
        for _, res in run_tasks(task, by_cost, workers=workers, scheduler=scheduler,
                                on_tick=bar.step if progress else None):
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
        write_json(root / PLAN, {"chains": [{"chain": c.identity, "folder": c.directory.name, "point": c.point,
                                             "steps": [s.dirname for s in c.steps]} for c in cs]})
