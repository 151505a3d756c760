"""`rollover-kinematics run`: the streaming graph on this machine, from a bag to a bag.

Starts bag_player, imu_conditioner, kinematics_integrator and bag_recorder (each its own
process; or conditioner + integrator composed in one, `--layout composed`) on a private
ROS_DOMAIN_ID with the loopback-only Fast DDS profile (ros_env.loopback_ros_env), waits
until the stream has ended and every node has exited, and exits 0. If a node dies, the
others are stopped (SIGINT, then SIGTERM, then SIGKILL) and run exits 1 naming the node.
The output bag appears only when complete (the recorder renames it into place).
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from pathlib import Path
from typing import Sequence

PACKAGE_PARENT = Path(__file__).resolve().parents[1]

NODE_MODULES = {
    'bag_player': 'rollover_kinematics.nodes.bag_player',
    'imu_conditioner': 'rollover_kinematics.nodes.imu_conditioner',
    'kinematics_integrator': 'rollover_kinematics.nodes.kinematics_integrator',
    'imu_pipeline': 'rollover_kinematics.nodes.composed',
    'bag_recorder': 'rollover_kinematics.nodes.bag_recorder',
}
LAYOUTS = ('separate', 'composed')
STOP_GRACE_S = 10.0


class RunError(Exception):
    """run failed: one line, exit status 1 (a node died) or 2 (bad arguments)."""

    def __init__(self, text: str, status: int = 1):
        super().__init__(text)
        self.status = status


def _p(name: str, value) -> list[str]:
    if isinstance(value, bool):
        value = 'true' if value else 'false'
    elif isinstance(value, (list, tuple)):
        value = '[' + ', '.join(f"'{v}'" for v in value) + ']'
    return ['-p', f'{name}:={value}']


def graph_commands(source: Path, out: Path, params: Path | None, rate: float,
                   filter_mode: str | None, publish_rate: float, layout: str,
                   imu_topic: str = '/imu/data_raw', overwrite: bool = False,
                   python: str | None = None,
                   extra: dict[str, list[str]] | None = None) -> dict[str, list[str]]:
    """{node process name: argv} of the graph (player last)."""
    if layout not in LAYOUTS:
        raise RunError(f'--layout must be one of {", ".join(LAYOUTS)}', 2)
    python = python or sys.executable
    files = ['--params-file', str(params)] if params else []

    def cmd(name: str, *params_: list[str]) -> list[str]:
        args = [python, '-m', NODE_MODULES[name], '--ros-args', *files,
                *_p('exit_at_end', True)]
        for item in params_:
            args += item
        return args + (extra or {}).get(name, [])

    conditioner = [_p('imu_topic', imu_topic)]
    if filter_mode:
        conditioner.append(_p('filter_mode', filter_mode))
    integrator = [_p('publish_rate_hz', float(publish_rate))]
    commands: dict[str, list[str]] = {
        'bag_recorder': cmd('bag_recorder', _p('output', str(out)), _p('overwrite', overwrite)),
    }
    if layout == 'separate':
        commands['kinematics_integrator'] = cmd('kinematics_integrator', *integrator)
        commands['imu_conditioner'] = cmd('imu_conditioner', *conditioner)
        wait_for = ['imu_conditioner', 'kinematics_integrator', 'bag_recorder']
    else:
        # Composed: /rollover/imu_filtered has no integrator behind it, thin it like the
        # integrator's outputs.
        commands['imu_pipeline'] = cmd('imu_pipeline', *conditioner, *integrator)
        wait_for = ['imu_conditioner', 'bag_recorder']
    commands['bag_player'] = cmd('bag_player', _p('bag', str(source)), _p('rate', float(rate)),
                                 _p('topics', [imu_topic]), _p('wait_for_nodes', wait_for),
                                 _p('wait_for_subscribers_s', 60.0))
    return commands


class Graph:
    """Child processes of one graph, their output and their orderly stop."""

    def __init__(self, commands: dict[str, list[str]], env: dict[str, str], echo: bool = True,
                 log_dir: Path | None = None):
        self.commands = commands
        self.env = env
        self.echo = echo
        self.log_dir = log_dir
        self.procs: dict[str, subprocess.Popen] = {}
        self.tails: dict[str, deque] = {}
        self.threads: list[threading.Thread] = []
        self.lock = threading.Lock()

    def start(self) -> None:
        for name, argv in self.commands.items():
            proc = subprocess.Popen(argv, env=self.env, stdin=subprocess.DEVNULL,
                                    stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                    start_new_session=True)
            self.procs[name] = proc
            self.tails[name] = deque(maxlen=200)
            thread = threading.Thread(target=self._pump, args=(name, proc), daemon=True)
            thread.start()
            self.threads.append(thread)

    def _pump(self, name: str, proc: subprocess.Popen) -> None:
        log = (self.log_dir / f'{name}.log').open('w') if self.log_dir else None
        for raw in iter(proc.stdout.readline, b''):
            line = raw.decode(errors='replace').rstrip()
            self.tails[name].append(line)
            if log:
                log.write(line + '\n')
            if self.echo:
                with self.lock:
                    print(f'[{name}] {line}', file=sys.stderr, flush=True)
        if log:
            log.close()

    def pids(self) -> dict[str, int]:
        return {name: p.pid for name, p in self.procs.items()}

    def wait(self, timeout_s: float, poll=None) -> None:
        """Until every node has exited 0; RunError naming the first that failed."""
        deadline = time.monotonic() + timeout_s
        while True:
            running = []
            for name, proc in self.procs.items():
                code = proc.poll()
                if code is None:
                    running.append(name)
                elif code != 0:
                    self.stop()
                    raise RunError(f'node {name} exited with status {code}: '
                                   f'{self.last_error(name)}')
            if not running:
                return
            if time.monotonic() > deadline:
                self.stop()
                raise RunError(f'timed out after {timeout_s:g} s waiting for '
                               f'{", ".join(running)}')
            if poll is not None:
                poll()
            time.sleep(0.05)

    def last_error(self, name: str) -> str:
        lines = [l for l in self.tails.get(name, ()) if l.strip()]
        for line in reversed(lines):
            if 'error' in line.lower() or 'Error' in line:
                return line.strip()
        return lines[-1].strip() if lines else '(no output)'

    def stop(self) -> None:
        """SIGINT, then SIGTERM, then SIGKILL, each with a grace period."""
        for sig, grace in ((signal.SIGINT, STOP_GRACE_S), (signal.SIGTERM, 5.0),
                           (signal.SIGKILL, 5.0)):
            alive = [p for p in self.procs.values() if p.poll() is None]
            if not alive:
                break
            for proc in alive:
                try:
                    proc.send_signal(sig)
                except ProcessLookupError:
                    pass
            end = time.monotonic() + grace
            while time.monotonic() < end and any(p.poll() is None for p in alive):
                time.sleep(0.05)
        for thread in self.threads:
            thread.join(timeout=2.0)


def child_env(domain_id: int | None = None) -> dict[str, str]:
    from rollover_kinematics.ros_env import loopback_ros_env
    env = loopback_ros_env(domain_id=domain_id)
    path = env.get('PYTHONPATH', '')
    env['PYTHONPATH'] = os.pathsep.join([str(PACKAGE_PARENT)] + ([path] if path else []))
    env['PYTHONUNBUFFERED'] = '1'
    env.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
    return env


def run_graph(source: Path, out: Path, params: Path | None = None, rate: float = 0.0,
              filter_mode: str | None = None, publish_rate: float = 0.0,
              layout: str = 'composed', imu_topic: str = '/imu/data_raw',
              overwrite: bool = False, timeout_s: float = 600.0, echo: bool = True,
              extra: dict[str, list[str]] | None = None) -> Path:
    """Run the graph from bag `source` to bag `out`; RunError if anything fails."""
    from rollover_kinematics.io.params import load_params
    source, out = Path(source), Path(out)
    if not source.exists():
        raise RunError(f'{source}: input bag does not exist', 2)
    if out.exists() and not overwrite:
        raise RunError(f'{out}: output exists (use --force)', 2)
    load_params(params)          # the file is checked here, one line naming file and key
    commands = graph_commands(source, out, params, rate, filter_mode, publish_rate, layout,
                              imu_topic, overwrite, extra=extra)
    graph = Graph(commands, child_env(), echo)
    graph.start()
    try:
        graph.wait(timeout_s)
    except BaseException as error:
        graph.stop()
        # The recorder closes a valid bag when it is stopped; a failed run's output is
        # not the stream's result, so it is moved aside rather than left at `out`.
        if out.exists() and (out / 'metadata.yaml').is_file():
            aside = _move_aside(out)
            if isinstance(error, RunError):
                error.args = (f'{error.args[0]} (incomplete output moved to {aside})',)
        raise
    if not (out / 'metadata.yaml').is_file():
        raise RunError(f'{out}: the recorder exited but no complete bag is there')
    return out


def _move_aside(out: Path) -> Path:
    import shutil
    aside = out.with_name(out.name + '.incomplete')
    if aside.exists():
        shutil.rmtree(aside)
    out.rename(aside)
    return aside


# --------------------------------------------------------------------------- CLI
def add_run_parser(sub) -> argparse.ArgumentParser:
    run = sub.add_parser('run', help='stream a bag through the ROS 2 node graph',
                         description=__doc__.strip().splitlines()[0] + ' Starts the nodes '
                         'on a private ROS_DOMAIN_ID, loopback only; exits 0 when the '
                         'output bag is complete, non-zero naming a node that died.')
    run.add_argument('input', type=Path, help='rosbag2 directory or .mcap file')
    run.add_argument('-o', '--output', type=Path, required=True, help='output bag directory')
    run.add_argument('--params', type=Path, help='ROS 2 parameter YAML (ros__parameters)')
    run.add_argument('--rate', type=float, default=0.0,
                     help='playback rate: 1.0 = real time, 0 = as fast as the graph takes '
                          'them (default 0)')
    run.add_argument('--filter-mode', choices=('zero_phase', 'causal'),
                     help='zero_phase (default: equals reconstruct) or causal')
    run.add_argument('--publish-rate', type=float, default=0.0, metavar='HZ',
                     help='publish every k-th result at about HZ (default 0: every sample)')
    run.add_argument('--layout', choices=LAYOUTS, default='composed',
                     help='separate: one process per node; composed (default): conditioner '
                          '+ integrator in one process')
    run.add_argument('--imu-topic', default='/imu/data_raw', help='IMU topic (/imu/data_raw)')
    run.add_argument('--timeout', type=float, default=3600.0, help='give up after this many s')
    run.add_argument('--force', action='store_true', help='replace an existing output')
    run.add_argument('--quiet', action='store_true', help="do not echo the nodes' logs")
    run.set_defaults(func=cmd_run)
    return run


def cmd_run(args: argparse.Namespace) -> int:
    try:
        out = run_graph(args.input, args.output, args.params, args.rate, args.filter_mode,
                        args.publish_rate, args.layout, args.imu_topic, args.force,
                        args.timeout, echo=not args.quiet)
    except RunError as error:
        print(f'rollover-kinematics run: error: {error}', file=sys.stderr)
        return error.status
    except KeyboardInterrupt:
        print('rollover-kinematics run: interrupted', file=sys.stderr)
        return 130
    print(out)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='rollover-kinematics')
    add_run_parser(parser.add_subparsers(dest='command', required=True))
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == '__main__':
    sys.exit(main())
