"""Simulated rollover tests with exact ground truth, and sensor-noise models (pure numpy/scipy)."""

from rollover_kinematics.sim.dolly import (
    DollyScenario,
    SimulatedTest,
    dolly_truth_at,
    impact_times_s,
    rest_time_s,
    simulate_dolly,
)
from rollover_kinematics.sim.noise import SensorNoise, add_sensor_noise

__all__ = [
    "DollyScenario",
    "SimulatedTest",
    "dolly_truth_at",
    "impact_times_s",
    "rest_time_s",
    "simulate_dolly",
    "SensorNoise",
    "add_sensor_noise",
]
