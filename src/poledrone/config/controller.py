"""The ``controller`` section: FS-LQR or plain LQR, and when the controller acts.

Both kinds share :class:`ControllerTiming` (sample time, delay) and the ``feedback``
choice; a config gives only the weights it changes, the rest are the thesis's.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import Discriminator, Field, Tag, field_validator

from ..model.names import INPUT_NAMES
from .base import InputName, NonNegative, Positive, StateName, Strict, _kind_tag
from .weights import THESIS_INPUT_WEIGHTS, THESIS_STATE_WEIGHTS, InputWeight, StateWeight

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


ControllerConfig = Annotated[
    Union[Annotated[FSLQRConfig, Tag("fslqr")], Annotated[LQRConfig, Tag("lqr")]],
    Discriminator(
        _kind_tag("fslqr"),
        custom_error_type="kind",
        custom_error_message="controller.kind must be 'fslqr' or 'lqr'",
    ),
]
