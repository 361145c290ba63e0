"""FS-LQR weights: a number or a filter per state and per input, and the thesis's values.

A weight is a number or a one-key mapping naming its filter (``{resonator: ...}``,
``{lead: ...}``, ``{tf: ...}``, ...); :func:`_weight_tag` picks the union member from
that key.  The filters themselves are built in :mod:`poledrone.control.shaping`.
"""

from __future__ import annotations

from typing import Annotated, Any, Union

from pydantic import BaseModel, Discriminator, Field, Tag, model_validator

from ..model.names import INPUT_NAMES
from .base import Finite, NonNegative, Positive, Strict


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
