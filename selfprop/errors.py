"""Errors that the CLI turns into one-line messages and exit code 2 (bad input) or 1 (a
failed run), and the one reader of input files, which turns every way a file can be
unusable into such a message."""

from __future__ import annotations

import re
import stat
from pathlib import Path

#: a run of whitespace holding a line break or another control character
_BREAK = re.compile(r"\s*[\x00-\x08\x0a-\x1f\x7f]+\s*")


def one_line(text: str) -> str:
    """``text`` with every line break and control character (and the spaces around it)
    turned into one space: what reaches the terminal as one line."""
    return _BREAK.sub(" ", text)


#: a key shown as it is written: a dotted scene key, an option, a file's role
_PLAIN_KEY = re.compile(r"[\w.\-\[\]]+(?: [\w.\-\[\]]+)*")


def shown_key(key: object) -> str:
    """A key as a message shows it: as written when it is a plain name (a dotted scene key,
    an option, 'scene file'), else quoted as Python writes it, so that a user's key with
    a newline, an '=' or nothing in it still reads as one key on one line."""
    text = str(key)
    return text if _PLAIN_KEY.fullmatch(text) else repr(text)


class SceneError(ValueError):
    """A scene value that cannot be simulated. The message names key, value, problem and
    fix; each is an attribute too, so that a caller can reword one without parsing. The
    message is one line whatever the key holds (a user's key is quoted if it holds a line
    break)."""

    def __init__(self, key: str, value: object, problem: str, fix: str) -> None:
        self.key = key
        self.value = value
        self.problem = problem
        self.fix = fix
        super().__init__(f"{shown_key(key)} = {value!r}: {one_line(problem)}; {one_line(fix)}")


class RunError(RuntimeError):
    """LAMMPS stopped a run; the message carries LAMMPS's own words and the run directory."""

    def __init__(self, message: str, run_dir: object = None) -> None:
        self.run_dir = run_dir
        where = f" (run directory: {run_dir})" if run_dir is not None else ""
        super().__init__(f"{message}{where}")


def check_regular_file(path: str | Path, key: str, fix: str, *, directory_ok: bool = False,
                       error: type[SceneError] = SceneError) -> int:
    """The ``st_mode`` of an input path that is a regular file (or, with ``directory_ok``,
    a directory), else ``error`` naming ``key``, the path and what it is instead. A FIFO
    would block until some writer appears and a device may never end, so neither is
    read; their permissions are not the problem and the message does not say they are."""
    p = Path(path)
    try:
        mode = p.stat().st_mode
    except FileNotFoundError:
        what = f"is a symbolic link to {p.readlink()}, which does not exist" if p.is_symlink() else "does not exist"
        raise error(key, str(p), what, fix) from None
    except OSError as exc:
        raise error(key, str(p), f"cannot be read ({exc.strerror})", fix) from None
    except ValueError:  # a NUL byte, which no path holds
        raise error(key, str(p), "holds a NUL byte", fix) from None
    if stat.S_ISDIR(mode) and not directory_ok:
        raise error(key, str(p), "is a directory", fix)
    if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
        kind = "a FIFO" if stat.S_ISFIFO(mode) else "a socket" if stat.S_ISSOCK(mode) else "a device"
        raise error(key, str(p), f"is not a regular file ({kind}, which is not read: it may never end)", fix)
    return mode


def read_input(path: str | Path, key: str = "scene file", kind: str = "scene") -> str:
    """The text of an input file, or a SceneError naming ``key``, the path and the fix.

    Checked before reading (:func:`check_regular_file`): only regular files are read.
    TOML must be UTF-8."""
    p = Path(path)
    check_regular_file(p, key, f"give the path of a {kind} TOML file")
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise SceneError(key, str(p), f"cannot be read ({exc.strerror})", "check its permissions") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise SceneError(key, str(p), f"is not UTF-8 text (byte {data[exc.start]:#04x} on line {line})",
                         "save it as UTF-8, the encoding TOML requires") from None
