"""fix_selfprop/CMakeLists.txt builds the plugin against a LAMMPS's headers, as LAMMPS's
examples/plugins does. Here the headers are the pinned wheel's (they suffice: the plugin
declares LAMMPS's small plugin ABI itself), the MPI the mpich wheel's; the plugin it builds
loads through LAMMPS_PLUGIN_PATH into the wheel's bare lmp, and a portable deck run with it
gives the thermo output of ``selfprop run`` to the bit."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import lammps
import pytest

from selfprop import cli
from selfprop.engine import parse_log
from selfprop.fix_selfprop import plugin_dir

BIN = Path(sys.executable).parent
CMAKE = str(BIN / "cmake")
HEADERS = Path(lammps.__file__).parent / "include" / "lammps"
SOURCE = Path(plugin_dir())


def _cmake(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([CMAKE, *args], capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> Path:
    build = tmp_path_factory.mktemp("cmake") / "build-plugin"
    conf = _cmake("-S", str(SOURCE), "-B", str(build), f"-DLAMMPS_HEADER_DIR={HEADERS}",
                  f"-DMPI_CXX_COMPILER={BIN / 'mpicxx'}")
    assert conf.returncode == 0, conf.stdout + conf.stderr
    make = _cmake("--build", str(build))
    assert make.returncode == 0, make.stdout + make.stderr
    return build


def test_the_cmake_build_configures_and_links(built: Path) -> None:
    plugin = built / "selfpropplugin.so"
    assert plugin.is_file()
    # LAMMPS's symbols stay undefined until lmp loads the plugin; the entry point is C
    symbols = subprocess.run(["nm", "-D", str(plugin)], capture_output=True, text=True, check=True).stdout
    assert " T lammpsplugin_init" in symbols
    assert any(line.split()[-1].startswith("_ZN9LAMMPS_NS3Fix") for line in symbols.splitlines()
               if line.lstrip().startswith("U "))


def test_it_refuses_a_folder_without_lammps_headers(tmp_path: Path) -> None:
    conf = _cmake("-S", str(SOURCE), "-B", str(tmp_path / "b"), f"-DLAMMPS_SOURCE_DIR={tmp_path}")
    assert conf.returncode != 0
    assert f"no lammps.h in LAMMPS_HEADER_DIR='{tmp_path}'" in " ".join(conf.stderr.split())


def test_the_cmake_plugin_runs_a_portable_deck_in_a_plain_lmp(built: Path, scene: Path, tmp_path: Path) -> None:
    from test_cli_surface import _plain_lmp, _plain_lmp_env

    deck = tmp_path / "portable"
    assert cli.main(["deck", str(scene), "-o", str(deck), "--portable"]) == 0
    env = {**_plain_lmp_env(), "LAMMPS_PLUGIN_PATH": str(built)}
    ok = subprocess.run([_plain_lmp(), "-in", "in.lmp", "-screen", "none"], cwd=deck, env=env, capture_output=True,
                        text=True)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    log = (deck / "log.lammps").read_text()
    assert f"Loaded 1 plugins from {built}" in log
    ref = tmp_path / "ref"
    assert cli.main(["run", str(scene), "-o", str(ref)]) == 0
    assert parse_log(deck / "log.lammps").equals(parse_log(ref / "log.lammps"))
