"""The rotor mixer: four rotor thrusts f (N) to total thrust and body torques (T, tau).

Rotor i sits at angle theta_i in the body x-y plane, at ``arm_length`` d from the centre:
theta_i = 45 deg + (i - 1) 90 deg for the ``x`` layout, (i - 1) 90 deg for ``plus`` (rotor 1 on
+x), so rotors count counter-clockwise seen from above.  Rotors 1 and 3 turn one way, 2 and 4
the other, and the reaction moment of a rotor is ``c f_i`` with the yaw-moment coefficient
``c = k_m / k_eta`` (m)::

    T = sum f_i,   tau_x = sum y_i f_i,   tau_y = -sum x_i f_i,   tau_z = c (f1 - f2 + f3 - f4)
"""

from __future__ import annotations

import math

import numpy as np

SPIN = (1.0, -1.0, 1.0, -1.0)


def mixer(layout: str, *, arm_length: float, yaw_moment_coefficient: float) -> np.ndarray:
    """The (4, 4) map f -> (T, tau_x, tau_y, tau_z) (N, N m); invertible for every layout."""
    offset = math.pi / 4 if layout == "x" else 0.0
    angles = [offset + k * math.pi / 2 for k in range(4)]
    xs = [arm_length * math.cos(a) for a in angles]
    ys = [arm_length * math.sin(a) for a in angles]
    return np.array([
        [1.0, 1.0, 1.0, 1.0],
        ys,
        [-x for x in xs],
        [yaw_moment_coefficient * s for s in SPIN],
    ])
