"""Shared by bench/stream.py and bench/load.py: run `run`'s graph, measure every process.

`run_graph_measured` starts the processes `graph/runner.graph_commands` gives (the same
as `rollover-kinematics run`), reaps each one itself with os.wait4 so that its own CPU
(user + sys, every thread) is exact, samples RSS and its peak (VmRSS, VmHWM of
/proc/<pid>/status; ru_maxrss is no use: Linux carries the forking parent's RSS over into
the child's) while it runs (flat in stream length?), and checks the bag: every topic's count against
the samples sent (zero loss) and the odometry against `reconstruct`'s (equal within
1e-6 m / 1e-6 rad). `reconstruct_measured` runs the batch command as a subprocess the
same way, so the figures of both come from one run. Figures, never assertions.
"""
from __future__ import annotations

import ast
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

PARAMS = REPO / 'config' / 'j2114_dolly.yaml'
RSS_PERIOD_S = 0.1


def load_text() -> str:
    """The load averages (1, 5, 15 min) as text."""
    return ' '.join(f'{x:.1f}' for x in os.getloadavg())


def make_bag(path: Path, seconds: float, rate_hz: float = 10000.0) -> Path:
    """The simulated dolly bag (`simulate`), made once."""
    from rollover_kinematics.commands.simulate import simulate_bag
    if not (path / 'metadata.yaml').exists():
        t = time.monotonic()
        simulate_bag(path, rate_hz, seconds, 'none', 0)
        print(f'   simulated {seconds:g} s at {rate_hz:g} Hz in {time.monotonic() - t:.1f} s '
              f'-> {path}', flush=True)
    return path


def rss_kb(pid: int) -> tuple[int, int] | None:
    """(VmRSS, VmHWM) of a process in kB, None once it is gone."""
    found = {}
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            key, _, value = line.partition(':')
            if key in ('VmRSS', 'VmHWM'):
                found[key] = int(value.split()[0])
    except (OSError, ValueError, IndexError):
        return None
    return (found['VmRSS'], found['VmHWM']) if len(found) == 2 else None


def reap(procs: dict[str, subprocess.Popen], usage: dict[str, dict]) -> None:
    """Reap the processes that have exited, keeping their rusage (os.wait4)."""
    for name, proc in procs.items():
        if proc.returncode is not None:
            continue
        try:
            pid, status, ru = os.wait4(proc.pid, os.WNOHANG)
        except ChildProcessError:
            continue
        if pid == 0:
            continue
        proc.returncode = os.waitstatus_to_exitcode(status)
        usage[name] = {'cpu_s': ru.ru_utime + ru.ru_stime, 'user_s': ru.ru_utime,
                       'sys_s': ru.ru_stime, 'exit': proc.returncode,
                       'end_t_s': time.monotonic()}


def run_graph_measured(bag: Path, out: Path, layout: str, *, rate: float = 0.0,
                       filter_mode: str | None = None, publish_rate: float = 0.0,
                       timeout_s: float = 1200.0, env: dict[str, str] | None = None,
                       log_dir: Path | None = None,
                       extra_nodes: dict[str, list[str]] | None = None,
                       on_poll=None, extra: dict[str, list[str]] | None = None) -> dict:
    """One graph run (as `run` builds it); per-process CPU and RSS, wall, errors.

    `extra_nodes`: more processes {node name: argv}, waited for like the graph's own
    (and by the player before it plays); `extra`: more arguments per node process.
    `on_poll(procs)`: called while it runs.
    """
    from rollover_kinematics.graph.runner import Graph, child_env, graph_commands
    commands = graph_commands(bag, out, PARAMS, rate, filter_mode, publish_rate, layout,
                              overwrite=True, extra=extra)
    if extra_nodes:      # started before the player (single: the pipeline, which plays
        # the bag), which waits for their progress too
        name = 'bag_player' if 'bag_player' in commands else 'imu_pipeline'
        player = commands.pop(name)
        commands.update(extra_nodes)
        at = next(i for i, arg in enumerate(player) if arg.startswith('wait_for_nodes:='))
        names = ast.literal_eval(player[at].partition(':=')[2]) + list(extra_nodes)
        player[at] = 'wait_for_nodes:=[' + ', '.join(f"'{n}'" for n in names) + ']'
        commands[name] = player
    graph = Graph(commands, env or child_env(), echo=False, log_dir=log_dir,
                  require_end=True)
    usage: dict[str, dict] = {}
    rss: dict[str, list[tuple[float, int, int]]] = {name: [] for name in commands}
    t0 = time.monotonic()
    graph.start()
    last = [0.0]

    def poll() -> None:
        if on_poll is not None:
            on_poll(graph.procs)
        reap(graph.procs, usage)
        now = time.monotonic()
        if now - last[0] >= RSS_PERIOD_S:
            last[0] = now
            for name, proc in graph.procs.items():
                if proc.returncode is None:
                    kb = rss_kb(proc.pid)
                    if kb is not None:
                        rss[name].append((now - t0, *kb))
    error = None
    try:
        # reap here (Graph.wait's Popen.poll would reap without the rusage), then let
        # Graph.wait judge the exit codes
        deadline = t0 + timeout_s
        while time.monotonic() < deadline:
            poll()
            codes = [p.returncode for p in graph.procs.values()]
            if all(c is not None for c in codes) or any(c for c in codes):
                break
            time.sleep(0.02)
        graph.wait(max(1.0, deadline - time.monotonic()), poll=poll)
    except Exception as exc:  # noqa: BLE001 - a figure, not a failure of the bench
        error = str(exc)
    finally:
        graph.stop()
        reap(graph.procs, usage)
    wall = time.monotonic() - t0
    for name, v in usage.items():
        v['rss_mb'] = [(round(t, 1), kb / 1024) for t, kb, _ in rss[name]]
        v['peak_rss_mb'] = max((hwm for _, _, hwm in rss[name]), default=0) / 1024
        v['wall_s'] = v.pop('end_t_s') - t0
    return {'layout': layout, 'rate': rate, 'wall_s': wall, 'error': error,
            'procs': usage, 'logs': log_dir}


def reconstruct_measured(bag: Path, out: Path) -> dict:
    """The batch `reconstruct` command on `bag` (a subprocess): wall, CPU, peak RSS."""
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, '-m', 'rollover_kinematics', 'reconstruct',
                             str(bag), '-o', str(out), '--params', str(PARAMS), '--quiet',
                             '--force'], cwd=REPO, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    hwm = 0
    while True:
        pid, status, ru = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            break
        kb = rss_kb(proc.pid)
        hwm = max(hwm, kb[1] if kb else 0)
        time.sleep(0.02)
    proc.returncode = os.waitstatus_to_exitcode(status)
    return {'wall_s': time.monotonic() - t0, 'cpu_s': ru.ru_utime + ru.ru_stime,
            'peak_rss_mb': hwm / 1024, 'exit': proc.returncode}


def check_output(out: Path, ref: Path | None, samples: int) -> dict:
    """Counts per topic against `samples` (zero loss), odometry against `ref`."""
    from rollover_kinematics.core import quaternion as quat
    from rollover_kinematics.io import cdr, outputs, visual
    from rollover_kinematics.io.bag import list_topics, read_topic_raw
    try:
        counts = {t: c for t, (_, c) in list_topics(out).items()}
    except Exception as exc:  # noqa: BLE001
        return {'counts': {}, 'loss': f'no bag: {exc}'}
    # recorded once per stream, not per sample (the viewer topics: io/recording.py)
    once = {visual.TF_STATIC_TOPIC, visual.VEHICLE_TOPIC}
    lost_once = {t: 1 - counts[t] for t in once if t in counts and counts[t] != 1}
    full = {t: c for t, c in counts.items() if t not in once | {outputs.DATA_QUALITY_TOPIC}}
    lost = {t: samples - c for t, c in full.items() if c != samples}
    lost.update(lost_once)
    result = {'counts': counts, 'loss': 'zero loss' if full and not lost else f'LOSS {lost}'}
    if ref is not None and not lost:
        a = cdr.decode_odometry(read_topic_raw(ref, outputs.ODOMETRY_TOPIC)[1])
        b = cdr.decode_odometry(read_topic_raw(out, outputs.ODOMETRY_TOPIC)[1])
        order = np.argsort(b.stamps_ns, kind='stable')
        if np.array_equal(a.stamps_ns, b.stamps_ns[order]):
            result['max_position_m'] = float(np.abs(b.position[order] - a.position).max())
            result['max_angle_rad'] = float(quat.angle_between(
                outputs.wxyz(b.orientation[order]), outputs.wxyz(a.orientation)).max())
        else:
            result['max_position_m'] = result['max_angle_rad'] = float('nan')
    return result


def per_sample(result: dict, samples: int) -> dict:
    """Whole-graph CPU-s and us per sample, samples/s over the wall time."""
    cpu = sum(v['cpu_s'] for v in result['procs'].values())
    return {'graph_cpu_s': cpu, 'us_per_sample': cpu / samples * 1e6,
            'samples_per_s': samples / result['wall_s']}


def proc_text(result: dict) -> str:
    return ', '.join(f'{name} {v["cpu_s"]:.2f} s ({v["peak_rss_mb"]:.0f} MB)'
                     for name, v in result['procs'].items())


def finish(results, json_path: Path | None, work: Path, keep: bool) -> int:
    """Write the results as JSON (if asked), remove the work directory unless kept."""
    import json
    import shutil
    if json_path:
        json_path.write_text(json.dumps(results, indent=1, default=str))
    if not keep:
        shutil.rmtree(work, ignore_errors=True)
    return 0


def median(values):
    values = [v for v in values if v == v]
    return float(np.median(values)) if values else float('nan')
