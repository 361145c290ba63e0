"""The schema's common ground: the :class:`Strict` base model and the shared field types.

Every section of :class:`~poledrone.config.schema.ExperimentConfig` derives from
:class:`Strict` (unknown keys rejected, no coercion, no NaN or infinity, frozen) and
builds its fields from the finite-float types here; state and input names are the
model's (:mod:`poledrone.model.names`), defined in one place.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from ..model.names import INPUT_NAMES, STATE_NAMES

StateName = Literal[STATE_NAMES]  # type: ignore[valid-type]  # the model's names, one place
InputName = Literal[INPUT_NAMES]  # type: ignore[valid-type]

Finite = Annotated[float, Field(strict=True, allow_inf_nan=False)]
Positive = Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0)]
NonNegative = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0)]
Pair = Annotated[tuple[Finite, Finite], Field(strict=False)]


class Strict(BaseModel):
    """Base model: unknown keys rejected, no coercion, no NaN/inf, frozen."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False, defer_build=True)


def _kind_tag(default: str):
    """The discriminator of a ``kind``-tagged union: the ``kind`` of a mapping or model, else ``default``."""

    def tag(value: Any) -> str:
        if isinstance(value, dict):
            return str(value.get("kind", default))
        return str(getattr(value, "kind", default))

    return tag
