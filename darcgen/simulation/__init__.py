"""Closed-loop simulation of a generated controller
(:func:`~darcgen.simulation.engine.simulate`)."""

from .controllers import Controller
from .engine import SimulationResult, simulate

__all__ = ["Controller", "SimulationResult", "simulate"]
