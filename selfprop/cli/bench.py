"""``selfprop bench [NAME] [--quick] [--large]``: the benchmarks of workflows/bench/."""

from __future__ import annotations

import argparse
import json
import math
import shutil
import tempfile
from pathlib import Path
from typing import Any

from selfprop.files import finite_or_null, write_json


def _cmd_bench(args: argparse.Namespace) -> int:
    from selfprop.errors import SceneError
    from selfprop.files import writable_dir
    from selfprop.ownership import owning
    from selfprop.rundir import locked
    from selfprop.workflows.bench import BENCH, NAMES
    from selfprop.workflows.bench.report import format_result
    from selfprop.workflows.bench.suite import run_benchmarks

    if args.repeats is not None and args.repeats < 1:
        raise SceneError("--repeats", args.repeats, "must be >= 1", "give the number of interleaved repetitions")
    names = list(NAMES) if args.name is None else [args.name]
    keep = args.output is not None
    workdir = writable_dir(args.output) if keep else Path(tempfile.mkdtemp(prefix="selfprop-bench-"))
    texts: list[str] = []

    def report(res: dict[str, Any]) -> None:
        texts.append(format_result(res))
        print(texts[-1], flush=True)

    try:
        # the benchmarks clear and rewrite their case folders: only theirs (selfprop.ownership)
        with owning(workdir, BENCH, force=args.force), locked(workdir, "-o", "bench"):
            out = run_benchmarks(names, workdir, quick=args.quick, large=args.large, repeats=args.repeats,
                                 report=report)
    finally:
        if not keep:
            shutil.rmtree(workdir, ignore_errors=True)
    m = out["machine"]
    speed = f"; steady-gas rms speed {out['v_rms']:.3g}" if math.isfinite(out["v_rms"]) else ""
    print(f"machine: {m['nproc']} cores, load average {m['loadavg'][0]:.1f} -> {m['loadavg_end'][0]:.1f}, "
          f"python {m['python']}, lammps {m['lammps']}{speed}")
    if keep:
        write_json(workdir / "bench.json", finite_or_null(json.loads(json.dumps(out, default=str)),
                                                          {"*": "not measured in this run"}))
        (workdir / "bench.md").write_text("\n".join(texts))
        print(f"figures in {workdir / 'bench.json'} and {workdir / 'bench.md'}")
    return 0


def register(sub: Any) -> None:
    from selfprop.workflows.bench import NAMES

    b = sub.add_parser("bench", help="benchmarks: drivers, scaling, mpi, sweep, rsa, tuning, analysis "
                                     "(figures, not tests)")
    b.add_argument("name", nargs="?", choices=NAMES, default=None, help="one benchmark (default: all)")
    b.add_argument("--quick", action="store_true", help="tiny sizes, one repetition: a smoke run of about a minute")
    b.add_argument("--large", action="store_true",
                   help="add 10^6 disks to scaling and mpi (a few minutes more)")
    b.add_argument("--repeats", type=int, default=None,
                   help="interleaved repetitions of each comparison run as separate processes")
    b.add_argument("-o", "--output", default=None,
                   help="keep the runs, bench.json and bench.md in DIR (default: a temporary directory, removed)")
    b.add_argument("--force", action="store_true",
                   help="write into a DIR holding files selfprop did not write (they are kept; the benchmark's own "
                        "folders are replaced)")
    b.set_defaults(func=_cmd_bench)
