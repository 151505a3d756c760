"""core/impacts.py: peaks of the CFC 60 specific-force magnitude, analytically and on the
five simulated scenarios against their known impact times."""
from __future__ import annotations

import numpy as np
import pytest

from rollover_kinematics.core.cfc import cfc_filter
from rollover_kinematics.core.constants import STANDARD_GRAVITY as G
from rollover_kinematics.core.impacts import detect_impacts, peaks_above
from rollover_kinematics.errors import ParamError
from rollover_kinematics.sim.dolly import DollyScenario
from rollover_kinematics.sim.noise import SensorNoise, add_sensor_noise
from rollover_kinematics.sim.rollover import FallOver
from rollover_kinematics.sim.scenarios import (
    SCENARIOS,
    impact_times_s,
    scenario,
    simulate_scenario,
)

RATE = 1000.0


def _at_rest(duration_s: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(int(duration_s * RATE) + 1) / RATE
    force = np.zeros((t.size, 3))
    force[:, 2] = G
    return t, force


def _pulse(t: np.ndarray, centre_s: float, width_s: float, peak: float) -> np.ndarray:
    """Half sine of `peak` (m/s^2) centred at `centre_s`, `width_s` long."""
    u = (t - centre_s) / width_s + 0.5
    return np.where((u > 0) & (u < 1), peak * np.sin(np.pi * np.clip(u, 0, 1)), 0.0)


def test_pulses_at_known_times_are_found_with_their_peaks():
    t, force = _at_rest()
    force[:, 1] += _pulse(t, 0.250, 0.020, 10 * G)       # lateral 10 g: |f| = sqrt(101) g
    force[:, 2] += _pulse(t, 0.600, 0.030, 4 * G)        # vertical: |f| = 5 g
    force[:, 0] += _pulse(t, 0.800, 0.020, 1.5 * G)      # |f| = sqrt(3.25) g < 3 g: none
    found = detect_impacts(t, force, gravity=G)
    np.testing.assert_allclose(found.times_s, [0.250, 0.600], atol=0.5 / RATE)
    np.testing.assert_allclose(found.peaks_m_s2, [np.sqrt(101.0) * G, 5.0 * G], rtol=1e-3)
    assert found.level_m_s2 == pytest.approx(3 * G)
    # a lower threshold sees the third one; a higher sees only the first
    assert detect_impacts(t, force, threshold_g=0.5).times_s.size == 3
    np.testing.assert_allclose(detect_impacts(t, force, threshold_g=5.0).times_s, [0.25],
                               atol=0.5 / RATE)


def test_free_fall_and_rest_are_no_impacts():
    t, force = _at_rest()
    force[300:600] = 0.0                                  # airborne: 0 g
    assert detect_impacts(t, force).times_s.size == 0


def test_peaks_closer_than_the_separation_are_one_impact():
    t, force = _at_rest()
    force[:, 2] += _pulse(t, 0.400, 0.016, 6 * G) + _pulse(t, 0.430, 0.016, 8 * G)
    one = detect_impacts(t, force)                        # 30 ms apart < 50 ms
    np.testing.assert_allclose(one.times_s, [0.430], atol=0.5 / RATE)
    np.testing.assert_allclose(one.peaks_m_s2, [9 * G], rtol=1e-3)
    two = detect_impacts(t, force, min_separation_s=0.02)
    np.testing.assert_allclose(two.times_s, [0.400, 0.430], atol=0.5 / RATE)


def test_peaks_above_keeps_the_highest_of_a_run_and_time_order():
    t = np.arange(10) * 0.01
    v = np.array([0, 5, 7, 6, 0, 0, 9, 0, 4, 0], float)
    assert peaks_above(t, v, 3.0, 0.0).tolist() == [2, 6, 8]
    assert peaks_above(t, v, 3.0, 0.025).tolist() == [2, 6]       # 9 beats 4 (20 ms)
    assert peaks_above(t, v, 3.0, 0.05).tolist() == [6]           # and 7 (40 ms)
    assert peaks_above(t, v, 10.0, 0.0).tolist() == []


def test_ringing_is_filtered_away_with_filter_cfc():
    """500 Hz ringing of 4 g on top of rest crosses 3 g; its CFC 60 filtered magnitude does not."""
    t = np.arange(int(0.5 * 10000) + 1) / 10000.0
    force = np.zeros((t.size, 3))
    force[:, 2] = G
    burst = (t > 0.2) & (t < 0.24)
    force[burst, 0] = 4 * G * np.sin(2 * np.pi * 500.0 * t[burst])
    assert detect_impacts(t, force).times_s.size >= 1
    assert detect_impacts(t, force, filter_cfc=60.0).times_s.size == 0


@pytest.mark.parametrize('kwargs, word', [({'threshold_g': 0.0}, 'threshold_g'),
                                          ({'threshold_g': float('nan')}, 'threshold_g'),
                                          ({'min_separation_s': -1.0}, 'min_separation_s')])
def test_bad_options_name_themselves(kwargs, word):
    t, force = _at_rest(0.1)
    with pytest.raises(ParamError, match=word):
        detect_impacts(t, force, **kwargs)
    with pytest.raises(ParamError, match=r'\(N, 3\)'):
        detect_impacts(t, force[:, :2])


def _impact_windows(sc) -> list[tuple[float, float]]:
    """(start, duration) of each impact of a scenario, s from the first sample."""
    generic = sc.as_rollover() if isinstance(sc, DollyScenario) else sc
    if isinstance(generic, FallOver):
        rows = [generic.landing_s]
    else:
        rows = [(offset, duration) for offset, duration, *_ in generic.impacts]
    return [(generic.release_time_s + o, d) for o, d in rows]


def _pulse_peaks(sc) -> np.ndarray:
    """Times (s) of the highest acceleration of each pulse: the middle of a single pulse, of
    each pulse of a doublet (sim/rollover.py impact_pulses)."""
    generic = sc.as_rollover() if isinstance(sc, DollyScenario) else sc
    out = []
    for start, duration in _impact_windows(sc):
        if generic.doublet is None:
            out.append(start + duration / 2)
        else:
            width = duration * generic.doublet[1]
            out += [start + width / 2, start + duration - width / 2]
    return np.array(out)


@pytest.mark.parametrize('name', list(SCENARIOS))
def test_the_simulated_impacts_are_found_at_their_times(name):
    """Realistic noise (biases, white noise, ringing of up to 3 g at each impact, 16 bits),
    CFC 60: each detection lies within 2 ms of a pulse's peak of the scenario, every impact
    has one inside its window, and (single pulses: the dolly) they are its impact times."""
    sc = scenario(name, 10000.0)
    sim = simulate_scenario(sc)
    _, accel = add_sensor_noise(sim, SensorNoise(), 3, impact_times_s(sc))
    found = detect_impacts(sim.t, accel, gravity=sc.gravity, filter_cfc=60.0)
    peaks = _pulse_peaks(sc)
    nearest = np.min(np.abs(found.times_s[:, None] - peaks[None, :]), axis=1)
    assert np.all(nearest < 0.002), (found.times_s, peaks)
    windows = _impact_windows(sc)
    for start, duration in windows:
        assert np.any((found.times_s >= start) & (found.times_s <= start + duration)), \
            (start, found.times_s)
    assert len(windows) <= found.times_s.size <= peaks.size
    assert np.all(found.peaks_m_s2 > 3 * G) and np.all(found.peaks_m_s2 < 25 * G)
    if isinstance(sc, DollyScenario):
        np.testing.assert_allclose(found.times_s, impact_times_s(sc), atol=0.002)
    # the same as on the noise-free record, to a millisecond and a few per cent
    clean = detect_impacts(sim.t, cfc_filter(sim.accel_body, 60.0, 10000.0), gravity=sc.gravity)
    np.testing.assert_allclose(found.times_s, clean.times_s, atol=0.001)
    np.testing.assert_allclose(found.peaks_m_s2, clean.peaks_m_s2, rtol=0.03)
