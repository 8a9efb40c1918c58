"""Shared fixtures: :func:`lmp_instance`, an in-process ``lammps`` with selfprop's plugin;
:func:`scene`, a scene file of a run that takes a fraction of a second."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from simhelpers import SHORT_SCENE

from selfprop.engine import open_lammps


@pytest.fixture
def lmp_instance() -> Iterator[Any]:
    """A fresh in-process LAMMPS (plugin auto-loaded through its entry point), closed after."""
    lmp = open_lammps()
    try:
        yield lmp
    finally:
        lmp.close()






@pytest.fixture
def scene(tmp_path: Path) -> Path:
    """The file of :data:`SHORT_SCENE` in the test's directory."""
    p = tmp_path / "short.toml"
    p.write_text(SHORT_SCENE)
    return p
