"""selfprop: self-driven inelastic disks in LAMMPS.

The API (docs/api.md)::

    import selfprop
    scene = selfprop.load_scene("examples/gas.toml").with_updates({"contact.gamma": 2.0})
    result = selfprop.run(scene, "runs/gas")       # .summary, .thermo, .steady, .warnings
    table = selfprop.sweep("examples/hysteresis.toml", "runs/h").table
    rows = selfprop.analyze("runs/gas", "runs/gas-analysis")

Kept free of imports: ``selfprop.fix_selfprop`` is imported by ``lammps`` itself
(through the ``lammps.plugins`` entry point) while ``lammps`` is being imported, and
``import selfprop`` must stay cheap (no pandas, matplotlib, LAMMPS or MDAnalysis): the
names of the API are looked up on first use (module ``__getattr__``): this file is the
roof's, and no floor below imports it.
"""

from typing import TYPE_CHECKING as _TYPE_CHECKING

from selfprop.version import __version__

#: the API's names and the module each comes from
_EXPORTS = {
    "Scene": "selfprop.scene",
    "load_scene": "selfprop.scene",
    "run": "selfprop.api",
    "RunResult": "selfprop.api",
    "sweep": "selfprop.api",
    "analyze": "selfprop.api",
    "reproduce": "selfprop.api",
    "explore": "selfprop.api",
    "export": "selfprop.api",
    "plot": "selfprop.api",
    "SceneError": "selfprop.errors",
    "RunError": "selfprop.errors",
}
__all__ = ["RunError", "RunResult", "Scene", "SceneError", "__version__", "analyze", "explore", "export",
           "load_scene", "plot", "reproduce", "run", "sweep"]

if _TYPE_CHECKING:
    from selfprop.api import RunResult, analyze, explore, export, plot, reproduce, run, sweep
    from selfprop.errors import RunError, SceneError
    from selfprop.scene import Scene, load_scene


def __getattr__(name: str) -> object:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'selfprop' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
