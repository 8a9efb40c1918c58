"""The environment is the lock: requirements/lock.txt is fresh, .venv holds exactly its pins,
and the pins satisfy pyproject.toml's ranges (so `pip install selfprop` and CI agree on
what is allowed, and only the lock decides what CI gets)."""

from __future__ import annotations

import importlib.util
import shutil
import sys
import tomllib
from importlib import metadata
from pathlib import Path

import pytest
from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.version import Version

ROOT = Path(__file__).resolve().parent.parent


def _lock_module():
    spec = importlib.util.spec_from_file_location("ci_lock", ROOT / ".ci" / "lock.py")
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


lock = _lock_module()


def _copy(tmp_path: Path) -> Path:
    (tmp_path / "requirements").mkdir()
    for rel in ("pyproject.toml", "requirements/lock.txt", "requirements/build.in", "requirements/bootstrap.txt"):
        shutil.copy(ROOT / rel, tmp_path / rel)
    return tmp_path


def test_the_committed_lock_is_fresh():
    assert lock.problems(ROOT) == []


def test_a_dependency_added_without_relocking_makes_the_lock_stale(tmp_path):
    root = _copy(tmp_path)
    py = root / "pyproject.toml"
    py.write_text(py.read_text().replace('"jinja2>=3.1",', '"jinja2>=3.1",\n    "sympy>=1.12",'))
    found = lock.problems(root)
    assert found and "stale" in found[0] and "make lock" in found[0] and "\n" not in found[0]
    assert any("sympy" in p for p in found)  # named, not pinned


def test_a_widened_range_or_a_new_extra_is_a_change_too(tmp_path):
    root = _copy(tmp_path)
    py = root / "pyproject.toml"
    py.write_text(py.read_text().replace('"numpy>=1.26"', '"numpy>=1.20"'))
    assert lock.problems(root)
    (tmp_path / "b").mkdir()
    root2 = _copy(tmp_path / "b")
    (root2 / "requirements" / "build.in").write_text("pip\nsetuptools\n")
    assert lock.problems(root2)


def test_reordering_pyproject_dependencies_is_not_a_change(tmp_path):
    root = _copy(tmp_path)
    py = root / "pyproject.toml"
    text = py.read_text()
    assert '"numpy>=1.26",\n    "pandas>=2.1",' in text
    py.write_text(text.replace('"numpy>=1.26",\n    "pandas>=2.1",', '"pandas>=2.1",\n    "numpy>=1.26",'))
    assert lock.problems(root) == []


def test_the_check_prints_one_line_and_fails(tmp_path, capsys):
    root = _copy(tmp_path)
    (root / "requirements" / "build.in").write_text("pip\n")
    assert lock.main(["check"], root) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("lock: ")
    assert lock.main(["check"], ROOT) == 0


def _requirements() -> list[Requirement]:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    reqs = [Requirement(r) for r in config["project"]["dependencies"]]
    for extra in config["project"]["optional-dependencies"].values():
        reqs += [Requirement(r) for r in extra]
    reqs += [Requirement(r) for r in config["build-system"]["requires"]]
    return reqs


def test_every_pin_lies_in_pyproject_ranges():
    pins = lock.pins((ROOT / "requirements" / "lock.txt").read_text())
    env = default_environment()
    for req in _requirements():
        if req.marker and not req.marker.evaluate(env):
            continue
        name = lock.canonical(req.name)
        assert name in pins, f"{req} is not locked"
        pinned = Version(pins[name])
        assert req.specifier.contains(pinned, prereleases=True), f"lock pins {name}=={pinned}, outside {req}"


@pytest.mark.skipif(not (ROOT / ".venv").exists() or Path(sys.prefix).resolve() != (ROOT / ".venv").resolve(),
                    reason="checks the repository's own .venv, built by make")
def test_the_venv_holds_exactly_the_lock():
    pins = lock.pins((ROOT / "requirements" / "lock.txt").read_text())
    installed = {lock.canonical(d.metadata["Name"]): d.version for d in metadata.distributions()}
    installed.pop("selfprop")
    assert installed == pins
    # the lint tools among them: their versions change only through the lock
    assert installed["ruff"] == pins["ruff"] and installed["mypy"] == pins["mypy"]
