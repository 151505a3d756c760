"""Markers on the report's time-series figures: the bias window and the detected impacts.

The bias window is the reconstruction's `bias_window_s` (s from the first sample) as the
bag's provenance record holds it, else as its /rollover/data_quality at-rest check of the
bias window recorded it (a recovered bag loses the record written at the end of the file),
else none is drawn. Impacts: core/impacts.py on the specific force the bag holds
(/rollover/imu_filtered, or the gravity-free world acceleration plus g when that topic is
missing), at CFC 60. Times are on the figures' time axis (from T0 when known).
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from rollover_kinematics.core.impacts import IMPACT_CFC, Impacts, detect_impacts
from rollover_kinematics.core.params import ReconstructionParams
from rollover_kinematics.errors import CfcError
from rollover_kinematics.io.exporters import ResultSeries

BIAS_STYLE = dict(color='tab:olive', alpha=0.18, lw=0, zorder=0)
IMPACT_STYLE = dict(color='k', lw=0.8, ls=':', alpha=0.75, zorder=1)


class Marks(NamedTuple):
    """What the time-series figures mark, on their time axis (s)."""

    bias_window: tuple[float, float] | None
    bias_source: str             # where the window comes from, or why there is none
    impacts: Impacts | None      # None: not detected (`impact_text` says why)
    impact_text: str             # the rule and the data used, or why none were detected


NO_MARKS = Marks(None, 'not drawn', None, 'impacts not detected')


def bias_window(series: ResultSeries, params: ReconstructionParams | None,
                quality: Sequence | None) -> tuple[tuple[float, float] | None, str]:
    """(start, end) s on the figures' time axis of the bias window, and where it comes from."""
    from rollover_kinematics.io.diagnostics import REST_ATTITUDE_STATUS

    first = float(series.t[0])
    if params is not None:
        a, b = params.bias_window_s
        return (first + a, first + b), "bias_window_s of the bag's provenance record"
    name = REST_ATTITUDE_STATUS.format(window='bias window')
    for status in quality or ():
        window = dict(status.values).get('window_s') if status.name == name else None
        if window is not None:
            try:
                a, b = (float(v) for v in window.split())
            except ValueError:
                break
            return (first + a, first + b), f'window_s of the data-quality status {name!r}'
    return None, 'not recorded in the bag (no provenance record, no bias-window status)'


def _impact_force(series: ResultSeries, gravity: float) -> tuple[np.ndarray, str]:
    """Specific force (m/s^2; only its magnitude matters) and what it is."""
    if series.specific_force_base is not None:
        return series.specific_force_base, '/rollover/imu_filtered'
    force = series.accel_world + np.array([0.0, 0.0, gravity]) * (
        1.0 if series.axes == 'rep103' else -1.0)
    return force, ('gravity-free world acceleration plus g (the bag has no '
                   '/rollover/imu_filtered at the result stamps)')


def report_marks(series: ResultSeries, params: ReconstructionParams | None,
                 quality: Sequence | None, gravity: float, threshold_g: float,
                 min_separation_s: float) -> Marks:
    """The bias window and the impacts of a reconstruction (thresholds: core/impacts.py)."""
    window, source = bias_window(series, params, quality)
    force, what = _impact_force(series, gravity)
    cfc = None if params is None else params.accel_cfc
    refilter = IMPACT_CFC if cfc is not None and cfc > IMPACT_CFC else None
    if cfc is None:
        filtered = 'its class not recorded in the bag (taken as filtered)'
    elif refilter is not None:
        filtered = f'recorded at CFC {cfc:g}, filtered here to CFC {IMPACT_CFC:g}'
    elif cfc < IMPACT_CFC:
        filtered = f'recorded at CFC {cfc:g} (below {IMPACT_CFC:g}: taken as it is)'
    else:
        filtered = f'CFC {cfc:g} as recorded'
    rule = (f'peaks of |specific force| above {1.0 + threshold_g:g} g ({threshold_g:g} g above '
            f'the 1 g of rest, g = {gravity:.5g} m/s^2), at least {min_separation_s * 1e3:g} ms '
            f'apart; from {what}, {filtered}')
    try:
        impacts = detect_impacts(series.t, force, gravity=gravity, threshold_g=threshold_g,
                                 min_separation_s=min_separation_s, filter_cfc=refilter)
    except CfcError as err:
        return Marks(window, source, None, f'impacts not detected: {err} ({rule})')
    return Marks(window, source, impacts, rule)


def draw_marks(ax, marks: Marks, label: bool = False) -> None:
    """Shade the bias window and draw a dotted line at each impact on a time axis."""
    if marks.bias_window is not None:
        ax.axvspan(*marks.bias_window, **BIAS_STYLE, label='bias window' if label else None)
    if marks.impacts is not None:
        for i, t in enumerate(marks.impacts.times_s):
            ax.axvline(t, **IMPACT_STYLE, label='impact' if label and i == 0 else None)


def impact_rows(marks: Marks, gravity: float) -> list[tuple[str, str, str]]:
    """(number, time in s, peak in g) of each detected impact, for index.html."""
    if marks.impacts is None:
        return []
    return [(f'{i + 1}', f'{t:.4f}', f'{peak / gravity:.2f}')
            for i, (t, peak) in enumerate(zip(marks.impacts.times_s, marks.impacts.peaks_m_s2))]
