"""The examples travel with the package: the files a build installs are the repository's
examples/, ``selfprop examples DIR`` writes them, and the help's "start here" works from
an installed package, run from a folder that holds no repository."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from selfprop import cli
from selfprop.cli import WORKFLOW
from selfprop.errors import SceneError
from selfprop.examples import names, write_examples

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The package as a build installs it (setuptools' build_py: pyproject's packages,
    package-dir and package-data), with the plugin compiled for this environment."""
    lib = tmp_path_factory.mktemp("built")
    subprocess.run([sys.executable, "setup.py", "-q", "build_py", "--build-lib", str(lib)], cwd=ROOT, check=True,
                   capture_output=True)
    plugin = ROOT / "fix_selfprop" / "selfpropplugin.so"
    shutil.copy(plugin, lib / "selfprop" / "fix_selfprop" / plugin.name)
    return lib


def _selfprop(lib: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    code = "import sys; from selfprop.cli import main; raise SystemExit(main(sys.argv[1:]))"
    env = {**os.environ, "PYTHONPATH": str(lib), "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-c", code, *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=300)


def test_the_installed_examples_are_the_repositorys(built: Path) -> None:
    installed = built / "selfprop" / "examples"
    repo = sorted(p.name for p in EXAMPLES.glob("*.toml"))
    assert sorted(p.name for p in installed.glob("*.toml")) == repo == names()
    for name in repo:
        assert (installed / name).read_bytes() == (EXAMPLES / name).read_bytes(), name


def test_start_here_works_from_an_installed_package(built: Path, tmp_path: Path) -> None:
    lines = [ln.strip().split("  ")[0] for ln in WORKFLOW.splitlines()[1:3]]
    assert lines == ["selfprop examples ex", "selfprop run ex/gas.toml -o runs/gas"]
    probe = _selfprop(built, tmp_path, "--version")
    assert probe.returncode == 0
    first = _selfprop(built, tmp_path, "examples", "ex")
    assert first.returncode == 0, first.stderr
    for name in names():
        assert (tmp_path / "ex" / name).read_bytes() == (EXAMPLES / name).read_bytes()
    where = subprocess.run([sys.executable, "-c", "import selfprop.examples as e; print(e.__file__)"], cwd=tmp_path,
                           env={**os.environ, "PYTHONPATH": str(built)}, capture_output=True, text=True)
    assert where.stdout.startswith(str(built))  # the built package ran, not the repository
    run = _selfprop(built, tmp_path, *lines[1].split()[1:])
    assert run.returncode == 0, run.stderr
    assert re.search(r"^\s+phase = ", run.stdout, re.MULTILINE)
    assert (tmp_path / "runs" / "gas" / "summary.json").is_file()


def test_examples_refuses_to_overwrite_and_keeps_other_files(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    d = tmp_path / "ex"
    d.mkdir()
    (d / "notes.txt").write_text("mine")
    assert cli.main(["examples", str(d)]) == 0
    assert sorted(p.name for p in d.iterdir()) == sorted([*names(), "notes.txt"])
    (d / "gas.toml").write_text("edited")
    capsys.readouterr()
    assert cli.main(["examples", str(d)]) == 2
    listed = ", ".join(names())
    assert capsys.readouterr().err == (f"selfprop: error: DIR = '{d}': holds {listed} already; choose another "
                                       "folder, or pass --force to replace the example files (only those)\n")
    assert (d / "gas.toml").read_text() == "edited"
    write_examples(d, force=True)
    assert (d / "gas.toml").read_bytes() == (EXAMPLES / "gas.toml").read_bytes()
    assert (d / "notes.txt").read_text() == "mine"
    (tmp_path / "file").write_text("")
    with pytest.raises(SceneError, match=r"^DIR = '.*file': is a file, not a directory"):
        write_examples(tmp_path / "file")
