"""What every benchmark shares: its scenes and states, its decks (template variants of
the production deck) in directories of their own, the machine, the steady gas speed."""

from __future__ import annotations

import math
import os
import platform
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from selfprop.deck import render_deck
from selfprop.errors import RunError
from selfprop.initial import State, make_state, write_data_file
from selfprop.layout import DATA_NAME, DECK_NAME
from selfprop.mapping import to_lammps
from selfprop.scene import Scene, scene_from_dict
from selfprop.timing import Case
from selfprop.workflows.runs import run_scene

R = 0.5
#: the production deck with the benchmarks' settings (``tuning``) and a closing
#: memory report; every benchmark deck is this template or one that extends it
TEMPLATE = "bench.lmp.j2"


def bench_scene(n: int, *, C: float = 0.5, driver: str = "selfprop", a: float = 1.0, gamma: float = 1.0,
                thermo_every: int = 100, sample_every: int = 10, seed: int = 1) -> Scene:
    """n disks in a square box at packing fraction C: a square lattice from C = 0.5 on,
    RSA below (the scene's own rule)."""
    L = math.sqrt(n * math.pi * R * R / C)
    return scene_from_dict({
        "name": f"bench-N{n}",
        "box": {"L": L},
        "disks": {"N": n, "R": R, "seed": seed, "init": "square" if C >= 0.5 else "rsa"},
        "contact": {"gamma": gamma},
        "drive": {"a": a, "driver": driver},
        "run": {"t_equil": 0.0, "t_measure": 1.0, "thermo_every": thermo_every, "sample_every": sample_every},
    })


def write_state(scene: Scene, path: Path, v_rms: float, *, shuffle: bool = False) -> Path:
    """The scene's positions with Maxwellian velocities of rms speed v_rms (2D: each
    component Gaussian of variance v_rms^2/2), seeded by the scene. A lattice lists its
    disks row by row, so neighbours in space are neighbours in memory; ``shuffle``
    lists them in random order instead, as RSA does (it places disks in random order)."""
    state = make_state(scene)
    rng = np.random.default_rng(np.random.SeedSequence(scene.disks.seed).spawn(3)[2])
    vel = rng.normal(0.0, v_rms / math.sqrt(2.0), size=state.velocities.shape)
    pos = state.positions
    if shuffle:
        perm = rng.permutation(len(pos))
        pos, vel = pos[perm], vel[perm]
    path.parent.mkdir(parents=True, exist_ok=True)
    write_data_file(path, State(pos, vel), to_lammps(scene), f"selfprop bench {scene.name}")
    return path


def deck_text(scene: Scene, steps: int, tuning: dict[str, Any] | None = None, *, template: str = TEMPLATE,
              **variables: Any) -> str:
    """The benchmark deck of a scene, ``steps`` steps long: the production deck with the
    settings of ``tuning`` (see templates/bench.lmp.j2), reading data.lmp."""
    return render_deck(scene, n_steps=steps, template=template, variables={"tuning": tuning or {}, **variables})


def link_data(directory: Path, data: Path) -> None:
    """Make DIR/data.lmp (the name every deck reads) a link to the shared state ``data``:
    no path reaches the deck, and a 10^6-disk state is written once."""
    target = directory / DATA_NAME
    if target.resolve() == data.resolve():
        return
    if target.is_symlink() or target.exists():
        target.unlink()
    target.symlink_to(os.path.relpath(data, directory))


def make_case(root: Path, name: str, text: str, data: Path, **opts: Any) -> Case:
    """ROOT/NAME with the deck ``text`` and a link to the state ``data``, as a Case."""
    d = root / name
    d.mkdir(parents=True, exist_ok=True)
    link_data(d, data)
    (d / DECK_NAME).write_text(text)
    return Case(name, d, **opts)


def steps_for(disk_steps: float, n: int, lo: int, hi: int = 10**7) -> int:
    """Steps of an n-disk run of about disk_steps disk-steps, within [lo, hi]."""
    return int(min(hi, max(lo, round(disk_steps / n))))


def machine_info() -> dict[str, Any]:
    def version(dist: str) -> str:
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            return "not installed"

    try:
        lscpu = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout.splitlines()[:12]
    except OSError:
        lscpu = [platform.processor()]
    return {
        "nproc": os.cpu_count(),
        "lscpu": lscpu,
        "python": sys.version.split()[0],
        "lammps": version("lammps"),
        "mpich": version("mpich"),
        "platform": platform.platform(),
        "loadavg": os.getloadavg(),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
    }


def steady_speed(workdir: Path, t_equil: float = 20.0, t_measure: float = 10.0) -> float:
    """rms speed of the steady gas a = 1, gamma = 1 at C = 0.45, L = 15 (the quick
    reproduction's base scene), from its mean kinetic energy after t_equil (the gas
    needs some 20 time units to come up from its initial speed 1)."""
    scene = scene_from_dict({
        "name": "bench-steady", "box": {"L": 15.0}, "disks": {"C": 0.45, "seed": 1},
        "contact": {"gamma": 1.0}, "drive": {"a": 1.0}, "run": {"t_equil": t_equil, "t_measure": t_measure},
    })
    s = run_scene(scene, workdir / "steady")
    ke = s.get("KE")
    if ke is None:
        raise RunError(f"the steady gas in {workdir / 'steady'} gave no kinetic energy: {s.get('null_reasons')}")
    return math.sqrt(2.0 * ke / (scene.N * scene.disks.m))


def start(name: str) -> dict[str, Any]:
    """A benchmark's result, its clock and load average started."""
    return {"name": name, "loadavg_start": os.getloadavg(), "t0": time.perf_counter()}


def finish(res: dict[str, Any]) -> dict[str, Any]:
    res["loadavg_end"] = os.getloadavg()
    res["elapsed_s"] = time.perf_counter() - res.pop("t0")
    return res
