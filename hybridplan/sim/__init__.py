"""Closed-loop simulation of planned trajectories: LQR tracking on a kinematic bicycle (NAVSIM protocol)."""

from hybridplan.sim.bicycle import VehicleParams
from hybridplan.sim.simulate import SimConfig, SimStart, SimulatedStates, sim_start_at, simulate_plans

__all__ = ["SimConfig", "SimStart", "SimulatedStates", "VehicleParams", "sim_start_at", "simulate_plans"]
