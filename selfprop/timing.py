"""How selfprop times LAMMPS: its log's "Loop time" block read once, and runs repeated
side by side.

Every cost figure of the project (the benchmarks, the accuracy study's cost axis, the
analysis benchmark's simulation cost) comes from LAMMPS's own "Loop time" (start-up,
read_data and setup excluded). On a machine other jobs share, time spent descheduled
inflates the wall clock of one run and not of the next, but not its CPU time, so
single-rank comparisons read loop time x LAMMPS's "% CPU use" (:attr:`Timing.cpu_ns`);
parallel speedups need the wall clock (:attr:`Timing.wall_ns`).

Runs that are compared are repeated interleaved (:func:`interleave`), their order
rotated every repetition, and a ratio is the median over repetitions of the ratio of
the two runs of one repetition (:func:`paired_ratio`), so that a load change between
repetitions cancels. :func:`spread` shows the range the median came from.
"""

from __future__ import annotations

import math
import re
import statistics
import subprocess
import time
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from selfprop.engine import lmp_command, run_env, run_inprocess
from selfprop.layout import LOG_NAME


@dataclass(frozen=True)
class Timing:
    """One LAMMPS run, as its log reports it (and, for a subprocess, the OS)."""

    loop_s: float
    cpu_frac: float  # LAMMPS's "% CPU use" over the loop / 100 (per rank; above 1 with threads)
    steps: int
    atoms: int
    ranks: int
    threads: int
    sections: dict[str, float]  # Pair, Neigh, Comm, Output, Modify, Other: average seconds over ranks
    memory_mb: float  # largest per-rank allocation LAMMPS reports
    neigh_builds: int
    dangerous_builds: int
    wall_s: float = math.nan  # the whole process or in-process call, start-up included
    # rank 0's peak resident set, from a deck's closing "info memory" (the benchmark
    # template's); not the OS's rusage of the child, which counts the pages of the
    # Python process it was forked from
    max_rss_mb: float = math.nan

    @property
    def disk_steps(self) -> int:
        return self.steps * self.atoms

    @property
    def cpu_s(self) -> float:
        """CPU seconds of the loop, all ranks and threads together; NaN where LAMMPS's CPU
        clock did not resolve the loop (it reads 0 % below ~1 ms)."""
        if not self.cpu_frac > 0:
            return math.nan
        return self.loop_s * self.cpu_frac * self.ranks

    @property
    def wall_ns(self) -> float:
        """Wall-clock loop time per disk-step, in ns."""
        return 1e9 * self.loop_s / max(self.disk_steps, 1)

    @property
    def cpu_ns(self) -> float:
        """CPU time of the loop per disk-step, in ns (see :attr:`cpu_s`)."""
        return 1e9 * self.cpu_s / max(self.disk_steps, 1)

    def replace(self, **changes: Any) -> Timing:
        return Timing(**{**asdict(self), **changes})

    def row(self) -> dict[str, Any]:
        d = asdict(self)
        d.update(wall_ns=self.wall_ns, cpu_ns=self.cpu_ns)
        return d


_LOOP = re.compile(r"Loop time of (\S+) on (\d+) procs for (\d+) steps with (\d+) atoms")
_CPU = re.compile(r"([\d.]+)% CPU use with (\d+) MPI tasks x (\d+) OpenMP threads")
_MEM = re.compile(r"Per MPI rank memory allocation \(min/avg/max\) = \S+ \| \S+ \| (\S+) Mbytes")
_BUILDS = re.compile(r"Neighbor list builds = (\d+)")
_DANGEROUS = re.compile(r"Dangerous builds = (\d+)")
_RSS = re.compile(r"Maximum resident set size: (\S+) Mbyte")


def parse_timings(text: str) -> list[Timing]:
    """The timing of every run in a LAMMPS log's text, in order."""
    loops = list(_LOOP.finditer(text))
    if not loops:
        raise RuntimeError("no 'Loop time' line in the log: the run did not finish")
    ends = [m.start() for m in loops[1:]] + [len(text)]
    starts = [0] + [m.start() for m in loops[:-1]]
    return [_timing(loop, text[start: loop.start()], text[loop.start(): end])
            for loop, start, end in zip(loops, starts, ends, strict=True)]


def parse_timing(text: str) -> Timing:
    """The timing of the last run in a LAMMPS log's text."""
    return parse_timings(text)[-1]


def read_timings(log: Path) -> list[Timing]:
    """The timing of every run in a LAMMPS log file; the error names the file."""
    try:
        return parse_timings(log.read_text(errors="replace"))
    except RuntimeError:
        raise RuntimeError(f"no 'Loop time' line in {log}: the run did not finish") from None


def loop_time(log: Path) -> float:
    """Seconds LAMMPS spent in all the run loops of a log (setup and start-up excluded)."""
    return sum(t.loop_s for t in read_timings(log))


def _timing(loop: re.Match[str], before: str, after: str) -> Timing:
    cpu = _CPU.search(after)
    mems = _MEM.findall(before)
    builds, dangerous = _BUILDS.search(after), _DANGEROUS.search(after)
    return Timing(
        loop_s=float(loop.group(1)),
        cpu_frac=float(cpu.group(1)) / 100.0 if cpu else math.nan,
        steps=int(loop.group(3)),
        atoms=int(loop.group(4)),
        ranks=int(loop.group(2)),
        threads=int(cpu.group(3)) if cpu else 1,
        sections=_sections(after),
        memory_mb=float(mems[-1]) if mems else math.nan,
        neigh_builds=int(builds.group(1)) if builds else -1,
        dangerous_builds=int(dangerous.group(1)) if dangerous else -1,
        max_rss_mb=float(rss[-1]) if (rss := _RSS.findall(after)) else math.nan,
    )


def _sections(block: str) -> dict[str, float]:
    """The "MPI task timing breakdown" table (not the per-thread one that may follow)."""
    out: dict[str, float] = {}
    start = block.find("MPI task timing breakdown")
    if start < 0:
        return out
    for line in block[start:].splitlines()[3:]:
        if not line.strip():
            break
        cols = line.split("|")
        if len(cols) >= 3:
            try:
                out[cols[0].strip()] = float(cols[2])
            except ValueError:
                continue
    return out


# ------------------------------------------------------------------ runs
def run_timed(directory: Path, *, deck: str = "in.lmp", log: str = LOG_NAME, np_ranks: int = 1, threads: int = 1,
              args: Sequence[str] = ()) -> Timing:
    """Run ``lmp -in deck`` (under mpirun for np_ranks > 1) and return the timing of its
    last run, with the process's wall time."""
    cmd = [*lmp_command(np_ranks), "-in", deck, "-log", log, "-screen", "none", *args]
    env = run_env()
    env["OMP_NUM_THREADS"] = str(threads)
    t0 = time.perf_counter()
    with open(directory / f"{log}.out", "wb") as out:
        proc = subprocess.run(cmd, cwd=directory, env=env, stdout=out, stderr=subprocess.STDOUT, check=False)
    wall = time.perf_counter() - t0
    text = (directory / log).read_text(errors="replace") if (directory / log).exists() else ""
    if proc.returncode != 0:
        tail = (directory / f"{log}.out").read_text(errors="replace")[-1500:]
        err = [ln for ln in text.splitlines() if "ERROR" in ln]
        raise RuntimeError(f"lmp failed in {directory} ({proc.returncode}): {err[:1] or tail}")
    return parse_timing(text).replace(wall_s=wall)


@dataclass
class Case:
    """A deck (DIR/in.lmp) run as often as a comparison asks, each run with its own log."""

    name: str
    directory: Path
    np_ranks: int = 1
    threads: int = 1
    args: tuple[str, ...] = ()
    callback: Any = None  # in-process with this callback(lmp) (the python_callback driver)
    runs: int = 0

    def run(self) -> Timing:
        log = f"log-{self.runs}.lammps"
        self.runs += 1
        if self.callback is not None:
            t0 = time.perf_counter()
            run_inprocess(self.directory, log=log, callback=self.callback)
            wall = time.perf_counter() - t0
            return parse_timing((self.directory / log).read_text(errors="replace")).replace(wall_s=wall)
        return run_timed(self.directory, log=log, np_ranks=self.np_ranks, threads=self.threads, args=self.args)


def interleave(cases: Sequence[Case], repeats: int) -> dict[str, list[Timing]]:
    """Run every case ``repeats`` times, round-robin, rotating the order each round so that
    no case always follows the same neighbour."""
    out: dict[str, list[Timing]] = {c.name: [] for c in cases}
    for rep in range(repeats):
        k = rep % max(len(cases), 1)
        for c in [*cases[k:], *cases[:k]]:
            out[c.name].append(c.run())
    return out


# ------------------------------------------------------------ statistics
def median(xs: Iterable[float]) -> float:
    """Median of the finite values (NaN if none)."""
    vals = [x for x in xs if math.isfinite(x)]
    return statistics.median(vals) if vals else math.nan


def paired_ratios(a: Sequence[Timing], b: Sequence[Timing], metric: str = "cpu_ns") -> list[float]:
    """a/b run by run (the runs of one repetition ran next to each other)."""
    return [getattr(x, metric) / getattr(y, metric) if getattr(y, metric) > 0 else math.nan
            for x, y in zip(a, b, strict=True)]


def paired_ratio(a: Sequence[Timing], b: Sequence[Timing], metric: str = "cpu_ns") -> float:
    """Median over repetitions of a/b, run by run."""
    return median(paired_ratios(a, b, metric))


def max_over_min(xs: Sequence[float]) -> float:
    vals = [x for x in xs if math.isfinite(x) and x > 0]
    return max(vals) / min(vals) if vals else math.nan


def spread(xs: Sequence[float]) -> str:
    """The range of the repetitions, to read a median's noise from."""
    vals = [x for x in xs if math.isfinite(x)]
    return f"{min(vals):.3g}-{max(vals):.3g}" if len(vals) > 1 else "-"
