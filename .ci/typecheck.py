"""mypy over the package as it is installed: selfprop.analysis, selfprop.workflows, ...
live in top-level folders (pyproject's [tool.setuptools.package-dir]), which mypy cannot
map, so a cross-package import (``from selfprop.analysis.phase import ...``) would stay
unresolved and unchecked. This lays the installed layout out as symlinks under
build/typecheck and runs mypy there with the settings of [tool.mypy]."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TREE = ROOT / "build" / "typecheck"


def main() -> int:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    dirs = config["tool"]["setuptools"]["package-dir"]
    shutil.rmtree(TREE, ignore_errors=True)
    # the top package's own files, then each subpackage's folder where the install puts it
    top = TREE / "selfprop"
    top.mkdir(parents=True)
    for f in (ROOT / dirs["selfprop"]).iterdir():
        if f.suffix in (".py", ".typed") or (f / "__init__.py").is_file():  # modules, and subpackages (cli)
            os.symlink(f, top / f.name)
    for name, folder in sorted(dirs.items()):
        if name == "selfprop" or name.count(".") > 1:  # nested packages come with their parent's folder
            continue
        os.symlink(ROOT / folder, top / name.split(".", 1)[1])
    cmd = [sys.executable, "-m", "mypy", "--config-file", str(ROOT / "pyproject.toml"), "selfprop"]
    return subprocess.call(cmd, cwd=TREE)


if __name__ == "__main__":
    sys.exit(main())
