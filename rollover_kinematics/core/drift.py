"""Rest end condition: the velocity and displacement drift removed with the vehicle at rest.

Doubly integrated accelerations drift (sensor noise, what is left of the biases, gravity
leaking through small attitude errors). Crash tests end with the vehicle at rest, and labs
survey where it stopped: these two facts fix the drift. Times in s from the first sample:
t0 = the end of the bias window (the offsets come from before it; nothing changes there),
[t1, t2] = the end window (core/rest.py), T = t1 - t0, s = (t - t0) / T; a, v, p = the world
ENU acceleration (gravity-free), velocity and CG displacement as integrated
(core/navigation.py).

1. Velocity (`end_condition: rest`). The drift is taken as a constant world acceleration bias
   b over the event; in the end window the vehicle is at rest:
       b = v(t1) / T                                         m/s^2, world
       a1(t) = a(t) - b        v1(t) = v(t) - b (t - t0)     t0 <= t <= t1   (v1(t1) = 0)
       a1(t) = 0               v1(t) = 0                     t1 <= t <= t2   (at rest)
       a1(t) = a(t)            v1(t) = v(t) - v(t2)          t > t2 (a window that ends early)
       p1(t) = p(0) + integral_0^t v1                        trapezoid rule, as p from v
   The velocity correction is v(t1) (m/s per axis) and b its equivalent acceleration bias.
   What the accelerometers add inside the window, v(t2) - v(t1), is dropped (and reported).
2. Position (`final_position_world` = p_s, the surveyed rest position). Step 1 misses it by
   r = p1(t2) - p_s. A bias drift, linear in time and zero on average over the event, removes
   r and keeps the final velocity zero:
       a2(t) = a1(t) - c (6 / T^2) (1 - 2 s)
       v2(t) = v1(t) - c (6 / T) s (1 - s)                   t0 <= t <= t1
       p2(t) = p1(t) - c (3 s^2 - 2 s^3)                     (p2 = p1 - c after t1)
   with c = r / I, I the trapezoid integral of (6 / T) s (1 - s) over the samples (1 up to
   O(dt^2 / T^2)), so that the re-integrated p2(t2) = p_s to rounding. Together the two steps
   subtract b + c (6 / T^2) (1 - 2 s) from the acceleration over [t0, t1]: a bias and a bias
   drift, the two vectors fixed by the two end conditions v(t1) = 0 and p(t2) = p_s.

Plausibility. The correction is an acceleration the sensors would have had to get wrong. A
peak |correction| (|b|, or the larger of |b +- 6 c / T^2| at the ends of the event) above
MAX_PLAUSIBLE_BIAS_M_S2 = 0.5 m/s^2 (0.051 g) is a warning: that is 2.5 times the 0.2 m/s^2
per-axis bias of the realistic sensor model (sim/noise.py), a bias the bias window removes
anyway, and the gravity leak g sin(2.9 deg) of a 2.9 deg attitude error, the size the
at-rest attitude check (rest_attitude_warn_deg, 3 deg) warns about. A larger one says the end
window is not at rest, the initial velocity is wrong or the attitude is off, not that a bias
drifted.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from rollover_kinematics.core.navigation import trapezoid_integral
from rollover_kinematics.core.rest import EndWindow
from rollover_kinematics.errors import DataError, ParamError

END_CONDITIONS = ('none', 'rest')
MAX_PLAUSIBLE_BIAS_M_S2 = 0.5


def streaming_end_condition(end_condition: str, filter_mode: str) -> str | None:
    """What a streaming node does with `end_condition` (it needs the end of the record):
    ParamError for 'rest' on a causal stream; for 'rest' on a zero-phase stream the note to
    log (the kinematics are published uncorrected); None for 'none'."""
    if end_condition != 'rest':
        return None
    if filter_mode == 'causal':
        raise ParamError("end_condition rest needs the end of the record: not with filter_mode "
                         "causal (use end_condition: none, or the batch reconstruct command)")
    return ('end_condition rest is offline only: the streamed kinematics are uncorrected; '
            'run the batch reconstruct command on the recording for the rest correction')


def _xyz(values: np.ndarray, digits: int = 4) -> str:
    return ', '.join(f'{v:.{digits}f}' for v in values)


class SurveyCorrection(NamedTuple):
    """Step 2: the surveyed final position (module text for the symbols)."""

    survey_m: np.ndarray                 # (3,) p_s, final_position_world
    residual_before_m: np.ndarray        # (3,) p(t2) - p_s, before any correction
    residual_m: np.ndarray               # (3,) r = p1(t2) - p_s, removed by step 2
    position_accel_m_s2: np.ndarray      # (3,) 6 c / T^2: step 2's acceleration at t0

    def line(self, event_s: tuple[float, float]) -> str:
        return (f'end condition rest: surveyed final position {_xyz(self.survey_m, 3)} m; before '
                f'correction off by {_xyz(self.residual_before_m)} m '
                f'(|{np.linalg.norm(self.residual_before_m):.4f}| m), after the velocity '
                f'correction by {_xyz(self.residual_m)} m, removed by a linear acceleration-bias '
                f'drift, {_xyz(self.position_accel_m_s2, 5)} m/s^2 at {event_s[0]:.3f} s to the '
                f'opposite at {event_s[1]:.3f} s')


class EndCorrection(NamedTuple):
    """What the rest end condition changed (module text for the symbols)."""

    window_s: tuple[float, float]        # [t1, t2], s from the first sample
    detected: bool                       # found by detection (False: end_window_s)
    event_s: tuple[float, float]         # [t0, t1]
    velocity_m_s: np.ndarray             # (3,) v(t1), the velocity drift removed, world
    accel_bias_m_s2: np.ndarray          # (3,) b = v(t1) / T
    window_drift_m_s: np.ndarray         # (3,) v(t2) - v(t1), dropped inside the window
    gravity: float                       # m/s^2, for the figures in g
    survey: SurveyCorrection | None = None   # with final_position_world

    @property
    def peak_accel_m_s2(self) -> float:
        """The largest |acceleration correction| over the event, m/s^2."""
        if self.survey is None:
            return float(np.linalg.norm(self.accel_bias_m_s2))
        drift = self.survey.position_accel_m_s2
        return max(float(np.linalg.norm(self.accel_bias_m_s2 + sign * drift))
                   for sign in (1.0, -1.0))

    @property
    def warning(self) -> bool:
        return self.peak_accel_m_s2 > MAX_PLAUSIBLE_BIAS_M_S2

    def lines(self) -> list[str]:
        """The summary lines (also the diagnostics' message)."""
        t1, t2 = self.window_s
        source = 'detected' if self.detected else 'end_window_s'
        bias_g = self.accel_bias_m_s2 / self.gravity
        out = [f'end condition rest: at rest in [{t1:.3f}, {t2:.3f}] s ({source}); velocity drift '
               f'removed over [{self.event_s[0]:.3f}, {t1:.3f}] s: {_xyz(self.velocity_m_s)} m/s '
               f'(world), an acceleration bias of {_xyz(self.accel_bias_m_s2, 5)} m/s^2 = '
               f'{_xyz(bias_g * 1e3, 3)} mg; inside the window the accelerometers add '
               f'{_xyz(self.window_drift_m_s)} m/s (dropped: at rest)']
        if self.survey is not None:
            out.append(self.survey.line(self.event_s))
        if self.warning:
            peak = self.peak_accel_m_s2
            out.append(f'WARNING: end condition rest: the correction needs up to {peak:.3g} '
                       f'm/s^2 ({peak / self.gravity:.3g} g) of acceleration bias, more than a '
                       f'sensor bias plausibly leaves '
                       f'({MAX_PLAUSIBLE_BIAS_M_S2:g} m/s^2): check that the end window is at '
                       f'rest, the initial velocity and the attitude')
        return out


class Corrected(NamedTuple):
    """World acceleration, velocity and displacement after the end condition."""

    accel_world: np.ndarray       # m/s^2 (N, 3)
    velocity_world: np.ndarray    # m/s (N, 3)
    position_world: np.ndarray    # m (N, 3)
    accel_removed: np.ndarray     # m/s^2 (N, 3): a - a_corrected (for the base_link outputs)
    correction: EndCorrection


class DriftPlan(NamedTuple):
    """Steps 1 and 2 of the module text as their constants, to correct a record chunk by
    chunk (`correct`): the same arithmetic, sample by sample, as on the whole record."""

    i0: int                          # the event's first sample (end of the bias window)
    i1: int                          # the end window's first sample
    i2: int                          # its last sample
    start_s: float                   # t0 = elapsed[i0]
    end_s: float                     # t1 = elapsed[i1]
    length_s: float                  # T = t1 - t0
    accel_bias: np.ndarray           # (3,) b = v(t1) / T
    velocity_end: np.ndarray         # (3,) v(t2) as integrated, removed after the window
    velocity_window: np.ndarray      # (3,) v(t1) as integrated
    survey_c: np.ndarray | None = None   # (3,) c of step 2 (final_position_world)

    @property
    def survey_accel_m_s2(self) -> np.ndarray:
        """Step 2's acceleration at t0, 6 c / T^2."""
        assert self.survey_c is not None
        return 6.0 / self.length_s ** 2 * self.survey_c

    def correct(self, start: int, elapsed: np.ndarray, velocity: np.ndarray,
                accel: np.ndarray) -> None:
        """Steps 1 (and 2) in place on the samples start, start + 1, ... of a chunk:
        `elapsed` their s from the first sample, `velocity` and `accel` (n, 3) world."""
        n = len(elapsed)

        def span(lo: int, hi: int) -> slice:
            return slice(min(max(lo - start, 0), n), min(max(hi - start, 0), n))
        event, before = span(self.i0, self.i1 + 1), span(self.i0, self.i1)
        velocity[event] -= (elapsed[event] - self.start_s)[:, None] * self.accel_bias
        accel[before] -= self.accel_bias
        velocity[span(self.i1, self.i2 + 1)] = 0.0
        accel[span(self.i1, self.i2 + 1)] = 0.0
        velocity[span(self.i2 + 1, start + n)] -= self.velocity_end
        if self.survey_c is None:
            return
        s = (elapsed[event] - self.start_s) / self.length_s
        velocity[event] -= (6.0 / self.length_s * s * (1.0 - s))[:, None] * self.survey_c
        s = s[:before.stop - before.start]
        accel[before] -= (6.0 / self.length_s ** 2 * (1.0 - 2.0 * s))[:, None] * self.survey_c

    def with_survey(self, elapsed: np.ndarray, survey: np.ndarray,
                    position_end: np.ndarray) -> tuple[DriftPlan, np.ndarray]:
        """Step 2 from step 1's displacement at t2 (`position_end`, re-integrated): (the
        plan with c, the residual r = p1(t2) - p_s). `elapsed`: the whole record's."""
        span = elapsed[self.i0:self.i1 + 1]
        T = span[-1] - span[0]
        s = (span - span[0]) / T
        shape = 6.0 / T * s * (1.0 - s)
        integral = float(np.sum(0.5 * np.diff(span) * (shape[1:] + shape[:-1])))
        residual = position_end - survey
        return self._replace(survey_c=residual / integral), residual

    def correction(self, window: EndWindow, gravity: float) -> EndCorrection:
        """What step 1 changes (EndCorrection, without the survey)."""
        return EndCorrection(window.window_s, window.detected,
                             (self.start_s, self.end_s),
                             self.velocity_window.copy(), self.accel_bias,
                             self.velocity_end - self.velocity_window, float(gravity))


def event_indices(elapsed: np.ndarray, bias_end_s: float, window: EndWindow
                  ) -> tuple[int, int, int]:
    """(i0, i1, i2): the event's first sample, the end window's first and last."""
    i0 = int(np.searchsorted(elapsed, bias_end_s - 1e-12))
    i1, i2 = window.start, window.stop - 1
    if i1 <= i0:
        raise DataError(f'end_condition rest: the end window starts at {window.window_s[0]:.6g} '
                        f's, not after the bias window ends ({bias_end_s:g} s): no event to '
                        f'correct')
    return i0, i1, i2


def drift_plan(elapsed: np.ndarray, i0: int, i1: int, i2: int, velocity_i1: np.ndarray,
               velocity_i2: np.ndarray) -> DriftPlan:
    """Step 1's constants from the integrated velocity at t1 and t2."""
    T = elapsed[i1] - elapsed[i0]
    v1 = np.asarray(velocity_i1, dtype=float)
    return DriftPlan(i0, i1, i2, float(elapsed[i0]), float(elapsed[i1]), float(T), v1 / T,
                     np.array(velocity_i2, dtype=float), v1.copy())


def correct_drift(t_s: np.ndarray, accel_world: np.ndarray, velocity_world: np.ndarray,
                  position_world: np.ndarray, bias_end_s: float, window: EndWindow,
                  survey_m: tuple[float, ...] = (), gravity: float = 9.80665) -> Corrected:
    """Steps 1 and (with `survey_m`) 2 of the module text on whole records (N, 3) (what
    `DriftPlan.correct` does chunk by chunk)."""
    elapsed = np.asarray(t_s, dtype=float) - float(t_s[0])
    i0, i1, i2 = event_indices(elapsed, bias_end_s, window)
    v = np.asarray(velocity_world, dtype=float)
    plan = drift_plan(elapsed, i0, i1, i2, v[i1], v[i2])

    def apply(plan: DriftPlan) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        velocity, accel = v.copy(), np.array(accel_world, dtype=float)
        plan.correct(0, elapsed, velocity, accel)
        return velocity, accel, trapezoid_integral(elapsed, velocity, position_world[0])
    velocity, accel, position = apply(plan)
    correction = plan.correction(window, gravity)
    if len(survey_m):
        survey = np.asarray(survey_m, dtype=float)
        plan, residual = plan.with_survey(elapsed, survey, position[i2])
        velocity, accel, position = apply(plan)
        correction = correction._replace(survey=SurveyCorrection(
            survey, np.asarray(position_world[i2]) - survey, residual, plan.survey_accel_m_s2))
    return Corrected(accel, velocity, position, np.asarray(accel_world) - accel, correction)
