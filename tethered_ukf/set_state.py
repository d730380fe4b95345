r"""
The ``~/set_state`` convention: a tether state and attitude as named values.

An ament_python package cannot build a custom ``.srv``, so ``estimator_node``'s
``~/set_state`` is a standard ``rcl_interfaces/srv/SetParameters`` service whose
"parameters" are the state, not node parameters::

    ros2 service call /estimator_node/set_state rcl_interfaces/srv/SetParameters \
      "{parameters: [{name: q1_deg, value: {type: 3, double_value: 1.5}},
                     {name: q2_deg, value: {type: 3, double_value: -0.5}},
                     {name: q3_m, value: {type: 3, double_value: 10.0}},
                     {name: yaw_deg, value: {type: 3, double_value: 30.0}}]}"

Names: ``q1_deg``, ``q2_deg``, ``q3_m`` (required) and the attitude as ``roll_deg``,
``pitch_deg``, ``yaw_deg`` (the package's angles, ``R = Rx(roll) Ry(pitch) Rz(yaw)``,
paper eqs. 54-56, as the estimates' Euler angles; missing ones are 0) or as
``quaternion_wxyz`` (four doubles, body to ENU), not both. The response has one result per
value: all successful, or all refused with the same reason and nothing changed.
:meth:`tethered_ukf.estimator.Estimator.set_state` then reinitialises from it.
"""

from __future__ import annotations

from collections.abc import Mapping
import math
from typing import Any

import numpy as np

from . import quaternion as quat

__all__ = ['ANGLE_NAMES', 'QUATERNION_NAME', 'TETHER_NAMES', 'state_from_values']

TETHER_NAMES = ('q1_deg', 'q2_deg', 'q3_m')
ANGLE_NAMES = ('roll_deg', 'pitch_deg', 'yaw_deg')
QUATERNION_NAME = 'quaternion_wxyz'


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f'{name} must be a number, got {value!r}')
    if not math.isfinite(value):
        raise ValueError(f'{name} is not finite')
    return float(value)


def state_from_values(values: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """
    Convert the named values of a ``~/set_state`` request to a tether state and attitude.

    Parameters
    ----------
    values
        Name -> value, as above.

    Returns
    -------
    tuple
        ``(tether, quaternion)``: ``[q1 rad, q2 rad, q3 m]`` and ``[w, x, y, z]``.

    Raises
    ------
    ValueError
        An unknown or missing name, a value of the wrong type, both attitude forms.

    """
    known = set(TETHER_NAMES) | set(ANGLE_NAMES) | {QUATERNION_NAME}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f'unknown {", ".join(unknown)}; the names are '
                         f'{", ".join(TETHER_NAMES + ANGLE_NAMES)} or {QUATERNION_NAME}')
    missing = [n for n in TETHER_NAMES if n not in values]
    if missing:
        raise ValueError(f'missing {", ".join(missing)}')
    q1, q2, q3 = (_number(n, values[n]) for n in TETHER_NAMES)
    tether = np.array([math.radians(q1), math.radians(q2), q3])
    if QUATERNION_NAME in values:
        if any(n in values for n in ANGLE_NAMES):
            raise ValueError(f'give the attitude as {"/".join(ANGLE_NAMES)} or as '
                             f'{QUATERNION_NAME}, not both')
        q = values[QUATERNION_NAME]
        if isinstance(q, (str, bytes)) or not hasattr(q, '__len__') or len(q) != 4:
            raise ValueError(f'{QUATERNION_NAME} must be four numbers w, x, y, z')
        return tether, np.array([_number(QUATERNION_NAME, v) for v in q])
    angles = [math.radians(_number(n, values.get(n, 0.0))) for n in ANGLE_NAMES]
    return tether, quat.quaternion_from_euler(*angles)
