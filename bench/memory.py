"""Peak memory and CPU of the batch commands against the record length (issue 10).

Simulates the J2114 dolly at RATE Hz for each DURATION (s), then runs `reconstruct`,
`export --format csv` and `report --truth` on it, each as its own process under
`/usr/bin/time -v`: peak RSS (stable under load, unlike wall time) and CPU s (user + sys).
Bytes per sample are the slope of a least-squares line through (samples, peak RSS); the
intercept is the fixed cost (the interpreter with numpy, scipy, rosbags and, for the
report, matplotlib). The figures feed commands/resources.py.

    python bench/memory.py [--durations 6 30 60 120] [--rate 10000]
                           [--commands reconstruct export report] [--params dolly|full]
                           [--memory-limit MB] [--work DIR] [--json FILE]

--memory-limit MB: run each measured command in a memory cgroup of its own limited to MB
(page cache included; cgroup v1 or v2, as root): a command that does not fit is killed
and reported as failed; the cgroup's own peak (`cgroup peak`) is printed beside the RSS.

--params dolly: config/j2114_dolly.yaml as shipped. full (default): the same with
end_condition rest, a lever arm (imu_position_base), a body point and the validation
accelerometer (simulated on /imu/validation): every pass and every output topic.
Run from the repository root with the project's interpreter; nothing is asserted.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DOLLY = REPO / 'config' / 'j2114_dolly.yaml'
VALIDATION_AT = (-0.4, 0.3, 0.2)          # m, base_link: the second accelerometer
FULL_EXTRA = f"""---
/**:
  ros__parameters:
    end_condition: rest
    imu_position_base: [0.1, -0.05, 0.02]
    point_names: [head]
    point_positions_base: [-0.3, 0.35, 0.45]
    validation_accel_topic: /imu/validation
    validation_accel_position_base: [{', '.join(repr(v) for v in VALIDATION_AT)}]
"""


def command(*args: str) -> list[str]:
    """The package's command line with this interpreter, the repository first on sys.path."""
    return [sys.executable, '-m', 'rollover_kinematics.commands.main', *args]


def memory_cgroup(limit_mb: float) -> tuple[Path, str]:
    """A new memory cgroup limited to `limit_mb` (v1 where mounted, else v2): its directory
    and the name of its peak-usage file."""
    v1, v2 = Path('/sys/fs/cgroup/memory'), Path('/sys/fs/cgroup')
    limit = str(int(limit_mb * 1e6))
    if (v1 / 'memory.limit_in_bytes').exists():
        group = v1 / f'rk-bench-{os.getpid()}'
        group.mkdir(exist_ok=True)
        (group / 'memory.limit_in_bytes').write_text(limit)
        return group, 'memory.max_usage_in_bytes'
    if (v2 / 'cgroup.controllers').exists():
        group = v2 / f'rk-bench-{os.getpid()}'
        group.mkdir(exist_ok=True)
        (group / 'memory.max').write_text(limit)
        (group / 'memory.swap.max').write_text('0')
        return group, 'memory.peak'
    raise SystemExit('--memory-limit: no memory cgroup to create here (cgroup v1 or v2, root)')


def measured(argv: list[str], limit_mb: float | None = None) -> dict[str, float]:
    """Run `argv` under /usr/bin/time -v (in a memory cgroup limited to `limit_mb` if
    given): peak RSS (bytes), CPU and wall s (and the cgroup's peak)."""
    group = None
    if limit_mb is not None:
        group, peak_file = memory_cgroup(limit_mb)
        argv = ['sh', '-c', f'echo $$ > {group}/cgroup.procs && exec "$@"', 'sh', *argv]
    try:
        done = subprocess.run(['/usr/bin/time', '-v', *argv], cwd=REPO, capture_output=True,
                              text=True)
        cgroup_peak = float((group / peak_file).read_text()) if group is not None else 0.0
    finally:
        if group is not None:
            group.rmdir()
    if done.returncode != 0:
        within = f' within --memory-limit {limit_mb:g} MB' if limit_mb is not None else ''
        raise SystemExit(f'failed ({done.returncode}){within}: {" ".join(argv)}\n'
                         f'{done.stderr[-3000:]}')

    def field(label: str) -> str:
        match = re.search(rf'^\s*{re.escape(label)}: (.+)$', done.stderr, re.MULTILINE)
        if match is None:
            raise SystemExit(f'/usr/bin/time -v gave no {label!r}')
        return match.group(1).strip()
    wall = field('Elapsed (wall clock) time (h:mm:ss or m:ss)').split(':')
    return {'rss_bytes': int(field('Maximum resident set size (kbytes)')) * 1024,
            'cpu_s': float(field('User time (seconds)')) + float(field('System time (seconds)')),
            'wall_s': sum(float(v) * 60 ** i for i, v in enumerate(reversed(wall))),
            'cgroup_peak_bytes': cgroup_peak}


def slope(samples: list[int], values: list[float]) -> tuple[float, float]:
    """(slope, intercept) of the least-squares line."""
    if len(samples) < 2:
        return float('nan'), float('nan')
    fit = np.polyfit(np.asarray(samples, float), np.asarray(values, float), 1)
    return float(fit[0]), float(fit[1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--durations', type=float, nargs='+', default=[6.0, 30.0, 60.0, 120.0])
    parser.add_argument('--rate', type=float, default=10_000.0)
    parser.add_argument('--commands', nargs='+', default=['reconstruct', 'export', 'report'],
                        choices=('reconstruct', 'export', 'report'))
    parser.add_argument('--params', choices=('dolly', 'full'), default='full')
    parser.add_argument('--memory-limit', type=float, metavar='MB',
                        help='run each command in a memory cgroup limited to MB')
    parser.add_argument('--work', type=Path, help='keep the bags here (default: a temporary '
                                                   'directory, removed)')
    parser.add_argument('--json', type=Path, help='also write the figures here')
    args = parser.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix='rk-memory-'))
    work.mkdir(parents=True, exist_ok=True)
    params = work / f'params-{args.params}.yaml'
    params.write_text(DOLLY.read_text() + (FULL_EXTRA if args.params == 'full' else ''))
    rows: dict[str, list[dict[str, float]]] = {name: [] for name in args.commands}
    try:
        for duration in args.durations:
            tag = f'{duration:g}s'
            sim, rec = work / f'sim-{tag}', work / f'rec-{tag}-{args.params}'
            samples = int(round(duration * args.rate)) + 1
            if not sim.exists():
                extra = ['--validation-accel=' + ','.join(map(str, VALIDATION_AT))]
                subprocess.run(command('simulate', '-o', str(sim), '--rate', f'{args.rate:g}',
                                       '--duration', f'{duration:g}', '--noise', 'realistic',
                                       *extra), cwd=REPO, check=True, stdout=subprocess.DEVNULL)
            runs = {
                'reconstruct': command('reconstruct', str(sim), '-o', str(rec), '--params',
                                       str(params), '--quiet', '--force'),
                'export': command('export', str(rec), '--format', 'csv', '-o',
                                  str(work / f'{tag}.csv'), '--force'),
                'report': command('report', str(rec), '-o', str(work / f'report-{tag}'),
                                  '--truth', str(sim), '--force'),
            }
            for name in ('reconstruct', 'export', 'report'):
                if name not in args.commands:
                    if name == 'reconstruct' and not rec.exists():
                        subprocess.run(runs[name], cwd=REPO, check=True,
                                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                    continue
                figures = measured(runs[name], args.memory_limit) | {'samples': samples,
                                                                     'duration_s': duration}
                rows[name].append(figures)
                print(f'{name:<11} {duration:6g} s {samples:9,d} samples: peak RSS '
                      f'{figures["rss_bytes"] / 1e6:8.1f} MB, CPU {figures["cpu_s"]:7.2f} s, '
                      f'wall {figures["wall_s"]:7.2f} s' + (
                          f', cgroup peak {figures["cgroup_peak_bytes"] / 1e6:.1f} MB of '
                          f'{args.memory_limit:g}' if args.memory_limit else ''), flush=True)
        print(f'\n{"command":<11} {"B/sample":>9} {"fixed MB":>9} {"CPU us/sample":>14}'
              f' {"CPU fixed s":>12}   ({args.params} parameters, {args.rate:g} Hz)')
        for name, found in rows.items():
            n = [r['samples'] for r in found]
            per, fixed = slope(n, [r['rss_bytes'] for r in found])
            cpu, cpu_fixed = slope(n, [r['cpu_s'] for r in found])
            print(f'{name:<11} {per:9.0f} {fixed / 1e6:9.1f} {cpu * 1e6:14.2f} {cpu_fixed:12.2f}')
        if args.json:
            args.json.write_text(json.dumps({'params': args.params, 'rate_hz': args.rate,
                                             'runs': rows}, indent=1))
    finally:
        if args.work is None:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
