"""Summary metrics of a run.  Names are a contract: sweeps, baselines and CI compare them.

The integrator folds every logged row into running sums and extremes as it goes
(:mod:`poledrone.sim.tally` defines them); this module turns them into :class:`Metrics`.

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
import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..config.reference import CircleReference, SetpointReference
from ..config.schema import ExperimentConfig

if TYPE_CHECKING:  # only types here: reading metric tables need not import numba
    from ..sim.simulate import SimResult
    from ..sim.tally import RunTally

OBSERVED = ("a", "va", "b", "vb")  # the observer's estimates, in the order of SimResult.estimates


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
        """Metrics as a mapping, absent (None) entries dropped (nested mappings copied)."""
        # not dataclasses.asdict: its recursive deep copy cost a sweep 0.1 ms per point
        values = ((f.name, getattr(self, f.name)) for f in dataclasses.fields(self))
        return {k: dict(v) if isinstance(v, dict) else v for k, v in values if v is not None}

    def flat(self) -> dict:
        """Nested entries flattened with dots (``observer_rms_error.va``)."""
        out = {}
        for k, v in self.as_dict().items():
            if isinstance(v, dict):
                out.update({f"{k}.{kk}": vv for kk, vv in v.items()})
            else:
                out[k] = v
        return out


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
    angle = np.asarray(angle_rad, float)
    return _mean_direction_deg(float(np.mean(np.cos(angle))), float(np.mean(np.sin(angle))))


def _mean_direction_deg(cos_mean: float, sin_mean: float) -> float:
    """The angle (deg, in (-180, 180]) of the mean unit vector (cos_mean, sin_mean); NaN below 1e-12."""
    if math.hypot(cos_mean, sin_mean) < 1e-12:
        return math.nan
    deg = math.degrees(math.atan2(sin_mean, cos_mean))
    return 180.0 if deg == -180.0 else deg


def compute_metrics(result: SimResult, *, config: ExperimentConfig) -> Metrics:
    """Compute :class:`Metrics` of a run from its tally (:mod:`poledrone.sim.tally`, where each
    metric's running sum or extreme is defined), or, for a result built from traces alone, from
    its traces folded through the same tally.

    A run that diverged logs huge values before the non-finite step; squaring them overflows to
    inf, which is the right metric (an infinite control energy), not a warning for the user.

    Raises
    ------
    ValueError : ``result`` has neither a tally nor traces
    """
    if result.tally is None and not result.has_traces:
        raise ValueError("the result has neither a tally nor traces: no metrics to compute")
    tally = result.tally if result.tally is not None else fold_traces(result, config=config)
    with np.errstate(over="ignore", invalid="ignore"):
        return _finish(tally, result=result, config=config)


def fold_traces(result: SimResult, *, config: ExperimentConfig) -> RunTally:
    """The tally of a result's traces (rows ``result.time``), as the integrator folds them."""
    from ..sim import tally as tl

    n = result.time.size
    V = np.zeros((n, tl.N_V))
    V[:, tl.V_X:tl.V_EST] = result.states  # each block of the row ends where the next begins
    if result.estimates is not None:
        V[:, tl.V_EST:tl.V_U] = result.estimates
    V[:, tl.V_U:tl.V_DU] = result.inputs
    V[:, tl.V_DU:tl.V_REF] = result.du
    V[:, tl.V_REF:tl.V_ROTOR] = result.reference
    rotors = result.rotor_thrust is not None
    if rotors:
        V[:, tl.V_ROTOR:tl.V_ROTOR_CMD] = result.rotor_thrust
        V[:, tl.V_ROTOR_CMD:tl.V_FORCE] = result.rotor_command
    if result.disturbance_force is not None:
        V[:, tl.V_FORCE:tl.V_COS] = result.disturbance_force
    acc = tl.fresh(1)[0]
    tl.tally_rows(acc, np.ascontiguousarray(result.time, float), V, tl.window_row(config, result.time),
                  tl.lane_par(config, rotor_bounds=result.rotor_bounds), np.int64(tl.reference_kind(config)),
                  result.estimates is not None, rotors)
    return tl.RunTally(sums=acc, rows=n, estimates=result.estimates is not None, rotors=rotors)


def _nanmax(*values: float) -> float:
    """The largest value, NaN if any is NaN (numpy's rule)."""
    return math.nan if any(math.isnan(v) for v in values) else max(values)


def _finish(tally: RunTally, *, result: SimResult, config: ExperimentConfig) -> Metrics:
    """The metrics of a tally; ``result`` gives the status, end time and whether it was disturbed."""
    from ..sim import tally as tl

    a = tally.sums.tolist()  # Python floats: every metric a float, not a numpy scalar
    n = tally.rows
    nan = math.nan
    L = config.plant.pole_length
    nw = a[tl.A_W_ROWS]
    windowed = nw > 0
    # peaks of monotone maps are the maps of the extreme arguments (arccos falls, arcsin rises)
    if n:
        tilt = math.acos(min(max(float(a[tl.A_COSCOS]), -1.0), 1.0))
        pole = math.asin(min(max(math.sqrt(a[tl.A_POLE2]) / L, 0.0), 1.0))
        pole_axis = math.asin(min(max(_nanmax(a[tl.A_A], a[tl.A_B]) / L, 0.0), 1.0))
    else:
        tilt = pole = pole_axis = nan
    peak = (lambda k: float(a[k])) if n else (lambda k: nan)
    fields = dict(
        status=result.status,
        end_time_s=float(result.end_time),
        max_abs_roll_deg=math.degrees(peak(tl.A_ROLL)),
        max_abs_pitch_deg=math.degrees(peak(tl.A_PITCH)),
        max_abs_yaw_deg=math.degrees(peak(tl.A_YAW)),
        max_tilt_deg=math.degrees(tilt),
        max_pole_tilt_deg=math.degrees(pole),
        max_pole_axis_deg=math.degrees(pole_axis),
        max_thrust_N=peak(tl.A_T_MAX),
        min_thrust_N=peak(tl.A_T_MIN),
        max_abs_torque_Nm=peak(tl.A_TORQUE),
        control_energy=float(a[tl.A_ENERGY]),
        rms_position_error_m=math.sqrt(a[tl.A_W_ERR2] / nw) if windowed else nan,
        max_position_error_m=float(a[tl.A_W_ERR]) if windowed else nan,
        max_abs_z_error_m=float(a[tl.A_W_ZERR]) if windowed else nan,
    )
    reference = config.reference
    if isinstance(reference, CircleReference):
        mean_r = a[tl.A_W_RADIUS] / nw if windowed else nan
        fields.update(
            mean_radius_m=float(mean_r),
            radius_error_pct=100.0 * (mean_r - reference.radius) / reference.radius,
            phase_lag_deg=_mean_direction_deg(a[tl.A_W_COS] / nw, a[tl.A_W_SIN] / nw) if windowed else nan,
        )
    elif isinstance(reference, SetpointReference):
        last = int(a[tl.A_OUTSIDE])
        if last < 0:
            settle = 0.0
        elif last == n - 1:
            settle = nan  # still outside the band at the end: it never settled
        else:
            settle = float(a[tl.A_OUTSIDE_T])
        over = [100.0 * max(0.0, float(a[tl.A_OVER + k])) / abs(a[tl.A_STEP + k])
                for k in range(3) if abs(a[tl.A_STEP + k]) > 1e-12]
        fields.update(  # a run that stopped before the window has no set-point metrics
            final_position_error_m=float(a[tl.A_LAST_ERR]) if windowed else nan,
            settling_time_s=settle if windowed else nan,
            overshoot_pct=(float(max(over)) if over else 0.0) if windowed else nan,
        )
    if tally.rotors:
        fields["max_rotor_thrust_N"] = peak(tl.A_ROTOR)
        fields["saturation_fraction"] = a[tl.A_AT_BOUND] / n if n else nan
    if result.disturbed:
        fields["max_disturbance_force_N"] = peak(tl.A_FORCE)
    if tally.estimates:
        fields["observer_rms_error"] = {
            name: math.sqrt(a[tl.A_W_EST2 + k] / nw) if windowed else nan for k, name in enumerate(OBSERVED)
        }
    return Metrics(**fields)
