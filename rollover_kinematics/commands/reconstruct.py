"""`rollover-kinematics reconstruct`: the method over a whole IMU bag, outputs to a bag.

Chunk by chunk (core/batch.py): the IMU topic is read chunk by chunk into one scratch file
per channel (core/store.ColumnStore in a temporary directory, removed at the end); the
steps that need the whole record (quality, offsets, the phaseless J211 filter, the at-rest
window: core/record.prepare_store) read one channel at a time; then each pass integrates
the conditioned record SWEEP_SAMPLES rows at a time, and the last one encodes and writes
every output topic as it goes (Rosbag2McapWriter). Memory: the stamps and one channel with
its filter's work, about 60 bytes a sample, not the record (commands/resources.py).
Refused before anything is read: a record the machine has not the memory or the scratch
space for; before anything is written: header stamps before 1970.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from rollover_kinematics.commands.progress import Progress
from rollover_kinematics.commands.resources import (
    RECONSTRUCT_BYTES_PER_SAMPLE,
    RECONSTRUCT_SCRATCH_BYTES_PER_SAMPLE,
    check_memory,
    scratch_directory,
)
from rollover_kinematics.commands.summary import rest_lines
from rollover_kinematics.core.batch import EndPlan, PointValidationStream, final_chunks, plan_end
from rollover_kinematics.core.drift import EndCorrection
from rollover_kinematics.core.offsets import Offsets
from rollover_kinematics.core.params import ReconstructionParams
from rollover_kinematics.core.pipeline import Kinematics
from rollover_kinematics.core.store import ColumnStore
from rollover_kinematics.core.record import Prepared, prepare_store
from rollover_kinematics.core.plausibility import Finding
from rollover_kinematics.core.quality import QualityReport
from rollover_kinematics.core.rest import RestAttitude
from rollover_kinematics.core.validation import PointValidation
from rollover_kinematics.errors import BagError, RolloverError, add_context
from rollover_kinematics.io import cdr, visual
from rollover_kinematics.io.bag import ImuValues, read_imu_store, topic_chunks
from rollover_kinematics.io.diagnostics import data_quality_topic
from rollover_kinematics.io.exporters import kinematics_from_bag
from rollover_kinematics.io.fsutil import check_output
from rollover_kinematics.io.import_time import utc_text
from rollover_kinematics.io.mcap_writer import Rosbag2McapWriter, TopicArrays
from rollover_kinematics.io.outputs import (
    BASE_FRAME,
    DATA_QUALITY_TOPIC,
    DIAGNOSTIC_ARRAY,
    VALIDATION_TOPIC,
    WORLD_FRAME,
    chunk_topics,
    offered_qos,
    output_topics,
)
from rollover_kinematics.io.params import load_params
from rollover_kinematics.io.provenance import METADATA_NAME, bag_record, read_provenance

PROG = 'rollover-kinematics reconstruct'
VALIDATION_KINDS = ('integrated', 'predicted')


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


class ReconstructedBag(NamedTuple):
    """What `reconstruct_bag` wrote: the figures of its summary (the arrays are in the bag)."""

    path: Path
    offsets: Offsets
    sample_rate_hz: float
    quality: QualityReport
    end_correction: EndCorrection | None
    rest_attitude: tuple[RestAttitude, ...]
    findings: tuple[Finding, ...]
    samples: int

    @property
    def kinematics(self) -> Kinematics:
        """The CG kinematics as written, read back from the bag (exporters.kinematics_from_bag:
        q_world_base renormalised, velocity_world rotated from the odometry's twist)."""
        return kinematics_from_bag(self.path)


def reconstruct_bag(source: Path, out: Path, params_file: Path | None, imu_topic: str,
                    overwrite: bool = False, quiet: bool = False,
                    allow: dict[str, bool] | None = None) -> ReconstructedBag:
    """Read IMU from `source`, reconstruct, write the outputs to `out` chunk by chunk.

    `allow`: parameters set to true over the file's (allow_stuck, allow_out_of_range)."""
    check_output(out, [source, params_file], overwrite)
    progress = Progress([('reading parameters', 0.02), ('reading IMU', 0.1),
                         ('filtering, end condition', 0.3), ('reconstructing, writing', 0.58)],
                        quiet)
    progress.start()
    params, node_values = load_params(params_file)
    allowed: dict[str, Any] = {k: True for k, v in (allow or {}).items() if v}
    params = dataclasses.replace(params, **allowed)
    if node_values:
        print(f"note: {params_file}: {', '.join(sorted(node_values))} only affect the streaming "
              f'nodes; reconstruct ignores them', file=sys.stderr)
    samples = topic_chunks(source, imu_topic).n_messages
    check_memory(f'reconstruct {source} {imu_topic}', samples, RECONSTRUCT_BYTES_PER_SAMPLE)
    record = bag_record('reconstruct', params, source, read_provenance(source))
    progress.advance()
    where = f'{source} {imu_topic}'
    with scratch_directory(f'reconstruct {source} {imu_topic}', samples,
                           RECONSTRUCT_SCRATCH_BYTES_PER_SAMPLE) as scratch:
        try:
            store = ColumnStore(6, scratch, 'imu')
            found = checked_input(read_imu_store(source, imu_topic, store), source, imu_topic)
            progress.advance()
            prepared = prepare_store(found.stamps_ns, store, params, where)
            end = plan_end(prepared)
        except RolloverError as error:
            raise add_context(error, where) from None
        progress.advance()
        if params_file is None:              # once the input is known to be good: one note
            print(defaults_note(), file=sys.stderr)
        for line in prepared.quality.lines():
            print(f'data quality: {where}: {line}', file=sys.stderr)
        for finding in prepared.findings:
            print(f'{PROG}: warning: {where}: {finding.message}', file=sys.stderr)
        validation = second_accelerometer(source, prepared, scratch)
        rest = write_reconstruction(out, prepared, end, validation, record, overwrite)
    progress.advance()
    return ReconstructedBag(out, prepared.offsets, prepared.rate_hz, prepared.quality,
                            end.correction, rest, prepared.findings,
                            len(prepared.output_stamps_ns))


def checked_input(values: ImuValues, source: Path, topic: str) -> ImuValues:
    """The IMU record, refused when stamped before 1970 (an output bag cannot log it); a
    note when its frame is not base_link."""
    stamps = values.stamps_ns
    if stamps.size and int(stamps.min()) < 0:
        first = int(stamps[0] if stamps[0] < 0 else stamps[np.argmax(stamps < 0)])
        raise BagError(f'{source} {topic}: header stamps before 1970: {first} ns '
                       f'({utc_text(first)}); an output bag cannot log them (MCAP log times '
                       f'count from 1970-01-01): re-import the record with `rollover-kinematics '
                       f'import ... --stamp-base` at the date of its T0')
    if values.frame_id not in ('base_link', ''):
        print(f'note: {source} {topic}: frame_id {values.frame_id!r} is taken as the CG '
              f'body frame (REP-103 axes)', file=sys.stderr)
    return values


def second_accelerometer(source: Path, prepared: Prepared,
                         scratch: Path) -> PointValidationStream | None:
    """The paper's validation when the parameters name a second accelerometer topic: its
    record (in files in `scratch`) offset-corrected and filtered whole, for the last pass."""
    params = prepared.params
    if not params.validation_accel_topic:
        return None
    topic = params.validation_accel_topic
    store = ColumnStore(3, scratch, 'validation')
    found = read_imu_store(source, topic, store, accel_only=True)
    try:
        return PointValidationStream(params, prepared.offsets.q_world_base0, prepared.rate_hz,
                                     prepared.output_stamps_ns, found.stamps_ns, store)
    except RolloverError as error:
        raise add_context(error, f'{source} {topic}') from None


def _validation_topics(validation: PointValidation) -> list[TopicArrays]:
    """/rollover/validation/{integrated,predicted}_position of a chunk (m, world)."""
    stamps = validation.stamps_ns
    return [TopicArrays(VALIDATION_TOPIC.format(kind=kind), cdr.VECTOR3_STAMPED, stamps,
                        cdr.encode_vector3_stamped(stamps, WORLD_FRAME, vector=values))
            for kind, values in zip(VALIDATION_KINDS, (validation.integrated_world,
                                                       validation.predicted_world))]


def write_reconstruction(out: Path, prepared: Prepared, end: EndPlan,
                         validation: PointValidationStream | None, record: dict[str, str],
                         overwrite: bool) -> tuple[RestAttitude, ...]:
    """The last pass, written as it goes: every output topic, the validation topics, the
    viewer's static topics (first, transient-local) and /rollover/data_quality (last, in a
    chunk of its own, stamped and logged at the first sample); prints the end condition and
    the validation. Returns the at-rest attitude checks."""
    params = prepared.params
    first = int(prepared.output_stamps_ns[0])
    statics = visual.static_topics(params, first, WORLD_FRAME, BASE_FRAME)
    names = [(t.topic, t.row.msgtype) for t in output_topics(None, params.point_names)
             if t.row.encode is not None]
    if validation is not None:
        names += [(VALIDATION_TOPIC.format(kind=kind), cdr.VECTOR3_STAMPED)
                  for kind in VALIDATION_KINDS]
    names += [(item.topic, item.msgtype) for item in statics]
    with Rosbag2McapWriter(out, overwrite=overwrite) as writer:
        for topic, msgtype in names[:len(names) - len(statics)]:
            writer.add_topic(topic, msgtype, offered_qos_profiles=offered_qos(topic))
        writer.add_topic(DATA_QUALITY_TOPIC, DIAGNOSTIC_ARRAY,
                         offered_qos_profiles=offered_qos(DATA_QUALITY_TOPIC))
        for topic, msgtype in names[len(names) - len(statics):]:
            writer.add_topic(topic, msgtype, offered_qos_profiles=offered_qos(topic))
        writer.add_metadata(METADATA_NAME, record)
        writer.write_batches(statics)
        for chunk in final_chunks(prepared, end):
            batches = chunk_topics(chunk)
            if validation is not None:
                batches += _validation_topics(validation.push(chunk.kinematics,
                                                              chunk.alpha_base))
            writer.write_batches(batches)
        writer.flush()
        writer.write_batches([_quality_topic(prepared, end, first)])
        rest = end.rest_attitude()
        for line in rest_lines(end.correction, rest):
            print(line, file=sys.stderr)
        if validation is not None:
            _print_validation(params, validation, end.correction is not None)
    return rest


def _quality_topic(prepared: Prepared, end: EndPlan, first: int) -> TopicArrays:
    params = prepared.params
    return data_quality_topic(first, prepared.quality, prepared.offsets,
                              end_condition=params.end_condition,
                              end_correction=end.correction, rest_attitude=end.rest_attitude(),
                              gravity=params.gravity,
                              plausibility=tuple(f for f in prepared.findings
                                                 if f.kind != 'offset'))


def _print_validation(params: ReconstructionParams, validation: PointValidationStream,
                      corrected: bool) -> None:
    at = (1.0, 2.0, 3.0)
    figures = ', '.join(f'{d:.4f} m up to {s:g} s'
                        for s, d in zip(at, validation.difference_at()))
    print(f'validation: {params.validation_accel_topic} at '
          f'{list(params.validation_accel_position_base)} m: own double integral vs '
          f'rigid-body prediction differ by {figures}', file=sys.stderr)
    if corrected:
        print('validation: note: the CG solution is drift-corrected (end_condition rest), the '
              "second accelerometer's own integral is not: the difference includes the CG "
              'correction', file=sys.stderr)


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
