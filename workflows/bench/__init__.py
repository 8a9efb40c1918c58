"""Benchmarks (issue 6): the drive fix, the engine at scale, MPI, sweep throughput, RSA,
the tuning of the deck's neighbour, sorting, thermo and /omp settings, and the analysis of
dumps against the simulation that wrote them; one module each, run by :mod:`.suite` and printed by :mod:`.report`.

Benchmarks print figures; they are not tests and assert nothing about speed.
docs/benchmarks.md records the figures and the machine they ran on.

How the numbers are taken, and why (:mod:`selfprop.timing` has the helpers):

* every LAMMPS figure is LAMMPS's own "Loop time" (start-up, read_data and setup
  excluded) divided by steps x disks: a cost per disk-step. Single-rank comparisons use
  the *CPU* cost, loop time x LAMMPS's "% CPU use", because the machine these were
  written on is shared with other jobs: time spent descheduled inflates the wall clock
  of one variant and not of the next, but not the CPU time. Parallel speedups
  (MPI ranks, OpenMP threads) use the wall clock, the only one that shows them;
* the variants of one comparison run side by side, interleaved, their order rotated
  every repetition; a ratio is the median over repetitions of the ratio of the two
  runs of one repetition (paired, so that a load change between repetitions cancels).
  Variants that differ only in settings LAMMPS accepts between runs take turns inside
  one process, a fraction of a second apart (:func:`.alternate.run_alternating`); the
  others run as separate processes;
* every deck is a template variant of the production deck (templates/bench.lmp.j2 and
  bench_kernel.lmp.j2 override its blocks), rendered by :func:`selfprop.deck.render_deck`;
* the states are those the study simulates: C = 0.5 from a square lattice (C = 0.45
  from RSA for the sweep), with Maxwellian velocities at the rms speed of the steady
  gas (a = 1, gamma = 1, measured first by :func:`.common.steady_speed`), so that
  neighbour rebuilds happen as often as in production runs and not as in a cold start.
"""

import re

from selfprop.ownership import Kind

NAMES = ("drivers", "scaling", "mpi", "sweep", "rsa", "tuning", "analysis")


#: the benchmarks' case folders
BENCH_FOLDERS = ("steady", "drivers", "mpi", "scaling", "overhead", "sweep", "quick-sample", "tuning", "analysis")


def _bench_owns(name: str) -> bool:
    return name in {"bench.json", "bench.md", *BENCH_FOLDERS} or re.fullmatch(r"w[0-9]+-r[0-9]+", name) is not None


#: a benchmark's folder (``selfprop bench -o DIR``): its case folders and its figures
BENCH = Kind("benchmark", _bench_owns, first=BENCH_FOLDERS)
