"""
A plant's state as a robot's joints: ``sensor_msgs/JointState`` in, the command out, no ROS.

An external plant (a robot, a simulator, the project's own ``plant`` node) speaks
ros2_control's topic interface: its state as ``JointState`` (``name``, ``position``,
``velocity`` per joint, in any order, other joints beside), its input as
``Float64MultiArray`` ``data``, one value per column of ``B``.  :class:`JointMap` turns the
one into a state vector by joint name and ``u`` into the other, refusing what cannot be
trusted with a stable reason (:data:`REFUSAL_REASONS`) that the caller counts.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Dict, Optional, Sequence, Tuple

import numpy as np

from .plants import Joint, Plant

#: A joint of the plant is not in the message.
MISSING_JOINT = 'missing_joint'
#: A value of the plant's joints is NaN or infinite.
NON_FINITE = 'non_finite'
#: ``position`` (or a non-empty ``velocity``) is not as long as ``name``, or ``velocity`` is
#: empty though a joint of the plant has one.
WRONG_LENGTH = 'wrong_length'
#: A joint of the plant is named twice in the message.
REPEATED_JOINT = 'repeated_joint'
#: The message could not be read at all (not a JointState).
MALFORMED = 'malformed'
#: Every reason a joint state is refused for.
REFUSAL_REASONS = (MISSING_JOINT, NON_FINITE, WRONG_LENGTH, REPEATED_JOINT, MALFORMED)


class JointStateRefused(ValueError):
    """A joint state that is not used: :attr:`reason` is one of :data:`REFUSAL_REASONS`."""

    def __init__(self, reason: str, detail: str = '') -> None:
        super().__init__(f'{reason}{": " + detail if detail else ""}')
        self.reason = reason


@dataclass(frozen=True, eq=False)
class JointMap:
    """
    The plant's joints and its input, for the messages of an external plant.

    Parameters
    ----------
    joints : tuple of Joint
        The plant's joints (:attr:`~mas_sync_ros.core.plants.Plant.joints`).
    n : int
        State dimension.
    m : int
        Input dimension (columns of ``B``): the length of a command.
    saturation : float, optional
        Largest ``|u_j|`` a command may carry; larger values are clipped to it.  None: no
        limit (the default).

    """

    joints: Tuple[Joint, ...]
    n: int
    m: int
    saturation: Optional[float] = None

    @staticmethod
    def for_plant(plant: Plant, saturation: Optional[float] = None) -> 'JointMap':
        """Return the map of ``plant``'s joints (``saturation``: see the class)."""
        if saturation is not None and not (math.isfinite(saturation) and saturation > 0):
            raise ValueError(f'saturation must be a positive finite number, got {saturation}')
        return JointMap(tuple(plant.joints), plant.n, plant.m, saturation)

    @staticmethod
    def for_leader(plant: Plant) -> 'JointMap':
        """Return the map of the leader's plant: ``plant``'s joints, and no input (m = 0)."""
        return JointMap(tuple(plant.joints), plant.n, 0)

    @property
    def names(self) -> Tuple[str, ...]:
        """Joint names, in the plant's order."""
        return tuple(j.name for j in self.joints)

    @property
    def has_velocity(self) -> bool:
        """Whether some joint has a velocity state."""
        return any(j.velocity is not None for j in self.joints)

    def decode(self, names: Sequence[str], position: Sequence[float],
               velocity: Sequence[float]) -> np.ndarray:
        """
        Return the state vector ``(n,)`` of a joint state, taking the plant's joints by name.

        Joints may come in any order; joints the plant does not have are ignored.  Raises
        :class:`JointStateRefused` for a joint missing or named twice, lengths that do not
        match ``name``, or a non-finite value of one of the plant's joints.
        """
        n_names = len(names)
        if len(position) != n_names or len(velocity) not in (0, n_names):
            raise JointStateRefused(WRONG_LENGTH, f'{n_names} names, {len(position)} '
                                                  f'positions, {len(velocity)} velocities')
        where: Dict[str, int] = {}
        wanted = set(self.names)
        for i, name in enumerate(names):
            if name in wanted:
                if name in where:
                    raise JointStateRefused(REPEATED_JOINT, name)
                where[name] = i
        x = np.empty(self.n)
        for joint in self.joints:
            i = where.get(joint.name)
            if i is None:
                raise JointStateRefused(MISSING_JOINT, joint.name)
            x[joint.position] = position[i]
            if joint.velocity is not None:
                if not velocity:
                    raise JointStateRefused(WRONG_LENGTH, f'no velocity for {joint.name}')
                x[joint.velocity] = velocity[i]
        if not np.isfinite(x).all():
            raise JointStateRefused(NON_FINITE)
        return x

    def encode(self, x: np.ndarray) -> Tuple[Tuple[str, ...], list, list]:
        """Return ``(name, position, velocity)`` of state ``x (n,)``, the plant's side."""
        x = np.asarray(x, dtype=float)
        position = [float(x[j.position]) for j in self.joints]
        velocity = ([float(x[j.velocity]) if j.velocity is not None else 0.0
                     for j in self.joints] if self.has_velocity else [])
        return self.names, position, velocity

    def command(self, u: Optional[np.ndarray]) -> Tuple[list, bool]:
        """
        Return the command of input ``u (m,)`` and whether it was changed.

        None (no input: a silent plant's safe hold) and a ``u`` with a non-finite value give
        zeros; values beyond :attr:`saturation` are clipped to it.  A command never carries
        a non-finite or over-limit value.
        """
        if u is None:
            return [0.0] * self.m, False
        u = np.asarray(u, dtype=float).reshape(self.m)
        if not np.isfinite(u).all():
            return [0.0] * self.m, True
        if self.saturation is not None:
            clipped = np.clip(u, -self.saturation, self.saturation)
            return [float(v) for v in clipped], bool(np.any(clipped != u))
        return [float(v) for v in u], False

    def read_command(self, data: Sequence[float]) -> np.ndarray:
        """
        Return ``u (m,)`` of a command's ``data`` (the plant's side).

        Raises :class:`JointStateRefused` (``wrong_length``, ``non_finite``) for one that
        cannot be applied.
        """
        if len(data) != self.m:
            raise JointStateRefused(WRONG_LENGTH, f'{len(data)} values, need {self.m}')
        u = np.array(data, dtype=float)
        if not np.isfinite(u).all():
            raise JointStateRefused(NON_FINITE)
        return u
