"""The plan of the accuracy-cost study (``selfprop accuracy``): the integrators, the time
steps dt = t_c/k, the collisions' damping rates and the steady states it measures, and
their lengths (workflows/studies/accuracy.py has the study)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

INTEGRATORS = ("verlet", "gear3")


@dataclass(frozen=True)
class StatePoint:
    """One steady state of the study (the paper's parameters)."""

    name: str
    L: float
    C: float
    a: float
    gamma: float
    #: a vortex: <|M|> is its order parameter and enters the dt rule; in the disordered
    #: phase <|M|> only measures fluctuations (~10 % noise here) and is reported alone
    ordered: bool = False


@dataclass(frozen=True)
class StudyConfig:
    k_values: tuple[int, ...] = (5, 10, 20, 50, 100, 200)
    integrators: tuple[str, ...] = INTEGRATORS
    collision_gammas: tuple[float, ...] = (1.0, 5.0, 11.0)
    n_phases: int = 64
    state_points: tuple[StatePoint, ...] = (
        StatePoint("gas", 15.0, 0.45, 5.0, 2.0),
        StatePoint("vortex", 15.0, 0.45, 5.0, 10.0, ordered=True),
    )
    t_equil: float = 10.0
    #: the long runs start the energy-balance and timing continuations and give absolute
    #: levels (states.csv); the biases come from the paired runs
    t_measure: float = 10.0
    Y: float = 1.0e5
    R: float = 0.5
    seed: int = 7
    tolerance: float = 0.01
    #: length of the every-step-sampled continuation that measures the energy balance
    t_balance: float = 5.0
    #: its thermo rows per undamped contact time
    balance_rows_per_tc: float = 2.0
    #: the timed continuation of each long run, and its interleaved repeats
    cost_steps: int = 20_000
    cost_repeats: int = 5
    #: paired runs (:func:`run_paired`): each seed's state point equilibrated once at
    #: k = paired_k_equil (t_equil, then paired_t_start more), then continued from that
    #: restart at every k; the window [paired_t_skip, + paired_t_window] of each
    #: continuation starts after the relaxation from k_equil's steady state to k's
    #: (E relaxes in ~0.4 time units here). Paired runs come apart within ~1.5 time units
    #: (:func:`paired_divergence`), so the window's length, not the pairing, sets the error
    #: (docs/accuracy.md): 32 units x 12 seeds put the gas E below 0.3 %
    paired_seeds: tuple[int, ...] = tuple(range(1, 13))
    paired_k_equil: int = 20
    paired_t_start: float = 1.0
    paired_t_skip: float = 1.5
    paired_t_window: float = 32.0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


FULL = StudyConfig()
#: a smoke test of the machinery (used by the tests): too short for conclusions
QUICK = replace(FULL, k_values=(5, 20, 100), collision_gammas=(1.0, 11.0), n_phases=16,
                t_equil=1.0, t_measure=2.0, t_balance=0.5, cost_steps=5_000, cost_repeats=3,
                paired_seeds=(1, 2, 3), paired_t_start=0.2, paired_t_skip=0.2, paired_t_window=0.5)


