"""The environment's lock: requirements/lock.txt pins every package .venv holds (runtime,
test and lint tools, the build tools the plugin is compiled with), each with its hashes.

    python3 .ci/lock.py check       one line and exit 1 when the lock is stale
    python3 .ci/lock.py refresh     recompile the lock with the pinned uv (`make lock`)

A lock is stale when what it was compiled from changed: pyproject.toml's dependencies,
extras, build requirements or requires-python, or requirements/build.in. The lock's header
records a hash of those inputs, so the check needs only the standard library and runs
before .venv exists. It also checks that every package named there is pinned in the lock
(a hand edit of the lock that drops one). The versions themselves are checked against the
ranges by tests/test_lock.py, in .venv, with the `packaging` the lock pins.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LOCK = ROOT / "requirements" / "lock.txt"
BUILD_IN = ROOT / "requirements" / "build.in"
BOOTSTRAP = ROOT / "requirements" / "bootstrap.txt"
# the Python the lock is resolved for and tested with (CI's, and this machine's)
PYTHON_VERSION = "3.11"
PLATFORM = "x86_64-manylinux_2_28"
HEADER = "# inputs-sha256: "
_NAME = re.compile(r"^\s*([A-Za-z0-9][A-Za-z0-9._-]*)")
_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;\\]+)")


def canonical(name: str) -> str:
    """PEP 503's normalised name: Jinja2, jinja2 and jinja_2 are one package."""
    return re.sub(r"[-_.]+", "-", name).lower()


def inputs(root: Path = ROOT) -> dict[str, object]:
    """What the lock is compiled from, in a canonical form (order and spacing don't count)."""
    config = tomllib.loads((root / "pyproject.toml").read_text())
    project = config["project"]
    build_in = (root / "requirements" / "build.in").read_text()
    return {
        "dependencies": sorted(" ".join(r.split()) for r in project.get("dependencies", [])),
        "extras": {k: sorted(" ".join(r.split()) for r in v)
                   for k, v in sorted(project.get("optional-dependencies", {}).items())},
        "build-system": sorted(" ".join(r.split()) for r in config["build-system"]["requires"]),
        "requires-python": project.get("requires-python"),
        "build.in": [line.split("#")[0].strip() for line in build_in.splitlines() if line.split("#")[0].strip()],
        "python": PYTHON_VERSION,
        "platform": PLATFORM,
    }


def inputs_hash(root: Path = ROOT) -> str:
    return hashlib.sha256(json.dumps(inputs(root), sort_keys=True).encode()).hexdigest()


def pins(lock_text: str) -> dict[str, str]:
    """name -> version of every ``name==version`` entry of a lock file."""
    out = {}
    for line in lock_text.splitlines():
        m = _PIN.match(line)
        if m:
            out[canonical(m.group(1))] = m.group(2)
    return out


def named(root: Path = ROOT) -> set[str]:
    """Every package pyproject.toml and build.in name directly."""
    data = inputs(root)
    reqs = list(data["dependencies"]) + list(data["build.in"])  # type: ignore[call-overload]
    for extra in data["extras"].values():  # type: ignore[attr-defined]
        reqs += extra
    names = set()
    for r in reqs:
        m = _NAME.match(r)
        if m:
            names.add(canonical(m.group(1)))
    return names - {"selfprop"}  # an extra that names the project itself


def problems(root: Path = ROOT) -> list[str]:
    lock = root / "requirements" / "lock.txt"
    if not lock.exists():
        return [f"{lock.relative_to(root)} is missing: run `make lock`"]
    text = lock.read_text()
    recorded = next((line[len(HEADER):].strip() for line in text.splitlines() if line.startswith(HEADER)), None)
    out = []
    if recorded != inputs_hash(root):
        out.append(f"{lock.relative_to(root)} is stale: pyproject.toml's dependencies or requirements/build.in "
                   "changed since it was compiled; run `make lock` and commit the lock")
    locked = pins(text)
    missing = sorted(named(root) - set(locked))
    if missing:
        out.append(f"{lock.relative_to(root)} pins no version of {', '.join(missing)}: run `make lock`")
    boot = root / "requirements" / "bootstrap.txt"
    if not boot.exists() or pins(boot.read_text()) != {"uv": locked.get("uv")}:
        out.append("requirements/bootstrap.txt does not hold the lock's uv: run `make lock`")
    return out


def refresh(upgrade: bool) -> int:
    """Compile the lock with the uv .venv holds (the lock's own pin), then the bootstrap."""
    uv = os.environ.get("UV") or ROOT / ".venv" / "bin" / "uv"
    extras = sorted(tomllib.loads((ROOT / "pyproject.toml").read_text())["project"].get("optional-dependencies", {}))
    cmd = [str(uv), "pip", "compile", "pyproject.toml", "requirements/build.in", "--generate-hashes",
           "--python-version", PYTHON_VERSION, "--python-platform", PLATFORM, "--no-header",
           "--quiet", "-o", str(LOCK.relative_to(ROOT))]
    cmd += [a for e in extras for a in ("--extra", e)]
    if upgrade:
        cmd.append("--upgrade")
    rc = subprocess.call(cmd, cwd=ROOT)
    if rc:
        return rc
    body = LOCK.read_text()
    LOCK.write_text(
        "# The whole environment of .venv and CI, pinned with hashes. Do not edit: `make lock`\n"
        "# keeps these pins and adds what pyproject.toml newly asks for; `make upgrade-lock`\n"
        "# moves every pin to the newest release the ranges allow.\n"
        f"# python {PYTHON_VERSION}, {PLATFORM}; extras: {', '.join(extras)}\n"
        f"{HEADER}{inputs_hash()}\n" + body)
    # uv installs the rest: the venv's own pip installs uv first, checked by these hashes
    entry, keep = [], False
    for line in body.splitlines():
        if _PIN.match(line):
            keep = canonical(_PIN.match(line).group(1)) == "uv"  # type: ignore[union-attr]
        if keep and not line.lstrip().startswith("#"):
            entry.append(line)
    BOOTSTRAP.write_text("# uv, from requirements/lock.txt (written by `make lock`)\n" + "\n".join(entry) + "\n")
    return 0


def main(argv: list[str], root: Path = ROOT) -> int:
    if argv[:1] == ["check"]:
        found = problems(root)
        for p in found[:1]:  # one line: the first problem is the one to fix
            print(f"lock: {p}", file=sys.stderr)
        return 1 if found else 0
    if argv[:1] == ["refresh"]:
        return refresh(upgrade="--upgrade" in argv)
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
