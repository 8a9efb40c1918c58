"""The API of ``import selfprop``: light to import, the calls of the command line, figures
that leave the backend alone."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import selfprop
from selfprop.errors import SceneError
from selfprop.mapping import to_lammps

HEAVY = ("matplotlib", "lammps", "MDAnalysis", "pandas", "numpy")


def _imported_after(code: str) -> list[str]:
    probe = f"import sys\n{code}\nprint(' '.join(m for m in {HEAVY!r} if m in sys.modules))"
    return subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout.split()


def test_import_selfprop_is_light() -> None:
    assert _imported_after("import selfprop") == []
    # the API's names resolve without matplotlib, LAMMPS or MDAnalysis too
    names = "selfprop.run, selfprop.sweep, selfprop.analyze, selfprop.reproduce, selfprop.Scene, selfprop.load_scene"
    assert set(_imported_after(f"import selfprop\n{names}")) <= {"pandas", "numpy"}


def test_the_api_names_are_the_library_functions() -> None:
    import inspect

    from selfprop import api, scene

    assert selfprop.run is api.run  # a plain function: its signature is its own
    assert list(inspect.signature(selfprop.run).parameters)[:2] == ["scene", "directory"]
    assert selfprop.sweep is api.sweep and selfprop.RunResult is api.RunResult
    assert selfprop.Scene is scene.Scene and selfprop.load_scene is scene.load_scene
    assert set(selfprop.__all__) == set(dir(selfprop))  # no typing names or modules in the listing
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        selfprop.nothing  # noqa: B018


def test_run_gives_a_result_with_its_verdict(tmp_path: Path) -> None:
    scene = selfprop.load_scene(Path(__file__).parents[1] / "examples" / "gas.toml").with_updates(
        {"box.L": 8.0, "run.t_equil": 0.1, "run.t_measure": 0.4, "run.until_steady": False})
    result = selfprop.run(scene, tmp_path / "r", progress=False)
    assert result.directory == tmp_path / "r"
    assert result.steady is result.summary["steady"] and result.warnings == result.summary["warnings"]
    p = to_lammps(scene)
    assert int(result.thermo["step"].iloc[-1]) == p.n_equil + p.n_measure  # the whole run
    assert result.summary["t_end"] == float(result.thermo["time"].iloc[-1])
    again = selfprop.RunResult.load(tmp_path / "r")
    assert again.summary == result.summary
    # the same call finds the finished run and reuses it
    assert selfprop.run(scene, tmp_path / "r", progress=False).summary == result.summary


def test_bad_calls_are_one_line_errors_before_anything_is_written(tmp_path: Path) -> None:
    with pytest.raises(SceneError, match=r"directory = .*holds no finished run"):
        selfprop.RunResult.load(tmp_path)
    with pytest.raises(SceneError, match=r"mode = 'fast': is not a reproduction; give 'quick'"):
        selfprop.reproduce("fast", tmp_path / "repro")
    assert not (tmp_path / "repro").exists()
    with pytest.raises(SceneError, match=r"Yn = 1: is not an analysis parameter; give one of Y, R, m, dt"):
        selfprop.analyze(tmp_path, tmp_path / "out", Yn=1)


def test_figures_leave_the_backend_alone() -> None:
    code = ("import matplotlib\nmatplotlib.use('svg')\nimport numpy as np\n"
            "from matplotlib.figure import Figure\nfrom selfprop.analysis import figures\n"
            "fig = figures.snapshot(np.zeros((1, 2)) + 1, np.ones((1, 2)), (2.0, 2.0))\n"
            "assert isinstance(fig, Figure)\nprint(matplotlib.get_backend())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "svg"
