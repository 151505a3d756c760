"""What the report's figures draw (`ReportData`) and the frame they draw it in.

Frames (METHOD.md "Frames and units"): `rep103` (the bags', default): body base_link x
forward, y left, z up (FLU), world ENU, z up, x along the initial heading. `j211` (SAE J211):
body x forward, y right, z down (FRD), world z down, x along the initial heading, y to its
right. The two are related by the 180 deg rotation about x: every vector (x, y, z) ->
(x, -y, -z) in both frames, q_world_base -> (w, x, -y, -z), so the ZYX Euler angles go
(roll, pitch, yaw) -> (roll, -pitch, -yaw) (io/exporters.to_j211, as `export --axes j211`).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from rollover_kinematics.core.params import ReconstructionParams
from rollover_kinematics.errors import ReportError
from rollover_kinematics.io.exporters import ResultSeries, flip_quaternion, flip_vectors, in_axes
from rollover_kinematics.report.marks import NO_MARKS, Marks

FRAMES = ('rep103', 'j211')
FRAME_ALIASES = {'flu': 'rep103'}


class FrameText(NamedTuple):
    """How titles and labels name a frame."""

    world: str           # in titles: 'world frame'
    body: str            # in titles: 'body frame'
    world_tag: str       # in axis labels
    body_tag: str
    tag: str             # the convention's name, in axis labels of angles
    axes: str            # the line under every title
    up: float            # +1 where z is up, -1 where it is down


FRAME_TEXT = {
    'rep103': FrameText('world frame', 'body frame', 'world ENU', 'body FLU', 'REP-103',
                        'REP-103: world ENU (z up), body x fwd / y left / z up', 1.0),
    'j211': FrameText('SAE J211 world frame (z down)', 'SAE J211 body frame', 'J211 world',
                      'J211 body', 'J211', 'SAE J211: world x initial heading / y right / z down, '
                      'body x fwd / y right / z down', -1.0),
}


def frame_name(frame: str) -> str:
    """'rep103' or 'j211' of a --frame value (flu = rep103); ReportError naming --frame."""
    name = FRAME_ALIASES.get(frame, frame)
    if name not in FRAMES:
        raise ReportError(f"--frame must be one of rep103 (flu), j211, got {frame!r}")
    return name


class TruthSeries(NamedTuple):
    """Truth at the result stamps it shares with the reconstruction."""

    source: str
    rows: np.ndarray             # indices into the result arrays
    t: np.ndarray                # s, the result's time axis at those indices
    position_world: np.ndarray   # m
    q_world_base: np.ndarray     # scalar first, Hamilton
    rpy: np.ndarray              # rad, ZYX
    velocity_world: np.ndarray   # m/s
    accel_world: np.ndarray      # m/s^2, gravity-free


class ReportData(NamedTuple):
    """The series (and truth) as drawn, in `frame`, with the figures' markers."""

    series: ResultSeries
    truth: TruthSeries | None
    gravity: float                                # m/s^2
    params: ReconstructionParams | None = None    # as recorded in the bag's provenance
    marks: Marks = NO_MARKS
    frame: str = 'rep103'

    @property
    def time_label(self) -> str:
        return f'time ({self.series.timing.label})'

    @property
    def text(self) -> FrameText:
        return FRAME_TEXT[self.frame]

    def vectors(self, v: np.ndarray) -> np.ndarray:
        """(N, 3) REP-103 vectors read from the bag, in the report's frame."""
        return v if self.frame == 'rep103' else flip_vectors(v)


def truth_in_frame(truth: TruthSeries | None, frame: str) -> TruthSeries | None:
    """Truth (REP-103 as simulated) in `frame`."""
    if truth is None or frame == 'rep103':
        return truth
    return truth._replace(position_world=flip_vectors(truth.position_world),
                          q_world_base=flip_quaternion(truth.q_world_base),
                          rpy=truth.rpy * np.array([1.0, -1.0, -1.0]),
                          velocity_world=flip_vectors(truth.velocity_world),
                          accel_world=flip_vectors(truth.accel_world))


def in_frame(data: ReportData, frame: str) -> ReportData:
    """`data` (REP-103, as read) with series and truth converted to `frame`."""
    frame = frame_name(frame)
    if data.frame != 'rep103':
        raise ReportError(f'report data are in {data.frame} already')
    return data._replace(series=in_axes(data.series, frame),
                         truth=truth_in_frame(data.truth, frame), frame=frame)
