"""
What a simulation produces: the recorded trajectories and reachability times of one run.

:class:`SimulationResult` is what :func:`~mas_sync_ros.core.simulate.simulate` returns in
every mode; the recorder and the reachability sums collect it tick by tick (or record time
by record time) inside the simulators.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional

import numpy as np

from .gains import GainDesign
from .links import LinkSchedule
from .reachability import TIME_TOLERANCE_S
from .scenario import Scenario

ProgressCallback = Callable[[float, float], None]
#: A run whose tracking error exceeds this norm is stopped and reported as diverged
#: (well below float64's 1.8e308, so the trace stays finite).
DIVERGENCE_LIMIT = 1e100
#: How often the progress callback is called, as a fraction of the horizon.
PROGRESS_FRACTION = 0.1


@dataclass(eq=False)
class SimulationResult:
    """Recorded trajectories of one run (record times ``t``; agents 1..N in index 0..N-1)."""

    scenario: Scenario
    seed: int
    mode: str
    schedule: LinkSchedule
    design: GainDesign
    gain_cap: Optional[np.ndarray]
    t: np.ndarray
    x0: np.ndarray
    e: np.ndarray
    gain: np.ndarray
    believed: np.ndarray
    true: np.ndarray
    final_gamma: np.ndarray
    true_reachable_time: np.ndarray
    believed_reachable_time: np.ndarray
    false_reachable_time: np.ndarray
    false_unreachable_time: np.ndarray
    unreachable_time_integral: float
    wall_time_s: float
    zoh_critical_gain: Optional[float] = None
    extra: Dict[str, object] = field(default_factory=dict)

    @property
    def error_norm(self) -> np.ndarray:
        """``|x_i - x0|`` at each record time, shape (R, N)."""
        return np.linalg.norm(self.e, axis=2)


class Recorder:
    """Collects samples at record times."""

    def __init__(self) -> None:
        self.t: List[float] = []
        self.x0: List[np.ndarray] = []
        self.e: List[np.ndarray] = []
        self.gain: List[np.ndarray] = []
        self.believed: List[np.ndarray] = []
        self.true: List[np.ndarray] = []

    def add(self, t: float, x0: np.ndarray, e: np.ndarray, gain: np.ndarray,
            believed: np.ndarray, true: np.ndarray) -> None:
        """Record time ``t`` [s]: leader state, errors (N, n), gains, believed, true (N,)."""
        self.t.append(t)
        self.x0.append(np.array(x0, dtype=float))
        self.e.append(np.array(e, dtype=float))
        self.gain.append(np.array(gain, dtype=float))
        self.believed.append(np.array(believed, dtype=bool))
        self.true.append(np.array(true, dtype=bool))

    def arrays(self) -> Dict[str, np.ndarray]:
        """Return the records as the :class:`SimulationResult` arrays ``t`` .. ``true``."""
        return {'t': np.array(self.t), 'x0': np.array(self.x0), 'e': np.array(self.e),
                'gain': np.array(self.gain), 'believed': np.array(self.believed),
                'true': np.array(self.true)}


class ReachabilityTimes:
    """Per-tick sums of true, believed, falsely and missed reachability (sampled modes)."""

    def __init__(self, n_agents: int) -> None:
        self.n_agents = n_agents
        self.true = np.zeros(n_agents)
        self.believed = np.zeros(n_agents)
        self.false_pos = np.zeros(n_agents)
        self.false_neg = np.zeros(n_agents)
        self.unreachable = 0.0

    def add(self, true_l: np.ndarray, ell: np.ndarray) -> None:
        """Count one tick of centralized (``true_l``) and announced (``ell``) reachability."""
        self.true += true_l
        self.believed += ell
        self.false_pos += ell & ~true_l
        self.false_neg += ~ell & true_l
        self.unreachable += self.n_agents - int(true_l.sum())

    def result_fields(self, h: float) -> Dict[str, object]:
        """Return the :class:`SimulationResult` fields, in seconds for a tick of ``h`` [s]."""
        return {'true_reachable_time': self.true * h,
                'believed_reachable_time': self.believed * h,
                'false_reachable_time': self.false_pos * h,
                'false_unreachable_time': self.false_neg * h,
                'unreachable_time_integral': self.unreachable * h}


class Progress:
    """
    The progress callback of a simulation, called about every tenth of the horizon.

    Parameters
    ----------
    callback : callable or None
        Called as ``callback(t [s], horizon [s])``; None: no progress reported.
    horizon : float
        The run's horizon, [s].

    """

    def __init__(self, callback: Optional[ProgressCallback], horizon: float) -> None:
        self.callback, self.horizon = callback, horizon
        self.next = PROGRESS_FRACTION * horizon

    def reached(self, t: float) -> None:
        """Report ``t`` [s] if the next tenth of the horizon is reached."""
        if self.callback is not None and t >= self.next - TIME_TOLERANCE_S:
            self.callback(t, self.horizon)
            while self.next <= t + TIME_TOLERANCE_S:
                self.next += PROGRESS_FRACTION * self.horizon
