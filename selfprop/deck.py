"""From a scene to a LAMMPS deck: data file, input script and scene.json.

Templates are Jinja2 with layered loaders: a user directory (if given) is searched
before the packaged ``selfprop/templates``, so a user ``deck.lmp.j2`` replaces the
packaged one; it can ``{% extends "selfprop/deck.lmp.j2" %}`` and override single
blocks (the packaged templates are also reachable under the ``selfprop/`` prefix).
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import jinja2

import selfprop.templates
from selfprop.engine import CALLBACK_MARK, RESUME_MARK
from selfprop.errors import SceneError
from selfprop.files import write_json, write_text
from selfprop.fix_selfprop import plugin_path
from selfprop.initial import State, make_state, write_data_file
from selfprop.layout import DATA_NAME, DECK_NAME, DUMP_NAME, LOG_NAME, SCENE_JSON
from selfprop.mapping import LammpsParams, to_lammps
from selfprop.provenance import full_provenance, reproduce_command, scene_identity
from selfprop.scene import Scene, neighbor_skin, plain_text
from selfprop.version import __version__

TEMPLATE = "deck.lmp.j2"


def _g(x: Any) -> str:
    """Shortest text that reads back as the same number."""
    if isinstance(x, bool):
        return str(int(x))
    if isinstance(x, int):
        return str(x)
    return repr(float(x))


def environment(template_dirs: list[Path] | None = None) -> jinja2.Environment:
    """Jinja environment: user directories first, then the packaged templates, which are
    also reachable as ``selfprop/<name>`` so that a user ``deck.lmp.j2`` can
    ``{% extends "selfprop/deck.lmp.j2" %}`` without extending itself.

    One environment per list of directories: building it (and compiling the template)
    took 20-35 ms of every sweep step (docs/benchmarks.md); Jinja's own cache still
    notices an edited template file."""
    return _environment(tuple(str(d) for d in template_dirs or []))


@functools.cache
def _environment(template_dirs: tuple[str, ...]) -> jinja2.Environment:
    packaged = jinja2.FileSystemLoader(str(Path(selfprop.templates.__file__).parent))
    loaders: list[jinja2.BaseLoader] = [
        jinja2.FileSystemLoader(list(template_dirs)),
        packaged,
        jinja2.PrefixLoader({"selfprop": packaged}),
    ]
    env = jinja2.Environment(
        loader=jinja2.ChoiceLoader(loaders),
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
        undefined=jinja2.StrictUndefined,
        autoescape=False,
    )
    env.filters["g"] = _g
    env.filters["plain"] = plain_text
    return env


def render_deck(
    scene: Scene, params: LammpsParams | None = None, *, template_dirs: list[Path] | None = None,
    restart_file: str | None = None, n_steps: int | None = None, upto: bool = False,
    template: str = TEMPLATE, variables: dict[str, Any] | None = None, final_restart: str | None = None,
    resume_step: int | None = None, plugin: str | None = None,
) -> str:
    """The LAMMPS input script of a scene, as text. Its variants are template inputs:

    * ``restart_file``: start from that restart file instead of the data file;
    * ``final_restart``: end with ``write_restart`` to that file (a sweep step's successor
      starts from it);
    * ``resume_step`` (with ``restart_file``): continue a killed run from its restart file
      at that step: append to the log behind a marker line and to the dump, and run only
      what is left (``run N upto``);
    * ``upto``: the one ``run`` line as ``run N upto``;
    * ``plugin``: the plugin's file name, which a portable deck names for an lmp outside
      this environment (``selfprop deck --portable``): LAMMPS loads it at start-up from a
      directory of ``LAMMPS_PLUGIN_PATH``, so the deck holds no path;
    * ``variables``: the settings a template variant reads besides the scene (a benchmark
      kernel's drive copies); they may not replace the deck's own names.

    Every deck holds the line CALLBACK_MARK before its first ``run``: where an in-process
    run attaches a Python callback (:func:`selfprop.engine.run_inprocess`)."""
    p = params or to_lammps(scene)
    env = environment(template_dirs)
    ctx = {
        "s": scene,
        "p": p,
        "version": __version__,
        "deck_name": DECK_NAME,
        "data_file": DATA_NAME,
        "dump_file": DUMP_NAME,
        "restart_file": restart_file,
        "tangential": scene.contact.gs > 0,
        "drive": scene.drive.a > 0,
        "skin": neighbor_skin(scene),
        "xc": 0.5 * (p.xlo + p.xhi),
        "yc": 0.5 * (p.ylo + p.yhi),
        "n_steps": n_steps if n_steps is not None else p.n_equil + p.n_measure,
        "upto": upto,
        "plugin_name": plugin,
        "lammps_version": lammps_release() if plugin else None,
        "final_restart": final_restart,
        "resume_step": resume_step,
        "resume_mark": RESUME_MARK.format(step=resume_step, restart=restart_file),
        "log_file": LOG_NAME,
        "callback_mark": CALLBACK_MARK,
    }
    if clash := sorted(set(variables or {}) & set(ctx)):
        raise ValueError(f"render_deck: variables {clash} would replace the deck's own")
    ctx.update(variables or {})
    text = env.get_template(template).render(**ctx)
    # collapse the blank lines left by blocks that are switched off
    out: list[str] = []
    for line in text.splitlines():
        if line.strip() == "" and (not out or out[-1] == ""):
            continue
        out.append(line.rstrip())
    return "\n".join(out).strip() + "\n"


@dataclass(frozen=True)
class Deck:
    directory: Path
    scene: Scene
    params: LammpsParams

    @property
    def input(self) -> Path:
        return self.directory / DECK_NAME

    @property
    def log(self) -> Path:
        return self.directory / LOG_NAME


def lammps_release() -> str:
    """The LAMMPS release the plugin is built against, in LAMMPS's words (22Jul2025), from
    the pinned wheel's version (2025.7.22.4.0: year, month, day, update)."""
    version = metadata.version("lammps")
    y, m, d = (int(x) for x in version.split(".")[:3])
    month = ("Jan Feb Mar Apr May Jun Jul Aug Sep Oct Nov Dec").split()[m - 1]
    return f"{d}{month}{y} (the lammps wheel {version})"


def portable_plugin() -> Path:
    """The compiled plugin, which a portable deck names by its file name only: an lmp of
    the same LAMMPS version outside this environment (no ``lammps.plugins`` entry point)
    loads every ``*plugin.so`` of the directories in ``LAMMPS_PLUGIN_PATH`` at start-up,
    LAMMPS's own convention (a ``plugin load PATH`` line would tie the deck to one disk)."""
    try:
        return plugin_path()
    except FileNotFoundError as exc:
        raise SceneError("--portable", "plugin", str(exc).split(":")[0] + " is missing",
                         "reinstall selfprop (pip install .) so that the plugin is compiled") from None


def checked_render(scene: Scene, params: LammpsParams, template_dirs: list[Path] | None, **variant: Any) -> str:
    """:func:`render_deck`, with a broken user template as a SceneError."""
    try:
        return render_deck(scene, params, template_dirs=template_dirs, **variant)
    except jinja2.TemplateError as exc:
        where = ", ".join(str(t) for t in template_dirs or []) or "the packaged templates"
        raise SceneError("--templates", where, f"template error: {exc}",
                         "fix the template (a block name, a variable, the Jinja syntax)") from None


def write_deck(
    scene: Scene, directory: str | Path, *, template_dirs: list[Path] | None = None, command: str | None = None,
    plugin: str | None = None, ident: str | None = None, restart_in: str | None = None,
    final_restart: str | None = None, extra: dict[str, Any] | None = None, state: State | None = None,
) -> Deck:
    """Write DIR/in.lmp, DIR/data.lmp (unless the deck starts from ``restart_in``) and
    DIR/scene.json (the scene, the derived numbers and the provenance); return the Deck.
    ``state``: the initial state, when the caller has made it already (selfprop.guards.preflight).
    Checks nothing about what the directory holds: that is :class:`selfprop.rundir.RunDir`'s."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    if not os.access(d, os.W_OK):
        raise PermissionError(f"output directory {d} is not writable: choose another with -o")
    params = to_lammps(scene)
    # render first: a broken user template must fail before anything is written
    text = checked_render(scene, params, template_dirs, restart_file=restart_in, final_restart=final_restart,
                          plugin=plugin)
    if restart_in is None:
        made = state if state is not None else make_state(scene)
        write_data_file(d / DATA_NAME, made, params, f"selfprop scene {scene.name}")
    write_text(d / DECK_NAME, text)
    info = {
        "scene": scene.to_dict(),
        "derived": {**params.to_dict(), "C": scene.C, "init": scene.init},
        **full_provenance(ident or scene_identity(scene, template_dirs), template_dirs),
        "reproduce": command or reproduce_command(d, 1, template_dirs),
        **(extra or {}),
    }
    write_json(d / SCENE_JSON, info)
    return Deck(d, scene, params)
