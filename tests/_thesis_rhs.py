"""Frozen verbatim copy of the thesis-model right-hand side (poledrone model/plant.py before the pole
with mass), so the bit-for-bit test of the massless limit does not depend on the current code."""

import numpy as np


def rhs(x, u, p, out):
    """Write f(x, u) into ``out``; plain scalar code so numba can compile it too.

    Parameters
    ----------
    x : (16,) array — state (real or complex: the complex step differentiates it)
    u : (4,) array — thrust N (positive up), torques N m
    p : (6,) array — see :func:`plant_vector`
    out : (16,) array — receives dx/dt
    """
    m, jx, jy, jz, length, g = p[0], p[1], p[2], p[3], p[4], p[5]
    phi, theta, psi = x[6], x[7], x[8]
    wx, wy, wz = x[9], x[10], x[11]
    a, va, b, vb = x[12], x[13], x[14], x[15]
    thrust = u[0]
    cphi, sphi = np.cos(phi), np.sin(phi)
    cth, sth = np.cos(theta), np.sin(theta)
    cpsi, spsi = np.cos(psi), np.sin(psi)

    acc_x = thrust / m * (cphi * sth * cpsi + sphi * spsi)
    acc_y = thrust / m * (cphi * sth * spsi - sphi * cpsi)
    acc_z = thrust / m * (cphi * cth) - g
    out[0] = x[1]
    out[1] = acc_x
    out[2] = x[3]
    out[3] = acc_y
    out[4] = x[5]
    out[5] = acc_z
    # RPY kinematics (thesis 3.7)
    out[6] = wx + sth / cth * (wy * sphi + wz * cphi)
    out[7] = wy * cphi - wz * sphi
    out[8] = (wy * sphi + wz * cphi) / cth
    # Euler's equations
    out[9] = (u[1] + (jy - jz) * wy * wz) / jx
    out[10] = (u[2] + (jz - jx) * wz * wx) / jy
    out[11] = (u[3] + (jx - jy) * wx * wy) / jz
    # Pole: point mass on a rod of length L, solved from the constraint (docs/model.md)
    zeta2 = length * length - a * a - b * b
    zeta = np.sqrt(zeta2)
    dzeta = -(a * va + b * vb) / zeta
    s2 = va * va + vb * vb + dzeta * dzeta
    gz = acc_z + g
    m11 = zeta2 + a * a
    m12 = a * b
    m22 = zeta2 + b * b
    r1 = a * zeta * gz - acc_x * zeta2 - a * s2
    r2 = b * zeta * gz - acc_y * zeta2 - b * s2
    det = zeta2 * length * length  # = m11 m22 - m12^2, exactly, without the cancellation
    out[12] = va
    out[13] = (m22 * r1 - m12 * r2) / det
    out[14] = vb
    out[15] = (m11 * r2 - m12 * r1) / det
