"""Decks that take turns inside one LAMMPS process: the least noisy comparison of
settings LAMMPS accepts between runs."""

from __future__ import annotations

from pathlib import Path

from selfprop.layout import DECK_NAME, LOG_NAME
from selfprop.timing import Timing, parse_timings, run_timed
from selfprop.workflows.bench.common import link_data

#: commands that set a run's parameters and may be given again between runs
#: ("comm_modify cutoff" apart from the deck's other comm_modify: the density drive raises it)
SETTINGS = ("neighbor", "neigh_modify", "atom_modify", "thermo", "thermo_style", "thermo_modify",
            "comm_modify cutoff")
#: what LAMMPS uses where a deck leaves a setting out (sort every 1000 steps, bins of
#: half the neighbour cutoff, ghosts out to the pair cutoff + skin)
DEFAULTS = {"atom_modify": "atom_modify     sort 1000 0.0", "comm_modify cutoff": "comm_modify     cutoff 0.0"}


def _key(line: str) -> tuple[str, ...] | None:
    tok = line.split()
    if not tok or tok[0].startswith("#"):
        return None
    if tok[0] in ("fix", "compute", "variable") and len(tok) > 1:
        return (tok[0], tok[1])
    if tok[:2] == ["comm_modify", "cutoff"] and len(tok) == 3:
        return ("comm_modify cutoff",)
    if tok[0] in SETTINGS:
        return (tok[0],)
    return ("line", line.strip())


def _head(text: str) -> list[str]:
    """A deck's lines before its run command (and the closing info line)."""
    lines = text.splitlines()
    i = next((k for k, ln in enumerate(lines) if ln.split()[:1] == ["run"]), len(lines))
    return lines[:i]


def alternating_deck(decks: dict[str, str], segment_steps: int, rounds: int) -> tuple[str, list[str]]:
    """One input that runs every deck of ``decks`` in turn, segment_steps steps each time,
    for ``rounds`` rounds (order rotated each round, reversed every other), switching
    between them with the commands in which they differ: settings given again, fixes
    redefined or unfixed, variables the decks define differently defined again. Other
    variables and computes are defined once (they cost nothing until read). Returns
    the input and the deck name of each of its runs, in order.

    Why: neighbouring segments a fraction of a second apart see the same machine load,
    so the ratio of two decks' loop times, segment by segment, is far less noisy than
    that of two processes run one after the other. The decks must share everything
    else (data file, pair style, walls) and their thermo and averaging periods must
    divide segment_steps (a run's last step always prints thermo)."""
    names = list(decks)
    heads = {n: _head(t) for n, t in decks.items()}
    keyed = {n: {k: ln for ln in h if (k := _key(ln)) is not None} for n, h in heads.items()}
    base = names[0]
    order: list[tuple[str, ...]] = []
    for n in names:
        order += [k for k in keyed[n] if k not in order]
    toggled = [k for k in order if (k[0] == "fix" or k[0] in SETTINGS)
               and len({keyed[n].get(k) for n in names}) > 1]
    # a variable two decks define differently is defined again before each run of a deck
    # that has it (the plain deck's P_in = 0 against a drive's f_drive); one deck's alone
    # is defined once
    redefined = [k for k in order if k[0] == "variable" and len({keyed[n][k] for n in names if k in keyed[n]}) > 1]
    head = list(heads[base])
    for k in order:
        if k in toggled or k in redefined or k in keyed[base]:
            continue
        defs = {keyed[n][k] for n in names if k in keyed[n]}
        if k[0] not in ("variable", "compute") or len(defs) > 1:
            raise ValueError(f"decks differ in {' '.join(k)}, which cannot change between runs")
        head.append(defs.pop())
    current = {k: keyed[base].get(k) for k in toggled + redefined}
    out, sequence = list(head), []
    for r in range(rounds):
        shift = r % len(names)
        turn = names[shift:] + names[:shift]
        for n in turn if r % 2 == 0 else reversed(turn):
            for k in toggled:
                want = keyed[n].get(k)
                if want == current[k]:
                    continue
                if want is None:
                    if k[0] == "fix":
                        out.append(f"unfix           {k[1]}")
                    elif k[0] in DEFAULTS:
                        out.append(DEFAULTS[k[0]])
                    else:
                        raise ValueError(f"deck {n!r} leaves out {k[0]}, which has no known default")
                else:
                    out.append(want)
                current[k] = want
            for k in redefined:
                want = keyed[n].get(k)
                if want is not None and want != current[k]:
                    out.append(want)
                    current[k] = want
            out.append(f"run             {segment_steps}")
            sequence.append(n)
    return "\n".join(out) + "\n", sequence


def run_alternating(directory: Path, decks: dict[str, str], data: Path, *, segment_steps: int, rounds: int,
                    warmup_rounds: int = 1) -> dict[str, list[Timing]]:
    """Run :func:`alternating_deck` in one ``lmp`` process; the timings of each deck, one
    per round, the first warmup_rounds left out (caches, first neighbour lists)."""
    text, sequence = alternating_deck(decks, segment_steps, rounds + warmup_rounds)
    directory.mkdir(parents=True, exist_ok=True)
    link_data(directory, data)
    (directory / DECK_NAME).write_text(text)
    run_timed(directory)
    timings = parse_timings((directory / LOG_NAME).read_text(errors="replace"))
    if len(timings) != len(sequence):
        raise RuntimeError(f"{directory}: {len(timings)} runs in the log, {len(sequence)} in the input")
    out: dict[str, list[Timing]] = {n: [] for n in decks}
    skip = warmup_rounds * len(decks)
    for name, t in list(zip(sequence, timings, strict=True))[skip:]:
        out[name].append(t)
    return out
