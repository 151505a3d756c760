"""Offline benchmark (issue: core >= 100x a per-sample RK4 loop, ahead of ahrs, command <= 2 s).

On the simulated dolly rollover (no noise, 10 kHz, 6 s = 60 001 samples) it times, in
one process on the same data:
- the core alone (`reconstruct`: offsets, CFC filters, attitude, gravity, integration),
- its attitude step alone (`integrate_orientation`, rk4 and exp),
- the paper's algorithm as written: a straightforward per-sample Python RK4 loop (eq. 4-5)
  with a numpy quaternion per sample, and the same loop hand-tuned on plain floats,
- the `ahrs` package's AngularRate integrator (closed form, one sample per step),
and the whole `reconstruct` command as a subprocess. Each attitude method's error
against the truth is printed beside its time. Figures only: nothing is asserted.
"""
from __future__ import annotations

import math
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from rollover_kinematics.allocator import tune_allocator  # noqa: E402
from rollover_kinematics.commands.simulate import simulate_bag  # noqa: E402
from rollover_kinematics.core.constants import DEFAULT_STAMP_BASE_NS  # noqa: E402
from rollover_kinematics.core import quaternion as quat  # noqa: E402
from rollover_kinematics.core.attitude import integrate_orientation  # noqa: E402
from rollover_kinematics.core.params import ReconstructionParams  # noqa: E402
from rollover_kinematics.core.pipeline import ImuSamples  # noqa: E402
from rollover_kinematics.core.record import reconstruct  # noqa: E402
from rollover_kinematics.core.reference import rk4_loop  # noqa: E402
from rollover_kinematics.sim import simulate_dolly  # noqa: E402


def paper_rk4_loop(q0, t, omega):
    """Eq. (4)-(5) as written: one RK4 step per sample pair, plain Python floats."""
    def f(q, w):
        q0_, q1, q2, q3 = q
        wx, wy, wz = w
        return (0.5 * (-q1 * wx - q2 * wy - q3 * wz), 0.5 * (q0_ * wx + q2 * wz - q3 * wy),
                0.5 * (q0_ * wy + q3 * wx - q1 * wz), 0.5 * (q0_ * wz + q1 * wy - q2 * wx))
    q = tuple(float(v) for v in q0)
    rates = omega.tolist()
    times = t.tolist()
    out = [q]
    for k in range(len(times) - 1):
        h = times[k + 1] - times[k]
        w1, w2 = rates[k], rates[k + 1]
        wm = ((w1[0] + w2[0]) / 2, (w1[1] + w2[1]) / 2, (w1[2] + w2[2]) / 2)
        k1 = f(q, w1)
        k2 = f(tuple(a + h / 2 * b for a, b in zip(q, k1)), wm)
        k3 = f(tuple(a + h / 2 * b for a, b in zip(q, k2)), wm)
        k4 = f(tuple(a + h * b for a, b in zip(q, k3)), w2)
        q = tuple(a + h / 6 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(q, k1, k2, k3, k4))
        norm = math.sqrt(sum(v * v for v in q))
        q = tuple(v / norm for v in q)
        out.append(q)
    return np.array(out)


def ahrs_angular_rate(q0, rate_hz, omega):
    from ahrs.filters import AngularRate
    return np.asarray(AngularRate(gyr=omega, q0=q0, frequency=rate_hz).Q)


def best_of(fn, repeat):
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return min(times), result


def main() -> int:
    sim = simulate_dolly()
    n = sim.t.size
    stamps = DEFAULT_STAMP_BASE_NS + np.round(sim.t * 1e9).astype(np.int64)
    q0 = sim.q_world_base[0]
    error = lambda q: float(np.degrees(quat.angle_between(q, sim.q_world_base)).max())
    print(f'offline benchmark: simulated dolly rollover, {n} samples at 10 kHz, no noise')
    print(f"{'method':<44}{'time':>12}{'vs loop':>10}{'max att. err':>16}")

    params = ReconstructionParams(initial_orientation_rpy_deg=(23.0, 0.0, 0.0),
                                  initial_velocity_world=(0.0, -13.408, 0.0),
                                  bias_window_s=(0.0, 0.3))
    samples = ImuSamples(stamps, sim.gyro_body, sim.accel_body)
    # before the allocator is tuned (what a library caller gets by default)
    untuned_att_s, _ = best_of(lambda: integrate_orientation(q0, sim.t, sim.gyro_body), 5)
    untuned_core_s, _ = best_of(lambda: reconstruct(samples, params), 5)
    tuned = tune_allocator()

    numpy_loop_s, q_numpy_loop = best_of(
        lambda: rk4_loop(q0, sim.t, sim.gyro_body), 1)
    loop_s, q_loop = best_of(lambda: paper_rk4_loop(q0, sim.t, sim.gyro_body), 1)
    rows = [('Python RK4 loop, numpy per sample (baseline)', numpy_loop_s, error(q_numpy_loop)),
            ('Python RK4 loop, plain floats (hand-tuned)', loop_s, error(q_loop))]
    ahrs_s, q_ahrs = best_of(lambda: ahrs_angular_rate(q0, 10_000.0, sim.gyro_body), 1)
    rows.append(('ahrs AngularRate (closed form, per sample)', ahrs_s, error(q_ahrs)))
    for name in ('rk4', 'exp'):
        seconds, q = best_of(lambda name=name: integrate_orientation(q0, sim.t, sim.gyro_body,
                                                                     name),
                             10)
        rows.append((f'core attitude, {name}', seconds, error(q)))
    core_s, result = best_of(lambda: reconstruct(samples, params), 10)
    rows.append(('core alone (filters + attitude + nav)', core_s,
                 error(result.kinematics.q_world_base)))
    for name, seconds, err in rows:
        print(f'{name:<44}{seconds * 1e3:10.1f} ms{numpy_loop_s / seconds:9.0f}x{err:14.2e} deg')
    print(f'allocator tuned (allocator.py): {tuned}; untuned: core attitude rk4 '
          f'{untuned_att_s * 1e3:.1f} ms, core alone {untuned_core_s * 1e3:.1f} ms')

    work = Path(tempfile.mkdtemp(prefix='rk-bench-'))
    try:
        bag = work / 'sim'
        simulate_bag(bag, 10_000.0, 6.0, 'none', 0)
        command = [sys.executable, '-m', 'rollover_kinematics', 'reconstruct', str(bag), '-o',
                   str(work / 'out'), '--params', str(REPO / 'config' / 'j2114_dolly.yaml'),
                   '--quiet', '--force']
        walls = []
        for _ in range(3):
            start = time.perf_counter()
            subprocess.run(command, check=True, cwd=REPO)
            walls.append(time.perf_counter() - start)
        startup = []
        for _ in range(3):
            start = time.perf_counter()
            subprocess.run([sys.executable, '-c', 'import numpy'], check=True)
            startup.append(time.perf_counter() - start)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(f'whole reconstruct command (read 60k Imu, write 5 x 60k msgs): best {min(walls):.2f} s, '
          f'median {sorted(walls)[1]:.2f} s (target <= 2 s); python+numpy start-up alone '
          f'{min(startup):.2f} s')
    rk4_s, rk4_err = rows[3][1], rows[3][2]
    print(f'ratios: core rk4 attitude vs the baseline loop {numpy_loop_s / rk4_s:.0f}x '
          f'(target >= 100x), vs the hand-tuned loop {loop_s / rk4_s:.0f}x; core alone vs '
          f'the baseline loop {numpy_loop_s / core_s:.0f}x; core rk4 vs ahrs '
          f'{ahrs_s / rk4_s:.0f}x faster at error {rk4_err:.1e} vs {rows[2][2]:.1e} deg')
    return 0


if __name__ == '__main__':
    sys.exit(main())
