"""`rollover-kinematics simulate`: a simulated rollover test with exact truth, as a bag,
and (--params-out) the parameter file that reconstructs it."""
from __future__ import annotations

import argparse
import math
from typing import TextIO
from pathlib import Path

import numpy as np

from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.core.constants import DEFAULT_STAMP_BASE_NS
from rollover_kinematics.core.pipeline import ImuSamples
from rollover_kinematics.core.points import relative_acceleration_base
from rollover_kinematics.commands.resources import SIMULATE_BYTES_PER_SAMPLE, check_memory
from rollover_kinematics.errors import CommandError
from rollover_kinematics.io import outputs
from rollover_kinematics.io.fsutil import atomic_text_file, check_output
from rollover_kinematics.io.mcap_writer import write_rosbag2_mcap
from rollover_kinematics.sim import (SCENARIOS, SensorNoise, SimulatedTest, add_sensor_noise,
                                     impact_times_s, scenario_parameters_yaml, simulate_scenario)
from rollover_kinematics.sim import scenario as make_scenario


def simulate_bag(out: Path, rate_hz: float, duration_s: float | None, noise: str, seed: int,
                 overwrite: bool = False,
                 validation_position: tuple[float, float, float] | None = None,
                 scenario_name: str = 'dolly') -> SimulatedTest:
    """Write the simulated rollover (IMU + truth) to a rosbag2 MCAP; returns the sim.

    `scenario_name`: one of sim.scenarios.SCENARIOS; `duration_s` None: its default length.
    `validation_position` (m, base_link): also record a second accelerometer there, on
    /imu/validation (its rates are the body rates).
    """
    for option, value in (('--rate', rate_hz), ('--duration', duration_s)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise CommandError(f'{option} must be a positive finite number, got {value!r}')
    check_output(out, (), overwrite)
    scenario = make_scenario(scenario_name, rate_hz, duration_s)
    samples = int(scenario.duration_s * scenario.rate_hz) + 1
    check_memory(f'simulate --rate {rate_hz:g} --duration {scenario.duration_s:g}', samples,
                 SIMULATE_BYTES_PER_SAMPLE)
    sim = simulate_scenario(scenario)
    stamps = DEFAULT_STAMP_BASE_NS + np.round(sim.t * 1e9).astype(np.int64)
    if noise == 'realistic':
        gyro, accel = add_sensor_noise(sim, SensorNoise(), seed, impact_times_s(scenario))
    else:
        gyro, accel = sim.gyro_body, sim.accel_body
    alpha_world = quat.rotate(sim.q_world_base, sim.angular_accel_body)
    topics = [
        outputs.imu_topic(outputs.IMU_RAW_TOPIC, ImuSamples(stamps, gyro, accel)),
        outputs.odometry_topic(outputs.TRUTH_ODOMETRY_TOPIC, stamps, sim.position_world,
                               sim.q_world_base,
                               quat.rotate_inverse(sim.q_world_base, sim.velocity_world),
                               sim.gyro_body),
        outputs.accel_topic(outputs.TRUTH_ACCEL_TOPIC, stamps, outputs.WORLD_FRAME,
                            sim.accel_world, alpha_world),
    ]
    if validation_position is not None:
        at_point = sim.accel_body + relative_acceleration_base(
            sim.gyro_body, sim.angular_accel_body, np.asarray(validation_position, float))
        point_sim = sim._replace(accel_body=at_point)
        if noise == 'realistic':
            gyro2, accel2 = add_sensor_noise(point_sim, SensorNoise(), seed + 1,
                                             impact_times_s(scenario))
        else:
            gyro2, accel2 = point_sim.gyro_body, point_sim.accel_body
        topics.append(outputs.imu_topic(outputs.VALIDATION_IMU_TOPIC,
                                        ImuSamples(stamps, gyro2, accel2)))
    write_rosbag2_mcap(out, topics, overwrite=overwrite, qos=outputs.offered_qos)
    return sim


def position(text: str) -> tuple[float, float, float]:
    """argparse type of an X,Y,Z position in metres."""
    try:
        values = tuple(float(v) for v in text.split(','))
    except ValueError:
        values = ()
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f'expected X,Y,Z in metres, got {text!r}')
    return values[0], values[1], values[2]


def check_params_out(path: Path, overwrite: bool) -> None:
    """Refuse an existing parameter file (without `overwrite`), a directory or a missing
    folder before anything is written (the atomic write checks again)."""
    folder = path.parent if str(path.parent) else Path('.')
    taken = path.exists() or path.is_symlink()
    problem = ('is a directory' if path.is_dir() else
               'exists already, not overwriting (pass --force)' if taken and not overwrite else
               f'cannot be written: directory {folder} does not exist' if not folder.is_dir()
               else None)
    if problem is not None:
        raise CommandError(f'--params-out {path} {problem}')


def write_params_file(path: Path, scenario_name: str, rate_hz: float, overwrite: bool) -> None:
    """The scenario's parameter file, written to a temporary file next to `path`, renamed
    (io/fsutil.atomic_text_file, as the export files)."""
    check_params_out(path, overwrite)
    text = scenario_parameters_yaml(make_scenario(scenario_name, rate_hz))
    def write(file: TextIO) -> None:
        file.write(text)
    atomic_text_file(path, overwrite, write)


def run(args: argparse.Namespace) -> int:
    if args.params_out is not None:
        check_params_out(args.params_out, args.force)
    simulate_bag(args.output, args.rate, args.duration, args.noise, args.seed, args.force,
                 args.validation_accel, args.scenario)
    print(args.output)
    if args.params_out is not None:
        write_params_file(args.params_out, args.scenario, args.rate, args.force)
        print(args.params_out)
    return 0


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """The `simulate` subcommand."""
    sim = sub.add_parser('simulate', help='write a simulated rollover test bag (SAE J2114 '
                                          'dolly by default)',
                         description='Write a simulated rollover test (docs/scenarios.md) as a '
                                     'rosbag2 MCAP: /imu/data_raw (sensor_msgs/Imu, base_link) '
                                     'and the truth /truth/odometry and /truth/accel; with '
                                     '--params-out also the parameter file that reconstructs '
                                     'it.')
    sim.add_argument('-o', '--output', type=Path, required=True, help='output bag directory')
    sim.add_argument('--scenario', choices=tuple(SCENARIOS), default='dolly',
                     help='the simulated test (dolly: SAE J2114, the paper\'s)')
    sim.add_argument('--params-out', type=Path, metavar='FILE',
                     help="write the scenario's reconstruction parameters (ROS 2 parameter "
                          'YAML) here')
    sim.add_argument('--rate', type=float, default=10_000.0, help='sample rate, Hz (10000)')
    sim.add_argument('--duration', type=float, default=None,
                     help="record length, s (the scenario's: dolly 6, curb_trip 4.5, "
                          'soil_trip 4.5, ditch 4, corkscrew 5.5)')
    sim.add_argument('--seed', type=int, default=0, help='noise seed (0)')
    sim.add_argument('--noise', choices=('none', 'realistic'), default='none',
                     help='sensor errors: none, or realistic (biases, white noise, ringing, '
                          '16-bit quantisation)')
    sim.add_argument('--validation-accel', type=position, metavar='X,Y,Z',
                     help='also record a second accelerometer at this body point (m, '
                          'base_link) on /imu/validation')
    sim.add_argument('--force', action='store_true',
                     help='replace an existing output bag and parameter file')
    sim.set_defaults(func=run)
    return sim
