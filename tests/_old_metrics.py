"""The summary metrics as numpy computed them from a run's traces before the integrator folded
them (poledrone 2139a79, src/poledrone/results/metrics.py, unchanged but for the names): the
oracle tests/test_metrics_oracle.py compares the tally against."""

from __future__ import annotations

import math

import numpy as np

from poledrone.config.reference import CircleReference, SetpointReference
from poledrone.config.schema import ExperimentConfig
from poledrone.model.names import IDX
from poledrone.results.metrics import Metrics
from poledrone.sim.simulate import SimResult

SETTLING_FRACTION = 0.05  # settling band: 5 % of the initial distance to the set-point
OBSERVED = ("a", "va", "b", "vb")
_READ = ("x", "y", "z", "roll", "pitch", "yaw", "a", "b")  # the states every run's metrics read


def _peak(values: np.ndarray) -> float:
    return float(np.max(np.abs(values))) if values.size else math.nan


def _trapz(y: np.ndarray, t: np.ndarray) -> float:
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t))) if t.size > 1 else 0.0


def _mean_direction_deg(cos_mean: float, sin_mean: float) -> float:
    """The angle (deg, in (-180, 180]) of the mean unit vector (cos_mean, sin_mean); NaN below 1e-12."""
    if math.hypot(cos_mean, sin_mean) < 1e-12:
        return math.nan
    deg = math.degrees(math.atan2(sin_mean, cos_mean))
    return 180.0 if deg == -180.0 else deg


def _unit(u: np.ndarray, v: np.ndarray, norm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) / norm, and (1, 0) (angle 0) where norm is 0, as atan2(v, u) gives for +0 (atan2 of a
    negative zero u is +-pi; the drone exactly at the centre has no direction either way)."""
    zero = norm == 0.0
    safe = np.where(zero, 1.0, norm)
    return np.where(zero, 1.0, u / safe), v / safe


def old_compute_metrics(result: SimResult, *, config: ExperimentConfig) -> Metrics:
    """Compute :class:`Metrics` from a run's traces.

    A run that diverged logs huge values before the non-finite step; squaring them overflows to
    inf, which is the right metric (an infinite control energy), not a warning for the user.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        return _metrics(result, config=config)


def _metrics(result: SimResult, *, config: ExperimentConfig) -> Metrics:
    # No trigonometric function per sample where a monotone map or an identity of unit vectors
    # does the same.  The logs are time-first (a row per sample): each series a metric reads is
    # copied out once (contiguous), so the later passes do not stride through the whole log.
    t = result.time
    x = {k: result.states[:, IDX[k]].copy() for k in _READ + (("va", "vb") if result.estimates is not None else ())}
    L = config.plant.pole_length
    n = t.size
    nan = math.nan
    a, b = x["a"], x["b"]
    roll, pitch = x["roll"], x["pitch"]
    u = result.inputs.T.copy()
    ref = result.reference.T.copy()
    err = [x[k] - ref[i] for i, k in enumerate("xyz")]
    err_norm = np.sqrt(err[0] * err[0] + err[1] * err[1] + err[2] * err[2])
    # the window [window_start, end] is a slice: t is increasing
    w = slice(int(np.searchsorted(t, config.simulation.window_start - 1e-12)), n)
    w_err = err_norm[w]
    du = result.du.T.copy()
    du2 = du[0] * du[0] + du[1] * du[1] + du[2] * du[2] + du[3] * du[3]
    # peaks of monotone maps are the maps of the extreme arguments (arccos falls, arcsin rises):
    # one inverse trigonometric function per metric instead of one per sample
    if n:
        tilt = math.acos(min(max(float(np.min(np.cos(roll) * np.cos(pitch))), -1.0), 1.0))
        pole = math.asin(min(max(float(np.sqrt(np.max(a * a + b * b))) / L, 0.0), 1.0))
        pole_axis = math.asin(min(max(float(np.max([_peak(a), _peak(b)])) / L, 0.0), 1.0))
    else:
        tilt = pole = pole_axis = nan
    fields = dict(
        status=result.status,
        end_time_s=float(result.end_time),
        max_abs_roll_deg=math.degrees(_peak(roll)),
        max_abs_pitch_deg=math.degrees(_peak(pitch)),
        max_abs_yaw_deg=math.degrees(_peak(x["yaw"])),
        max_tilt_deg=math.degrees(tilt),
        max_pole_tilt_deg=math.degrees(pole),
        max_pole_axis_deg=math.degrees(pole_axis),
        max_thrust_N=float(np.max(u[0])) if n else nan,
        min_thrust_N=float(np.min(u[0])) if n else nan,
        max_abs_torque_Nm=float(np.max([_peak(u[1]), _peak(u[2]), _peak(u[3])])),  # NaN if any is
        control_energy=_trapz(du2, t),
        rms_position_error_m=float(np.sqrt(np.mean(w_err * w_err))) if w_err.size else nan,
        max_position_error_m=float(np.max(w_err)) if w_err.size else nan,
        max_abs_z_error_m=_peak(err[2][w]) if w_err.size else nan,
    )
    reference = config.reference
    if isinstance(reference, CircleReference):
        cx, cy = reference.center
        dx, dy = x["x"][w] - cx, x["y"][w] - cy
        rx, ry = ref[0, w] - cx, ref[1, w] - cy
        radius = np.hypot(dx, dy)
        # phase lag: the reference's angle ahead of the drone's, atan2(rx, ry) - atan2(dx, dy), as the
        # unit vector e^{j theta_ref} e^{-j theta_drone} (no angle per sample), then its circular mean
        cr, sr = _unit(ry, rx, np.hypot(rx, ry))
        cd, sd = _unit(dy, dx, radius)
        mean_r = float(np.mean(radius)) if radius.size else nan
        fields.update(
            mean_radius_m=mean_r,
            radius_error_pct=100.0 * (mean_r - reference.radius) / reference.radius,
            phase_lag_deg=(_mean_direction_deg(float(np.mean(cr * cd + sr * sd)), float(np.mean(sr * cd - cr * sd)))
                           if radius.size else nan),
        )
    elif isinstance(reference, SetpointReference):
        target = np.asarray(reference.position)
        pos0 = np.array([x[k][0] for k in "xyz"]) if n else np.full(3, nan)
        step = target - pos0
        d0 = float(np.linalg.norm(step))
        outside = np.nonzero(err_norm > SETTLING_FRACTION * d0)[0]
        if not outside.size:
            settle = 0.0
        elif outside[-1] == n - 1:
            settle = nan  # still outside the band at the end: it never settled
        else:
            settle = float(t[outside[-1]])
        over = [
            100.0 * max(0.0, float(np.max((x[name] - target[k]) * np.sign(step[k])))) / abs(step[k])
            for k, name in enumerate("xyz") if abs(step[k]) > 1e-12
        ]
        reached = bool(w_err.size)  # a run that stopped before the window has no set-point metrics
        fields.update(
            final_position_error_m=float(err_norm[-1]) if reached else nan,
            settling_time_s=settle if reached else nan,
            overshoot_pct=(float(max(over)) if over else 0.0) if reached else nan,
        )
    if result.rotor_thrust is not None:
        f_min, f_max = result.rotor_bounds
        cmd = result.rotor_command
        at_bound = np.any((cmd <= f_min) | (cmd >= f_max), axis=1)
        fields["max_rotor_thrust_N"] = float(np.max(result.rotor_thrust)) if n else nan
        fields["saturation_fraction"] = float(np.mean(at_bound)) if n else nan
    if result.disturbed:
        fields["max_disturbance_force_N"] = _peak(np.linalg.norm(result.disturbance_force, axis=1))
    if result.estimates is not None:
        fields["observer_rms_error"] = {
            name: (float(np.sqrt(np.mean((result.estimates[w, k] - x[name][w]) ** 2)))
                   if w_err.size else nan)
            for k, name in enumerate(OBSERVED)
        }
    return Metrics(**fields)
