"""A python-control user's whole script for poledrone's default experiment (the 15-s circle).

What someone who has the model but not poledrone would write: the thesis's FS-LQR designed
with ``control.lqr`` on the augmented system (thesis 4.48-4.52, weights realized with
``control.ss(control.tf(...))``), the nonlinear plant as an ``nlsys``, the controller as an
``ss`` block, interconnected and simulated with ``control.input_output_response`` over 15 s
on poledrone's output times (every 1 ms).  The numbers are the thesis's, written out as a
user would.  Only the model itself is borrowed from poledrone -- ``poledrone.model.plant``,
plain numpy, so both integrate the same equations.

    python benchmarks/pc_user_circle.py                  # interconnected blocks, as python-control teaches
    python benchmarks/pc_user_circle.py --loop one-nlsys # one hand-written closed-loop update function

It prints one JSON line: the rms position error over 10-15 s (poledrone's
``rms_position_error_m``), the slowest closed-loop poles, the solver's success.  See
benchmarks/README.md (``bench_process.py`` times it as a whole process).
"""

from __future__ import annotations

import argparse
import json

import control
import numpy as np

from poledrone.model.names import IDX, INPUT_NAMES, STATE_NAMES
from poledrone.model.plant import PlantParams, dynamics, linearize

PLANT = PlantParams(mass=0.5, inertia=(3.2e-3, 3.2e-3, 5.5e-3), pole_length=1.0, gravity=9.81)
# thesis section 4.6: resonators on x, y, an integrator on z, constants elsewhere, leads on the inputs
STATE_WEIGHTS = {"x": control.tf([500.0], [1.0, 0.0, 9.0]), "y": control.tf([500.0], [1.0, 0.0, 9.0]),
                 "z": control.tf([20.0], [1.0, 0.0]), "vx": 20.0, "vy": 20.0, "vz": 20.0,
                 "roll": 70.0, "pitch": 70.0, "yaw": 70.0, "wx": 50.0, "wy": 50.0, "wz": 50.0,
                 "a": 70.0, "va": 70.0, "b": 70.0, "vb": 70.0}
INPUT_WEIGHT = control.tf([0.03, 1.0], [0.0015, 1.0])
RADIUS, OMEGA, HEIGHT = 0.5, 3.0, 1.0
DURATION, DT = 15.0, 1e-3


def stack(weights):
    """Block-diagonal state-space of SISO weights: (A, B, C, D), one input/output per weight."""
    blocks = [control.ss(w) if isinstance(w, control.TransferFunction) else control.ss([], [], [], [[w]])
              for w in weights]
    n = sum(b.nstates for b in blocks)
    k = len(blocks)
    A, B, C, D = np.zeros((n, n)), np.zeros((n, k)), np.zeros((k, n)), np.zeros((k, k))
    i = 0
    for j, b in enumerate(blocks):
        s = slice(i, i + b.nstates)
        A[s, s], B[s, j], C[j, s], D[j, j] = b.A, b.B[:, 0], b.C[0], b.D[0, 0]
        i += b.nstates
    return A, B, C, D


def design():
    lin = linearize(PLANT)
    A, B = lin.A, lin.B
    Aq, Bq, Cq, Dq = stack([STATE_WEIGHTS[s] for s in STATE_NAMES])
    Ar, Br, Cr, Dr = stack([INPUT_WEIGHT] * 4)
    n, m, nq, nr = 16, 4, Aq.shape[0], Ar.shape[0]
    A_a = np.block([[A, np.zeros((n, nq + nr))],
                    [Bq, Aq, np.zeros((nq, nr))],
                    [np.zeros((nr, n + nq)), Ar]])
    B_a = np.vstack([B, np.zeros((nq, m)), Br])
    Mq = np.hstack([Dq, Cq, np.zeros((n, nr))])
    Mr = np.hstack([np.zeros((m, n + nq)), Cr])
    Q_a, N_a, R_a = Mq.T @ Mq + Mr.T @ Mr, Mr.T @ Dr, Dr.T @ Dr
    K, _, poles = control.lqr(A_a, B_a, Q_a, R_a, N_a)
    # the controller e -> du: filter states c = [z_q; z_r], du = -K [e; z_q; z_r]
    Kx, Kq, Kr = K[:, :n], K[:, n:n + nq], K[:, n + nq:]
    Ac = np.block([[Aq, np.zeros((nq, nr))], [-Br @ Kq, Ar - Br @ Kr]])
    Bc = np.vstack([Bq, -Br @ Kx])
    Cc = np.hstack([-Kq, -Kr])
    return lin, (Ac, Bc, Cc, -Kx), poles


def reference(t):
    return np.array([RADIUS * np.sin(OMEGA * t), RADIUS * np.cos(OMEGA * t), HEIGHT])


def interconnected(lin, ctrl_ss):
    """Plant, reference, error, controller and feed-forward blocks, connected by signal names."""
    Ac, Bc, Cc, Dc = ctrl_ss
    ustar = lin.u_eq
    plant = control.nlsys(lambda t, x, u, params: dynamics(x, u, PLANT), lambda t, x, u, params: x,
                          states=[f"p_{s}" for s in STATE_NAMES], inputs=list(INPUT_NAMES),
                          outputs=list(STATE_NAMES), name="plant")
    ref = control.nlsys(None, lambda t, x, u, params: reference(t), inputs=0,
                        outputs=["x_ref", "y_ref", "z_ref"], name="reference")
    S = np.zeros((16, 3))
    S[IDX["x"], 0] = S[IDX["y"], 1] = S[IDX["z"], 2] = 1.0
    e_names = [f"e_{s}" for s in STATE_NAMES]
    du_names = [f"du_{u}" for u in INPUT_NAMES]
    error = control.ss(np.zeros((0, 0)), np.zeros((0, 19)), np.zeros((16, 0)), np.hstack([np.eye(16), -S]),
                       inputs=list(STATE_NAMES) + ["x_ref", "y_ref", "z_ref"], outputs=e_names, name="error")
    ctrl = control.ss(Ac, Bc, Cc, Dc, inputs=e_names, outputs=du_names, name="controller")
    ff = control.nlsys(None, lambda t, x, u, params: ustar + u, inputs=du_names, outputs=list(INPUT_NAMES),
                       name="feedforward")
    return control.interconnect([plant, ref, error, ctrl, ff], inplist=[], outlist=list(STATE_NAMES),
                                name="closed_loop")


def one_nlsys(lin, ctrl_ss):
    """The whole closed loop in one hand-written update function."""
    Ac, Bc, Cc, Dc = ctrl_ss
    ustar = lin.u_eq
    pos = [IDX["x"], IDX["y"], IDX["z"]]

    def update(t, X, u, params):
        x, c = X[:16], X[16:]
        e = x.copy()
        e[pos] -= reference(t)
        du = Cc @ c + Dc @ e
        return np.concatenate([dynamics(x, ustar + du, PLANT), Ac @ c + Bc @ e])

    return control.nlsys(update, lambda t, X, u, params: X[:16], states=16 + Ac.shape[0], inputs=0,
                         outputs=16, name="closed_loop")


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--loop", choices=("interconnect", "one-nlsys"), default="interconnect")
    args = p.parse_args(argv)
    lin, ctrl_ss, poles = design()
    loop = (interconnected if args.loop == "interconnect" else one_nlsys)(lin, ctrl_ss)
    T = np.arange(round(DURATION / DT) + 1) * DT
    X0 = np.concatenate([lin.x_eq, np.zeros(ctrl_ss[0].shape[0])])
    resp = control.input_output_response(loop, timepts=T, initial_state=X0, t_eval=T)
    x = np.asarray(resp.outputs).T
    err = np.linalg.norm(x[:, [IDX["x"], IDX["y"], IDX["z"]]] - np.array([reference(t) for t in T]), axis=1)
    window = T >= DURATION * 2.0 / 3.0 - 1e-12
    slowest = sorted(np.asarray(poles, complex), key=lambda v: -v.real)[:4]
    print(json.dumps({"loop": args.loop, "success": bool(resp.success),
                      "rms_position_error_m": float(np.sqrt(np.mean(err[window] ** 2))),
                      "slowest_poles": [[v.real, v.imag] for v in slowest]}))


if __name__ == "__main__":
    main()
