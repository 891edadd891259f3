"""Closed-loop simulation of planned trajectories: LQR tracking on a kinematic bicycle (NAVSIM protocol)."""

from hybridplan.sim.bicycle import VehicleParams
from hybridplan.sim.simulate import InitialState, SimConfig, SimulatedStates, initial_state_at, simulate_plans

__all__ = ["InitialState", "SimConfig", "SimulatedStates", "VehicleParams", "initial_state_at", "simulate_plans"]
