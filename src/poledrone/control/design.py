"""Controller synthesis: FS-LQR (thesis 4.44-4.52), plain LQR, and the pole observer (4.3).

The FS-LQR augments the 16 plant states with the state-filter states z_q and the
input-filter states z_r (25 states for the thesis's weights) and solves the cross-term
LQR ``J = int x_a' Q_a x_a + 2 x_a' N_a u + u' R_a u dt`` (:func:`.lqr.care`: the ordered
Schur form of the Hamiltonian, scipy's ``solve_continuous_are`` where R is poorly conditioned
or the Schur solution's residual is large);
the tests check every gain against ``control.lqr`` and scipy's solver.  The Riccati solver accepts an indefinite cost
silently, so the four assumptions of the thesis (R_a > 0, Q_bar >= 0, (A_bar, B_a)
stabilizable, (A_bar, Q_bar^1/2) detectable) are checked first; a failure raises
:class:`DesignError` naming the one that fails (:mod:`.lqr`).  The observer's poles are placed by
:func:`poledrone.control.placement.place`, ``control.place``'s algorithm; python-control
itself (seconds to import) is not needed to design.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

from itertools import permutations

import numpy as np

from ..model.analysis import RankReport, controllability, observability
from ..model.names import INPUT_NAMES, STATE_NAMES
from ..config.controller import FSLQRConfig, LQRConfig
from ..config.schema import ExperimentConfig
from ..model.plant import LinearModel, PlantParams, linearize
from .errors import DesignError, quiet_numerics
from .lqr import R_RTOL, check_lqr_assumptions, lqr_gain, solve_lqr  # noqa: F401  (importable from here too)
from .placement import place
from .shaping import FilterBank, filter_bank

POLE_RTOL = 1e-6  # achieved observer poles this close (relative) to the requested ones are placed


@dataclass(frozen=True)
class ObserverDesign:
    """Luenberger observer of the pole, thesis sign convention: de/dt = (A_p + H C_p) e.

    Attributes
    ----------
    A_p : (4, 4), B_p : (4, 2) inputs roll, pitch (rad), C_p : (2, 4) measures a, b
    H : (4, 2) observer gain
    requested_poles : (4,) complex, as configured
    achieved_poles : (4,) complex, eig(A_p + H C_p) sorted like the requested ones
    observability : of (A_p, C_p)
    """

    A_p: np.ndarray
    B_p: np.ndarray
    C_p: np.ndarray
    H: np.ndarray
    requested_poles: np.ndarray
    achieved_poles: np.ndarray
    observability: RankReport


@dataclass(frozen=True)
class Design:
    """A designed controller (and observer) on the design plant's hover linearization.

    Attributes
    ----------
    kind : 'fslqr' or 'lqr'
    linear : the plant's hover linearization (A, B)
    A_a : (n_a, n_a), B_a : (n_a, 4) — augmented pair (A, B for plain LQR)
    Q_a, R_a, N_a : the cost, (n_a, n_a), (4, 4), (n_a, 4)
    K : (4, n_a) gain, du = -K [e; z_q; z_r]
    closed_loop_poles : (n_a,) complex, eig(A_a - B_a K), slowest first
    augmented_states : (n_a,) names
    controllability_plant : of the plant's (A, B)
    controllability_augmented : of (A_a, B_a) (the plant's for plain LQR): computed when first
        read, since a sweep's points never read it (about a sixth of a design's time)
    """

    kind: str
    linear: LinearModel
    A_a: np.ndarray
    B_a: np.ndarray
    Q_a: np.ndarray
    R_a: np.ndarray
    N_a: np.ndarray
    K: np.ndarray
    closed_loop_poles: np.ndarray
    augmented_states: tuple[str, ...]
    controllability_plant: RankReport
    bank: FilterBank | None
    observer: ObserverDesign | None

    @cached_property
    def controllability_augmented(self) -> RankReport:
        """Staircase rank and PBH margin of (A_a, B_a); the plant's report for plain LQR."""
        return self.controllability_plant if self.bank is None else controllability(self.A_a, self.B_a)

    @property
    def controller_states(self) -> tuple[str, ...]:
        """Names of the controller's own states (filter states), in order."""
        return self.augmented_states[len(STATE_NAMES):]

    def _gains(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """K split by the states it feeds back: K_x (4, 16) plant, K_q (4, n_q) state filters,
        K_r (4, n_r) input filters (both empty for plain LQR)."""
        n = len(STATE_NAMES)
        nq = 0 if self.bank is None else self.bank.A_q.shape[0]
        return self.K[:, :n], self.K[:, n:n + nq], self.K[:, n + nq:]

    def controller_ss(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The controller as one LTI block from the error e (16,) to du (4,).

        Returns
        -------
        Ac : (n_c, n_c), Bc : (n_c, 16), Cc : (4, n_c), Dc : (4, 16)
            with dc/dt = Ac c + Bc e, du = Cc c + Dc e, c = [z_q; z_r].
        """
        K_x, K_q, K_r = self._gains()
        n = K_x.shape[1]
        if self.bank is None:
            return np.zeros((0, 0)), np.zeros((0, n)), np.zeros((4, 0)), -K_x
        b = self.bank
        nq = b.A_q.shape[0]
        Ac = np.block([[b.A_q, np.zeros((nq, b.A_r.shape[0]))], [-b.B_r @ K_q, b.A_r - b.B_r @ K_r]])
        Bc = np.vstack([b.B_q, -b.B_r @ K_x])
        Cc = np.hstack([-K_q, -K_r])
        return Ac, Bc, Cc, -K_x

    def controller_parts(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The controller of :meth:`controller_ss` with its input filters driven by the command du.

        Returns
        -------
        Af : (n_c, n_c), Bf : (n_c, 16), Ef : (n_c, 4), Cc : (4, n_c), Dc : (4, 16)
            with dc/dt = Af c + Bf e + Ef du and du = Cc c + Dc e: Af = diag(A_q, A_r),
            Bf = [B_q; 0], Ef = [0; B_r] (so ``Ac = Af + Ef Cc`` and ``Bc = Bf + Ef Dc``).
            Computing du first and feeding it to the input filters costs 4 dense rows fewer
            per evaluation than the folded ``Ac``, ``Bc``, whose input-filter rows are ``B_r K``.
        """
        K_x, K_q, K_r = self._gains()
        n = K_x.shape[1]
        if self.bank is None:
            return np.zeros((0, 0)), np.zeros((0, n)), np.zeros((0, 4)), np.zeros((4, 0)), -K_x
        b = self.bank
        nq, nr = b.A_q.shape[0], b.A_r.shape[0]
        Af = np.block([[b.A_q, np.zeros((nq, nr))], [np.zeros((nr, nq)), b.A_r]])
        Bf = np.vstack([b.B_q, np.zeros((nr, n))])
        Ef = np.vstack([np.zeros((nq, b.B_r.shape[1])), b.B_r])
        return Af, Bf, Ef, np.hstack([-K_q, -K_r]), -K_x


def sort_slowest_first(poles: np.ndarray) -> np.ndarray:
    """Sort eigenvalues by real part, closest to the imaginary axis first."""
    poles = np.asarray(poles, complex)
    return poles[np.lexsort((poles.imag, -poles.real))]


def augment(linear: LinearModel, bank: FilterBank) -> tuple[np.ndarray, ...]:
    """Augmented system and cost (thesis 4.48-4.52, C_a = I).

    Returns
    -------
    A_a, B_a, Q_a, R_a, N_a
    """
    A, B = linear.A, linear.B
    n, m = B.shape
    nq, nr = bank.A_q.shape[0], bank.A_r.shape[0]
    A_a = np.block([
        [A, np.zeros((n, nq)), np.zeros((n, nr))],
        [bank.B_q, bank.A_q, np.zeros((nq, nr))],
        [np.zeros((nr, n)), np.zeros((nr, nq)), bank.A_r],
    ])
    B_a = np.vstack([B, np.zeros((nq, m)), bank.B_r])
    # cost = |y_p|^2 + |u_p|^2 with y_p = D_q x + C_q z_q, u_p = C_r z_r + D_r u
    M_q = np.hstack([bank.D_q, bank.C_q, np.zeros((n, nr))])
    M_r = np.hstack([np.zeros((m, n + nq)), bank.C_r])
    Q_a = M_q.T @ M_q + M_r.T @ M_r
    N_a = M_r.T @ bank.D_r
    R_a = bank.D_r.T @ bank.D_r
    return A_a, B_a, Q_a, R_a, N_a


def match_poles(requested: np.ndarray, achieved: np.ndarray) -> np.ndarray:
    """``achieved`` reordered to pair with ``requested``: the pairing of least total distance.

    Exhaustive over the n! pairings (n = 4 for the pole observer); ties go to the first
    pairing in lexicographic order.
    """
    cost = np.abs(requested[:, None] - achieved[None, :])
    rows = np.arange(len(requested))
    best = min(permutations(range(len(achieved))), key=lambda p: cost[rows, list(p)].sum())
    return achieved[list(best)]


def design_observer(linear: LinearModel, poles: tuple[complex, ...]) -> ObserverDesign:
    """Place eig(A_p + H C_p) at ``poles``: H = place(A_p^T, -C_p^T, P)^T (thesis 2.3.2).

    ``place`` is YT, as in ``control.place``: with two measurements the gain is not unique,
    and YT picks the one with the best-conditioned closed-loop eigenvectors.
    """
    A_p, B_p, C_p = linear.pole_model()
    obs = observability(A_p, C_p)
    if not obs.full:
        raise DesignError(f"(A_p, C_p) is not observable: rank {obs.rank} of {obs.n}")
    requested = np.array(poles, complex)
    try:
        with quiet_numerics("observer pole placement") as caught:
            H = place(A_p.T, -C_p.T, requested).T
            achieved = np.linalg.eigvals(A_p + H @ C_p)
    except DesignError:
        raise
    except Exception as exc:
        raise DesignError(f"observer pole placement failed ({' '.join(str(exc).split())})") from None
    if not (np.all(np.isfinite(H)) and np.all(np.isfinite(achieved))):
        raise DesignError("observer pole placement failed (the gain H is not finite)")
    achieved = match_poles(requested, achieved)
    miss = float(np.max(np.abs(achieved - requested) / np.maximum(1.0, np.abs(requested))))
    if miss > POLE_RTOL:  # a numerical warning (if any) is the reason; else it stays silent
        why = f" ({caught[0]})" if caught else ""
        raise DesignError(f"observer poles could not be placed: achieved poles differ from the requested ones "
                          f"by {miss:.3g} (relative){why}")
    return ObserverDesign(A_p=A_p, B_p=B_p, C_p=C_p, H=H, requested_poles=requested,
                          achieved_poles=achieved, observability=obs)


def _check_finite(**matrices: np.ndarray) -> None:
    """DesignError naming the first matrix with an infinity or NaN (a weight too large to square)."""
    for label, M in matrices.items():
        if not np.all(np.isfinite(M)):
            raise DesignError(f"{label} is not finite: a weight or filter coefficient is too large for double "
                              "precision (weights enter the cost squared; keep them below about 1e150)")


@dataclass(frozen=True)
class PlantAnalysis:
    """What a design needs of the design plant alone, shared by every design on that plant.

    Attributes
    ----------
    params : the design plant
    linear : its hover linearization
    controllability : of (A, B), staircase rank and PBH margin
    """

    params: PlantParams
    linear: LinearModel
    controllability: RankReport


def analyse_plant(params: PlantParams) -> PlantAnalysis:
    """Linearize the design plant at hover and test its controllability (DesignError if not finite)."""
    with quiet_numerics("the hover linearization"):
        linear = linearize(params)
    if not (np.all(np.isfinite(linear.A)) and np.all(np.isfinite(linear.B))):
        raise DesignError("the hover linearization is not finite for these plant parameters")
    for shared in (linear.A, linear.B, linear.x_eq, linear.u_eq):  # shared by every design on the plant
        shared.setflags(write=False)
    return PlantAnalysis(params=params, linear=linear, controllability=controllability(linear.A, linear.B))


def design(config: ExperimentConfig, *, plant: PlantAnalysis | None = None) -> Design:
    """Design the configured controller and observer on ``config.model_plant``.

    ``plant`` is :func:`analyse_plant` of that plant when the caller has it already (a sweep
    designs many controllers on one plant); it must be of ``config.model_plant``.
    """
    params = config.model_plant.params()
    if plant is None:
        plant = analyse_plant(params)
    elif plant.params != params:
        raise ValueError("design(plant=...) is the analysis of another plant than config.model_plant")
    linear, plant_report = plant.linear, plant.controllability
    ctrl = config.controller
    if isinstance(ctrl, FSLQRConfig):
        with quiet_numerics("building the weight filters"):
            bank = filter_bank(state_weights=ctrl.state_weights, input_weights=ctrl.input_weights)
            A_a, B_a, Q_a, R_a, N_a = augment(linear, bank)
        names = STATE_NAMES + bank.q_names + bank.r_names
        _check_finite(A_a=A_a, B_a=B_a, Q_a=Q_a, R_a=R_a, N_a=N_a)
    elif isinstance(ctrl, LQRConfig):
        bank = None
        A_a, B_a = linear.A, linear.B
        Q_a = np.diag([ctrl.q[s] for s in STATE_NAMES])
        R_a = np.diag([ctrl.r[u] for u in INPUT_NAMES])
        N_a = np.zeros(B_a.shape)
        names = STATE_NAMES
    else:  # pragma: no cover - the config union has two members
        raise DesignError(f"unknown controller kind {ctrl.kind!r}")
    _check_finite(Q_a=Q_a, R_a=R_a)
    K = solve_lqr(A_a, B_a, Q_a, R_a, N_a, names=names)
    observer = design_observer(linear, config.observer.pole_values()) if config.observer else None
    return Design(
        kind=ctrl.kind, linear=linear, A_a=A_a, B_a=B_a, Q_a=Q_a, R_a=R_a, N_a=N_a, K=K,
        closed_loop_poles=sort_slowest_first(np.linalg.eigvals(A_a - B_a @ K)),
        augmented_states=names, controllability_plant=plant_report, bank=bank, observer=observer,
    )
