"""Running LAMMPS: the wheel's ``lmp`` (optionally under the wheel's ``mpirun``) or
the Python ``lammps`` module in-process; reading thermo output back.
"""

from __future__ import annotations

import atexit
import ctypes
import logging
import os
import re
import shlex
import shutil
import subprocess
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from selfprop.errors import RunError
from selfprop.layout import LOG_NAME

#: thermo keywords of the deck (templates/deck.lmp.j2) and the names of their columns
THERMO_COLUMNS = {
    "Step": "step",
    "Time": "time",
    "c_ke": "KE",
    "v_E_el": "E_el",
    "v_E": "E",
    "v_M": "M",
    "v_order": "order",
    "v_P_in": "P_in",
    "v_P_diss": "P_diss",
    "f_power[1]": "P_in_avg",
    "f_power[2]": "P_diss_avg",
    "c_contacts[5]": "n_contacts",
    "c_contacts[6]": "n_wall_contacts",
    "v_max_overlap": "max_overlap",
}
#: the columns of a deck without the contact tally (output.contacts = false) that differ:
#: its power average holds P_in alone, so LAMMPS names it without an index
NO_TALLY_COLUMNS = {"f_power": "P_in_avg"}


#: the line of every deck (templates/deck.lmp.j2, block run) before which an in-process
#: run executes the deck and after which it attaches its Python callback
CALLBACK_MARK = "# selfprop: a Python callback attaches here"


_log = logging.getLogger(__name__)


def _venv_bin(name: str) -> str:
    """A console script of the environment selfprop runs in (lmp, mpirun)."""
    cand = Path(sys.executable).parent / name
    if cand.exists():
        return str(cand)
    found = shutil.which(name)
    if found is None:
        raise RunError(f"cannot find '{name}': install selfprop with its lammps[mpi] dependency")
    return found


def lmp_command(np_ranks: int = 1) -> list[str]:
    lmp = _venv_bin("lmp")
    if np_ranks <= 1:
        return [lmp]
    return [_venv_bin("mpirun"), "-np", str(np_ranks), lmp]


def run_env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


def run_lmp(directory: Path, deck: str = "in.lmp", *, np_ranks: int = 1, log: str | None = "log.lammps",
            timeout: float | None = None, pass_fds: tuple[int, ...] = ()) -> None:
    """Run ``lmp -in deck`` in directory; a failure raises RunError with LAMMPS's message.

    ``log=None`` starts LAMMPS with ``-log none``, for decks that open their own log
    (a resumed run appends to the original one). ``pass_fds`` are inherited by LAMMPS:
    a lock held on one of them stays held as long as LAMMPS lives, even if this
    process is killed first.
    """
    log_file = directory / (log or LOG_NAME)
    cmd = [*lmp_command(np_ranks), "-in", deck, "-log", log or "none", "-screen", "none"]
    _log.debug("in %s: %s", directory, shlex.join(cmd))
    try:
        proc = subprocess.run(cmd, cwd=directory, env=run_env(), capture_output=True, text=True,
                              timeout=timeout, pass_fds=pass_fds)
    except subprocess.TimeoutExpired:
        raise RunError(f"LAMMPS did not finish within {timeout:g} s and was stopped", directory) from None
    if proc.returncode != 0:
        output = proc.stdout + proc.stderr
        if proc.returncode < 0:
            # killed by a signal: LAMMPS wrote no ERROR line of its own
            output += f"\nLAMMPS was killed by signal {-proc.returncode}"
        raise RunError(f"LAMMPS failed: {lammps_error(log_file, output)}", directory)


#: how a resumed run's first log line starts
RESUME_MARK_PREFIX = "selfprop: resumed at step "
#: the line a resumed deck prints first (templates/deck.lmp.j2, block header)
RESUME_MARK = RESUME_MARK_PREFIX + "{step} from {restart}"


def lammps_error(log: Path, fallback: str = "") -> str:
    """The last ERROR line LAMMPS wrote (and the input line that caused it).

    Only after the last resume mark: a resumed run appends to the log of the run it
    continues, which may hold the error that stopped an earlier attempt, and a resumed
    run that crashed without an ERROR line must not be reported with that older one."""
    text = log.read_text(errors="replace") if log.exists() else ""
    mark = text.rfind(RESUME_MARK_PREFIX)
    if mark >= 0:
        text = text[mark:]
    for source in (text, fallback):
        lines = source.splitlines()
        for i in range(len(lines) - 1, -1, -1):
            if "ERROR" in lines[i]:
                extra = [ln.strip() for ln in lines[i + 1 : i + 2] if ln.startswith("Last input line")]
                return " ".join([lines[i].strip(), *extra])
    tail = (fallback or text).strip().splitlines()[-3:]
    return " | ".join(tail) or "no error message (crashed?)"


def parse_log(path: str | Path) -> pd.DataFrame:
    """Thermo output of every run in a LAMMPS log, as one table.

    Works on any log: columns are named by the thermo header, and those of
    selfprop decks are renamed by THERMO_COLUMNS. Rows repeated at the boundary of
    consecutive runs (the last step of one is the first of the next) are kept once.
    """
    p = Path(path)
    try:
        text = p.read_text(errors="replace")
    except OSError as exc:
        raise RunError(f"cannot read log {p}: {exc.strerror}") from None
    return parse_log_text(text, str(p))


def _column_names(header: list[str]) -> list[str]:
    return [THERMO_COLUMNS.get(h, NO_TALLY_COLUMNS.get(h, h)) for h in header]


def parse_log_text(text: str, source: str = "log") -> pd.DataFrame:
    """:func:`parse_log` on the text of a log (or of one part of it)."""
    blocks: list[tuple[list[str], list[list[float]]]] = []
    header: list[str] | None = None
    rows: list[list[float]] = []
    for line in text.splitlines():
        parts = line.split()
        if parts and parts[0] == "Step" and len(parts) > 1:
            if header and rows:
                blocks.append((header, rows))
            header, rows = parts, []
            continue
        if header is None:
            continue
        if line.startswith("Loop time"):
            if rows:
                blocks.append((header, rows))
            header, rows = None, []
            continue
        if len(parts) != len(header):
            continue
        try:
            rows.append([float(x) for x in parts])
        except ValueError:
            continue
    if header and rows:
        blocks.append((header, rows))
    blocks = _other_thermo_styles(text) or blocks
    if not blocks:
        raise RunError(f"no thermo output in {source}")
    if all(h == blocks[0][0] for h, _ in blocks):
        # one thermo_style throughout (every selfprop deck): one array, no pandas concat,
        # which is most of the cost of a sweep step's parsing
        arr = np.array([r for _, rs in blocks for r in rs], dtype=np.float64)
        df = pd.DataFrame(arr, columns=_column_names(blocks[0][0]))
    else:
        df = pd.concat([pd.DataFrame(rs, columns=_column_names(h)) for h, rs in blocks], ignore_index=True)
    if "step" in df:
        # keep the last of rows repeated at the boundary of two runs, in its place
        step = df["step"].to_numpy()
        _, first_in_reversed = np.unique(step[::-1], return_index=True)
        df = df.iloc[np.sort(len(step) - 1 - first_in_reversed)].reset_index(drop=True)
        df["step"] = df["step"].astype(np.int64)
    return df


_OTHER_STYLES = re.compile(r"^-+ Step\s|^keywords:", re.MULTILINE)


def _other_thermo_styles(text: str) -> list[tuple[list[str], list[list[float]]]]:
    """Every thermo block of a log that holds ``thermo_style multi`` or ``yaml`` output
    (empty for any other), in file order: runs in those styles through LAMMPS's own reader
    ``lammps.formats.LogFile``, the others through :func:`parse_log_text` (LogFile cannot
    switch styles within one log). selfprop decks print one-line thermo only, which the
    loop of :func:`parse_log_text` reads much faster."""
    # substring tests first: the regular expression alone costs a sixth of parsing a one-line log
    if ("- Step " not in text and "keywords:" not in text) or not _OTHER_STYLES.search(text):
        return []
    import tempfile

    from lammps.formats import LogFile

    parts = re.split(r"^(Loop time of.*\n?)", text, flags=re.MULTILINE)
    blocks: list[tuple[list[str], list[list[float]]]] = []
    for run_text in ("".join(parts[i : i + 2]) for i in range(0, len(parts), 2)):
        if not _OTHER_STYLES.search(run_text):
            try:
                df = parse_log_text(run_text)
            except RunError:
                continue
            blocks.append((list(df.columns), df.to_numpy(dtype=np.float64).tolist()))
            continue
        with tempfile.TemporaryDirectory() as tmp:
            log = Path(tmp) / "log"
            log.write_text(run_text)
            try:
                runs = LogFile(str(log)).runs
            except (ValueError, KeyError, TypeError, IndexError, RuntimeError, UnicodeDecodeError):
                continue  # not a thermo block after all, or one cut off mid-line
        for run in runs:
            header = [k for k, v in run.items() if isinstance(v, list) and v]
            n = min((len(run[k]) for k in header), default=0)  # a run cut off mid-row
            try:
                rows = [[float(run[k][i]) for k in header] for i in range(n)]
            except (TypeError, ValueError):
                continue
            if header and rows:
                blocks.append((header, rows))
    return blocks


# ------------------------------------------------------------------ in-process
_MPI_LOADED = False


def _load_mpi() -> None:
    """liblammps links libmpi.so.12 from the mpich wheel, which is not on the loader's path."""
    global _MPI_LOADED
    if _MPI_LOADED:
        return
    files = metadata.files("mpich") or []
    libs = [f for f in files if str(f).endswith("libmpi.so.12")]
    if libs:
        ctypes.CDLL(str(libs[0].locate()), mode=ctypes.RTLD_GLOBAL)
    _MPI_LOADED = True


def open_lammps(log: str | Path | None = None, screen: bool = False) -> Any:
    """A ``lammps.lammps`` instance with selfprop's plugin loaded (through its entry point)."""
    _load_mpi()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import lammps

    args = ["-log", str(log) if log else "none"]
    if not screen:
        args += ["-screen", "none"]
    return lammps.lammps(cmdargs=args)


#: the instance a process keeps for run_inprocess(reuse=True)
_SHARED: Any = None


def _shared_instance() -> Any:
    """This process's kept instance, cleared (``clear`` keeps the plugin loaded)."""
    global _SHARED
    if _SHARED is None:
        _SHARED = open_lammps()
        atexit.register(_drop_shared)
    else:
        _SHARED.command("clear")
    return _SHARED


def _drop_shared() -> None:
    global _SHARED
    if _SHARED is not None:
        _SHARED.close()
        _SHARED = None


def run_inprocess(directory: Path, deck: str = "in.lmp", *, log: str | None = "log.lammps",
                  callback: Any = None, reuse: bool = False) -> None:
    """Run a deck through the Python module; ``callback(lmp)`` is called before the run
    commands, e.g. to attach a fix external callback. ``log=None``: the deck opens its log.

    ``reuse``: run in the process's kept instance after a ``clear`` instead of a new one
    (sweeps: it saves the instance start, a tenth of a short step's overhead). ``clear``
    restores every default, so the run is the same bit for bit; after a failure the
    instance is closed and the next run starts a new one."""
    text = (directory / deck).read_text()
    cwd = os.getcwd()
    os.chdir(directory)
    lmp = None
    try:
        if reuse:
            lmp = _shared_instance()
            if log:
                lmp.command(f'log "{log}"')
        else:
            lmp = open_lammps(log=log)
        head, mark, run_lines = text.partition(f"\n{CALLBACK_MARK}\n")
        if callback is not None and not mark:
            raise RunError(f"the deck has no line '{CALLBACK_MARK}' to attach the drive's callback at: a "
                           "user template that overrides block run must keep {{ callback_mark }}", directory)
        lmp.commands_string(head)
        if callback is not None:
            callback(lmp)
        lmp.commands_string(run_lines)
    except Exception as exc:
        if reuse:
            _drop_shared()
            lmp = None
        msg = lammps_error(directory / (log or LOG_NAME), str(exc))
        raise RunError(f"LAMMPS failed: {msg}", directory) from exc
    finally:
        if lmp is not None:
            if reuse:
                lmp.command("log none")  # closes this run's log file
            else:
                lmp.close()
        os.chdir(cwd)


def restart_step(path: Path) -> int | None:
    """The time step a LAMMPS restart file holds, or None if LAMMPS cannot read all of it
    (a file cut short when its writer was killed is reported as corrupted by read_restart)."""
    lmp = open_lammps()
    try:
        lmp.command(f'read_restart "{path}"')
        return int(lmp.extract_global("ntimestep"))
    except Exception:  # LAMMPS raises a bare Exception carrying its ERROR line
        return None
    finally:
        lmp.close()
