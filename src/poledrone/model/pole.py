"""Drone + rigid pole with mass on a spherical joint at the drone's CoM (README, section "Reality").

Model
-----
Generalised coordinates: the drone's CoM ``r`` (3,) m and the horizontal offsets
``q = (a, b)`` m of the pole's end (the point at distance ``L`` from the joint),
``rho = (a, b, zeta)``, ``zeta = sqrt(L^2 - a^2 - b^2)``, ``J = d rho / d q`` (3, 2)::

    J = [[1, 0], [0, 1], [-a/zeta, -b/zeta]]

The pole (mass ``m_p`` kg, CoM at ``l_c`` m from the joint, transverse inertia ``I_p`` kg m^2
about the joint, no inertia about its own axis) has its CoM at ``r + (l_c/L) rho``.  With
``c = l_c/L`` the Lagrangian is::

    T = 1/2 (M + m_p) |r'|^2 + m_p c r'.rho' + 1/2 (I_p/L^2) |rho'|^2
    V = (M + m_p) g r_z + m_p c g rho_z

and the external force ``F = R(roll, pitch, yaw) T e3 + f_ext`` (N) acts at the joint, so its
generalised force on ``q`` is zero.  Lagrange's equations are::

    (M + m_p) r'' + m_p c rho''        = F - (M + m_p) g e3                     (3 rows)
    J^T [ rho'' + kappa (r'' + g e3) ]  = 0,   kappa = L/L_eff = m_p l_c L / I_p (2 rows)
    rho'' = J q'' + Jdot q',   (Jdot q')_z = -s^2/zeta,  s^2 = a'^2 + b'^2 + zeta'^2

Analytic elimination (exact, no 5x5 solve).  The first row gives
``r'' + g e3 = F/(M + m_p) - mu c rho''`` with ``mu = m_p/(M + m_p)``; substituting,
``(1 - kappa mu c) J^T rho'' = -kappa J^T F/(M + m_p)``.  The factor
``eps = 1 - kappa mu c = 1 - m_p^2 l_c^2 / (I_p (M + m_p)) >= M/(M + m_p) > 0`` (parallel
axes: ``I_p >= m_p l_c^2``), so::

    J^T rho'' = -J^T G,    G = w F,   w = m_p l_c L / (I_p (M + m_p) - m_p^2 l_c^2)  (1/kg)

which is *the same 2x2 system as the massless model* with the drone's specific
force ``acc + g e3 = F/M`` replaced by ``G``.  Multiplying by ``zeta^2``::

    [zeta^2 + a^2   a b         ] [a'']   [a zeta G_z - G_x zeta^2 - a s^2]
    [a b            zeta^2 + b^2] [b''] = [b zeta G_z - G_y zeta^2 - b s^2],  det = zeta^2 L^2

then ``zeta'' = -(a a'' + b b'' + s^2)/zeta`` and ``r'' = F/(M + m_p) - g e3 - mu c rho''``.

Notes
-----
* Point mass at the end (``l_c = L``, ``I_p = m_p L^2``): ``w = 1/M`` for every ``m_p``, so the
  pole rows are exactly the massless model's (a massless rod can only push the tip along
  itself, and the drone's specific force *excluding* the rod force is ``F/M``); only the drone's
  rows feel the pole.  Uniform rod: ``w = (3/2) / (M + m_p/4)`` -> ``3/(2 M)`` as ``m_p -> 0``
  (``L/L_eff = 3/2``).
* ``w`` is evaluated as ``l_c L / ((I_p/m_p)(M + m_p) - m_p l_c^2)``: continuous (and free of
  0/0) as ``m_p -> 0`` with ``I_p/m_p`` fixed, as :func:`pole_params` gives.
* ``m_p == 0`` (a parameter test, never a state test) takes the thesis's massless branch:
  the arithmetic of the thesis's 3D model verbatim, with the wind added to the drone's
  acceleration, ``acc = (R T e3 + f_ext)/m - g e3``.  That branch is the point-mass pole
  (``L_eff = L``) whatever ``l_c, I_p`` say; it is the ``m_p -> 0`` limit for a point-mass
  pole only (for a uniform rod the limit has ``L_eff = 2L/3``).
* Rotational rows (6..11) are the thesis's: the joint is at the drone's CoM, so the pole
  exerts no torque on the drone.
* Only arithmetic, ``np.sqrt``, ``np.cos``, ``np.sin`` act on the state: complex states work
  (complex-step differentiation).  Valid while ``a^2 + b^2 < L^2`` (pole above the joint).
"""

from __future__ import annotations

import numpy as np

#: parameter layout of :func:`rhs_coupled`
PARAM_NAMES = ("m", "Jx", "Jy", "Jz", "L", "g", "m_p", "l_c", "I_p")
PARAM_UNITS = ("kg", "kg m^2", "kg m^2", "kg m^2", "m", "m/s^2", "kg", "m", "kg m^2")
N_PARAMS = 9
N_TRIG = 6  #: rows of :func:`rhs_lanes`'s scratch: cos and sin of roll, pitch, yaw
TRIG_COS_ROLL, TRIG_COS_PITCH = 0, 2  #: its rows of cos(roll) and cos(pitch)


def rhs_coupled(x, u, p, f_ext, out):
    """Write dx/dt of the drone + rigid pole into ``out``: one lane of :func:`rhs_lanes`.

    Parameters
    ----------
    x : (16,) array — state [x, vx, y, vy, z, vz, roll, pitch, yaw, wx, wy, wz, a, va, b, vb]
        (m, m/s, rad, rad/s); real or complex (complex step)
    u : (4,) array — thrust N (positive up), tau_x, tau_y, tau_z N m
    p : (9,) array — [m kg, Jx, Jy, Jz kg m^2, L m, g m/s^2, m_p kg, l_c m, I_p kg m^2];
        ``m_p = 0`` selects the thesis's massless pole (bitwise the thesis's 3D model)
    f_ext : (3,) array — external inertial force on the drone, N (e.g. wind)
    out : (16,) array — receives dx/dt
    """
    trig = np.empty((N_TRIG, 1), dtype=np.result_type(x.dtype, np.float64))  # an integer state has real sines
    rhs_lanes(x[:, None], u[:, None], p[:, None], f_ext[:, None], out[:, None], trig, 0, 1)


def trig_lanes(x, trig, b0, b1):
    """Write cos and sin of roll, pitch, yaw of lanes b0..b1-1 into ``trig``: numpy's, any dtype.

    In numba-compiled code this function is replaced by :mod:`poledrone.sim.trig`'s vectorized
    one (within 1 ulp of these, real states only); plain Python, complex states included, runs
    this one.

    Parameters
    ----------
    x : (>= 9, nb) array — states, rows 6, 7, 8 the angles roll, pitch, yaw, rad
    trig : (N_TRIG, nb) array — receives cos, sin of roll, then of pitch, then of yaw
    b0, b1 : lanes b0 <= b < b1
    """
    for b in range(b0, b1):
        trig[0, b], trig[1, b] = np.cos(x[6, b]), np.sin(x[6, b])
        trig[2, b], trig[3, b] = np.cos(x[7, b]), np.sin(x[7, b])
        trig[4, b], trig[5, b] = np.cos(x[8, b]), np.sin(x[8, b])


def rhs_lanes(x, u, p, f_ext, out, trig, b0, b1):
    """dx/dt of the drone + rigid pole for lanes (columns) b0..b1-1: plain code for numba.

    The lane is the last axis of every array (the layout of the compiled kernel's batches).  The
    trigonometric functions come first (:func:`trig_lanes`).  The compiled loop over the lanes
    is scalar (its divisions and the many arrays it reads leave the compiler no profitable
    vectorization: forcing it measured no faster).  A lane computes only its own branch of the
    pole's equations (``m_p == 0``: the massless one); its arithmetic is the same, operation for
    operation, whatever the other lanes hold.

    Parameters
    ----------
    x : (>= 16, nb) array — states (rows as in :func:`rhs_coupled`); real or complex
    u : (4, nb) array — inputs, N and N m
    p : (9, nb) array — parameters (see :func:`rhs_coupled`)
    f_ext : (3, nb) array — external force on the drone, N
    out : (>= 16, nb) array — receives dx/dt in rows 0..15
    trig : (N_TRIG, nb) array, at least float64 — scratch: cos and sin of roll, pitch, yaw
    b0, b1 : lanes b0 <= b < b1 (a compiled caller passes unsigned integers)
    """
    trig_lanes(x, trig, b0, b1)
    for b in range(b0, b1):
        m, jx, jy, jz, length, g = p[0, b], p[1, b], p[2, b], p[3, b], p[4, b], p[5, b]
        m_p, l_c, i_p = p[6, b], p[7, b], p[8, b]
        wx, wy, wz = x[9, b], x[10, b], x[11, b]
        a, va, bb, vb = x[12, b], x[13, b], x[14, b], x[15, b]
        thrust = u[0, b]
        cphi, sphi, cth, sth, cpsi, spsi = trig[0, b], trig[1, b], trig[2, b], trig[3, b], trig[4, b], trig[5, b]

        # RPY kinematics (thesis 3.7) and Euler's equations
        out[0, b] = x[1, b]
        out[2, b] = x[3, b]
        out[4, b] = x[5, b]
        out[6, b] = wx + sth / cth * (wy * sphi + wz * cphi)
        out[7, b] = wy * cphi - wz * sphi
        out[8, b] = (wy * sphi + wz * cphi) / cth
        out[9, b] = (u[1, b] + (jy - jz) * wy * wz) / jx
        out[10, b] = (u[2, b] + (jz - jx) * wz * wx) / jy
        out[11, b] = (u[3, b] + (jx - jy) * wx * wy) / jz

        # rod constraint kinematics (shared by both branches)
        zeta2 = length * length - a * a - bb * bb
        zeta = np.sqrt(zeta2)
        dzeta = -(a * va + bb * vb) / zeta
        s2 = va * va + vb * vb + dzeta * dzeta
        m11 = zeta2 + a * a
        m12 = a * bb
        m22 = zeta2 + bb * bb
        det = zeta2 * length * length  # = m11 m22 - m12^2, exactly, without the cancellation
        out[12, b] = va
        out[14, b] = vb

        # the thrust's direction R e3 in the inertial frame (both branches)
        ex, ey, ez = cphi * sth * cpsi + sphi * spsi, cphi * sth * spsi - sphi * cpsi, cphi * cth
        if m_p == 0.0:
            # massless pole: the thesis's 3D model verbatim, wind added to the drone's acceleration
            acc_x = thrust / m * ex + f_ext[0, b] / m
            acc_y = thrust / m * ey + f_ext[1, b] / m
            acc_z = thrust / m * ez + f_ext[2, b] / m - g
            gz0 = acc_z + g
            r1_0 = a * zeta * gz0 - acc_x * zeta2 - a * s2
            r2_0 = bb * zeta * gz0 - acc_y * zeta2 - bb * s2
            out[1, b] = acc_x
            out[3, b] = acc_y
            out[5, b] = acc_z
            out[13, b] = (m22 * r1_0 - m12 * r2_0) / det
            out[15, b] = (m11 * r2_0 - m12 * r1_0) / det
            continue
        # rigid pole with mass: analytic elimination of the 5x5 system (module docstring)
        mt = m + m_p
        fx = thrust * ex + f_ext[0, b]
        fy = thrust * ey + f_ext[1, b]
        fz = thrust * ez + f_ext[2, b]
        w = l_c * length / ((i_p / m_p) * mt - m_p * l_c * l_c)
        r1 = a * zeta * (w * fz) - (w * fx) * zeta2 - a * s2
        r2 = bb * zeta * (w * fz) - (w * fy) * zeta2 - bb * s2
        dda = (m22 * r1 - m12 * r2) / det
        ddb = (m11 * r2 - m12 * r1) / det
        ddzeta = -(a * dda + bb * ddb + s2) / zeta
        k = m_p * l_c / (length * mt)  # mu c
        out[1, b] = fx / mt - k * dda
        out[3, b] = fy / mt - k * ddb
        out[5, b] = fz / mt - g - k * ddzeta
        out[13, b] = dda
        out[15, b] = ddb


def pole_params(kind, mass, length):
    """CoM distance and transverse inertia about the joint of a standard pole.

    Parameters
    ----------
    kind : {'point_mass', 'uniform_rod'}
    mass : float — pole mass m_p, kg
    length : float — L, m (joint to the pole's end)

    Returns
    -------
    l_c : float — joint to the pole's CoM, m
    I_p : float — inertia about the joint (transverse), kg m^2
    """
    if kind == "point_mass":
        return float(length), float(mass * length * length)
    if kind == "uniform_rod":
        return float(length / 2.0), float(mass * length * length / 3.0)
    raise ValueError(f"unknown pole kind {kind!r}: expected 'point_mass' or 'uniform_rod'")


def coupled_params(m, inertia, length, g, m_p, kind="point_mass"):
    """Pack the (9,) parameter vector of :func:`rhs_coupled` (convenience).

    Returns
    -------
    p : (9,) array — [m, Jx, Jy, Jz, L, g, m_p, l_c, I_p] (kg, kg m^2, m, m/s^2, kg, m, kg m^2)
    """
    l_c, i_p = pole_params(kind, m_p, length)
    jx, jy, jz = inertia
    return np.array([m, jx, jy, jz, length, g, m_p, l_c, i_p], dtype=float)


def _pole_jacobian(a, b, length):
    """J = d rho / d(a, b), (3, 2); zeta m."""
    zeta = np.sqrt(length * length - a * a - b * b)
    jac = np.array([[1.0, 0.0], [0.0, 1.0], [-a / zeta, -b / zeta]])
    return jac, zeta


def generalized_mass_matrix(x, p):
    """Mass matrix of the translational coordinates (r, a, b) (rotation decouples).

    Parameters
    ----------
    x : (16,) array — state (only a, b are used)
    p : (9,) array — see :func:`rhs_coupled`

    Returns
    -------
    Mq : (5, 5) array — kg; kinetic energy = 1/2 qdot^T Mq qdot, qdot = (vx, vy, vz, va, vb)
    """
    m, length, m_p, l_c, i_p = p[0], p[4], p[6], p[7], p[8]
    jac, _ = _pole_jacobian(x[12], x[14], length)
    mq = np.zeros((5, 5))
    mq[:3, :3] = (m + m_p) * np.eye(3)
    mq[:3, 3:] = m_p * (l_c / length) * jac
    mq[3:, :3] = mq[:3, 3:].T
    mq[3:, 3:] = (i_p / (length * length)) * (jac.T @ jac)
    return mq


def impulse_velocity_change(x, p, impulse, target):
    """Instantaneous jump of (vx, vy, vz, va, vb) caused by an impulse.

    Impulsive form of the equations of motion: ``Mq dqdot = J_point^T impulse`` with
    ``Mq`` from :func:`generalized_mass_matrix` and ``J_point`` (3, 5) the Jacobian of the
    point of application w.r.t. (r, a, b): ``[I3, 0]`` for the drone (its CoM, the joint),
    ``[I3, J]`` for the pole's end ``r + rho``.  The total linear momentum
    ``(M + m_p) v + m_p (l_c/L) J (va, vb)`` changes by exactly ``impulse``.

    Massless pole (``m_p == 0``), target 'drone': the drone's velocity jumps by
    ``impulse/M``; the tip point keeps its inertial velocity *perpendicular to the rod*
    and the rod's impulsive (axial) force changes the component along the rod as the
    constraint requires: ``J^T (dv + J d(va, vb)) = 0``, i.e.
    ``d(va, vb) = -(J^T J)^-1 J^T dv``.  This is the ``m_p -> 0`` limit of the massive
    point-mass pole (continuous), and the pole-row equation ``J^T (rho'' + r'' + g e3) = 0``
    of the massless model in impulsive form.  Keeping the tip's full inertial velocity is
    impossible (3 conditions, 2 unknowns); keeping only its horizontal velocity
    (``d(va, vb) = -(dvx, dvy)``) would violate the rod's force direction whenever the pole
    is tilted.  Upright (a = b = 0) all these agree: ``d(va, vb) = -(dvx, dvy)``.

    Parameters
    ----------
    x : (16,) array — state (a, b used), m
    p : (9,) array — see :func:`rhs_coupled`
    impulse : (3,) array — N s, inertial frame
    target : {'drone', 'pole'} — where it acts: the drone's CoM or the pole's end

    Returns
    -------
    dv : (5,) array — jump of (vx, vy, vz, va, vb), m/s

    Raises
    ------
    ValueError — unknown target, or target 'pole' with ``m_p == 0`` (a massless point
    cannot take an impulse)
    """
    impulse = np.asarray(impulse, dtype=float).reshape(3)
    x = np.asarray(x, dtype=float)
    p = np.asarray(p, dtype=float)
    m, length, m_p = p[0], p[4], p[6]
    jac, _ = _pole_jacobian(x[12], x[14], length)
    if target not in ("drone", "pole"):
        raise ValueError(f"unknown impulse target {target!r}: expected 'drone' or 'pole'")
    if m_p == 0.0:
        if target == "pole":
            raise ValueError("an impulse on the pole's end needs a pole with mass (m_p > 0)")
        dv = impulse / m
        dq = -np.linalg.solve(jac.T @ jac, jac.T @ dv)
        return np.concatenate([dv, dq])
    if target == "drone":
        gen = np.concatenate([impulse, np.zeros(2)])
    else:
        gen = np.concatenate([impulse, jac.T @ impulse])
    return np.linalg.solve(generalized_mass_matrix(x, p), gen)


def impulse_jump(x, p, impulse, to_pole, out, mq):
    """:func:`impulse_velocity_change` in plain scalar code (numba compiles it into the kernel).

    Parameters
    ----------
    x : (>= 16,) array — state (a, b used), m
    p : (9,) array — see :func:`rhs_coupled`
    impulse : (3,) array — N s, inertial frame
    to_pole : bool — the impulse acts on the pole's end (needs ``m_p > 0``; the config checks it),
        else on the drone's CoM
    out : (5,) array — receives the jump of (vx, vy, vz, va, vb), m/s
    mq : (5, 6) array — scratch (the augmented system), overwritten; the caller allocates it,
        so the compiled kernel allocates nothing
    """
    m, length, m_p, l_c, i_p = p[0], p[4], p[6], p[7], p[8]
    a, b = x[12], x[14]
    zeta = np.sqrt(length * length - a * a - b * b)
    j31, j32 = -a / zeta, -b / zeta  # rows 1, 2 of J are the identity
    if m_p == 0.0:
        dvx, dvy, dvz = impulse[0] / m, impulse[1] / m, impulse[2] / m
        # d(va, vb) = -(J^T J)^-1 J^T dv
        g11, g12, g22 = 1.0 + j31 * j31, j31 * j32, 1.0 + j32 * j32
        h1, h2 = dvx + j31 * dvz, dvy + j32 * dvz
        det = g11 * g22 - g12 * g12
        out[0], out[1], out[2] = dvx, dvy, dvz
        out[3] = -(g22 * h1 - g12 * h2) / det
        out[4] = -(g11 * h2 - g12 * h1) / det
        return
    mt = m + m_p
    k = m_p * l_c / length
    r = i_p / (length * length)
    mq[:, :] = 0.0  # augmented [Mq | generalized impulse]
    for i in range(3):
        mq[i, i] = mt
    jac = ((1.0, 0.0), (0.0, 1.0), (j31, j32))
    for i in range(3):
        for j in range(2):
            mq[i, 3 + j] = k * jac[i][j]
            mq[3 + j, i] = k * jac[i][j]
    for i in range(2):
        for j in range(2):
            mq[3 + i, 3 + j] = r * (jac[0][i] * jac[0][j] + jac[1][i] * jac[1][j] + jac[2][i] * jac[2][j])
    for i in range(3):
        mq[i, 5] = impulse[i]
    if to_pole:
        for j in range(2):
            mq[3 + j, 5] = jac[0][j] * impulse[0] + jac[1][j] * impulse[1] + jac[2][j] * impulse[2]
    # Gaussian elimination (Mq is symmetric positive definite: no pivoting needed)
    for c in range(5):
        for i in range(c + 1, 5):
            f = mq[i, c] / mq[c, c]
            for j in range(c, 6):
                mq[i, j] -= f * mq[c, j]
    for i in range(4, -1, -1):
        acc = mq[i, 5]
        for j in range(i + 1, 5):
            acc -= mq[i, j] * out[j]
        out[i] = acc / mq[i, i]
