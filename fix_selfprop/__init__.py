"""The LAMMPS plugin of selfprop: ``fix selfprop``, ``fix gear3`` and
``compute selfprop/contacts``, compiled at install time into ``selfpropplugin.so``.

The wheel's ``lmp`` script and ``lammps/__init__.py`` call every entry point of the
``lammps.plugins`` group and add the directory it returns to ``LAMMPS_PLUGIN_PATH``,
so LAMMPS loads the plugin with no ``plugin load`` line. This module must stay free
of heavy imports: it is imported while ``lammps`` itself is being imported.
"""

from __future__ import annotations

from pathlib import Path

PLUGIN_NAME = "selfpropplugin.so"


def plugin_dir() -> str:
    """Directory holding ``selfpropplugin.so`` (the ``lammps.plugins`` entry point)."""
    return str(Path(__file__).resolve().parent)


def plugin_path() -> Path:
    """Path of the compiled plugin; raise if the install did not build it."""
    path = Path(plugin_dir()) / PLUGIN_NAME
    if not path.is_file():
        raise FileNotFoundError(
            f"selfprop's LAMMPS plugin {path} is missing: reinstall the package "
            "(pip install .) so that setup.py compiles fix_selfprop/*.cpp"
        )
    return path
