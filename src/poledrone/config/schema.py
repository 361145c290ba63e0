"""Experiment configuration: the strict pydantic schema every command validates.

A YAML file declares one experiment; every field defaults to the thesis's value
(docs/model.md), so ``reference: {kind: circle}`` alone is a complete experiment.
Validation happens once, here; the rest of the library receives the frozen
:class:`ExperimentConfig` and never a raw mapping.  Loading, line numbers and
``--set`` overrides live in :mod:`poledrone.config.loader`.

This module is the top level: :class:`ExperimentConfig` and the checks that span its
sections.  The sections live in their own modules (:mod:`~poledrone.config.base`,
:mod:`~poledrone.config.plant`, :mod:`~poledrone.config.weights`,
:mod:`~poledrone.config.controller`, :mod:`~poledrone.config.observer`,
:mod:`~poledrone.config.reference`, :mod:`~poledrone.config.simulation`,
:mod:`~poledrone.config.reality`); their public names are importable from here too.
"""

from __future__ import annotations

import math
from typing import Annotated

from pydantic import Field, model_validator

from ..model.names import INPUT_NAMES, STATE_NAMES
from .base import Finite, InputName, NonNegative, Pair, Positive, StateName, Strict
from .controller import (
    DEFAULT_LQR_Q, DEFAULT_LQR_R, ControllerConfig, ControllerTiming, Feedback, FSLQRConfig, LQRConfig,
)
from .observer import ObserverConfig, Pole
from .plant import Gravity, Inertia, Length, Mass, PlantConfig
from .reality import (
    ActuatorConfig, DisturbanceConfig, GustConfig, IdealActuators, PushConfig, RotorActuators, Vector3, WindConfig,
)
from .reference import CircleReference, ReferenceConfig, SetpointReference
from .simulation import (
    MAX_STEPS, MIN_STEPS, NoiseConfig, NoiseSignal, SimulationConfig, SweepConfig, exact_steps, whole_steps,
)
from .weights import (
    THESIS_INPUT_WEIGHTS, THESIS_STATE_WEIGHTS, InputWeight, IntegratorParams, IntegratorWeight, LeadParams, LeadWeight,
    ResonatorIntegratorParams, ResonatorIntegratorWeight, ResonatorParams, ResonatorWeight, StateWeight, TfParams,
    TfWeight,
)

__all__ = [
    "DEFAULT_LQR_Q", "DEFAULT_LQR_R", "INPUT_NAMES", "MAX_STEPS", "MIN_STEPS", "STATE_NAMES", "THESIS_INPUT_WEIGHTS",
    "THESIS_STATE_WEIGHTS", "ActuatorConfig", "CircleReference", "ControllerConfig", "ControllerTiming",
    "DisturbanceConfig", "ExperimentConfig", "FSLQRConfig", "Feedback", "Finite", "Gravity", "GustConfig",
    "IdealActuators", "Inertia", "InputName", "InputWeight", "IntegratorParams", "IntegratorWeight", "LQRConfig",
    "LeadParams", "LeadWeight", "Length", "Mass", "NoiseConfig", "NoiseSignal", "NonNegative", "ObserverConfig",
    "Pair", "PlantConfig", "Pole", "Positive", "PushConfig", "ReferenceConfig", "ResonatorIntegratorParams",
    "ResonatorIntegratorWeight", "ResonatorParams", "ResonatorWeight", "RotorActuators", "SetpointReference",
    "SimulationConfig", "StateName", "StateWeight", "Strict", "SweepConfig", "TfParams", "TfWeight", "Vector3",
    "WindConfig", "exact_steps", "whole_steps",
]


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
            if exact_steps(ctrl.sample_time, sim.dt) is None:
                raise ValueError(f"controller.sample_time: must be a whole number of simulation.dt = {sim.dt} steps "
                                 f"(got {ctrl.sample_time} = {ctrl.sample_time / sim.dt:.6g} dt)")
            if ctrl.sample_time > sim.duration:
                raise ValueError(f"controller.sample_time: must be <= simulation.duration (got {ctrl.sample_time})")
        if exact_steps(ctrl.delay, sim.dt) is None:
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
            if exact_steps(push.time, sim.dt) is None:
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
