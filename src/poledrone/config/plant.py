"""The ``plant`` (and ``design_plant``) section: the drone and its pole, within physical bounds.

:meth:`PlantConfig.params` converts it to the model's plain
:class:`~poledrone.model.plant.PlantParams` (the model knows nothing of the schema).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Literal

from pydantic import Field

from .base import Strict

if TYPE_CHECKING:  # model.plant imports numpy; validating a config does not need it
    from ..model.plant import PlantParams

# Physical bounds (README, "Configuration reference"): wide enough for any multicopter that
# can balance a pole, narrow enough that every derived number (m g, 1/J, g/L) stays finite.
Mass = Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0, le=1000)]  # kg
Inertia = Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0, le=100)]  # kg m^2
Length = Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0, le=100)]  # m
Gravity = Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0, le=100)]  # m/s^2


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
