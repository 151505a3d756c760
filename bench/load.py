#!/usr/bin/env python3
"""Load benchmark: how the graph's cost grows with stream length and sample rate.

Full-rate replays (rate 0, every sample on every output topic, recorded, as `run`) of
simulated dolly bags: 6 s at 10 kHz (the reference), 60 s at 10 kHz (600 001 samples;
the dolly's motion is over after a few seconds, the rest is at rest) and 20 s at 20 kHz
(400 001 samples), in each layout (`--layouts`). For each: wall, samples/s over the wall
time and while playing (the player's first publish to its end of stream), whole-graph
CPU-s and us per sample, and per process its CPU-s, peak RSS (VmHWM) and RSS once it
plays (t = 3 s) and at its end: if memory does not grow with the stream's length, the
6 s and 60 s figures are the same. Also: zero loss (every topic's count against the
samples sent) and the odometry against `reconstruct` of the same bag (`--compare`; the
batch command holds the whole record: 1.2 GB for 60 s). Figures, no assertions; the load
is printed with them; loopback-only Fast DDS profile, private ROS_DOMAIN_ID; child
processes are stopped (SIGINT, SIGTERM, SIGKILL). bench/graphrun.py measures.

    python bench/load.py [--cases 6@10000,60@10000,20@20000] [--layouts composed,separate]
                         [--compare] [--keep DIR] [--json out.json]
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import sys
import tempfile
from pathlib import Path

import graphrun

START_T_S = 3.0        # "start" RSS: the first sample after this (the stream is playing)


def rss_start_end(proc: dict) -> tuple[float, float]:
    rows = proc.get('rss_mb') or [(0.0, float('nan'))]
    start = next((mb for t, mb in rows if t >= START_T_S), rows[0][1])
    return start, rows[-1][1]


def run_case(work: Path, seconds: float, rate_hz: float, layout: str, compare: bool) -> dict:
    bag = graphrun.make_bag(work / f'bag_{seconds:g}s_{rate_hz:g}Hz', seconds, rate_hz)
    samples = int(round(seconds * rate_hz)) + 1
    ref = work / f'ref_{seconds:g}s_{rate_hz:g}Hz'
    if compare and not (ref / 'metadata.yaml').exists():
        rc = graphrun.reconstruct_measured(bag, ref)
        print(f'   reconstruct {seconds:g} s at {rate_hz:g} Hz: wall {rc["wall_s"]:.1f} s, '
              f'cpu {rc["cpu_s"]:.1f} s, peak {rc["peak_rss_mb"]:.0f} MB', flush=True)
    out = work / f'out_{seconds:g}s_{rate_hz:g}Hz_{layout}'
    logs = work / f'logs_{seconds:g}s_{rate_hz:g}Hz_{layout}'
    logs.mkdir(parents=True, exist_ok=True)
    r = graphrun.run_graph_measured(bag, out, layout, log_dir=logs,
                                    timeout_s=max(600.0, samples / 500))
    r.update({'seconds': seconds, 'rate_hz': rate_hz, 'samples': samples,
              'load': graphrun.load_text()})
    r.update(graphrun.check_output(out, ref if compare else None, samples))
    r.update(graphrun.per_sample(r, samples))
    player = logs / 'bag_player.log'
    found = re.findall(r'in ([0-9.]+) s \((\d+) samples/s\)',
                       player.read_text() if player.exists() else '')
    if found:
        r['play_s'], r['play_samples_per_s'] = float(found[-1][0]), int(found[-1][1])
    shutil.rmtree(out, ignore_errors=True)
    return r


def print_case(r: dict) -> None:
    title = f'{r["seconds"]:g} s at {r["rate_hz"] / 1000:g} kHz, {r["layout"]}'
    if r.get('error'):
        print(f'\n== {title}: error: {r["error"]}')
        return
    print(f'\n== {title}: {r["samples"]} samples, wall {r["wall_s"]:.1f} s, '
          f'{r["samples_per_s"]:.0f} samples/s (playing {r.get("play_samples_per_s", 0)}/s), '
          f'graph cpu {r["graph_cpu_s"]:.1f} s = {r["us_per_sample"]:.1f} us/sample; '
          f'{r["loss"]}' + (f', max |dp| {r["max_position_m"]:.1e} m, max angle '
                            f'{r["max_angle_rad"]:.1e} rad' if 'max_position_m' in r else '')
          + f'; load {r["load"]}')
    print(f'   {"process":22s} {"CPU-s":>7s} {"us/sample":>10s} {"peak MB":>8s} '
          f'{"RSS@3s MB":>10s} {"RSS end MB":>11s}')
    for name, v in r['procs'].items():
        start, end = rss_start_end(v)
        print(f'   {name:22s} {v["cpu_s"]:7.2f} {v["cpu_s"] / r["samples"] * 1e6:10.1f} '
              f'{v["peak_rss_mb"]:8.0f} {start:10.0f} {end:11.0f}')


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--cases', default='6@10000,60@10000,20@20000',
                        help='SECONDS@RATE_HZ,... (default %(default)s)')
    parser.add_argument('--layouts', default='composed,separate')
    parser.add_argument('--compare', action='store_true',
                        help='also check the odometry against reconstruct (1.2 GB at 60 s)')
    parser.add_argument('--keep', type=Path, help='work directory (kept)')
    parser.add_argument('--json', type=Path)
    args = parser.parse_args()
    work = args.keep or Path(tempfile.mkdtemp(prefix='rk_bench_load_'))
    work.mkdir(parents=True, exist_ok=True)
    print(f'load benchmark, {os.cpu_count()} cores, load {graphrun.load_text()}, '
          f'work dir {work}', flush=True)
    results = []
    for case in args.cases.split(','):
        seconds, _, rate = case.partition('@')
        for layout in args.layouts.split(','):
            r = run_case(work, float(seconds), float(rate or 10000), layout, args.compare)
            print_case(r)
            sys.stdout.flush()
            results.append(r)
    print('\n== per sample and per process, by case (flat in stream length?)')
    for r in results:
        if r.get('error'):
            continue
        peaks = ', '.join(f'{n} {v["peak_rss_mb"]:.0f}' for n, v in r['procs'].items())
        print(f'   {r["seconds"]:4g} s {r["rate_hz"] / 1000:4g} kHz {r["layout"]:9s} '
              f'{r["samples_per_s"]:7.0f} samples/s {r["us_per_sample"]:6.1f} us/sample, '
              f'peak MB: {peaks}')
    return graphrun.finish(results, args.json, work, bool(args.keep))


if __name__ == '__main__':
    sys.exit(main())
