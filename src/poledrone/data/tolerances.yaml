# Default tolerances of `poledrone compare`; override any of them with --tolerances FILE.
#
# A metric is unchanged when |new - base| <= atol + rtol * |base|.  Outside that band
# `direction` decides the verdict:
#   lower           lower is better (errors, peaks, energy)
#   higher          higher is better
#   closer_to_zero  a smaller magnitude is better (signed errors such as a phase lag)
#   equal           any change is a regression
#   info            a change is reported but never a regression (judged via another metric)
# Keys are metric names as `run --json` and metrics.csv spell them (nested ones dotted);
# `*` and `?` are wildcards (observer_rms_error.*).  An entry gives only the fields it
# changes; the rest come from `default`.  In an override file, an entry is merged over
# the entry of the same key here, and its own entries (exact or pattern) win over these.
# The simulation is deterministic (fixed-step RK4, seeded noise), so the defaults are
# tight: they flag any change of behaviour.  Loosen `default.rtol` in your own file if
# CI machines differ in BLAS/LAPACK.

default: {atol: 1.0e-9, rtol: 1.0e-6, direction: lower}

metrics:
  status: {direction: equal}             # a changed status is always a regression
  end_time_s: {rtol: 0.0, direction: higher}   # a run that stops earlier failed earlier

  # peaks over the whole run (deg, N, N m): lower is better, the default
  max_abs_roll_deg: {atol: 1.0e-6}
  max_abs_pitch_deg: {atol: 1.0e-6}
  max_abs_yaw_deg: {atol: 1.0e-6}
  max_tilt_deg: {atol: 1.0e-6}
  max_pole_tilt_deg: {atol: 1.0e-6}
  max_pole_axis_deg: {atol: 1.0e-6}
  min_thrust_N: {direction: higher}      # a deep thrust dip is worse
  max_abs_torque_Nm: {atol: 1.0e-12}

  # tracking in the evaluation window (m, %, deg)
  mean_radius_m: {direction: info}       # reported; judged through radius_error_pct
  radius_error_pct: {atol: 1.0e-6, direction: closer_to_zero}
  phase_lag_deg: {atol: 1.0e-6, direction: closer_to_zero}

  # set-point response
  settling_time_s: {atol: 1.5e-3, rtol: 0.0}   # sampled every dt: allow one sample
  overshoot_pct: {atol: 1.0e-6}

  # design margins of `sweep --margins` (s): more is better
  delay_margin_s: {rtol: 1.0e-4, direction: higher}
  motor_lag_margin_s: {rtol: 1.0e-4, direction: higher}

  # observer estimation error (m, m/s)
  "observer_rms_error.*": {atol: 1.0e-12}
