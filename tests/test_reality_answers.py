"""Known answers for the reality effects: the rotor lag's step, the sampled controller's step
response, the gusts' statistics and spectrum, and the latency at which the nonlinear loop breaks.

Statistical tolerances are several times the sampling error (stated at each), and every draw is
seeded, so these tests are deterministic.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.signal import cont2discrete, dlsim, lsim, welch

from conftest import short
from poledrone.config.reality import DisturbanceConfig
from poledrone.control.design import design
from poledrone.control.time_margins import delay_margin
from poledrone.model.names import IDX
from poledrone.sim.disturbances import force_schedule
from poledrone.sim.simulate import prepare, simulate, simulate_prepared


# --------------------------------------------------------------------------- rotor lag
@pytest.mark.parametrize("actuators", [{"kind": "rotors", "time_constant": 0.005},
                                       {"kind": "ideal", "time_constant": 0.02}])
def test_lag_step_is_one_minus_exp(actuators):
    """A step of the command from 0 (lag states zero, controller gains zero, command = hover) gives
    f(t) = f_hover (1 - e^(-t/tau)) on every rotor (or input): exactly RK4's amplification
    R(-h/tau)^k, and the continuous answer to RK4's error (h/tau = 0.2: 5.8e-6 measured)."""
    c = short({"actuators": actuators, "reference": {"kind": "setpoint"}}, duration=0.1)
    p = prepare(c, design(c))
    m = p.loop
    assert p.substeps == 1 and m.n_lag == 4
    step = dataclasses.replace(m, Cc=np.zeros_like(m.Cc), Dc=np.zeros_like(m.Dc),
                               x0=np.concatenate([m.x0[:-4], np.zeros(4)]))
    r = simulate_prepared([dataclasses.replace(p, loop=step)])[0]
    tau, t = actuators["time_constant"], r.time
    target = m.unmix @ m.ustar  # the hover thrust per rotor (identity mixer for the ideal lag)
    assert_allclose(target, m.ustar[0] / 4 if actuators["kind"] == "rotors" else m.ustar, rtol=1e-12)
    f = r.rotor_thrust if actuators["kind"] == "rotors" else r.inputs
    z = -1e-3 / tau
    R = 1 + z + z * z / 2 + z ** 3 / 6 + z ** 4 / 24
    assert_allclose(f, np.outer(1 - R ** np.arange(t.size), target), rtol=1e-12, atol=1e-14)
    assert_allclose(f, np.outer(1 - np.exp(-t / tau), target), rtol=0, atol=1e-5 * np.max(target))


# --------------------------------------------------------------------------- sampled controller
def test_sampled_controller_step_response_is_cont2discrete_zoh():
    """The sampled filters' response to a held unit step of the x error equals scipy's
    cont2discrete ZOH (dlsim) and, at the samples, the continuous filters' step response; in a
    flown run the logged filters obey c[k+1] = Ad c[k] + Bd e[k] at every sample instant and the
    command is held at du = Cc c[k] + Dc e[k] between them."""
    Ts = 0.002
    c = short({"controller": {"sample_time": Ts}}, duration=0.5)
    d = design(c)
    r = simulate(c, d)
    assert r.status == "completed"
    m = prepare(c, d).loop
    Ac, Bc, Cc, Dc = d.controller_ss()
    Ad, Bd, *_ = cont2discrete((Ac, Bc, Cc, Dc), Ts, method="zoh")
    u = np.zeros((60, Bc.shape[1]))
    u[:, IDX["x"]] = 1.0
    cc, ys = np.zeros(Ac.shape[0]), []
    for k in range(u.shape[0]):
        ys.append(Cc @ cc + Dc @ u[k])
        cc = m.Ac @ cc + m.Bc @ u[k]
    _, y_zoh, _ = dlsim((Ad, Bd, Cc, Dc, Ts), u)
    _, y_cont, _ = lsim((Ac, Bc, Cc, Dc), u, np.arange(u.shape[0]) * Ts)
    assert np.max(np.abs(y_zoh)) > 0.5
    assert_allclose(ys, y_zoh, rtol=1e-12, atol=1e-14)
    assert_allclose(ys, y_cont, rtol=1e-9, atol=1e-12)
    e = r.states.copy()
    e[:, [IDX["x"], IDX["y"], IDX["z"]]] -= r.reference
    n = 2  # steps per sample
    k = np.arange(0, r.time.size - n, n)
    assert_allclose(r.filter_states[k + n], r.filter_states[k] @ Ad.T + e[k] @ Bd.T, rtol=1e-10, atol=1e-12)
    du = r.filter_states[k] @ Cc.T + e[k] @ Dc.T
    for j in range(n):
        assert_allclose(r.du[k + j], du, rtol=1e-10, atol=1e-12)


# --------------------------------------------------------------------------- gusts
GUSTS = DisturbanceConfig.model_validate({"gusts": {"std": [0.3, 0.2, 0.1], "time_constant": 0.05}})


def test_gust_std_correlation_time_spectrum_and_independence():
    """2e6 steps of 1 ms, 40 000 correlation times.  Sampling errors (AR(1), phi = e^(-dt/tau)):
    std 0.35 %, correlation time from the lag-1 autocorrelation 0.7 %, a cross-correlation
    0.005, the Welch level averaged over 0.1-2 Hz about 1.5 %; tolerances are 4-6 of them.
    Measured (seed 3): std 0.30007, 0.19973, 0.09972 N; tau 50.09, 49.90, 49.72 ms."""
    dt, tau = 1e-3, 0.05
    f = force_schedule(GUSTS, n_steps=2_000_000, dt=dt, rng=np.random.default_rng(3))
    assert_allclose(np.std(f, axis=0), [0.3, 0.2, 0.1], rtol=0.02)
    assert_allclose(np.mean(f, axis=0), 0.0, atol=0.02 * 0.3)  # mean's error: std sqrt(2 tau / T) = 0.0067 std
    for axis in range(3):
        g = f[:, axis] - f[:, axis].mean()
        r1 = np.dot(g[:-1], g[1:]) / np.dot(g, g)
        assert_allclose(-dt / math.log(r1), tau, rtol=0.04)
        r_tau = np.dot(g[:-50], g[50:]) / np.dot(g, g)
        assert_allclose(r_tau, math.exp(-1), atol=0.03)  # autocorrelation std^2 e^(-|t|/tau) at t = tau
    cross = np.corrcoef(f.T)[np.triu_indices(3, 1)]
    assert np.all(np.abs(cross) < 0.03)
    # the two-sided spectrum per hertz, S = 2 std^2 tau / (1 + (w tau)^2) at w = 2 pi f
    fr, S = welch(f[:, 0], fs=1 / dt, nperseg=8192, return_onesided=False, detrend=False)
    band = (np.abs(fr) > 0.1) & (np.abs(fr) < 2.0)
    want = 2 * 0.3 ** 2 * tau / (1 + (2 * math.pi * fr[band] * tau) ** 2)
    assert_allclose(np.mean(S[band] / want), 1.0, rtol=0.06)


def test_gusts_are_stationary_from_the_start():
    """Over 4000 seeds the force at t = 0 and at t = tau has the configured std (sampling error
    1.1 %, tolerance 5 %) and the correlation e^(-1) between them (error 0.012, tolerance 0.05)."""
    g = np.array([force_schedule(GUSTS, n_steps=50, dt=1e-3, rng=np.random.default_rng(s))[[0, 50]]
                  for s in range(4000)])
    assert_allclose(np.std(g[:, 0], axis=0), [0.3, 0.2, 0.1], rtol=0.05)
    assert_allclose(np.std(g[:, 1], axis=0), [0.3, 0.2, 0.1], rtol=0.05)
    rho = [np.corrcoef(g[:, 0, k], g[:, 1, k])[0, 1] for k in range(3)]
    assert_allclose(rho, math.exp(-1), atol=0.05)


# --------------------------------------------------------------------------- latency
def test_nonlinear_latency_boundary_brackets_the_linear_delay_margin():
    """The thesis circle at dt = 0.1 ms: 1.6 ms of latency flies 5 s, 1.7 ms does not, either side
    of the linear delay margin 1.660 ms (measured on 10 s at dt = 0.01 ms: 1.66 flies, 1.67 drops
    the pole at 4.4 s)."""
    c = short({"reference": {"kind": "circle"}, "simulation": {"dt": 1e-4}}, duration=5.0)
    d = design(c)
    Ac, Bc, Cc, Dc = d.controller_ss()
    tau = delay_margin(d.linear.A, d.linear.B, Ac, Bc, Cc, Dc, check=False).tau
    assert 1.6e-3 < tau < 1.7e-3
    inside = short({"reference": {"kind": "circle"}, "simulation": {"dt": 1e-4}, "controller": {"delay": 1.6e-3}},
                   duration=5.0)
    outside = short({"reference": {"kind": "circle"}, "simulation": {"dt": 1e-4}, "controller": {"delay": 1.7e-3}},
                    duration=5.0)
    assert simulate(inside, d).status == "completed"
    assert simulate(outside, d).status != "completed"
