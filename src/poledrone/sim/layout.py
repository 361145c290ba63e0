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
SIG_CMD = 0                        # controller command u* + du (4): held between samples with a sample time
SIG_DELAYED = SIG_CMD + N_U        # the command after the latency buffer, u* + du (4): what reaches the actuators
SIG_U = SIG_DELAYED + N_U          # thrust and torques the plant receives (4), N, N m
SIG_DU = SIG_U + N_U               # those minus the hover feed-forward u* (4)
SIG_ROTOR = SIG_DU + N_U           # rotor thrusts delivered (4), N
SIG_ROTOR_CMD = SIG_ROTOR + N_ROTORS  # rotor commands from the mixer, before saturation (4), N
SIG_FORCE = SIG_ROTOR_CMD + N_ROTORS  # disturbance force on the drone (3), N
N_SIG = SIG_FORCE + N_FORCE

# rows of the kernel's signal registers R (rows, lanes): the signals of one evaluation; the
# controller's input v = [c; e; xh; y_obs] starts at R_V and its output z follows v
R_NOISE = 0                        # measurement noise on the 16 states, held over the step
R_Y = R_NOISE + N_PLANT            # measured state
R_CMD = R_Y + N_PLANT              # controller output du (4)
R_HELD = R_CMD + N_U               # held du of a sampled controller (4)
R_DELAYED = R_HELD + N_U           # du after the latency (4)
R_U = R_DELAYED + N_U              # thrust and torques to the plant (4), N, N m
R_F_CMD = R_U + N_U                # rotor commands (4), N
R_F = R_F_CMD + N_ROTORS           # rotor thrusts delivered (4), N
R_V = R_F + N_ROTORS               # controller input v (n_c + 16 + 2 n_obs), then its output z (n_c + 4 + n_obs)

# actuator kinds
ACT_IDEAL, ACT_ROTORS = 0, 1
# push table columns
PUSH_STEP, PUSH_TO_POLE, PUSH_J = 0, 1, 2
N_PUSH_COLS = PUSH_J + 3
# schedule (integers shared by a batch)
STAGES = 4  # RK4 evaluations per (sub)step; the latency buffer holds one command per evaluation

# run status
COMPLETED, POLE_DROPPED, DIVERGED, OUT_OF_BOUNDS = 0, 1, 2, 3
RUNNING = -1  # a lane still integrating (never a final status)
STATUS = ("completed", "pole_dropped", "diverged", "out_of_bounds")
