"""Summary metrics of a run.  Names are a contract: sweeps, baselines and CI compare them.

Whole run: peak angles, tilt, pole tilt, thrust and torque extremes, control energy,
status and end time.  Evaluation window ``[simulation.window_start, end]``: position
error; circle radius and phase lag (a circular mean); set-point final error, settling time, overshoot;
observer estimation error.  With rotors: peak rotor thrust and the share of logged samples with
a rotor command at a bound; with disturbances: the peak disturbance force.  A window that the
run never reached (it stopped before ``window_start``) gives NaN for every windowed metric, the
set-point ones included.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..config.schema import CircleReference, ExperimentConfig, SetpointReference
from ..model.names import IDX

if TYPE_CHECKING:  # only a type here: reading metric tables need not import numba
    from ..sim.simulate import SimResult

SETTLING_FRACTION = 0.05  # settling band: 5 % of the initial distance to the set-point
OBSERVED = ("a", "va", "b", "vb")


@dataclass(frozen=True)
class Metrics:
    """Summary of one run (angles in degrees, lengths in m, thrust in N, torque in N m).

    ``control_energy`` is int |du|^2 dt over the four inputs as they are (N^2 s for thrust,
    N^2 m^2 s for the torques, summed): a relative measure between designs, not a physical energy.
    """

    status: str
    end_time_s: float
    max_abs_roll_deg: float
    max_abs_pitch_deg: float
    max_abs_yaw_deg: float
    max_tilt_deg: float
    max_pole_tilt_deg: float
    max_pole_axis_deg: float
    max_thrust_N: float
    min_thrust_N: float
    max_abs_torque_Nm: float
    control_energy: float
    rms_position_error_m: float
    max_position_error_m: float
    max_abs_z_error_m: float
    mean_radius_m: float | None = None
    radius_error_pct: float | None = None
    phase_lag_deg: float | None = None
    final_position_error_m: float | None = None
    settling_time_s: float | None = None
    overshoot_pct: float | None = None
    observer_rms_error: dict[str, float] | None = None
    max_rotor_thrust_N: float | None = None
    saturation_fraction: float | None = None
    max_disturbance_force_N: float | None = None

    def as_dict(self) -> dict:
        """Metrics as a mapping, absent (None) entries dropped."""
        return {k: v for k, v in asdict(self).items() if v is not None}

    def flat(self) -> dict:
        """Nested entries flattened with dots (``observer_rms_error.va``)."""
        out = {}
        for k, v in self.as_dict().items():
            if isinstance(v, dict):
                out.update({f"{k}.{kk}": vv for kk, vv in v.items()})
            else:
                out[k] = v
        return out


def _peak(values: np.ndarray) -> float:
    return float(np.max(np.abs(values))) if values.size else math.nan


def _trapz(y: np.ndarray, t: np.ndarray) -> float:
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t))) if t.size > 1 else 0.0


def circular_mean_deg(angle_rad: np.ndarray) -> float:
    """Mean of angles on the unit circle: the angle of the mean of e^{j angle}, degrees in (-180, 180].

    A mean of wrapped angles is wrong near +-180 deg (179 and -179 average to 0, not 180).
    NaN for no angles or when the angles cancel (|mean of e^{j angle}| below 1e-12).

    Parameters
    ----------
    angle_rad : (N,) array — rad, any wrapping
    """
    if not np.size(angle_rad):
        return math.nan
    mean = complex(np.mean(np.exp(1j * np.asarray(angle_rad, float))))
    if abs(mean) < 1e-12:
        return math.nan
    deg = math.degrees(math.atan2(mean.imag, mean.real))
    return 180.0 if deg == -180.0 else deg


def compute_metrics(result: SimResult, *, config: ExperimentConfig) -> Metrics:
    """Compute :class:`Metrics` from a run's traces.

    A run that diverged logs huge values before the non-finite step; squaring them overflows to
    inf, which is the right metric (an infinite control energy), not a warning for the user.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        return _metrics(result, config=config)


def _metrics(result: SimResult, *, config: ExperimentConfig) -> Metrics:
    t, x = result.time, result.states
    L = config.plant.pole_length
    a, b = x[:, IDX["a"]], x[:, IDX["b"]]
    roll, pitch = x[:, IDX["roll"]], x[:, IDX["pitch"]]
    # peaks of monotone maps are the maps of the extreme arguments (arccos falls, arcsin rises):
    # one inverse trigonometric function per metric instead of one per sample
    tilt = np.arccos(np.clip(np.min(np.cos(roll) * np.cos(pitch)), -1.0, 1.0)) if t.size else np.zeros(0)
    pole = np.arcsin(np.clip(np.max(np.hypot(a, b)) / L, 0.0, 1.0)) if t.size else np.zeros(0)
    pole_axis = np.arcsin(np.clip(np.maximum(_peak(a), _peak(b)) / L, 0.0, 1.0)) if t.size else np.zeros(0)
    pos = x[:, [IDX["x"], IDX["y"], IDX["z"]]]
    err = pos - result.reference
    err_norm = np.linalg.norm(err, axis=1)
    win = t >= config.simulation.window_start - 1e-12
    nan = math.nan
    w_err = err_norm[win]
    fields = dict(
        status=result.status,
        end_time_s=float(result.end_time),
        max_abs_roll_deg=math.degrees(_peak(roll)),
        max_abs_pitch_deg=math.degrees(_peak(pitch)),
        max_abs_yaw_deg=math.degrees(_peak(x[:, IDX["yaw"]])),
        max_tilt_deg=math.degrees(_peak(tilt)),
        max_pole_tilt_deg=math.degrees(_peak(pole)),
        max_pole_axis_deg=math.degrees(_peak(pole_axis)),
        max_thrust_N=float(np.max(result.inputs[:, 0])) if t.size else nan,
        min_thrust_N=float(np.min(result.inputs[:, 0])) if t.size else nan,
        max_abs_torque_Nm=_peak(result.inputs[:, 1:]),
        control_energy=_trapz(np.sum(result.du**2, axis=1), t),
        rms_position_error_m=float(np.sqrt(np.mean(w_err**2))) if w_err.size else nan,
        max_position_error_m=float(np.max(w_err)) if w_err.size else nan,
        max_abs_z_error_m=_peak(err[win, 2]) if w_err.size else nan,
    )
    ref = config.reference
    if isinstance(ref, CircleReference):
        cx, cy = ref.center
        dx, dy = pos[win, 0] - cx, pos[win, 1] - cy
        rx, ry = result.reference[win, 0] - cx, result.reference[win, 1] - cy
        radius = np.hypot(dx, dy)
        lag = np.arctan2(rx, ry) - np.arctan2(dx, dy)  # rad, the reference's angle ahead of the drone's
        mean_r = float(np.mean(radius)) if radius.size else nan
        fields.update(
            mean_radius_m=mean_r,
            radius_error_pct=100.0 * (mean_r - ref.radius) / ref.radius,
            phase_lag_deg=circular_mean_deg(lag),
        )
    elif isinstance(ref, SetpointReference):
        target = np.asarray(ref.position)
        step = target - pos[0]
        d0 = float(np.linalg.norm(step))
        outside = np.nonzero(err_norm > SETTLING_FRACTION * d0)[0]
        if not outside.size:
            settle = 0.0
        elif outside[-1] == t.size - 1:
            settle = nan  # still outside the band at the end: it never settled
        else:
            settle = float(t[outside[-1]])
        over = [
            100.0 * max(0.0, float(np.max((pos[:, k] - target[k]) * np.sign(step[k])))) / abs(step[k])
            for k in range(3) if abs(step[k]) > 1e-12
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
        fields["max_rotor_thrust_N"] = float(np.max(result.rotor_thrust)) if t.size else nan
        fields["saturation_fraction"] = float(np.mean(at_bound)) if t.size else nan
    if result.disturbed:
        fields["max_disturbance_force_N"] = _peak(np.linalg.norm(result.disturbance_force, axis=1))
    if result.estimates is not None:
        fields["observer_rms_error"] = {
            name: (float(np.sqrt(np.mean((result.estimates[win, k] - x[win, IDX[name]]) ** 2)))
                   if w_err.size else nan)
            for k, name in enumerate(OBSERVED)
        }
    return Metrics(**fields)
