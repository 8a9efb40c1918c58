"""Every file in examples/ loads and validates as written, and the cheap ones run.

The runs are shortened to a few time units (the physics of each example is tested
elsewhere at full length); what is checked here is that a file a user copies works, and
that its runs produce the state the file describes."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pytest

from selfprop.guards import preflight
from selfprop.scene import Scene, load_scene
from selfprop.workflows.chain import build_chains
from selfprop.workflows.runs import run_scene
from selfprop.workflows.spec import SweepSpec, load_sweep
from selfprop.workflows.sweep import run_sweep

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
FILES = sorted(p.name for p in EXAMPLES.glob("*.toml"))
SHORT = {"run.t_equil": 0.5, "run.t_measure": 1.0}


def _is_sweep(name: str) -> bool:
    return "base" in tomllib.loads((EXAMPLES / name).read_text())


def _short_sweep(name: str) -> SweepSpec:
    spec = load_sweep(EXAMPLES / name)
    spec.base["run"].update({k.split(".")[1]: v for k, v in SHORT.items()})
    return spec


def test_one_example_per_experiment() -> None:
    wanted = {"state-equation.toml", "hysteresis.toml", "vortex-snapshot.toml", "phase-slice.toml",
              "rectangle.toml", "accuracy.toml", "gas.toml"}
    assert wanted <= set(FILES)
    readme = (EXAMPLES.parent / "README.md").read_text()
    for name in FILES:
        assert f"examples/{name}" in readme, f"{name} is not listed in the README"


@pytest.mark.parametrize("name", FILES)
def test_example_loads_and_validates(name: str, tmp_path: Path) -> None:
    if _is_sweep(name):
        spec = load_sweep(EXAMPLES / name)
        chains = build_chains(spec, tmp_path)  # every scene of every chain, preflight of each first step
        assert chains and all(ch.steps for ch in chains)
    else:
        scene = load_scene(EXAMPLES / name)
        preflight(scene)


def test_vortex_snapshot_scene_is_the_studys() -> None:
    s = load_scene(EXAMPLES / "vortex-snapshot.toml")
    assert (s.N, s.box.lx, s.drive.a, s.contact.gamma) == (400, 25.0, 1.0, 5.0)
    assert s.C == pytest.approx(400 * math.pi * 0.25 / 625)  # the study's "C ~ 0.5"
    assert s.output.dump_every > 0


def test_rectangle_is_twice_as_long_as_wide() -> None:
    s = load_scene(EXAMPLES / "rectangle.toml")
    assert s.box.lx == 2 * s.box.ly


@pytest.mark.parametrize("name", ["gas.toml", "vortex-snapshot.toml", "rectangle.toml"])
def test_scene_example_runs(name: str, tmp_path: Path) -> None:
    scene: Scene = load_scene(EXAMPLES / name).with_updates(SHORT)
    summary = run_scene(scene, tmp_path / "run")
    assert (summary["N"], summary["gamma"], summary["a"]) == (scene.N, scene.contact.gamma, scene.drive.a)
    # nearly hard disks, as the examples' Y promises (the guard would stop at 0.5 R)
    assert summary["E"] > 0 and summary["max_overlap"] < 0.2
    if scene.output.dump_every:
        assert (tmp_path / "run" / "dump.lammpstrj").stat().st_size > 0


@pytest.mark.parametrize("name", ["state-equation.toml", "accuracy.toml"])
def test_sweep_example_runs(name: str, tmp_path: Path) -> None:
    spec = _short_sweep(name)
    res = run_sweep(spec, tmp_path / "sweep", workers=1, progress=False)
    assert not res.failures
    n_steps = len(spec.grid_points()) * len(spec.sequence())
    assert len(res.table) == n_steps
    assert (res.table["E"] > 0).all()


@pytest.mark.slow
@pytest.mark.parametrize("name, phase", [("gas.toml", "disordered"), ("vortex-snapshot.toml", "vortex")])
def test_scene_example_as_written_reaches_its_phase(name: str, phase: str, tmp_path: Path) -> None:
    """Run as written (30 time units, 2-4 s here): the gas stays disordered, the snapshot scene turns."""
    from selfprop.analysis.phase import phase_of

    summary = run_scene(load_scene(EXAMPLES / name), tmp_path / "run")
    assert phase_of(summary["order"], summary["order_err"]) == phase, summary
