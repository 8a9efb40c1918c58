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
names of the API are looked up on first use (module ``__getattr__``). ``selfprop.run``
is the module selfprop/run.py, made callable: calling it is :func:`selfprop.api.run`.
"""

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

#: the API's names and the module each comes from
_EXPORTS = {
    "Scene": "selfprop.scene",
    "load_scene": "selfprop.scene",
    "run": "selfprop.run",
    "RunResult": "selfprop.api",
    "sweep": "selfprop.api",
    "analyze": "selfprop.api",
    "reproduce": "selfprop.api",
    "explore": "selfprop.api",
    "SceneError": "selfprop.errors",
    "RunError": "selfprop.errors",
}
__all__ = ["RunError", "RunResult", "Scene", "SceneError", "__version__", "analyze", "explore", "load_scene",
           "reproduce", "run", "sweep"]

if TYPE_CHECKING:
    from selfprop.api import RunResult, analyze, explore, reproduce, run, sweep
    from selfprop.errors import RunError, SceneError
    from selfprop.scene import Scene, load_scene


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'selfprop' has no attribute {name!r}")
    import importlib

    mod = importlib.import_module(module)
    # importing selfprop.run binds it here as the (callable) module itself
    value = mod if module == f"selfprop.{name}" else getattr(mod, name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})
