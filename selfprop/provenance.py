"""What a run is and how it was made: its identity, and the provenance scene.json records.

A run's *identity* (:func:`identity`) is the hash of what decides the files LAMMPS writes:
the validated scene without its ``name`` (a label), the contents of the user templates,
and :func:`run_code_hash`, the sources of the code that writes the run's inputs and
reads its outputs: the modules :mod:`selfprop.deck` and :mod:`selfprop.engine` import,
at every depth (found by reading their imports, not listed by hand), the packaged
templates and the plugin's sources. Nothing above the core counts: an edited report
sentence, help text, figure style or analysis rule leaves every run's identity as it was.
The analysis of a run has an identity of its own, the same kind of hash over the modules
the summary imports (:func:`source_hash`, called by selfprop.analysis.summary), so a
changed analysis re-derives summaries from the run's files without rerunning LAMMPS.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import importlib.util
import json
import platform
import shlex
import subprocess
import sys
from collections.abc import Iterable
from importlib import metadata
from pathlib import Path
from typing import Any

import selfprop.templates
from selfprop import fix_selfprop
from selfprop.layout import SCENE_JSON
from selfprop.scene import Scene, from_run_source
from selfprop.version import __version__

#: the modules whose import closure is a run's code identity: the deck (scene, mapping,
#: initial state, templates) and the engine (how LAMMPS runs, how its log becomes the
#: thermo table)
RUN_MODULES = ("selfprop.deck", "selfprop.engine")


def _module_file(name: str) -> Path | None:
    """The source file of a selfprop module, or None when ``name`` is no module (an
    attribute in ``from selfprop.x import y``). Looked up, not imported: only the
    packages on the way are, and those are imported already by whoever asks."""
    try:
        spec = importlib.util.find_spec(name)
    except (ModuleNotFoundError, ValueError):
        return None
    if spec is None or spec.origin is None or not spec.origin.endswith(".py"):
        return None
    return Path(spec.origin)


def _top_level_imports(path: Path) -> list[str]:
    """The selfprop modules a source file imports at module level (where the architecture
    test keeps every selfprop import); ``if TYPE_CHECKING:`` blocks name types only. For
    ``from package import name``, the submodule when ``name`` is one, else the package."""
    tree = ast.parse(path.read_text())
    names: list[str] = []

    def visit(body: list[ast.stmt]) -> None:
        for node in body:
            if isinstance(node, ast.Import):
                names.extend(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                for a in node.names:
                    sub = f"{node.module}.{a.name}"
                    names.append(sub if _module_file(sub) is not None else node.module)
            elif isinstance(node, ast.If):
                if not (isinstance(node.test, ast.Name) and node.test.id.endswith("TYPE_CHECKING")):
                    visit(node.body)
                    visit(node.orelse)
            elif isinstance(node, ast.Try):
                visit(node.body)

    visit(tree.body)
    return [n for n in names if n == "selfprop" or n.startswith("selfprop.")]


def source_closure(modules: Iterable[str]) -> dict[str, Path]:
    """``modules`` and every selfprop module they import, at any depth: name -> source file."""
    found: dict[str, Path] = {}
    todo = list(modules)
    while todo:
        name = todo.pop()
        if name in found:
            continue
        path = _module_file(name)
        if path is None:
            continue
        found[name] = path
        todo.extend(_top_level_imports(path))
    return found


def _packaged(pkg: Any, suffixes: tuple[str, ...]) -> list[tuple[str, Path]]:
    root = Path(pkg.__file__ or "").parent
    return [(f"{pkg.__name__}/{f.name}", f) for f in sorted(root.iterdir()) if f.suffix in suffixes]


def _digest(files: Iterable[tuple[str, Path]]) -> str:
    h = hashlib.sha256()
    for name, f in sorted(files):
        h.update(name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


@functools.cache
def source_hash(modules: tuple[str, ...]) -> str:
    """sha256 of the sources of :func:`source_closure` (``modules``), once per process."""
    return _digest(source_closure(modules).items())


def run_sources() -> list[tuple[str, Path]]:
    """The files a run's code identity hashes: the import closure of :data:`RUN_MODULES`,
    the packaged templates and the plugin's sources (not the compiled plugin, whose bytes
    differ between builds of the same sources)."""
    return [*source_closure(RUN_MODULES).items(), *_packaged(selfprop.templates, (".j2",)),
            *_packaged(fix_selfprop, (".cpp", ".h"))]


@functools.cache
def run_code_hash() -> str:
    """sha256 of :func:`run_sources`, computed once per process."""
    return _digest(run_sources())


def template_contents(template_dirs: list[Path] | None) -> dict[str, str]:
    """sha256 of every file in the user template folders, by path relative to its folder:
    an edited template is another identity although the folder's path is the same."""
    out: dict[str, str] = {}
    for i, d in enumerate(template_dirs or []):
        for f in sorted(p for p in Path(d).rglob("*") if p.is_file()):
            out[f"{i}/{f.relative_to(d)}"] = hashlib.sha256(f.read_bytes()).hexdigest()
    return out


def physics_of(scene: Scene) -> dict[str, Any]:
    """The validated scene, defaults filled in, without its name (a label, not physics),
    and without the cap of an adaptive measurement that a fixed run does not have. A
    scene that starts from another run's final state holds that run's identity in place
    of its path: the same state from a moved or copied run is the same run."""
    out = {k: v for k, v in scene.to_dict().items() if k != "name"}
    if not scene.run.until_steady:
        out["run"] = {k: v for k, v in out["run"].items() if k not in ("until_steady", "t_max")}
    if scene.disks.from_run is not None:
        source = from_run_source(scene.disks.from_run)
        out["disks"] = {**out["disks"], "from_run": {"identity": source["identity"]}}
    return out


def _canonical(x: Any) -> Any:
    """Numbers as floats (a = 1 and a = 1.0 are one scene), containers recursively."""
    if isinstance(x, dict):
        return {k: _canonical(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_canonical(v) for v in x]
    if isinstance(x, int) and not isinstance(x, bool):
        return float(x)
    return x


def identity(physics: dict[str, Any], template_dirs: list[Path] | None = None) -> str:
    """The one identity of a run (or of a sweep chain): its physics, the template contents
    and the run's code."""
    blob = json.dumps({"physics": _canonical(physics), "templates": template_contents(template_dirs),
                       "code": run_code_hash()}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def scene_identity(scene: Scene, template_dirs: list[Path] | None = None) -> str:
    return identity({"scene": physics_of(scene)}, template_dirs)


# ---------------------------------------------------------------- provenance
@functools.cache
def _plugin_identity() -> str:
    """Path and sha256 of the plugin LAMMPS loads: two builds of one selfprop version
    (another compiler, another lammps wheel) are told apart."""
    try:
        path = fix_selfprop.plugin_path()
    except FileNotFoundError as exc:
        return f"missing ({exc})"
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    return f"{path} sha256:{digest} (built against lammps {dist_version('lammps')})"


def dist_version(dist: str) -> str:
    """Installed version of a distribution, or 'not installed'."""
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "not installed"


def provenance() -> dict[str, str]:
    """Versions of everything a run depends on (a copy: callers may extend it)."""
    return dict(_provenance())


@functools.cache
def _provenance() -> dict[str, str]:
    # looked up once per process: a sweep step paid 1.5 ms for it (docs/benchmarks.md)
    return {
        "selfprop": __version__,
        "lammps": dist_version("lammps"),
        "plugin": _plugin_identity(),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        **{d: dist_version(d) for d in ("numpy", "scipy", "pandas", "mpich")},
    }


@functools.cache
def git_revision() -> str | None:
    """The commit (with ``-dirty`` for uncommitted changes) of the checkout the package runs
    from, or None for an installed copy."""
    root = Path(__file__).resolve().parent.parent
    if not (root / ".git").exists():
        return None
    try:
        rev = subprocess.run(["git", "-C", str(root), "describe", "--always", "--dirty", "--abbrev=40"],
                             capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return rev or None


def full_provenance(ident: str, template_dirs: list[Path] | None) -> dict[str, Any]:
    """What a run's scene.json records about how it was made."""
    return {
        "identity": ident,
        "code_hash": run_code_hash(),
        "git_revision": git_revision(),
        "versions": provenance(),
        "templates": {"folders": [str(Path(t).resolve()) for t in template_dirs or []],
                      "sha256": template_contents(template_dirs)},
    }


def reproduce_command(directory: Path, np_ranks: int = 1, template_dirs: list[Path] | None = None) -> str:
    """The command that runs this scene again, to be typed in the run directory: it reads
    the directory's own scene.json and writes a fresh sibling directory, so that it works
    in a copy of the directory and can never overwrite the original."""
    cmd = ["selfprop", "run", SCENE_JSON, "-o", f"../{directory.resolve().name}-reproduced"]
    if np_ranks > 1:
        cmd += ["--np", str(np_ranks)]
    for t in template_dirs or []:
        cmd += ["--templates", str(Path(t).resolve())]
    return shlex.join(cmd)
