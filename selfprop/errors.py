"""Errors that the CLI turns into one-line messages and exit code 2."""

from __future__ import annotations


class SceneError(ValueError):
    """A scene value that cannot be simulated. The message names key, value and fix."""

    def __init__(self, key: str, value: object, problem: str, fix: str) -> None:
        self.key = key
        self.value = value
        super().__init__(f"{key} = {value!r}: {problem}; {fix}")


class RunError(RuntimeError):
    """LAMMPS stopped a run; the message carries LAMMPS's own words and the run directory."""

    def __init__(self, message: str, run_dir: object = None) -> None:
        self.run_dir = run_dir
        where = f" (run directory: {run_dir})" if run_dir is not None else ""
        super().__init__(f"{message}{where}")
