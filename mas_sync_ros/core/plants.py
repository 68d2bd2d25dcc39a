"""
Agent plants ``x' = A x + f(x) + B u``: the class and the paper's two examples.

Every function here is vectorized over agents: a state array has shape ``(M, n)`` for ``M``
agents of state dimension ``n``; a single state ``(n,)`` is accepted too.

Besides ``f`` a plant offers ``f_diff(x0, e) = f(x0 + e) - f(x0)``, the nonlinearity of the
tracking-error dynamics.  The leader's state is unbounded, so subtracting two evaluations of
``f`` at huge arguments would bury a small error under rounding; the built-in plants
implement ``f_diff`` with trigonometric identities that are exact to rounding in ``e``.
User-defined plants are built from a scenario's ``plant`` entry by core/userplants.py.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Dict, Mapping, Optional, Sequence, Tuple

import numpy as np

from .errors import ScenarioError

StateFunction = Callable[[np.ndarray], np.ndarray]
DiffFunction = Callable[[np.ndarray, np.ndarray], np.ndarray]


#: Character a state label may not contain: ROS tools read it as a name separator
#: (PlotJuggler splits a series at every ``/`` of a JointState name into a tree).
LABEL_SEPARATOR = '/'


def check_state_labels(labels: Sequence[object]) -> None:
    """
    Check state labels: non-empty strings, distinct, without :data:`LABEL_SEPARATOR`.

    The labels name the state values of every sample message (``sensor_msgs/JointState``
    ``name``), ``summary.json``'s ``state_labels`` and the report's plots.

    Raises
    ------
    ScenarioError
        Naming the first offending label.

    """
    seen = set()
    for k, label in enumerate(labels):
        if not isinstance(label, str) or not label.strip():
            raise ScenarioError(f'plant.state_labels[{k}]: must be a non-empty string, '
                                f'got {label!r}')
        if LABEL_SEPARATOR in label:
            raise ScenarioError(
                f'plant.state_labels[{k}]: {label!r} contains {LABEL_SEPARATOR!r}, which ROS '
                "tools read as a name separator; write the unit with underscores ('v_m_s')")
        if label in seen:
            raise ScenarioError(f'plant.state_labels[{k}]: {label!r} is given twice')
        seen.add(label)


@dataclass(frozen=True)
class Joint:
    """
    One joint of a plant: a name and the states that are its position and velocity.

    Parameters
    ----------
    name : str
        The joint's name in ``sensor_msgs/JointState`` ``name``.
    position : int
        Index of the state that is the joint's position (``position[i]`` of the message).
    velocity : int, optional
        Index of the state that is its velocity (``velocity[i]``); None: position only.

    """

    name: str
    position: int
    velocity: Optional[int] = None


def check_joints(joints: Sequence[Joint], labels: Sequence[str]) -> None:
    """
    Check that ``joints`` name every state exactly once, with distinct joint names.

    Raises
    ------
    ScenarioError
        Naming the first offending joint or state.

    """
    n = len(labels)
    if not joints:
        raise ScenarioError('plant.joints: needs at least one joint')
    names = set()
    covered: Dict[int, str] = {}
    for j, joint in enumerate(joints):
        if not isinstance(joint.name, str) or not joint.name.strip() or \
                LABEL_SEPARATOR in joint.name:
            raise ScenarioError(f'plant.joints[{j}].name: must be a non-empty string without '
                                f'{LABEL_SEPARATOR!r}, got {joint.name!r}')
        if joint.name in names:
            raise ScenarioError(f'plant.joints[{j}].name: {joint.name!r} is given twice')
        names.add(joint.name)
        for what, index in (('position', joint.position), ('velocity', joint.velocity)):
            if index is None and what == 'velocity':
                continue
            if not isinstance(index, int) or not 0 <= index < n:
                raise ScenarioError(f'plant.joints[{j}].{what}: not a state of the plant')
            if index in covered:
                raise ScenarioError(f'plant.joints[{j}].{what}: state {labels[index]!r} is '
                                    f'already the {covered[index]}')
            covered[index] = f'{what} of joint {joint.name!r}'
    left = [labels[k] for k in range(n) if k not in covered]
    if left:
        raise ScenarioError(f"plant.joints: states {left} are no joint's position or "
                            'velocity')


def joints_from_spec(spec: object, labels: Sequence[str]) -> Tuple[Joint, ...]:
    """
    Build a user plant's joints from its scenario entry ``joints``.

    A list of ``{name, position, velocity?}`` mappings, ``position`` and ``velocity`` being
    state labels (see :func:`check_joints`).
    """
    if not isinstance(spec, (list, tuple)):
        raise ScenarioError('plant.joints: must be a list of {name, position, velocity}')
    index = {label: k for k, label in enumerate(labels)}
    joints = []
    for j, entry in enumerate(spec):
        if not isinstance(entry, Mapping) or 'name' not in entry or 'position' not in entry:
            raise ScenarioError(f'plant.joints[{j}]: must be a mapping with name and '
                                'position (and velocity, optional)')
        unknown = set(entry) - {'name', 'position', 'velocity'}
        if unknown:
            raise ScenarioError(f'plant.joints[{j}]: unknown keys {sorted(unknown)}')
        found = []
        for what in ('position', 'velocity'):
            label = entry.get(what)
            if label is None:
                found.append(None)
                continue
            if label not in index:
                raise ScenarioError(f'plant.joints[{j}].{what}: {label!r} is not a state '
                                    f'label ({list(labels)})')
            found.append(index[label])
        joints.append(Joint(str(entry['name']), found[0], found[1]))
    check_joints(joints, labels)
    return tuple(joints)


@dataclass(frozen=True, eq=False)
class Plant:
    """
    A nonlinear agent model ``x' = A x + f(x) + B u``.

    Parameters
    ----------
    name : str
        Identifier (used in scenario files and reports).
    A : ndarray, shape (n, n)
        System matrix.
    B : ndarray, shape (n, m)
        Input matrix.
    f : callable
        ``f(x)`` for ``x`` of shape ``(M, n)``, returning ``(M, n)``.
    state_labels : tuple of str
        One label per state, with its unit after an underscore, e.g. ``'ddelta_rad_s'``
        (rad/s); distinct, and without ``/`` (see :func:`check_state_labels`).
    f_diff : callable, optional
        ``f_diff(x0, e) = f(x0 + e) - f(x0)`` computed without cancellation; by default the
        plain difference.
    lipschitz : float, optional
        A global Lipschitz constant ``rho`` of ``f`` (Assumption 2), if one exists.
    description : str
        Free text.
    joints : tuple of Joint, optional
        Which states are which joint's position and velocity, as a robot's
        ``sensor_msgs/JointState`` names them (:mod:`~mas_sync_ros.core.joints`); by
        default one joint per state, named by its label, position only.

    """

    name: str
    A: np.ndarray
    B: np.ndarray
    f: StateFunction
    state_labels: Tuple[str, ...]
    f_diff: Optional[DiffFunction] = None
    lipschitz: Optional[float] = None
    description: str = ''
    params: Mapping[str, float] = field(default_factory=dict)
    joints: Optional[Tuple['Joint', ...]] = None

    def __post_init__(self) -> None:
        A = np.array(self.A, dtype=float)
        B = np.array(self.B, dtype=float)
        if B.ndim == 1:
            B = B.reshape(-1, 1)
        if A.ndim != 2 or A.shape[0] != A.shape[1]:
            raise ScenarioError(f'plant.A: must be a square matrix, got shape {A.shape}')
        if B.ndim != 2 or B.shape[0] != A.shape[0]:
            raise ScenarioError(
                f'plant.B: must have {A.shape[0]} rows (the state dimension), got shape {B.shape}')
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
            raise ScenarioError('plant.A / plant.B: entries must be finite numbers')
        if len(self.state_labels) != A.shape[0]:
            raise ScenarioError(
                f'plant.state_labels: need {A.shape[0]} labels, got {len(self.state_labels)}')
        check_state_labels(self.state_labels)
        A.setflags(write=False)
        B.setflags(write=False)
        object.__setattr__(self, 'A', A)
        object.__setattr__(self, 'B', B)
        object.__setattr__(self, 'state_labels', tuple(self.state_labels))
        joints = (tuple(Joint(label, k) for k, label in enumerate(self.state_labels))
                  if self.joints is None else tuple(self.joints))
        check_joints(joints, self.state_labels)
        object.__setattr__(self, 'joints', joints)

    @property
    def n(self) -> int:
        """State dimension."""
        return self.A.shape[0]

    @property
    def m(self) -> int:
        """Input dimension."""
        return self.B.shape[1]

    def nonlinearity(self, x: np.ndarray) -> np.ndarray:
        """Evaluate ``f`` on states of shape ``(M, n)`` or ``(n,)``."""
        x = np.asarray(x, dtype=float)
        if x.ndim == 2:
            out = self.f(x)
            if isinstance(out, np.ndarray) and out.shape == x.shape and out.dtype == float:
                return out  # the common case, called four times per RK4 step
            return np.asarray(out, dtype=float).reshape(x.shape)
        out = np.asarray(self.f(np.atleast_2d(x)), dtype=float)
        return out.reshape(x.shape)

    def nonlinearity_diff(self, x0: np.ndarray, e: np.ndarray) -> np.ndarray:
        """Return ``f(x0 + e) - f(x0)`` for a leader state ``x0 (n,)`` and errors ``e (M, n)``."""
        e = np.asarray(e, dtype=float)
        if self.f_diff is not None:
            return np.asarray(self.f_diff(np.asarray(x0, dtype=float), np.atleast_2d(e)),
                              dtype=float).reshape(e.shape)
        return self.nonlinearity(x0 + e) - self.nonlinearity(x0)

    def rhs(self, x: np.ndarray, u: Optional[np.ndarray] = None) -> np.ndarray:
        """Right-hand side ``A x + f(x) + B u`` (``u`` of shape ``(M, m)`` or None)."""
        x = np.asarray(x, dtype=float)
        dx = x @ self.A.T + self.nonlinearity(x)
        if u is not None:
            dx = dx + np.asarray(u, dtype=float) @ self.B.T
        return dx

    def error_rhs(self, x0: np.ndarray, e: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Tracking-error dynamics ``e' = A e + f(x0 + e) - f(x0) + B u``."""
        return e @ self.A.T + self.nonlinearity_diff(x0, e) + u @ self.B.T


def _sin_diff(a: np.ndarray, d: np.ndarray) -> np.ndarray:
    """``sin(a + d) - sin(a)`` without cancellation."""
    return 2.0 * np.cos(a + 0.5 * d) * np.sin(0.5 * d)


def _cos_diff(a: np.ndarray, d: np.ndarray) -> np.ndarray:
    """``cos(a + d) - cos(a)`` without cancellation."""
    return -2.0 * np.sin(a + 0.5 * d) * np.sin(0.5 * d)


# --- Sec. 6.1: one-link manipulator with an elastic shaft --------------------------------

MANIPULATOR_A = ((0.0, 0.0, 1.0, 0.0),
                 (0.0, 0.0, 0.0, 1.0),
                 (-1.13, 1.33, -0.10, 0.0),
                 (3.33, -5.0, 0.0, 0.28))
MANIPULATOR_B = ((0.0, 0.0), (1.0, 0.0), (0.0, 0.0), (0.0, 1.0))
#: Constant external torque in f (the term that makes the reference unbounded), [rad/s^2].
MANIPULATOR_TORQUE = 0.2
#: Amplitude of the cosine term of f, [rad/s^2].
MANIPULATOR_COS_GAIN = 0.5


def manipulator() -> Plant:
    """
    Return the one-link manipulator of Sec. 6.1.

    ``f(x) = [0, 0, 1/5, cos(x_2 / 2) / 2]``; its Lipschitz constant is 1/4.
    """
    def f(x: np.ndarray) -> np.ndarray:
        out = np.zeros(x.shape)
        out[:, 2] = MANIPULATOR_TORQUE
        out[:, 3] = MANIPULATOR_COS_GAIN * np.cos(0.5 * x[:, 1])
        return out

    def f_diff(x0: np.ndarray, e: np.ndarray) -> np.ndarray:
        out = np.zeros(e.shape)
        out[:, 3] = MANIPULATOR_COS_GAIN * _cos_diff(0.5 * x0[1], 0.5 * e[:, 1])
        return out

    return Plant(
        name='manipulator', A=np.array(MANIPULATOR_A), B=np.array(MANIPULATOR_B), f=f,
        f_diff=f_diff, lipschitz=0.5 * MANIPULATOR_COS_GAIN,  # |d/dq2 cos(q2/2)/2| <= 1/4
        state_labels=('q1_rad', 'q2_rad', 'dq1_rad_s', 'dq2_rad_s'),
        joints=(Joint('q1', 0, 2), Joint('q2', 1, 3)),
        description='one-link manipulator with elastic shaft (paper Sec. 6.1)')


# --- Sec. 6.2: Fieldbus multi-motor system ------------------------------------------------

#: The paper's motor parameters (Sec. 6.2).  D = 4 M.
MOTOR_PARAMS = {'P_W': 0.815, 'M': 0.0147, 'D': 4 * 0.0147, 'varrho': 6.6,
                'eta1': 2.0, 'eta2': 2.7, 'eta3': 1.7}
#: 'equation': A[1, 1] = -D/M, as in the motor's differential equation (the default, see
#: docs/claims.md for why); 'printed': A[1, 1] = +D/M, as in the paper's printed A.
MOTOR_DAMPING_CONVENTIONS = ('equation', 'printed')


def motor(damping: str = 'equation', **overrides: float) -> Plant:
    """
    Return the Fieldbus motor of Sec. 6.2, ``x = (delta, d delta/dt, E_q)``.

    Parameters
    ----------
    damping : {'equation', 'printed'}
        Sign of the damping entry ``A[1, 1]``: ``-D/M`` as in the model's equation
        ``M delta'' = P_W - D delta' - eta1 E_q sin(delta)`` (default) or ``+D/M`` as in the
        printed matrix, which adds an unstable mode ``e^{(D/M) t} = e^{4 t}``.
    **overrides : float
        Replace any of ``MOTOR_PARAMS``.

    """
    if damping not in MOTOR_DAMPING_CONVENTIONS:
        raise ScenarioError(
            f'plant.params.damping: {damping!r} is not one of {MOTOR_DAMPING_CONVENTIONS}')
    unknown = set(overrides) - set(MOTOR_PARAMS)
    if unknown:
        raise ScenarioError(f'plant.params: unknown motor parameter(s) {sorted(unknown)}; '
                            f'known: {sorted(MOTOR_PARAMS)}')
    p = {**MOTOR_PARAMS, **{k: float(v) for k, v in overrides.items()}}
    if p['M'] <= 0 or p['varrho'] <= 0:
        raise ScenarioError('plant.params: M and varrho must be positive')
    sign = -1.0 if damping == 'equation' else 1.0
    M, vr, e1, e2, e3 = p['M'], p['varrho'], p['eta1'], p['eta2'], p['eta3']
    A = np.array([[0.0, 1.0, 0.0],
                  [0.0, sign * p['D'] / M, e1 / M],
                  [0.0, 0.0, -e2 / vr]])
    B = np.array([[0.0], [0.0], [1.0 / vr]])

    def f(x: np.ndarray) -> np.ndarray:
        out = np.zeros(x.shape)
        out[:, 1] = p['P_W'] / M - e1 / M * x[:, 2] - e1 / M * x[:, 2] * np.sin(x[:, 0])
        out[:, 2] = e3 / vr * np.cos(x[:, 0])
        return out

    def f_diff(x0: np.ndarray, e: np.ndarray) -> np.ndarray:
        out = np.zeros(e.shape)
        # x3 sin x1 evaluated at (x0 + e) minus at x0, split so no large term cancels.
        d_prod = (e[:, 2] * np.sin(x0[0] + e[:, 0])
                  + x0[2] * _sin_diff(x0[0], e[:, 0]))
        out[:, 1] = -e1 / M * e[:, 2] - e1 / M * d_prod
        out[:, 2] = e3 / vr * _cos_diff(x0[0], e[:, 0])
        return out

    return Plant(
        name='motor', A=A, B=B, f=f, f_diff=f_diff, lipschitz=None, params=p,
        state_labels=('delta_rad', 'ddelta_rad_s', 'E_q_pu'),
        description=f'Fieldbus synchronous motor (paper Sec. 6.2), damping={damping}')


BUILTIN_PLANTS: Dict[str, Callable[..., Plant]] = {'manipulator': manipulator, 'motor': motor}
