"""Named indices of the compiled loop: the integrated state, the logged signals, the status codes.

Every index the kernel uses is defined here once, so ``X[P_A]`` reads as the pole's offset
and a status is ``POLE_DROPPED``, not ``1``.

Integrated state ``X`` (n_tot,): ``[plant (16); controller filter states (n_c);
observer estimates a, va, b, vb (0 or 4); rotor thrusts (0 or 4)]``.  With a sample time the
controller and observer states change only at sample instants (their derivative is zero).
"""

from __future__ import annotations

from ..model.names import IDX, N_INPUTS, N_STATES

# plant states (the model's names, in the model's order)
P_X, P_VX, P_Y, P_VY, P_Z, P_VZ = (IDX[s] for s in ("x", "vx", "y", "vy", "z", "vz"))
P_ROLL, P_PITCH = IDX["roll"], IDX["pitch"]
P_A, P_VA, P_B, P_VB = (IDX[s] for s in ("a", "va", "b", "vb"))
N_PLANT = N_STATES
N_U = N_INPUTS
N_OBS = 4          # the observer estimates a, va, b, vb
N_ROTORS = 4
N_FORCE = 3        # disturbance force, N, inertial x, y, z
# velocities that an impulse changes, in the order of poledrone.model.pole.impulse_jump
IMPULSE_ROWS = (P_VX, P_VY, P_VZ, P_VA, P_VB)
# the observer's inputs: measured roll, pitch (its B_p) and a, b (its output injection)
OBS_INPUTS = (P_ROLL, P_PITCH, P_A, P_B)
REF_ROWS = (P_X, P_Y, P_Z)  # rows of the error that subtract the position reference

# logged signals, one row per logged instant (columns of the kernel's signal log)
SIG_CMD = 0                        # controller output du (4): held between samples with a sample time
SIG_DELAYED = SIG_CMD + N_U        # du after the latency buffer (4): what reaches the actuators
SIG_U = SIG_DELAYED + N_U          # thrust and torques the plant receives (4), N, N m
SIG_ROTOR = SIG_U + N_U            # rotor thrusts delivered (4), N
SIG_ROTOR_CMD = SIG_ROTOR + N_ROTORS  # rotor commands from the mixer, before saturation (4), N
SIG_FORCE = SIG_ROTOR_CMD + N_ROTORS  # disturbance force on the drone (3), N
N_SIG = SIG_FORCE + N_FORCE

# the kernel's scratch vector of one run (one flat array: no array objects to reference-count
# per evaluation); the controller's next filter states follow at W_C_NEXT (n_c of them)
W_NOISE = 0                        # measurement noise on the 16 states, held over the step
W_Y = W_NOISE + N_PLANT            # measured state
W_E = W_Y + N_PLANT                # the controller's input (error)
W_CMD = W_E + N_PLANT              # controller output du (4)
W_HELD = W_CMD + N_U               # held du of a sampled controller (4)
W_DELAYED = W_HELD + N_U           # du after the latency (4)
W_U = W_DELAYED + N_U              # thrust and torques to the plant (4)
W_V = W_U + N_U                    # commanded thrust and torques, u* + du (4)
W_F_CMD = W_V + N_U                # rotor commands (4)
W_F = W_F_CMD + N_ROTORS           # rotor thrusts delivered (4)
W_YO = W_F + N_ROTORS              # the observer's measured inputs (4)
W_XH_NEXT = W_YO + N_OBS           # the observer's next sample (4)
W_JUMP = W_XH_NEXT + N_OBS         # velocity jump of an impulse (5)
W_SIG = W_JUMP + 5                 # the signals of this evaluation (N_SIG), copied to the log
W_C_NEXT = W_SIG + N_SIG

# actuator kinds
ACT_IDEAL, ACT_ROTORS = 0, 1
# push table columns
PUSH_STEP, PUSH_TO_POLE, PUSH_J = 0, 1, 2
N_PUSH_COLS = PUSH_J + 3
# schedule (integers shared by a batch)
STAGES = 4  # RK4 evaluations per (sub)step; the latency buffer holds one command per evaluation

# run status
COMPLETED, POLE_DROPPED, DIVERGED, OUT_OF_BOUNDS = 0, 1, 2, 3
STATUS = ("completed", "pole_dropped", "diverged", "out_of_bounds")
