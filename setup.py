"""Build step for the LAMMPS plugin; all metadata lives in pyproject.toml.

The plugin is compiled against the headers of the pinned ``lammps`` wheel (and the
``mpi.h`` of the ``mpich`` wheel), which pip installs into the build environment
from ``[build-system].requires``. The wheel has no usable CMake config and no
``lammpsplugin.h`` (see fix_selfprop/selfpropplugin.cpp), so the compiler is called
through setuptools' extension machinery with the include paths found here.
LAMMPS's symbols stay undefined in the .so and resolve when LAMMPS loads it.
"""

from __future__ import annotations

from importlib import metadata
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext


def _dist_dir(dist: str, marker: str) -> str:
    files = metadata.files(dist) or []
    for f in files:
        if str(f).endswith(marker):
            return str(Path(str(f.locate())).parent)
    raise RuntimeError(f"cannot find {marker} in the installed {dist} wheel")


class BuildPlugin(build_ext):
    """Names the library ``selfpropplugin.so``: LAMMPS only auto-loads files ending in plugin.so."""

    def finalize_options(self) -> None:
        super().finalize_options()
        ext = self.extensions[0]
        ext.include_dirs += [
            _dist_dir("lammps", "include/lammps/lammps.h"),
            _dist_dir("mpich", "include/mpi.h"),
        ]

    def get_ext_filename(self, fullname: str) -> str:
        return str(Path(*fullname.split("."))) + ".so"


plugin = Extension(
    "selfprop.fix_selfprop.selfpropplugin",
    sources=[
        "fix_selfprop/fix_selfprop.cpp",
        "fix_selfprop/fix_gear3.cpp",
        "fix_selfprop/fix_selfprop_walls.cpp",
        "fix_selfprop/compute_selfprop_contacts.cpp",
        "fix_selfprop/selfpropplugin.cpp",
    ],
    depends=[str(p) for p in Path("fix_selfprop").glob("*.h")],
    define_macros=[("LAMMPS_SMALLBIG", None)],
    extra_compile_args=["-std=c++17", "-O2", "-Wall"],
    language="c++",
)

setup(ext_modules=[plugin], cmdclass={"build_ext": BuildPlugin})
