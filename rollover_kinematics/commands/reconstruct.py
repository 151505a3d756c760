"""`rollover-kinematics reconstruct`: the method over a whole IMU bag, outputs to a bag."""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

from rollover_kinematics.commands.progress import Progress
from rollover_kinematics.commands.summary import rest_lines
from rollover_kinematics.core.params import ReconstructionParams
from rollover_kinematics.core.pipeline import (
    ImuSamples,
    KinematicsChunk,
    Reconstruction,
    reconstruct,
)
from rollover_kinematics.core.validation import validate_point_accelerometer
from rollover_kinematics.errors import RolloverError, add_context
from rollover_kinematics.io import cdr, visual
from rollover_kinematics.io.bag import read_imu
from rollover_kinematics.io.diagnostics import data_quality_topic
from rollover_kinematics.io.fsutil import check_output
from rollover_kinematics.io.mcap_writer import TopicArrays, write_rosbag2_mcap
from rollover_kinematics.io.outputs import (BASE_FRAME, VALIDATION_TOPIC, WORLD_FRAME,
                                            chunk_topics, offered_qos)
from rollover_kinematics.io.params import load_params
from rollover_kinematics.io.provenance import METADATA_NAME, bag_record, read_provenance

PROG = 'rollover-kinematics reconstruct'


def defaults_note() -> str:
    """The one note of a reconstruction without --params: the defaults that matter."""
    p = ReconstructionParams()
    level = ('a level start' if p.initial_orientation_mode == 'fixed'
             and not any(p.initial_orientation_rpy_deg) else 'a start')
    rest = 'at rest' if not any(p.initial_velocity_world) else 'moving'

    def vector(values):
        return '[' + ', '.join(f'{v:g}' for v in values) + ']'
    return (f'note: no --params: the defaults are used: {level} {rest} '
            f'(initial_orientation_mode {p.initial_orientation_mode}, '
            f'initial_orientation_rpy_deg {vector(p.initial_orientation_rpy_deg)} deg, '
            f'initial_velocity_world {vector(p.initial_velocity_world)} m/s), '
            f'bias_window_s {vector(p.bias_window_s)} s, accel_offset {p.accel_offset}, '
            f'gyro_offset {p.gyro_offset}, accel_cfc {p.accel_cfc:g}, gyro_cfc {p.gyro_cfc:g}, '
            f'gravity {p.gravity:g} m/s^2; a tilted or moving start (the J2114 dolly: '
            f'config/j2114_dolly.yaml) needs its parameter file')


def reconstruct_bag(source: Path, out: Path, params_file: Path | None, imu_topic: str,
                    overwrite: bool = False, quiet: bool = False,
                    allow: dict[str, bool] | None = None) -> Reconstruction:
    """Read IMU from `source`, reconstruct, write the outputs to `out`; returns the result.

    `allow`: parameters set to true over the file's (allow_stuck, allow_out_of_range)."""
    check_output(out, [source, params_file], overwrite)
    progress = Progress([('reading parameters', 0.05), ('reading IMU', 0.2),
                         ('reconstructing', 0.3), ('encoding', 0.1), ('writing', 0.35)], quiet)
    progress.start()
    params, node_values = load_params(params_file)
    params = dataclasses.replace(params, **{k: True for k, v in (allow or {}).items() if v})
    if node_values:
        print(f"note: {params_file}: {', '.join(sorted(node_values))} only affect the streaming "
              f'nodes; reconstruct ignores them', file=sys.stderr)
    progress.advance()
    series = read_imu(source, imu_topic)
    record = bag_record('reconstruct', params, source, read_provenance(source))
    if series.frame_id not in ('base_link', ''):
        print(f'note: {source} {imu_topic}: frame_id {series.frame_id!r} is taken as the CG '
              f'body frame (REP-103 axes)', file=sys.stderr)
    samples = ImuSamples(series.stamps_ns, series.angular_velocity, series.linear_acceleration)
    progress.advance()
    where = f'{source} {imu_topic}'
    try:
        result = reconstruct(samples, params, where)
    except RolloverError as error:
        raise add_context(error, where) from None
    progress.advance()
    if params_file is None:              # once the input is known to be good: one note
        print(defaults_note(), file=sys.stderr)
    for line in result.quality.lines():
        print(f'data quality: {where}: {line}', file=sys.stderr)
    for finding in result.findings:
        print(f'{PROG}: warning: {where}: {finding.message}', file=sys.stderr)
    for line in rest_lines(result.end_correction, result.rest_attitude):
        print(line, file=sys.stderr)
    validation_topics = validate_second_accelerometer(source, params, result)
    topics = chunk_topics(KinematicsChunk(result.conditioned, result.kinematics,
                                          result.alpha_base, result.points))
    topics += validation_topics
    topics.append(data_quality_topic(int(series.stamps_ns[0]), result.quality, result.offsets,
                                     end_condition=params.end_condition,
                                     end_correction=result.end_correction,
                                     rest_attitude=result.rest_attitude,
                                     gravity=params.gravity,
                                     plausibility=tuple(f for f in result.findings
                                                        if f.kind != 'offset')))
    topics += visual.static_topics(params, int(series.stamps_ns[0]), WORLD_FRAME, BASE_FRAME)
    progress.advance()
    write_rosbag2_mcap(out, topics, overwrite=overwrite, qos=offered_qos,
                       metadata={METADATA_NAME: record})
    progress.advance()
    return result


def validate_second_accelerometer(source: Path, params: ReconstructionParams,
                                  result: Reconstruction) -> list[TopicArrays]:
    """The paper's validation when params name a second accelerometer topic: prints the
    differences at 1, 2, 3 s and returns /rollover/validation/{integrated,predicted}_position."""
    if not params.validation_accel_topic:
        return []
    topic = params.validation_accel_topic
    series = read_imu(source, topic)
    try:
        validation = validate_point_accelerometer(
            result.kinematics, result.alpha_base, result.offsets.q_world_base0, params,
            result.sample_rate_hz, series.stamps_ns, series.linear_acceleration,
            np.array(params.validation_accel_position_base))
    except RolloverError as error:
        raise add_context(error, f'{source} {topic}') from None
    at = (1.0, 2.0, 3.0)
    figures = ', '.join(f'{d:.4f} m up to {s:g} s'
                        for s, d in zip(at, validation.difference_at(at)))
    print(f'validation: {topic} at {list(params.validation_accel_position_base)} m: own double '
          f'integral vs rigid-body prediction differ by {figures}', file=sys.stderr)
    if result.end_correction is not None:
        print('validation: note: the CG solution is drift-corrected (end_condition rest), the '
              "second accelerometer's own integral is not: the difference includes the CG "
              'correction', file=sys.stderr)
    stamps = validation.stamps_ns
    return [TopicArrays(VALIDATION_TOPIC.format(kind=kind), cdr.VECTOR3_STAMPED, stamps,
                        cdr.encode_vector3_stamped(stamps, WORLD_FRAME, vector=values))
            for kind, values in (('integrated', validation.integrated_world),
                                 ('predicted', validation.predicted_world))]


def run(args: argparse.Namespace) -> int:
    allow = {'allow_stuck': args.allow_stuck, 'allow_out_of_range': args.allow_out_of_range}
    reconstruct_bag(args.input, args.output, args.params, args.imu_topic, args.force, args.quiet,
                    allow)
    if not args.quiet:
        print(args.output)
    return 0


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """The `reconstruct` subcommand."""
    rec = sub.add_parser('reconstruct', help='reconstruct the motion from an IMU bag',
                         description='Offset correction, SAE J211 filtering, quaternion '
                                     'attitude, gravity removal and CG displacement of the '
                                     'IMU topic of a bag; outputs a rosbag2 MCAP with '
                                     '/rollover/{imu_filtered,odometry,accel,accel_body,euler} '
                                     'and its provenance record (parameters, input and its '
                                     'SHA-256, T0 of an imported test, version, command). '
                                     'Offsets no calibrated sensor has, and stuck channels at '
                                     'an end of the record, are warnings; a channel stuck '
                                     'over the whole record and samples beyond any crash '
                                     'sensor are errors unless allowed.')
    rec.add_argument('input', type=Path, help='rosbag2 directory or .mcap file')
    rec.add_argument('-o', '--output', type=Path, required=True, help='output bag directory')
    rec.add_argument('--params', type=Path, help='ROS 2 parameter YAML (ros__parameters)')
    rec.add_argument('--imu-topic', default='/imu/data_raw', help='IMU topic (/imu/data_raw)')
    rec.add_argument('--allow-stuck', action='store_true',
                     help='a channel stuck at one value over the whole record is a warning, '
                          'not an error (sets the parameter allow_stuck: true)')
    rec.add_argument('--allow-out-of-range', action='store_true',
                     help='samples beyond 2000 g or 50 000 deg/s are a warning, not an error '
                          '(sets allow_out_of_range: true)')
    rec.add_argument('--force', action='store_true', help='replace an existing output')
    rec.add_argument('--quiet', action='store_true', help='no progress bar')
    rec.set_defaults(func=run)
    return rec
