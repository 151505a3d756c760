"""The five simulated scenarios (sim.scenarios, 10 kHz, default lengths) through
core.record.reconstruct with their own parameters, with and without `end_condition: rest`.

Prints two markdown tables: the kinematics (from the exact truth) with the clean-record
errors, and the realistic-record errors (sim.noise.SensorNoise(), seeds 0..2 unless given,
ringing at each scenario's impacts). Errors are against truth: the largest attitude error (deg)
and CG displacement error (m) over the first 3 s and over the whole record, and the final
displacement error |p(end) - p_true(end)| (mm), for end_condition none and rest (and rest with
final_position_world = the true final position). Figures only: nothing is asserted
(test/test_end_condition.py asserts the targets).

    python bench/scenarios.py [--seeds 0 1 2]
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from rollover_kinematics.core import quaternion as quat  # noqa: E402
from rollover_kinematics.core.constants import DEFAULT_STAMP_BASE_NS  # noqa: E402
from rollover_kinematics.core.pipeline import ImuSamples  # noqa: E402
from rollover_kinematics.core.record import reconstruct  # noqa: E402
from rollover_kinematics.io.params import params_from_mapping  # noqa: E402
from rollover_kinematics.sim import scenarios as registry  # noqa: E402
from rollover_kinematics.sim.noise import SensorNoise, add_sensor_noise  # noqa: E402


def errors(result, sim) -> dict[str, float]:
    """Max attitude (deg) and displacement (m) errors to 3 s and over all; final (m)."""
    kin = result.kinematics
    angle = np.degrees(quat.angle_between(kin.q_world_base, sim.q_world_base))
    dp = np.linalg.norm(kin.position_world - sim.position_world, axis=1)
    early = sim.t <= 3.0 + 1e-9
    return {'deg3': float(angle[early].max()), 'm3': float(dp[early].max()),
            'deg': float(angle.max()), 'm': float(dp.max()), 'final': float(dp[-1])}


def run_all(record, sim, gyro, accel) -> dict[str, dict[str, float]]:
    params = params_from_mapping(registry.scenario_parameters(record))[0]
    samples = ImuSamples(DEFAULT_STAMP_BASE_NS + np.round(sim.t * 1e9).astype(np.int64),
                         gyro, accel)
    variants = {'none': params, 'rest': dataclasses.replace(params, end_condition='rest'),
                'survey': dataclasses.replace(params, end_condition='rest',
                                              final_position_world=tuple(sim.position_world[-1]))}
    return {name: errors(reconstruct(samples, p), sim) for name, p in variants.items()}


def kinematics(record, sim) -> str:
    roll = np.unwrap(quat.to_rpy(sim.q_world_base)[:, 0])
    rolls = (roll[-1] - roll[0]) / (2 * np.pi)
    peak = np.degrees(np.max(np.abs(sim.gyro_body[:, 0])))
    speed = np.linalg.norm(sim.velocity_world[0])
    return (f'{rolls:.2f} | {peak:.0f} | {speed:.2f} | {registry.rest_time_s(record):.2f} / '
            f'{record.duration_s:g}')


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seeds', type=int, nargs='+', default=[0, 1, 2])
    seeds = parser.parse_args().seeds
    clean_rows, noisy_rows = [], []
    for name in registry.SCENARIOS:
        record = registry.scenario(name)
        sim = registry.simulate_scenario(record)
        clean = run_all(record, sim, sim.gyro_body, sim.accel_body)
        clean_rows.append(
            f"| {name} | {kinematics(record, sim)} | {clean['none']['deg3']:.1e}, "
            f"{clean['none']['m3'] * 1e3:.4f} | {clean['none']['deg']:.1e}, "
            f"{clean['none']['m'] * 1e3:.4f} | {clean['rest']['deg']:.1e}, "
            f"{clean['rest']['m'] * 1e3:.4f} |")
        noisy = [run_all(record, sim, *add_sensor_noise(sim, SensorNoise(), seed,
                                                        registry.impact_times_s(record)))
                 for seed in seeds]

        def worst(variant, key, runs=noisy):
            return max(run[variant][key] for run in runs)

        def finals(variant, runs=noisy):
            return ' / '.join(f"{run[variant]['final'] * 1e3:.1f}" for run in runs)

        noisy_rows.append(
            f"| {name} | {worst('none', 'deg3'):.4f}, {worst('none', 'm3'):.4f} | "
            f"{worst('none', 'deg'):.4f}, {worst('none', 'm'):.4f} | "
            f"{worst('rest', 'm3'):.4f} | {worst('rest', 'm'):.4f} | {finals('none')} | "
            f"{finals('rest')} | {worst('survey', 'm'):.4f}, {worst('survey', 'final'):.1e} |")
    print('Kinematics (exact truth) and clean-record errors, 10 kHz; errors: max attitude '
          'error deg, max CG displacement error mm\n')
    print('| scenario | rolls | peak roll rate, deg/s | speed, m/s | at rest from / record, s '
          '| clean, first 3 s | clean, full record | clean, full, end_condition rest |')
    print('|---|---|---|---|---|---|---|---|')
    print('\n'.join(clean_rows))
    print(f'\nRealistic records (sim.noise.SensorNoise(), seeds {seeds}): worst of the seeds '
          'for the maxima (deg, m); final displacement error per seed (mm)\n')
    print('| scenario | none, first 3 s | none, full record | rest, first 3 s, m '
          '| rest, full record, m | final error, none, mm | final error, rest, mm '
          '| rest + surveyed final position: full, m; final, m |')
    print('|---|---|---|---|---|---|---|---|')
    print('\n'.join(noisy_rows))
    return 0


if __name__ == '__main__':
    sys.exit(main())
