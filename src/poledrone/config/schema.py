"""Experiment configuration: the strict pydantic schema every command validates.

A YAML file declares one experiment; every field defaults to the thesis's value
(docs/model.md), so ``reference: {kind: circle}`` alone is a complete experiment.
Validation happens once, here; the rest of the library receives the frozen
:class:`ExperimentConfig` and never a raw mapping.  Loading, line numbers and
``--set`` overrides live in :mod:`poledrone.config.loader`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Annotated, Any, Literal, Union

from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    field_validator,
    model_validator,
)

from ..model.names import INPUT_NAMES, STATE_NAMES

if TYPE_CHECKING:  # model.plant imports numpy; validating a config does not need it
    from ..model.plant import PlantParams

StateName = Literal[STATE_NAMES]  # type: ignore[valid-type]  # the model's names, one place
InputName = Literal[INPUT_NAMES]  # type: ignore[valid-type]
MAX_STEPS = 2_000_000  # logged steps per run: 2000 s at 1 ms, ~0.7 GB of traces

Finite = Annotated[float, Field(strict=True, allow_inf_nan=False)]
Positive = Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0)]
NonNegative = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0)]
# Physical bounds (README, "Configuration reference"): wide enough for any multicopter that
# can balance a pole, narrow enough that every derived number (m g, 1/J, g/L) stays finite.
MIN_STEPS = 100  # a run needs at least this many steps of dt (fewer: no trajectory to speak of)
Mass = Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0, le=1000)]  # kg
Inertia = Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0, le=100)]  # kg m^2
Length = Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0, le=100)]  # m
Gravity = Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0, le=100)]  # m/s^2


class Strict(BaseModel):
    """Base model: unknown keys rejected, no coercion, no NaN/inf, frozen."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False, defer_build=True)


# --------------------------------------------------------------------------- plant
class PlantConfig(Strict):
    """Physical parameters (defaults: AscTec Hummingbird, Mueller & D'Andrea 2014; docs/model.md)."""

    mass: Mass = 0.5
    inertia: tuple[Inertia, Inertia, Inertia] = Field((3.2e-3, 3.2e-3, 5.5e-3), strict=False)
    pole_length: Length = 1.0
    gravity: Gravity = 9.81
    pole_mass: Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0, le=1000)] = 0.0  # kg
    pole_kind: Literal["point_mass", "uniform_rod"] = "point_mass"

    def params(self) -> PlantParams:
        """The plain parameters the model takes."""
        from ..model.plant import PlantParams

        return PlantParams(mass=self.mass, inertia=tuple(self.inertia), pole_length=self.pole_length,
                           gravity=self.gravity, pole_mass=self.pole_mass, pole_kind=self.pole_kind)


# --------------------------------------------------------------------------- weights
# A weight enters the cost squared (|W(jw) x|^2): a negative gain would be its positive twin
# with the sign silently dropped, so gains and constant weights must be >= 0.
class ResonatorParams(Strict):
    gain: NonNegative
    omega: NonNegative


class IntegratorParams(Strict):
    gain: NonNegative


class ResonatorIntegratorParams(Strict):
    gain: NonNegative
    omega: NonNegative
    integral_gain: NonNegative


class TfParams(Strict):
    """A proper transfer function num(s)/den(s), coefficients highest power first."""

    num: list[Finite] = Field(min_length=1)
    den: list[Finite] = Field(min_length=1)

    @model_validator(mode="after")
    def _proper(self) -> "TfParams":
        if self.den[0] == 0.0:
            raise ValueError("den: leading coefficient must be nonzero")
        num = list(self.num)
        while len(num) > 1 and num[0] == 0.0:
            num.pop(0)
        if len(num) > len(self.den):
            raise ValueError(
                f"transfer function must be proper (num degree {len(num) - 1} > den degree {len(self.den) - 1})"
            )
        return self


class LeadParams(Strict):
    """(zero_tau s + 1) / (pole_tau s + 1)."""

    zero_tau: NonNegative
    pole_tau: Positive


class ResonatorWeight(Strict):
    """gain / (s^2 + omega^2)."""

    resonator: ResonatorParams


class IntegratorWeight(Strict):
    """gain / s."""

    integrator: IntegratorParams


class ResonatorIntegratorWeight(Strict):
    """gain / (s^2 + omega^2) + integral_gain / s (the thesis's future-work double filter)."""

    resonator_integrator: ResonatorIntegratorParams


class TfWeight(Strict):
    tf: TfParams


class LeadWeight(Strict):
    lead: LeadParams


def _weight_tag(value: Any) -> str | None:
    """Pick the union member from the single key of a weight mapping."""
    if isinstance(value, BaseModel):
        return next(iter(type(value).model_fields))
    if isinstance(value, dict):
        if len(value) == 1:
            return str(next(iter(value)))
        return "mapping"
    return "number"


StateWeight = Annotated[
    Union[
        Annotated[NonNegative, Tag("number")],
        Annotated[ResonatorWeight, Tag("resonator")],
        Annotated[IntegratorWeight, Tag("integrator")],
        Annotated[ResonatorIntegratorWeight, Tag("resonator_integrator")],
        Annotated[TfWeight, Tag("tf")],
    ],
    Discriminator(
        _weight_tag,
        custom_error_type="weight_kind",
        custom_error_message=(
            "a state weight is a number or one of {resonator: ...}, {integrator: ...}, "
            "{resonator_integrator: ...}, {tf: ...}"
        ),
    ),
]
InputWeight = Annotated[
    Union[
        Annotated[NonNegative, Tag("number")],
        Annotated[LeadWeight, Tag("lead")],
        Annotated[TfWeight, Tag("tf")],
    ],
    Discriminator(
        _weight_tag,
        custom_error_type="weight_kind",
        custom_error_message="an input weight is a number or one of {lead: ...}, {tf: ...}",
    ),
]

# Thesis section 4.6: the FS-LQR weights, cited once here.
THESIS_STATE_WEIGHTS: dict[str, Any] = {
    "x": {"resonator": {"gain": 500.0, "omega": 3.0}},
    "vx": 20.0,
    "y": {"resonator": {"gain": 500.0, "omega": 3.0}},
    "vy": 20.0,
    "z": {"integrator": {"gain": 20.0}},
    "vz": 20.0,
    "roll": 70.0, "pitch": 70.0, "yaw": 70.0,
    "wx": 50.0, "wy": 50.0, "wz": 50.0,
    "a": 70.0, "va": 70.0, "b": 70.0, "vb": 70.0,
}
THESIS_INPUT_WEIGHTS: dict[str, Any] = {
    name: {"lead": {"zero_tau": 0.03, "pole_tau": 0.0015}} for name in INPUT_NAMES
}
# Plain LQR (thesis 5.3 lost its Q): the squares of the FS-LQR's constant weights,
# positions weighted like their velocities (20^2); R = 2 I as the thesis printed.
DEFAULT_LQR_Q: dict[str, float] = {
    name: (20.0 if isinstance(w, dict) else float(w)) ** 2 for name, w in THESIS_STATE_WEIGHTS.items()
}
DEFAULT_LQR_R: dict[str, float] = {name: 2.0 for name in INPUT_NAMES}


def _merge_defaults(value: Any, defaults: dict[str, Any]) -> Any:
    """A config may give only the weights it changes: fill in the rest."""
    if isinstance(value, dict):
        return {**defaults, **value}
    return value


Feedback = Literal["state", "observer"]


class ControllerTiming(Strict):
    """When the controller acts: continuously (the thesis) or sampled every ``sample_time`` s
    (filters and observer discretized exactly, command held), after ``delay`` s of latency."""

    sample_time: Positive | None = None
    delay: NonNegative = 0.0


class FSLQRConfig(ControllerTiming):
    """Frequency-shaped LQR (thesis 4.5-4.6)."""

    kind: Literal["fslqr"] = "fslqr"
    state_weights: dict[StateName, StateWeight] = Field(
        default_factory=lambda: dict(THESIS_STATE_WEIGHTS), validate_default=True
    )
    input_weights: dict[InputName, InputWeight] = Field(
        default_factory=lambda: dict(THESIS_INPUT_WEIGHTS), validate_default=True
    )
    feedback: Feedback = "state"

    @field_validator("state_weights", mode="before")
    @classmethod
    def _fill_states(cls, value: Any) -> Any:
        return _merge_defaults(value, THESIS_STATE_WEIGHTS)

    @field_validator("input_weights", mode="before")
    @classmethod
    def _fill_inputs(cls, value: Any) -> Any:
        return _merge_defaults(value, THESIS_INPUT_WEIGHTS)


class LQRConfig(ControllerTiming):
    """Plain LQR on the 16-state model with diagonal Q and R."""

    kind: Literal["lqr"]
    q: dict[StateName, NonNegative] = Field(default_factory=lambda: dict(DEFAULT_LQR_Q), validate_default=True)
    r: dict[InputName, Positive] = Field(default_factory=lambda: dict(DEFAULT_LQR_R), validate_default=True)
    feedback: Feedback = "state"

    @field_validator("q", mode="before")
    @classmethod
    def _fill_q(cls, value: Any) -> Any:
        return _merge_defaults(value, DEFAULT_LQR_Q)

    @field_validator("r", mode="before")
    @classmethod
    def _fill_r(cls, value: Any) -> Any:
        return _merge_defaults(value, DEFAULT_LQR_R)


def _kind_tag(default: str):
    def tag(value: Any) -> str:
        if isinstance(value, dict):
            return str(value.get("kind", default))
        return str(getattr(value, "kind", default))

    return tag


ControllerConfig = Annotated[
    Union[Annotated[FSLQRConfig, Tag("fslqr")], Annotated[LQRConfig, Tag("lqr")]],
    Discriminator(
        _kind_tag("fslqr"),
        custom_error_type="kind",
        custom_error_message="controller.kind must be 'fslqr' or 'lqr'",
    ),
]


# --------------------------------------------------------------------------- observer
Pair = Annotated[tuple[Finite, Finite], Field(strict=False)]
Pole = Annotated[
    Union[Annotated[Finite, Tag("real")], Annotated[Pair, Tag("complex")]],
    Discriminator(lambda v: "complex" if isinstance(v, (list, tuple)) else "real"),
]


class ObserverConfig(Strict):
    """Luenberger observer of the pole (thesis 4.3): four poles of A_p + H C_p."""

    poles: list[Pole] = Field(min_length=4, max_length=4)
    initial_estimate: dict[Literal["a", "va", "b", "vb"], Finite] = Field(default_factory=dict)

    @field_validator("poles")
    @classmethod
    def _check_poles(cls, poles: list[Any]) -> list[Any]:
        values = [_as_complex(p) for p in poles]
        for v in values:
            if sum(abs(w - v) <= 1e-12 * max(1.0, abs(v)) for w in values) > 2:
                raise ValueError(f"pole {_fmt_complex(v)} is repeated more than twice: with two measurements "
                                 "(a, b) a pole can be placed at most twice")
            if v.real >= 0:
                raise ValueError(f"every observer pole needs a negative real part (got {_fmt_complex(v)})")
        unmatched = [v for v in values if v.imag != 0]
        for v in list(unmatched):
            if v in unmatched:
                unmatched.remove(v)
                if v.conjugate() in unmatched:
                    unmatched.remove(v.conjugate())
                else:
                    raise ValueError(f"complex pole {_fmt_complex(v)} has no conjugate partner")
        return poles

    def pole_values(self) -> tuple[complex, ...]:
        """The requested poles as complex numbers, in config order."""
        return tuple(_as_complex(p) for p in self.poles)


def _as_complex(p: Any) -> complex:
    return complex(p[0], p[1]) if isinstance(p, tuple) else complex(p)


def _fmt_complex(v: complex) -> str:
    return f"{v.real:g}" if v.imag == 0 else f"[{v.real:g}, {v.imag:g}]"


# --------------------------------------------------------------------------- reference
class SetpointReference(Strict):
    """A constant position reference from t = 0."""

    kind: Literal["setpoint"]
    position: tuple[Finite, Finite, Finite] = Field((1.0, 1.0, 1.0), strict=False)

    @field_validator("position")
    @classmethod
    def _above_ground(cls, position: tuple[float, float, float]) -> tuple[float, float, float]:
        if position[2] < 0:
            raise ValueError(f"z must be >= 0: the ground is at z = 0, z points up (got {position[2]})")
        return position


class CircleReference(Strict):
    """x = cx + R sin(w t), y = cy + R cos(w t), z = height (thesis 5.2.2)."""

    kind: Literal["circle"]
    radius: Positive = 0.5
    omega: NonNegative = 3.0
    height: Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0)] = 1.0  # m above the ground (z up)
    center: tuple[Finite, Finite] = Field((0.0, 0.0), strict=False)


ReferenceConfig = Annotated[
    Union[Annotated[SetpointReference, Tag("setpoint")], Annotated[CircleReference, Tag("circle")]],
    Discriminator(
        _kind_tag(""),
        custom_error_type="kind",
        custom_error_message="reference.kind must be 'setpoint' or 'circle'",
    ),
]


# --------------------------------------------------------------------------- noise
class NoiseSignal(Strict):
    """Measurement noise on one signal: ``std`` (held every ``sample_time``, default dt)
    or ``psd`` with ``sample_time`` (Simulink band-limited white noise: variance psd/sample_time)."""

    std: NonNegative | None = None
    psd: NonNegative | None = None
    sample_time: Positive | None = None

    @model_validator(mode="after")
    def _one_of(self) -> "NoiseSignal":
        if (self.std is None) == (self.psd is None):
            raise ValueError("give exactly one of std or psd")
        if self.psd is not None and self.sample_time is None:
            raise ValueError("psd needs a sample_time (s)")
        return self


class NoiseConfig(Strict):
    seed: Annotated[int, Field(ge=0)] = 0
    signals: dict[StateName, NoiseSignal] = Field(default_factory=dict)


# --------------------------------------------------------------------------- simulation
class SimulationConfig(Strict):
    duration: Positive = 15.0
    dt: Positive = 1e-3
    pole_limit_deg: Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0, lt=90)] = 60.0
    bounds: dict[StateName, "Pair"] = Field(
        default_factory=lambda: {"x": (-10.0, 10.0), "y": (-10.0, 10.0), "z": (-10.0, 10.0)}
    )
    metrics_from: NonNegative | None = None
    initial_state: dict[StateName, Finite] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _consistent(self) -> "SimulationConfig":
        if self.duration < self.dt:
            raise ValueError(f"duration: must be >= dt (got duration={self.duration}, dt={self.dt})")
        steps = self.duration / self.dt
        if abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
            raise ValueError(f"duration: must be a whole number of dt steps (got {self.duration} / {self.dt} = {steps:.6g})")
        if steps < MIN_STEPS - 1e-6:
            raise ValueError(f"duration: a run needs at least {MIN_STEPS} steps of dt (got {self.duration} / "
                             f"{self.dt} = {steps:.6g}): lengthen the run or refine dt")
        if steps > MAX_STEPS:
            raise ValueError(f"duration: at most {MAX_STEPS} steps of dt (got {steps:.3g}); raise dt or shorten the run")
        if self.metrics_from is not None and self.metrics_from >= self.duration:
            raise ValueError(f"metrics_from: must be < duration (got {self.metrics_from})")
        for name, (lo, hi) in self.bounds.items():
            if not lo < hi:
                raise ValueError(f"bounds.{name}: lower bound must be < upper bound (got [{lo}, {hi}])")
        return self

    @property
    def window_start(self) -> float:
        """Start of the metrics evaluation window, s (default: the last third)."""
        return self.duration * 2.0 / 3.0 if self.metrics_from is None else self.metrics_from

    @property
    def n_steps(self) -> int:
        """Number of logged steps of length dt."""
        return int(round(self.duration / self.dt))


# --------------------------------------------------------------------------- actuators
class IdealActuators(Strict):
    """The plant receives the commanded thrust and torques (the thesis), optionally through a
    first-order lag of ``time_constant`` s on each of the four (no saturation: the lag alone,
    as the motor-lag margin assumes)."""

    kind: Literal["ideal"] = "ideal"
    time_constant: NonNegative = 0.0


class RotorActuators(Strict):
    """Four rotors: the mixer inverts (T, tau) to rotor thrusts, each saturated and lagged."""

    kind: Literal["rotors"]
    layout: Literal["x", "plus"] = "x"
    arm_length: Positive = 0.17
    yaw_moment_coefficient: Positive = 1.36e-7 / 5.57e-6
    min_rotor_thrust: NonNegative = 0.0
    max_rotor_thrust: Positive = 12.5
    time_constant: NonNegative = 0.005

    @model_validator(mode="after")
    def _range(self) -> "RotorActuators":
        if not self.max_rotor_thrust > self.min_rotor_thrust:
            raise ValueError(f"max_rotor_thrust: must be > min_rotor_thrust (got {self.max_rotor_thrust} <= "
                             f"{self.min_rotor_thrust})")
        return self


ActuatorConfig = Annotated[
    Union[Annotated[IdealActuators, Tag("ideal")], Annotated[RotorActuators, Tag("rotors")]],
    Discriminator(
        _kind_tag("ideal"),
        custom_error_type="kind",
        custom_error_message="actuators.kind must be 'ideal' or 'rotors'",
    ),
]


# --------------------------------------------------------------------------- disturbances
Vector3 = Annotated[tuple[Finite, Finite, Finite], Field(strict=False)]


class WindConfig(Strict):
    """A constant inertial force on the drone from t = 0."""

    force: Vector3 = (0.0, 0.0, 0.0)


class GustConfig(Strict):
    """First-order Gauss-Markov force per axis: std (N) and correlation time (s)."""

    std: Annotated[tuple[NonNegative, NonNegative, NonNegative], Field(strict=False)]
    time_constant: Positive


class PushConfig(Strict):
    """An impulse (N s, inertial) on the drone's CoM or on the pole's end at ``time`` s."""

    time: NonNegative
    target: Literal["drone", "pole"] = "drone"
    impulse: Vector3


class DisturbanceConfig(Strict):
    wind: WindConfig = Field(default_factory=WindConfig)
    gusts: GustConfig | None = None
    pushes: list[PushConfig] = Field(default_factory=list)

    @property
    def active(self) -> bool:
        """Any force or impulse at all."""
        return any(self.wind.force) or self.gusts is not None or bool(self.pushes)


# --------------------------------------------------------------------------- sweep
class SweepConfig(Strict):
    """A grid over config key paths; values are lists, range strings or random forms (see poledrone.sweep.grid)."""

    grid: dict[str, Union[list[Any], str]] = Field(default_factory=dict, strict=False)
    zip: bool = False
    seed: Annotated[int, Field(ge=0)] = 0  # the generator random axes (uniform(...), ...) draw from


def _steps(value: float, dt: float) -> int | None:
    """``value / dt`` when it is a whole number (to 1e-6 relative), else None."""
    n = value / dt
    return int(round(n)) if abs(n - round(n)) <= 1e-6 * max(1.0, n) else None


def whole_steps(value: float, dt: float) -> int:
    """``value / dt`` of a validated duration (the config checked it is whole)."""
    return int(round(value / dt))


# --------------------------------------------------------------------------- top level
class ExperimentConfig(Strict):
    """One experiment: plant, controller, observer, reference, noise and simulation."""

    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$", max_length=128)] = "experiment"
    plant: PlantConfig = Field(default_factory=PlantConfig)
    design_plant: PlantConfig | None = None
    controller: ControllerConfig = Field(default_factory=FSLQRConfig)
    observer: ObserverConfig | None = None
    reference: ReferenceConfig = Field(default_factory=lambda: CircleReference(kind="circle"))
    noise: NoiseConfig = Field(default_factory=NoiseConfig)
    simulation: SimulationConfig = Field(default_factory=SimulationConfig)
    actuators: ActuatorConfig = Field(default_factory=IdealActuators)
    disturbances: DisturbanceConfig = Field(default_factory=DisturbanceConfig)
    sweep: SweepConfig | None = None

    @model_validator(mode="after")
    def _consistent(self) -> "ExperimentConfig":
        # messages start with the key they concern, relative to the top level
        if self.controller.feedback == "observer" and self.observer is None:
            raise ValueError("controller.feedback: 'observer' needs an observer section")
        sim = self.simulation
        for name, signal in self.noise.signals.items():
            if signal.sample_time is not None and signal.sample_time < sim.dt * (1 - 1e-9):
                raise ValueError(f"noise.signals.{name}.sample_time: must be >= simulation.dt = {sim.dt} "
                                 f"(got {signal.sample_time})")
        init = sim.initial_state
        for angle in ("roll", "pitch"):
            if abs(init.get(angle, 0.0)) >= math.pi / 2:
                raise ValueError(f"simulation.initial_state.{angle}: must be within (-pi/2, pi/2) rad "
                                 f"(got {init[angle]})")
        offset = math.hypot(init.get("a", 0.0), init.get("b", 0.0))
        limit = self.plant.pole_length * math.sin(math.radians(sim.pole_limit_deg))
        if offset >= limit:
            key = "a" if "a" in init else "b"
            raise ValueError(f"simulation.initial_state.{key}: the pole starts past pole_limit_deg "
                             f"(sqrt(a^2 + b^2) = {offset:g} m >= L sin(limit) = {limit:g} m)")
        for name, (lo, hi) in sim.bounds.items():
            if not lo <= init.get(name, 0.0) <= hi:
                raise ValueError(f"simulation.initial_state.{name}: starts outside simulation.bounds.{name} "
                                 f"[{lo}, {hi}] (got {init.get(name, 0.0)})")
        self._check_reality()
        return self

    def _check_reality(self) -> None:
        """Sample time, delay, rotors and disturbances against the plant and the step."""
        sim, ctrl = self.simulation, self.controller
        if ctrl.sample_time is not None:
            if _steps(ctrl.sample_time, sim.dt) is None:
                raise ValueError(f"controller.sample_time: must be a whole number of simulation.dt = {sim.dt} steps "
                                 f"(got {ctrl.sample_time} = {ctrl.sample_time / sim.dt:.6g} dt)")
            if ctrl.sample_time > sim.duration:
                raise ValueError(f"controller.sample_time: must be <= simulation.duration (got {ctrl.sample_time})")
        if _steps(ctrl.delay, sim.dt) is None:
            raise ValueError(f"controller.delay: must be a whole number of simulation.dt = {sim.dt} steps "
                             f"(got {ctrl.delay} = {ctrl.delay / sim.dt:.6g} dt)")
        if ctrl.delay >= sim.duration:
            raise ValueError(f"controller.delay: must be < simulation.duration (got {ctrl.delay})")
        act = self.actuators
        if isinstance(act, RotorActuators):
            hover = self.plant.mass + self.plant.pole_mass
            per_rotor = hover * self.plant.gravity / 4.0
            if not act.min_rotor_thrust <= per_rotor <= act.max_rotor_thrust:
                raise ValueError(f"actuators.max_rotor_thrust: the hover thrust per rotor {per_rotor:.4g} N "
                                 f"(plant mass {hover:g} kg) must lie within [min_rotor_thrust, max_rotor_thrust] = "
                                 f"[{act.min_rotor_thrust:g}, {act.max_rotor_thrust:g}] N")
        for k, push in enumerate(self.disturbances.pushes):
            key = f"disturbances.pushes.{k}"
            if _steps(push.time, sim.dt) is None:
                raise ValueError(f"{key}.time: must be a whole number of simulation.dt = {sim.dt} steps "
                                 f"(got {push.time})")
            if push.time >= sim.duration:
                raise ValueError(f"{key}.time: must be < simulation.duration (got {push.time})")
            if push.target == "pole" and self.plant.pole_mass == 0.0:
                raise ValueError(f"{key}.target: 'pole' needs plant.pole_mass > 0 (a massless pole cannot take an "
                                 "impulse)")

    @property
    def model_plant(self) -> PlantConfig:
        """The plant the controller and observer are designed on."""
        return self.design_plant if self.design_plant is not None else self.plant
