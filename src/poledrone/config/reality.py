"""Reality beyond the thesis: the ``actuators`` (ideal or four rotors) and the ``disturbances``.

Wind, gusts and pushes act on the drone (a push also on the pole's end); the checks
against the plant and the step (hover thrust, push times) are the top level's.
"""

from __future__ import annotations

from typing import Annotated, Literal, Union

from pydantic import Discriminator, Field, Tag, model_validator

from .base import Finite, NonNegative, Positive, Strict, _kind_tag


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
