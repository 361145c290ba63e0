"""The ``reference`` section: what the drone is asked to fly, a set-point or a circle.

z points up and the ground is z = 0: no reference may lie below it.
"""

from __future__ import annotations

from typing import Annotated, Literal, Union

from pydantic import Discriminator, Field, Tag, field_validator

from .base import Finite, NonNegative, Positive, Strict, _kind_tag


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
