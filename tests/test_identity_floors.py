"""A run's identity is physics; a summary is re-derived when the analysis changes.

On a copy of the package (laid out as installed), a finished run is reused after an edit
of a report, a help text or a figure style; after an edit of an analysis rule it is
reused too and its summary derived again from its files, without LAMMPS; after an edit
of the deck's code it is another run."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from test_faults import BASE as SCENE

ROOT = Path(__file__).resolve().parents[1]


def installed_copy(dest: Path) -> Path:
    """The package as pip lays it out (pyproject's package-dir), copied under dest."""
    dirs = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    top = dest / "selfprop"
    shutil.copytree(ROOT / dirs["selfprop"], top, ignore=ignore)
    for name, folder in sorted(dirs.items()):
        if name == "selfprop" or name.count(".") > 1:  # nested packages come with their parent's folder
            continue
        shutil.copytree(ROOT / folder, top / name.split(".", 1)[1], ignore=ignore, dirs_exist_ok=True)
    return dest


def run(copy: Path, scene: Path, out: Path) -> subprocess.CompletedProcess[str]:
    code = "import sys; from selfprop.cli import main; raise SystemExit(main(sys.argv[1:]))"
    env = {**os.environ, "PYTHONPATH": str(copy), "OMP_NUM_THREADS": "1"}
    # run from the copy's folder: the repository's own selfprop/ must not be on the path
    return subprocess.run([sys.executable, "-c", code, "run", str(scene), "-o", str(out)], env=env, cwd=copy,
                          capture_output=True, text=True, timeout=300)


def append(path: Path, text: str) -> None:
    path.write_text(path.read_text() + text)


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    tmp = tmp_path_factory.mktemp("floors")
    copy = installed_copy(tmp / "pkg")
    scene = tmp / "scene.toml"
    scene.write_text(SCENE)
    out = tmp / "run"
    first = run(copy, scene, out)
    assert first.returncode == 0, first.stderr
    assert "reused" not in first.stdout
    probe = subprocess.run([sys.executable, "-c", "import selfprop.workflows as w; print(w.__file__)"],
                           env={**os.environ, "PYTHONPATH": str(copy)}, cwd=copy, capture_output=True, text=True)
    assert probe.stdout.startswith(str(copy))  # the copy is the package that runs, not the installed one
    return copy, scene, out


def test_an_edit_above_the_physics_reuses_the_finished_run(setup: tuple[Path, Path, Path]) -> None:
    copy, scene, out = setup
    log = (out / "log.lammps").stat().st_mtime_ns
    summary = (out / "summary.json").read_bytes()
    pkg = copy / "selfprop"
    append(pkg / "workflows" / "studies" / "report.py", "\n# a sentence of the report, edited\n")
    append(pkg / "cli" / "__init__.py", '\nUSAGE = USAGE + " (a help text, edited)"\n')
    append(pkg / "analysis" / "figures.py", '\nSTYLE["lines.linewidth"] = 1.3  # a figure style, edited\n')
    again = run(copy, scene, out)
    assert again.returncode == 0, again.stderr
    assert "reused, nothing was run" in again.stdout
    assert (out / "log.lammps").stat().st_mtime_ns == log  # LAMMPS did not run
    assert (out / "summary.json").read_bytes() == summary  # nor was anything analysed again


def test_an_edited_analysis_rule_rederives_the_summary_without_lammps(setup: tuple[Path, Path, Path]) -> None:
    copy, scene, out = setup
    log = (out / "log.lammps").stat().st_mtime_ns
    before = json.loads((out / "summary.json").read_text())
    steady = copy / "selfprop" / "analysis" / "steady.py"
    steady.write_text(steady.read_text().replace("ORDER_THRESHOLD = 0.25", "ORDER_THRESHOLD = 0.3"))
    again = run(copy, scene, out)
    assert again.returncode == 0, again.stderr
    assert "reused, nothing was run" in again.stdout
    assert (out / "log.lammps").stat().st_mtime_ns == log
    after = json.loads((out / "summary.json").read_text())
    assert after["analysis"] != before["analysis"] and after["identity"] == before["identity"]
    for key in ("E", "E_err", "order", "n_samples", "wall_time_s"):  # the same files, the same numbers
        assert after[key] == before[key], key


def test_an_edit_of_the_deck_code_is_another_run(setup: tuple[Path, Path, Path]) -> None:
    copy, scene, out = setup
    append(copy / "selfprop" / "mapping.py", "\n# the mapping, edited\n")
    again = run(copy, scene, out)
    assert again.returncode == 2
    assert "holds a run of another scene, template or code version" in again.stderr
