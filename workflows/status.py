"""``selfprop status SWEEP_DIR``: where each chain of a sweep stands, from its files alone
(while the sweep runs, after it ended, or after it was killed).

A chain is *running* while its lock is held (selfprop.rundir.lock_held), *failed* when a
step left FAILED, *done* when every step has its summary, *reused* when the last sweep
that reached it ran none of its steps (it found them all done), *pending* when no step
has finished and *incomplete* when some have (a sweep killed between steps). The steps
of a chain come from the sweep's plan (sweep-plan.json, written as a sweep starts), or,
for a sweep directory from before plans, from the step directories found.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from selfprop.errors import SceneError
from selfprop.layout import FAILED, SUMMARY
from selfprop.rundir import lock_held
from selfprop.workflows.chain import CHAIN_RECORD
from selfprop.workflows.executor import PLAN

STATES = ("done", "reused", "running", "failed", "incomplete", "pending")


@dataclass
class ChainStatus:
    chain: str
    point: dict[str, Any]
    state: str
    steps: int
    done: int
    reused: int = 0
    failure: str | None = None
    failed_dir: str | None = None
    #: False for a chain the sweep's plan does not list (left by an earlier spec or code version)
    planned: bool = True
    #: steps whose summary.json is there but is no JSON object (cut short, overwritten): not done
    corrupt: list[str] = field(default_factory=list)
    #: the chain's folder under chains/ (its label and its identity, workflows/chain.py)
    folder: str = ""

    def line(self) -> str:
        point = ", ".join(f"{k} = {v}" for k, v in self.point.items()) or "-"
        text = f"{self.state:<10} {self.folder or self.chain}  {point}: {self.done}/{self.steps} steps"
        if self.reused:
            text += f" ({self.reused} reused)"
        if self.failure:
            first = self.failure.strip().splitlines()[0] if self.failure.strip() else "failed"
            text += f"; step {Path(self.failed_dir).name if self.failed_dir else '?'}: {first}"
        if self.corrupt:
            text += (f"; {SUMMARY} of step {self.corrupt[0]} is corrupt (no JSON object)"
                     + (f", and of {len(self.corrupt) - 1} more" if len(self.corrupt) > 1 else "")
                     + ": not counted as done")
        if not self.planned:
            text += " [not in the last sweep's plan]"
        return text


@dataclass
class SweepStatus:
    root: Path
    chains: list[ChainStatus] = field(default_factory=list)
    running: bool = False

    def counts(self) -> dict[str, int]:
        return {s: sum(c.state == s for c in self.chains) for s in STATES}

    def total_line(self) -> str:
        counts = ", ".join(f"{n} {s}" for s, n in self.counts().items() if n)
        steps = sum(c.done for c in self.chains), sum(c.steps for c in self.chains)
        sweep = "the sweep is running" if self.running else "no sweep is running"
        stale = sum(not c.planned for c in self.chains)
        extra = f"; {stale} not in the last sweep's plan (an earlier sweep file or code version)" if stale else ""
        return (f"total: {len(self.chains)} chain{'s' if len(self.chains) != 1 else ''} ({counts or 'none'}), "
                f"{steps[0]}/{steps[1]} steps done{extra}; {sweep}")


def _json(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def sweep_status(root: str | Path) -> SweepStatus:
    """The status of every chain of the sweep in ``root``; a SceneError for a directory
    that holds no sweep."""
    d = Path(root)
    plan = _json(d / PLAN)
    chains_dir = d / "chains"
    if not d.is_dir() or (plan is None and not chains_dir.is_dir() and not (d / "sweep.json").exists()):
        raise SceneError("SWEEP_DIR", str(d), "holds no sweep (no sweep-plan.json, sweep.json or chains/)",
                         "give the -o directory of a selfprop sweep")
    planned: dict[str, dict[str, Any]] = {}  # by folder
    listed = (plan or {}).get("chains")
    # a plan of another shape (edited, written by something else) lists nothing
    for c in listed if isinstance(listed, list) else []:
        if isinstance(c, dict) and isinstance(c.get("chain"), str):
            # a plan from before readable folders names the folder by the identity alone
            folder = c.get("folder")
            planned[folder if isinstance(folder, str) else c["chain"]] = c
    found = sorted(p.name for p in chains_dir.iterdir() if p.is_dir()) if chains_dir.is_dir() else []
    out = SweepStatus(d, running=lock_held(d))
    for folder in [*planned, *(f for f in found if f not in planned)]:
        status = chain_status(chains_dir / folder, planned.get(folder))
        status.planned = plan is None or folder in planned
        out.chains.append(status)
    return out


def chain_status(directory: Path, planned: dict[str, Any] | None) -> ChainStatus:
    record = _json(directory / CHAIN_RECORD)
    steps = (planned or record or {}).get("steps")
    if not isinstance(steps, list) or not all(isinstance(x, str) for x in steps):
        steps = sorted(p.name for p in directory.iterdir() if p.is_dir()) if directory.is_dir() else []
    point = (planned or record or {}).get("point") or {}
    same = record is not None and record.get("steps") == steps
    # steps a settled leg left out (workflows/sweep.py settled) are not owed
    skipped_list = record.get("skipped") if same and record is not None else None
    skipped = {x for x in skipped_list if isinstance(x, str)} if isinstance(skipped_list, list) else set()
    owed = [s for s in steps if s not in skipped]
    # a step is done when its summary can be read, not when a file of that name exists
    summaries = {s: _json(directory / s / SUMMARY) is not None for s in owed}
    corrupt = [s for s in owed if not summaries[s] and (directory / s / SUMMARY).exists()]
    done = sum(summaries.values())
    failed = [s for s in owed if (directory / s / FAILED).is_file() and not summaries[s]]
    # the identity is the record's (the plan's, chain.json's); a folder of neither is named alone
    cid = (planned or record or {}).get("chain")
    status = ChainStatus(cid if isinstance(cid, str) else directory.name, point if isinstance(point, dict) else {},
                         "pending", len(owed), done, corrupt=corrupt, folder=directory.name)
    if lock_held(directory):
        status.state = "running"
    elif failed:
        status.state = "failed"
        status.failed_dir = str(directory / failed[0])
        try:
            status.failure = (directory / failed[0] / FAILED).read_text(errors="replace")
        except OSError:
            status.failure = "FAILED"
    elif owed and done == len(owed):
        # the record of the last sweep that ran the chain says how many steps it found done
        if same and record is not None and isinstance(record.get("reused"), int):
            status.reused = int(record["reused"])
        status.state = "reused" if status.reused == len(owed) else "done"
    elif same and record is not None and record.get("failure"):
        # a chain that failed before any step ran (another process held it, say)
        status.state = "failed"
        status.failure, status.failed_dir = str(record["failure"]), record.get("failed_dir")
    elif done:
        status.state = "incomplete"
    return status
