"""``selfprop info``: what the engine is and where the plugin comes from."""

from __future__ import annotations

from typing import Any

from selfprop.engine import open_lammps
from selfprop.fix_selfprop import plugin_path
from selfprop.provenance import dist_version
from selfprop.version import __version__

#: LAMMPS packages the decks rely on
NEEDED_PACKAGES = ("GRANULAR", "BROWNIAN", "PLUGIN")


def info() -> dict[str, Any]:
    lmp = open_lammps()
    try:
        installed = set(lmp.installed_packages)
        version = lmp.version()
        styles = {
            "fix selfprop": lmp.has_style("fix", "selfprop"),
            "fix selfprop/walls": lmp.has_style("fix", "selfprop/walls"),
            "fix gear3": lmp.has_style("fix", "gear3"),
            "compute selfprop/contacts": lmp.has_style("compute", "selfprop/contacts"),
        }
    finally:
        lmp.close()
    return {
        "selfprop": __version__,
        "lammps": f"{version} (wheel {dist_version('lammps')})",
        "mpich": dist_version("mpich"),
        "packages": {p: ("yes" if p in installed else "MISSING") for p in NEEDED_PACKAGES},
        "plugin": str(plugin_path()),
        "styles": {k: ("loaded" if v else "NOT LOADED") for k, v in styles.items()},
    }
