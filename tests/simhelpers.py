"""Helpers of the plugin, physics and driver tests (a plain module: tests/analysis has
its own conftest.py, and two modules named conftest shadow each other on sys.path).

* :func:`run_scene_dict` -- a scene from a dict, rendered and run in a directory;
* :func:`collide` -- a scene run with a per-step dump, read back as arrays;
* :func:`run_deck` -- a hand-written deck run by the wheel's ``lmp`` (or ``mpirun``).
* :func:`renumbered` -- one dump frame repeated at increasing steps.
"""

from __future__ import annotations

import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from selfprop.deck import Deck, write_deck
from selfprop.engine import lmp_command, parse_log, run_env, run_lmp
from selfprop.layout import DUMP_NAME, LOG_NAME
from selfprop.scene import Scene, scene_from_dict
from selfprop.workflows.runs import run_scene

#: 51 disks, 427 steps: a whole `selfprop run` in well under a second
SHORT_SCENE = """\
name = "short"
[box]
L = 10.0
[disks]
C = 0.4
seed = 3
[run]
t_equil = 0.05
t_measure = 0.1
"""


Array = NDArray[np.float64]


@dataclass(frozen=True)
class SceneRun:
    scene: Scene
    summary: dict[str, Any]
    thermo: pd.DataFrame
    directory: Path


def run_scene_dict(data: dict[str, Any], directory: Path, **kwargs: Any) -> SceneRun:
    """Validate a scene dict and run it with ``selfprop.workflows.runs.run_scene`` in ``directory``."""
    scene = scene_from_dict(data)
    summary = run_scene(scene, directory, **kwargs)
    return SceneRun(scene, summary, parse_log(directory / LOG_NAME), directory)


@dataclass(frozen=True)
class Trajectory:
    """Per-step dump of a run, atoms sorted by id: x and v have shape (frames, N, 2)."""

    deck: Deck
    time: Array
    x: Array
    v: Array
    thermo: pd.DataFrame

    @property
    def dt(self) -> float:
        return self.deck.params.dt


def read_dump(path: Path) -> tuple[NDArray[np.int64], dict[str, Array]]:
    """Steps and columns (frames, N) of a ``dump custom`` file with a fixed atom count."""
    lines = path.read_text().splitlines()
    n = int(lines[3])
    cols = lines[8].split()[2:]
    block = 9 + n
    nframes = len(lines) // block
    steps = np.array([int(lines[k * block + 1]) for k in range(nframes)], dtype=np.int64)
    rows = [ln for k in range(nframes) for ln in lines[k * block + 9 : (k + 1) * block]]
    table = np.loadtxt(rows, ndmin=2).reshape(nframes, n, len(cols))
    order = np.argsort(table[:, :, cols.index("id")], axis=1)
    table = np.take_along_axis(table, order[:, :, None], axis=1)
    return steps, {c: table[:, :, i] for i, c in enumerate(cols)}


def collide(data: dict[str, Any], directory: Path) -> Trajectory:
    """Run a scene with a dump of x and v every step (the dump is added here)."""
    data = {**data, "output": {"dump_every": 1, "dump_fields": ["id", "x", "y", "z", "vx", "vy", "vz"]}}
    scene = scene_from_dict(data)
    deck = write_deck(scene, directory)
    run_lmp(directory)
    steps, c = read_dump(directory / DUMP_NAME)
    x = np.stack([c["x"], c["y"]], axis=-1)
    v = np.stack([c["vx"], c["vy"]], axis=-1)
    time = np.asarray(steps * deck.params.dt, dtype=np.float64)
    return Trajectory(deck, time, x, v, parse_log(directory / LOG_NAME))


def run_deck(text: str, directory: Path, *, np_ranks: int = 1, timeout: float = 120.0) -> str:
    """Run a hand-written deck with the wheel's lmp (under mpirun for np_ranks > 1);
    return its log text, or raise with LAMMPS's output on failure."""
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "in.lmp").write_text(text)
    cmd = [*lmp_command(np_ranks), "-in", "in.lmp", "-log", "log.lammps", "-screen", "none"]
    proc = subprocess.run(cmd, cwd=directory, env=run_env(), capture_output=True, text=True,
                          timeout=timeout, check=False)
    log = (directory / "log.lammps").read_text() if (directory / "log.lammps").exists() else ""
    if proc.returncode != 0:
        raise RuntimeError(f"lmp failed ({proc.returncode}): {proc.stdout[-2000:]}{proc.stderr[-2000:]}{log[-2000:]}")
    return log


def renumbered(frame: bytes, n: int) -> bytes:
    """``frame`` n times, at steps 0, 10, 20, ...: a dump whose time goes forward (one
    whose steps repeat or go back is refused as two runs appended)."""
    head, _, rest = frame.split(b"\n", 2)
    return b"".join(b"%s\n%d\n%s" % (head, 10 * i, rest) for i in range(n))
