"""Shared fixtures: :func:`lmp_instance`, an in-process ``lammps`` with selfprop's plugin."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from selfprop.engine import open_lammps


@pytest.fixture
def lmp_instance() -> Iterator[Any]:
    """A fresh in-process LAMMPS (plugin auto-loaded through its entry point), closed after."""
    lmp = open_lammps()
    try:
        yield lmp
    finally:
        lmp.close()


