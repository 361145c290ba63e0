"""Names, units and long names of the model's states and inputs (one place for all of them).

State ``x`` (16,): x, vx, y, vy, z, vz (m, m/s, inertial), roll, pitch, yaw (rad, RPY),
wx, wy, wz (rad/s, body rates), a, va, b, vb (m, m/s: horizontal offset of the pole's
end from the drone's centre of mass, and its rate).  Input ``u`` (4,): thrust (N, positive
up), tau_x, tau_y, tau_z (N m).
"""

from __future__ import annotations

STATE_NAMES: tuple[str, ...] = (
    "x", "vx", "y", "vy", "z", "vz",
    "roll", "pitch", "yaw", "wx", "wy", "wz",
    "a", "va", "b", "vb",
)
INPUT_NAMES: tuple[str, ...] = ("thrust", "tau_x", "tau_y", "tau_z")
N_STATES = len(STATE_NAMES)
N_INPUTS = len(INPUT_NAMES)
IDX: dict[str, int] = {name: i for i, name in enumerate(STATE_NAMES)}
POSITION = (IDX["x"], IDX["y"], IDX["z"])
POLE_STATES = ("a", "va", "b", "vb")

STATE_UNITS = ("m", "m/s", "m", "m/s", "m", "m/s", "rad", "rad", "rad",
               "rad/s", "rad/s", "rad/s", "m", "m/s", "m", "m/s")
INPUT_UNITS = ("N", "N m", "N m", "N m")
STATE_LONG_NAMES = (
    "drone x position", "drone x velocity", "drone y position", "drone y velocity",
    "drone z position", "drone z velocity", "roll angle", "pitch angle", "yaw angle",
    "body rate about x", "body rate about y", "body rate about z",
    "pole end offset along x", "pole end offset rate along x",
    "pole end offset along y", "pole end offset rate along y",
)
INPUT_LONG_NAMES = ("total thrust (positive up)", "torque about body x",
                    "torque about body y", "torque about body z")
