"""The ``selfprop`` command line. It parses arguments and calls the library, nothing more.

Bad input (SceneError, missing files) prints one line ``selfprop: error: ...`` and
exits with status 2 before any LAMMPS process starts; a failed LAMMPS run exits 1.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from selfprop.errors import RunError, SceneError


def _cmd_deck(args: argparse.Namespace) -> int:
    from selfprop.deck import write_deck
    from selfprop.scene import load_scene

    scene = load_scene(args.scene)
    out = _writable_dir(args.output)
    deck = write_deck(scene, out, template_dirs=_templates(args))
    print(f"wrote {deck.input}, {out / 'data.lmp'}, {out / 'scene.json'}  (N = {scene.N}, C = {scene.C:.4f})")
    print(f"run it by hand: cd {out} && lmp -in {deck.input.name}")
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from selfprop.run import run_scene
    from selfprop.scene import load_scene

    if args.np < 1:
        raise SceneError("--np", args.np, "must be >= 1", "give the number of MPI ranks, e.g. --np 2")
    scene = load_scene(args.scene)
    out = _writable_dir(args.output)
    summary = run_scene(scene, out, np_ranks=args.np, template_dirs=_templates(args))
    keys = ("N", "C", "gamma", "a", "E", "E_err", "abs_M", "abs_M_err", "order", "order_err",
            "P_in", "P_diss", "balance_residual", "max_overlap", "wall_time_s")
    for k in keys:
        if k in summary:
            v = summary[k]
            print(f"{k:>18} = {v:.6g}" if isinstance(v, float) else f"{k:>18} = {v}")
    print(f"outputs in {out}: log.lammps thermo.parquet thermo.csv summary.json")
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    from selfprop.info import info

    data = info()
    if args.json:
        print(json.dumps(data, indent=2))
    else:
        for k, v in data.items():
            if isinstance(v, dict):
                print(f"{k}:")
                for kk, vv in v.items():
                    print(f"  {kk}: {vv}")
            else:
                print(f"{k}: {v}")
    return 0


def _templates(args: argparse.Namespace) -> list[Path] | None:
    if getattr(args, "templates", None):
        d = Path(args.templates)
        if not d.is_dir():
            raise SceneError("--templates", str(d), "is not a directory", "give a folder holding deck.lmp.j2 overrides")
        return [d]
    return None


def _writable_dir(path: str) -> Path:
    """Create the output directory and prove it writable before anything runs."""
    d = Path(path)
    try:
        d.mkdir(parents=True, exist_ok=True)
        probe = d / ".selfprop-write-test"
        probe.write_bytes(b"x" * 4096)
        probe.unlink()
    except OSError as exc:
        raise SceneError("-o", str(d), f"cannot be written ({exc.strerror})",
                         "choose a writable directory with free space") from None
    return d


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="selfprop", description=__doc__.split("\n")[0] if __doc__ else None)
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("deck", help="write DIR/in.lmp, the data file and scene.json")
    d.add_argument("scene", help="scene TOML file")
    d.add_argument("-o", "--output", required=True, help="output directory")
    d.add_argument("--templates", help="directory of user templates searched before the packaged ones")
    d.set_defaults(func=_cmd_deck)

    r = sub.add_parser("run", help="render, run and summarise a scene")
    r.add_argument("scene", help="scene TOML file")
    r.add_argument("-o", "--output", required=True, help="run directory")
    r.add_argument("--np", type=int, default=1, help="MPI ranks (through the wheel's mpirun)")
    r.add_argument("--templates", help="directory of user templates searched before the packaged ones")
    r.set_defaults(func=_cmd_run)

    i = sub.add_parser("info", help="LAMMPS version, packages, plugin location")
    i.add_argument("--json", action="store_true")
    i.set_defaults(func=_cmd_info)

    for register in _extensions():
        register(sub)
    return p


def _extensions() -> list[Callable[[Any], None]]:
    """Subcommands that live in the analysis and workflows parts of the package."""
    regs: list[Callable[[Any], None]] = []
    for mod in (
        "selfprop.analysis.cli",
        "selfprop.workflows.sweep_cli",
        "selfprop.workflows.accuracy_cli",
        "selfprop.workflows.bench_cli",
    ):
        try:
            module = __import__(mod, fromlist=["register"])
        except ModuleNotFoundError as exc:
            if exc.name != mod:
                raise
            continue
        regs.append(module.register)
    return regs


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except SceneError as exc:
        print(f"selfprop: error: {exc}", file=sys.stderr)
        return 2
    except RunError as exc:
        print(f"selfprop: run failed: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
