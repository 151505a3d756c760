"""Causal-mode benchmark (issue 9: causal within 2x of zero-phase, <= 0.08 m and <= 0.05 deg
over 3 s on the realistic dolly, output latency <= 5 ms plus the filters' delay).

On the simulated dolly rollover (10 kHz, 6 s, config/j2114_dolly.yaml), clean and with the
realistic sensor errors (sim.noise, seed 0), it compares with the exact truth:
- zero-phase (`reconstruct`, the offline phaseless filter),
- causal as it was (`reconstruct(..., filter_mode='causal', alignment='none')`: gravity
  removed with an attitude
  tau_a - tau_g ahead of the acceleration),
- causal aligned, outputs at the input stamps but describing earlier instants ('gravity'),
- the same outputs restamped by the instant each describes (attitude t - tau_g, velocity
  and displacement t - tau_a; compared with the truth there),
- causal aligned and predicted to the input stamps ('predict', the default),
and the same with a lever arm (IMU 0.8, -0.4, 0.3 m from the CG), where the ablation
'predict, rates not delayed' shows what delaying the lever-arm rates by Delta is worth.
Columns: max displacement (m) and attitude (deg) error up to 3 s and 6 s, max velocity
error (m/s), and the 3 s ratios to zero-phase. Then the delays (analytic and
scipy.signal.group_delay), the output latency of each mode and the cost per 1000-sample
chunk. Figures only: nothing is asserted.

    python bench/causal.py
"""
from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from rollover_kinematics.core import quaternion as quat  # noqa: E402
from rollover_kinematics.core.causal import causal_delays, dc_group_delay_samples  # noqa: E402
from rollover_kinematics.core.cfc import cfc_coefficients  # noqa: E402
from rollover_kinematics.core.constants import DEFAULT_STAMP_BASE_NS  # noqa: E402
from rollover_kinematics.core.pipeline import Conditioner, ImuSamples, KinematicsStream  # noqa: E402
from rollover_kinematics.core.points import relative_acceleration_base  # noqa: E402
from rollover_kinematics.core.record import reconstruct  # noqa: E402
from rollover_kinematics.io.params import default_config_path, load_params  # noqa: E402
from rollover_kinematics.sim import (  # noqa: E402
    DollyScenario,
    SensorNoise,
    add_sensor_noise,
    dolly_truth_at,
    impact_times_s,
    simulate_dolly,
)

RATE = 10_000.0
LEVER_ARM = (0.8, -0.4, 0.3)


class _RatesNotDelayed(KinematicsStream):
    """Ablation: the lever-arm rates and angular accelerations not delayed by Delta."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._delay_rates = False


def errors(kin, truth_q, truth_p, truth_v, t):
    att = np.degrees(quat.angle_between(kin.q_world_base, truth_q))
    pos = np.linalg.norm(kin.position_world - truth_p, axis=1)
    vel = np.linalg.norm(kin.velocity_world - truth_v, axis=1)
    m3 = t <= 3.0 + 1e-9
    return pos[m3].max(), pos.max(), att[m3].max(), att.max(), vel.max()


def cases(sim, scenario, params, noise: str, lever: bool):
    stamps = DEFAULT_STAMP_BASE_NS + np.round(sim.t * 1e9).astype(np.int64)
    accel_clean = sim.accel_body
    if lever:
        accel_clean = accel_clean + relative_acceleration_base(
            sim.gyro_body, sim.angular_accel_body, np.asarray(LEVER_ARM))
        params = dataclasses.replace(params, imu_position_base=LEVER_ARM)
    if noise == 'realistic':
        gyro, accel = add_sensor_noise(sim._replace(accel_body=accel_clean), SensorNoise(), 0,
                                       impact_times_s(scenario))
    else:
        gyro, accel = sim.gyro_body, accel_clean
    samples = ImuSamples(stamps, gyro, accel)
    truth = (sim.q_world_base, sim.position_world, sim.velocity_world, sim.t)
    rows = [('zero-phase', errors(reconstruct(samples, params).kinematics, *truth))]
    rows.append(('causal as it was (none)',
                 errors(reconstruct(samples, params, filter_mode='causal',
                                    alignment='none').kinematics, *truth)))
    late = reconstruct(samples, params, filter_mode='causal', alignment='gravity').kinematics
    rows.append(('aligned, at input stamps (gravity)', errors(late, *truth)))
    delays = causal_delays(params, RATE)
    at_g = dolly_truth_at(scenario, sim.t - delays.gyro_s)
    at_a = dolly_truth_at(scenario, sim.t - delays.accel_s)
    rows.append(('aligned, restamped (t - tau)',
                 errors(late, at_g.q_world_base, at_a.position_world, at_a.velocity_world,
                        sim.t)))
    rows.append(('aligned, predicted (predict)',
                 errors(reconstruct(samples, params, filter_mode='causal',
                                    alignment='predict').kinematics, *truth)))
    if lever:
        import rollover_kinematics.core.pipeline as pipeline
        saved = pipeline.KinematicsStream
        pipeline.KinematicsStream = _RatesNotDelayed
        try:
            kin = reconstruct(samples, params, filter_mode='causal',
                              alignment='predict').kinematics
        finally:
            pipeline.KinematicsStream = saved
        rows.append(('predict, lever-arm rates not delayed', errors(kin, *truth)))
    return rows, samples, params


def chunk_cost(samples, params, filter_mode, alignment, chunk=1000):
    """Median wall time of KinematicsStream.push per chunk of `chunk` conditioned samples."""
    conditioner = Conditioner(params, RATE, 'causal')
    conditioned = conditioner.push(samples)
    stream = KinematicsStream(params, conditioner.offsets.q_world_base0, samples.stamps_ns[0],
                              filter_mode, RATE, alignment)
    times = []
    for i in range(0, len(conditioned.stamps_ns), chunk):
        piece = ImuSamples(*(a[i:i + chunk] for a in conditioned))
        start = time.perf_counter()
        stream.push(piece)
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def main() -> int:
    params, _ = load_params(default_config_path())
    scenario = DollyScenario(rate_hz=RATE, duration_s=6.0)
    sim = simulate_dolly(scenario)
    delays = causal_delays(params, RATE)
    print(f'causal benchmark: simulated dolly rollover, {sim.t.size} samples at '
          f'{RATE / 1e3:g} kHz, {default_config_path().name}')
    import scipy.signal
    for name, cfc in (('accel', params.accel_cfc), ('gyro', params.gyro_cfc)):
        section = cfc_coefficients(cfc, RATE)
        _, gd = scipy.signal.group_delay((section.b, section.a), w=[0.0, 10.0, 50.0], fs=RATE)
        print(f'  {name} CFC {cfc:g}: DC group delay {dc_group_delay_samples(section):.6f} '
              f'samples (scipy {gd[0]:.6f}; {gd[1]:.3f} at 10 Hz, {gd[2]:.3f} at 50 Hz) = '
              f'{dc_group_delay_samples(section) / RATE * 1e3:.4f} ms')
    print(f'  Delta = tau_a - tau_g = {delays.gravity_s * 1e3:.4f} ms '
          f'({delays.gravity_s * RATE:.3f} samples)')
    head = (f"{'case':<44}{'pos 3 s':>10}{'pos 6 s':>10}{'att 3 s':>10}{'att 6 s':>10}"
            f"{'vel 6 s':>9}{'x zp pos':>10}{'x zp att':>10}")
    summary = {}
    for lever in (False, True):
        for noise in ('none', 'realistic'):
            rows, samples, case_params = cases(sim, scenario, params, noise, lever)
            title = f'{"clean" if noise == "none" else "realistic (seed 0)"}'
            if lever:
                title += f', IMU at {LEVER_ARM} m from the CG'
            print(f'\n{title}: max error (m, deg, m/s)')
            print(head)
            zp = rows[0][1]
            for name, (p3, p6, a3, a6, v6) in rows:
                print(f'{name:<44}{p3:10.2e}{p6:10.2e}{a3:10.2e}{a6:10.2e}{v6:9.1e}'
                      f'{p3 / zp[0]:9.2f}x{a3 / zp[2]:9.2f}x')
            summary[(lever, noise)] = dict(rows)
            if not lever and noise == 'realistic':
                cost_samples, cost_params = samples, case_params
    conditioner = Conditioner(params, RATE, 'zero_phase')
    lag_ms = conditioner.lag_samples / RATE * 1e3
    print(f'\noutput latency (sample in -> its result out; the one-sample hold of the angular '
          f'acceleration in every mode = {1e3 / RATE:.1f} ms):')
    print(f'  zero-phase: look-ahead {conditioner.lag_samples} samples = {lag_ms:.1f} ms; '
          f'results exact at their stamps')
    print(f'  causal none / gravity: 0 added; results describe t - {delays.gyro_s * 1e3:.4f} ms '
          f'(attitude) and t - {delays.accel_s * 1e3:.4f} ms (velocity, displacement)')
    print('  causal predict: 0 added (history and prediction use past samples only); results '
          'describe their stamps; accelerations stay t - tau_a, rates t - tau_g')
    for mode in ('none', 'predict'):
        cost = chunk_cost(cost_samples, cost_params, 'causal', mode)
        print(f'  KinematicsStream.push, causal {mode}: {cost * 1e3:.2f} ms per 1000 samples')
    real = summary[(False, 'realistic')]
    p3, _, a3, _, _ = real['aligned, predicted (predict)']
    zp3, _, zpa3, _, _ = real['zero-phase']
    n3, _, na3, _, _ = real['causal as it was (none)']
    print(f'\ntarget (realistic, 3 s): causal predict {p3:.4f} m, {a3:.4f} deg '
          f'(<= 0.08 m, <= 0.05 deg; {p3 / zp3:.2f}x and {a3 / zpa3:.2f}x zero-phase, '
          f'<= 2x); as it was {n3:.4f} m, {na3:.4f} deg ({n3 / zp3:.0f}x zero-phase '
          f'{zp3:.4f} m)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
