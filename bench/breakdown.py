#!/usr/bin/env python3
"""Where the graph's CPU goes, per sample: full-rate replay (`run --rate 0`) of the 6 s,
10 kHz simulated dolly (60 001 samples) in each layout, every process instrumented.

Per process: its CPU-s (os.wait4), split into start-up (process start to its first
sample: imports, rclpy, discovery, waiting), streaming (first sample to the end of the
stream) and teardown; the streaming part split further by main-thread CPU timers around
the node's batch-level functions (bench/instr/sitecustomize.py: take, decode, core,
encode, record, publish, flow control, ...), the rest of it being the executor, timers,
the DDS threads and GC; and the whole run per thread (/proc/<pid>/task: the main thread,
Fast DDS's event and receive threads, ...). In us per sample. Figures, no assertions;
the load is printed with them. Instrumented runs cost some 1-3 % more than plain ones.

    python bench/breakdown.py [--seconds 6] [--layouts composed,separate] [--repeat 1]
                              [--rate 1.0 --filter-mode causal --publish-rate 1000]
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import graphrun

HERE = Path(__file__).resolve().parent
THREAD_PERIOD_S = 0.05


def thread_times(pid: int) -> dict[int, tuple[str, float]]:
    """{tid: (name, CPU-s)} of a process's threads."""
    out = {}
    tick = os.sysconf('SC_CLK_TCK')
    try:
        tids = os.listdir(f'/proc/{pid}/task')
    except OSError:
        return out
    for tid in tids:
        try:
            stat = Path(f'/proc/{pid}/task/{tid}/stat').read_text()
        except OSError:
            continue
        name = stat[stat.index('(') + 1:stat.rindex(')')]
        fields = stat[stat.rindex(')') + 2:].split()
        out[int(tid)] = (name, (int(fields[11]) + int(fields[12])) / tick)
    return out


def thread_group(pid: int, tid: int, name: str) -> str:
    if tid == pid:
        return 'main thread'
    if name.startswith('dds.'):
        return f'Fast DDS {name.split(".")[1]}'   # ev (events), shm/udp (receive), asyn
    return f'thread {name}'           # python: OpenBLAS workers (numpy's BLAS)


class ThreadWatch:
    """Polls every process's threads; keeps the last CPU-s seen per thread."""

    def __init__(self) -> None:
        self.last: dict[str, dict[int, tuple[str, float]]] = {}
        self.t = 0.0

    def __call__(self, procs) -> None:
        now = time.monotonic()
        if now - self.t < THREAD_PERIOD_S:
            return
        self.t = now
        for name, proc in procs.items():
            if proc.returncode is None:
                seen = thread_times(proc.pid)
                if seen:
                    self.last.setdefault(name, {}).update(seen)

    def groups(self, name: str, pid: int) -> dict[str, float]:
        out: dict[str, float] = {}
        for tid, (thread, cpu) in self.last.get(name, {}).items():
            key = thread_group(pid, tid, thread)
            out[key] = out.get(key, 0.0) + cpu
        return out


def instrumented_run(bag: Path, work: Path, layout: str, samples: int, k: int,
                     extra_env: dict[str, str] | None = None, **graph) -> dict:
    from rollover_kinematics.graph.runner import child_env
    stats = work / f'instr_{layout}_{k}'
    shutil.rmtree(stats, ignore_errors=True)
    stats.mkdir(parents=True)
    env = child_env()
    env['PYTHONPATH'] = os.pathsep.join([str(HERE / 'instr'), env['PYTHONPATH']])
    env['RK_BREAKDOWN_DIR'] = str(stats)
    env.update(extra_env or {})
    watch = ThreadWatch()
    out = work / f'out_{layout}_{k}'
    pids: dict[str, int] = {}

    def poll(procs) -> None:
        pids.update({n: p.pid for n, p in procs.items()})
        watch(procs)
    r = graphrun.run_graph_measured(bag, out, layout, env=env, on_poll=poll, **graph)
    r['load'] = graphrun.load_text()
    r.update(graphrun.check_output(out, None, samples))
    shutil.rmtree(out, ignore_errors=True)
    for name, usage in r['procs'].items():
        found = list(stats.glob(f'*.{pids.get(name)}.json'))
        usage['instr'] = json.loads(found[0].read_text()) if found else {}
        usage['threads'] = watch.groups(name, pids.get(name, -1))
    return r


def print_run(r: dict, samples: int) -> None:
    us = 1e6 / samples
    total = sum(v['cpu_s'] for v in r['procs'].values())
    print(f'\n== {r["layout"]}: {samples} samples, wall {r["wall_s"]:.2f} s, graph '
          f'{total:.2f} CPU-s = {total * us:.1f} us/sample, {r["loss"]}; load {r["load"]}')
    for name, v in r['procs'].items():
        instr = v.get('instr') or {}
        marks = instr.get('marks', {})
        cpu = v['cpu_s']
        first, end = marks.get('first', 0.0), marks.get('end', cpu)
        streaming = max(0.0, end - first)
        print(f'   {name}: {cpu:.2f} CPU-s = {cpu * us:.1f} us/sample')
        print(f'      start-up (to its first sample)           {first * us:7.1f}')
        stats = instr.get('stats', {})
        inner = 0.0
        for category, s in sorted(stats.items(), key=lambda kv: -kv[1]['cpu_s']):
            if category.startswith('node ticks'):
                continue
            inner += s['cpu_s']
            print(f'      {category:42s} {s["cpu_s"] * us:7.1f}   ({s["calls"]} calls)')
        print(f'      {"rest of streaming (executor, DDS threads, GC)":42s} '
              f'{max(0.0, streaming - inner) * us:7.1f}')
        print(f'      teardown (after the end of the stream)   '
              f'{max(0.0, cpu - max(end, first)) * us:7.1f}')
        threads = v.get('threads') or {}
        if threads:
            print('      whole run by thread: ' + ', '.join(
                f'{k} {t * us:.1f}' for k, t in sorted(threads.items(), key=lambda kv: -kv[1])))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=6.0)
    parser.add_argument('--layouts', default='composed,separate')
    parser.add_argument('--repeat', type=int, default=1)
    parser.add_argument('--rate', type=float, default=0.0, help='player rate (1.0: live)')
    parser.add_argument('--filter-mode', choices=('zero_phase', 'causal'))
    parser.add_argument('--publish-rate', type=float, default=0.0, metavar='HZ')
    parser.add_argument('--env', action='append', default=[], metavar='NAME=VALUE',
                        help='an environment variable for the graph processes (A/B tests)')
    parser.add_argument('--keep', type=Path)
    parser.add_argument('--json', type=Path)
    args = parser.parse_args()
    work = args.keep or Path(tempfile.mkdtemp(prefix='rk_bench_breakdown_'))
    work.mkdir(parents=True, exist_ok=True)
    bag = graphrun.make_bag(work / f'bag_{args.seconds:g}s', args.seconds)
    samples = int(round(args.seconds * 10000)) + 1
    print(f'CPU breakdown, {os.cpu_count()} cores, load {graphrun.load_text()}, in us per '
          f'sample (1 CPU-s = {1e6 / samples:.1f} us/sample)', flush=True)
    results = []
    for k in range(args.repeat):
        for layout in args.layouts.split(','):
            r = instrumented_run(bag, work, layout, samples, k,
                                 dict(item.split('=', 1) for item in args.env),
                                 rate=args.rate, filter_mode=args.filter_mode,
                                 publish_rate=args.publish_rate)
            print_run(r, samples)
            sys.stdout.flush()
            results.append(r)
    return graphrun.finish(results, args.json, work, bool(args.keep))


if __name__ == '__main__':
    sys.exit(main())
