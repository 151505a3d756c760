"""Impacts of a rollover record: peaks of the specific-force magnitude (numpy only, no ROS).

Rule (`detect_impacts`): take the CFC 60 filtered specific force f (m/s^2, any frame: only its
magnitude is used), |f| = sqrt(fx^2 + fy^2 + fz^2). At rest |f| = 1 g, airborne (free fall)
about 0, so a ground contact is where |f| rises above (1 + threshold_g) g, default 3 g (2 g
above the 1 g of rest). Each run of samples above that level gives its highest sample; of
candidates closer than `min_separation_s` (default 50 ms) only the highest is kept (the
others are the same contact, e.g. a doublet or ringing crossing the level twice). Returned:
the peak times (s, on the time axis given) and the peak magnitudes |f| (m/s^2).

The input must already be CFC 60 filtered (the /rollover/imu_filtered of a reconstruction
with the default accel_cfc: 60) or `filter_cfc` asks for it: 200-800 Hz structural ringing
of several g would otherwise make peaks of its own.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from rollover_kinematics.core.cfc import cfc_filter
from rollover_kinematics.core.constants import STANDARD_GRAVITY
from rollover_kinematics.errors import ParamError

IMPACT_CFC = 60.0
"""SAE J211 class of the specific force whose magnitude is searched for impacts."""
IMPACT_THRESHOLD_G = 2.0
"""g above the 1 g of rest: a peak of |f| above (1 + this) g is an impact."""
IMPACT_MIN_SEPARATION_S = 0.05
"""s: of two peaks closer than this only the higher one is an impact."""


class Impacts(NamedTuple):
    """Detected impacts, in time order."""

    times_s: np.ndarray          # (K,) s, on the time axis given to detect_impacts
    peaks_m_s2: np.ndarray       # (K,) |f| at the peak, m/s^2
    level_m_s2: float            # the detection level (1 + threshold_g) g, m/s^2


def check_impact_options(threshold_g: float, min_separation_s: float,
                         names: tuple[str, str] = ('threshold_g', 'min_separation_s')) -> None:
    """ParamError naming the option (`names`) when a threshold (g) or a separation (s) is
    unusable."""
    if not (np.isfinite(threshold_g) and threshold_g > 0):
        raise ParamError(f'{names[0]} must be a positive number of g, got {threshold_g!r}')
    if not (np.isfinite(min_separation_s) and min_separation_s >= 0):
        raise ParamError(f'{names[1]} must be a finite number of s >= 0, got '
                         f'{min_separation_s!r}')


def peaks_above(t_s: np.ndarray, values: np.ndarray, level: float,
                min_separation_s: float) -> np.ndarray:
    """Indices (time order) of the highest sample of each run of `values` above `level`,
    keeping, of peaks closer than `min_separation_s` (s), the highest (the earlier on a tie)."""
    above = np.flatnonzero(values > level)
    if above.size == 0:
        return np.array([], dtype=int)
    breaks = np.flatnonzero(np.diff(above) > 1)
    starts = np.concatenate([[above[0]], above[breaks + 1]])
    ends = np.concatenate([above[breaks], [above[-1]]])
    candidates = np.array([s + int(np.argmax(values[s:e + 1])) for s, e in zip(starts, ends)])
    kept: list[int] = []
    for i in candidates[np.argsort(-values[candidates], kind='stable')]:
        if all(abs(t_s[i] - t_s[j]) >= min_separation_s for j in kept):
            kept.append(int(i))
    return np.array(sorted(kept), dtype=int)


def detect_impacts(t_s: np.ndarray, specific_force: np.ndarray, *,
                   gravity: float = STANDARD_GRAVITY,
                   threshold_g: float = IMPACT_THRESHOLD_G,
                   min_separation_s: float = IMPACT_MIN_SEPARATION_S,
                   filter_cfc: float | None = None) -> Impacts:
    """Impacts in a record of specific force (module doc for the rule).

    Args:
        t_s: (N,) increasing sample times, s.
        specific_force: (N, 3) specific force, m/s^2 (any frame), CFC 60 filtered unless
            `filter_cfc` is given.
        gravity: the 1 g of rest and the unit of `threshold_g`, m/s^2.
        threshold_g: detection level above 1 g, in g.
        min_separation_s: shortest time between two impacts, s.
        filter_cfc: filter the force with this SAE J211 class first (its sample rate from
            the median step of `t_s`; CfcError when the record is too short or the rate too
            low for the class).

    """
    check_impact_options(threshold_g, min_separation_s)
    t = np.asarray(t_s, dtype=float)
    force = np.asarray(specific_force, dtype=float)
    if force.ndim != 2 or force.shape != (t.size, 3):
        raise ParamError(f'specific force must be (N, 3) at the N = {t.size} times, got '
                         f'{force.shape}')
    level = (1.0 + threshold_g) * gravity
    if t.size < 2:
        return Impacts(np.array([]), np.array([]), level)
    if filter_cfc is not None:
        force = cfc_filter(force, filter_cfc, 1.0 / float(np.median(np.diff(t))))
    magnitude = np.linalg.norm(force, axis=1)
    index = peaks_above(t, magnitude, level, min_separation_s)
    return Impacts(t[index], magnitude[index], level)
