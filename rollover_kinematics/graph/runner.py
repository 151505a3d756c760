"""The streaming graph on this machine, from a bag to a bag (`rollover-kinematics run`).

Starts bag_player, imu_conditioner, kinematics_integrator and bag_recorder, each its own
process (`--layout separate`); or bag_player and imu_pipeline (`--layout composed`, the
default): conditioner + integrator in one process, which records its outputs itself
(`record:=`, no recorder process, no DDS for the recorded samples); or imu_pipeline alone
(`--layout single`), which also plays the bag itself (`play_bag:=`: no player process, no DDS
for the input; the output topics are published as in composed). On a private
ROS_DOMAIN_ID with the loopback-only Fast DDS profile (ros_env.loopback_ros_env), it
waits until the stream has ended and every node has exited, and exits 0. If a node dies,
the others are stopped (SIGINT, then SIGTERM, then SIGKILL) and run exits 1 naming the
node. The output bag appears only when complete (the recording renames it into place);
log time = the header stamps (`log_time:=header`).
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Sequence
from pathlib import Path

from rollover_kinematics.errors import RolloverError, RunError
from rollover_kinematics.graph.downstream import NO_DOWNSTREAM, Downstream
from rollover_kinematics.graph.ros_env import loopback_ros_env
from rollover_kinematics.graph.shm import fastdds_shm_names, remove_dead_shm
from rollover_kinematics.io import outputs, provenance
from rollover_kinematics.io.fsutil import check_output, publish_dir
from rollover_kinematics.io.mcap_writer import not_a_bag_dir
from rollover_kinematics.io.params import load_params
from rollover_kinematics.io.recording import recorded_topics

PACKAGE_PARENT = Path(__file__).resolve().parents[2]

NODE_MODULES = {
    'bag_player': 'rollover_kinematics.nodes.bag_player',
    'imu_conditioner': 'rollover_kinematics.nodes.imu_conditioner',
    'kinematics_integrator': 'rollover_kinematics.nodes.kinematics_integrator',
    'imu_pipeline': 'rollover_kinematics.nodes.composed',
    'bag_recorder': 'rollover_kinematics.nodes.bag_recorder',
    'foxglove_bridge': 'rollover_kinematics.nodes.foxglove_bridge',
}
LIVE_PACE = 1.5           # live_pace = this x --rate (nodes/publishing.Outbox)
SINGLE_LIVE_TICK_S = 0.005   # --layout single, live: the pipeline's tick_s
PLAYER_WAIT_S = 60.0       # the player's wait for its subscribers and wait_for_nodes
FOXGLOVE_WAIT_S = 30.0     # how long the stream waits for a Foxglove viewer to subscribe
LAYOUTS = ('separate', 'composed', 'single')
STOP_GRACE_S = 10.0
SETTLE_S = 3.0          # after a node failed: how long the others may take to end by themselves
SHM_REFRESH_S = 0.25        # how often the nodes' Fast DDS segments are noted (a killed node's
                            # segments made since the last look stay behind)
END_LINE = re.compile(r'\]: end of stream(: | \()')
ERROR_LINE = re.compile(r'^(\S+): error: (.*)$')
#: Environment variables the nodes read (nodes/node_main.py): the pid of `run`, and for
#: the recorder where its bag goes if `run` dies before moving it (JSON [bag, aside]).
PARENT_PID_VAR = 'ROLLOVER_KINEMATICS_PARENT_PID'
ORPHAN_MOVE_VAR = 'ROLLOVER_KINEMATICS_ORPHAN_MOVE'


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
                   extra: dict[str, list[str]] | None = None,
                   foxglove: str | None = None,
                   downstream: Downstream = NO_DOWNSTREAM,
                   live_pace: float | None = None,
                   recorded: Sequence[str] | None = None) -> dict[str, list[str]]:
    """{node process name: argv} of the graph (player last); with `foxglove` ([HOST:]PORT)
    also foxglove_bridge, which the player waits for (and it for a viewer, at most
    FOXGLOVE_WAIT_S). `downstream` (graph/downstream.py): the conditioner and the
    integrator take no input (and the player, which waits for them, does not start)
    until those of their output topics have their matched subscriptions and the ack
    topics a publisher, at most `downstream.wait_s` (then they exit 2 naming the topic);
    the integrator is held by the ack topics' stamps; in the separate layout a count asked
    of a topic comes on top of the graph's own subscriptions of it (`separate_subscriptions`:
    the integrator's, and the recorder's of `recorded`, the topics it records; None: not
    known, not counted). `live_pace` (rate > 0):
    the conditioner's and integrator's (None: LIVE_PACE x rate; 0: not paced)."""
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
    integrator = [_p('publish_rate_hz', float(publish_rate))]
    player_wait_s = PLAYER_WAIT_S
    own = None
    if layout == 'separate':    # (a recorder given other topics here: not counted)
        custom = any(a.startswith('topics:=') for a in (extra or {}).get('bag_recorder', []))
        own = separate_subscriptions(() if custom else recorded)
    gate = [_p(name, value) for name, value in downstream.gate_params(own)]
    if gate:
        player_wait_s = max(player_wait_s, float(downstream.wait_s) + PLAYER_WAIT_S)
    integrator += [_p(name, value) for name, value in downstream.ack_params()]
    for params_ in (conditioner, integrator):
        params_ += gate + _stream_params(rate, filter_mode, live_pace)
    # a replay: the recorded log times are the header stamps (io/recording.py)
    recording = [_p('overwrite', overwrite), _p('log_time', 'header')]
    commands: dict[str, list[str]] = {}
    if layout == 'separate':
        commands['bag_recorder'] = cmd('bag_recorder', _p('output', str(out)), *recording)
        commands['kinematics_integrator'] = cmd('kinematics_integrator', *integrator)
        commands['imu_conditioner'] = cmd('imu_conditioner', *conditioner)
        wait_for = ['imu_conditioner', 'kinematics_integrator', 'bag_recorder']
    else:
        # Composed: /rollover/imu_filtered has no integrator behind it, thin it like the
        # integrator's outputs; every sample is recorded in the process (record:=).
        pipeline = [*conditioner, *integrator, _p('record', str(out)), *recording]
        wait_for = ['imu_conditioner']
    if foxglove:
        commands['foxglove_bridge'] = cmd('foxglove_bridge',
                                          _p('address', foxglove_address(foxglove)),
                                          _p('publish_rate_hz', float(publish_rate)),
                                          _p('wait_for_client_s', FOXGLOVE_WAIT_S))
        wait_for.append('foxglove_bridge')
    if layout == 'single':      # the pipeline plays the bag itself (nodes/bag_feed.py)
        if rate > 0:            # live: half the CPU of a 2 ms tick (README, Benchmarks)
            pipeline.append(_p('tick_s', SINGLE_LIVE_TICK_S))
        commands['imu_pipeline'] = cmd('imu_pipeline', *pipeline, _p('play_bag', str(source)),
                                       _p('play_rate', float(rate)),
                                       _p('wait_for_nodes', wait_for[1:]),
                                       _p('wait_for_nodes_s', player_wait_s))
        return commands
    if layout == 'composed':
        commands['imu_pipeline'] = cmd('imu_pipeline', *pipeline)
    commands['bag_player'] = cmd('bag_player', _p('bag', str(source)), _p('rate', float(rate)),
                                 _p('topics', [imu_topic]), _p('wait_for_nodes', wait_for),
                                 _p('wait_for_subscribers_s', player_wait_s))
    return commands


def _stream_params(rate: float, filter_mode: str | None,
                   live_pace: float | None) -> list[list[str]]:
    """The conditioner's and the integrator's common parameters: live_pace (live: backlogs,
    the bias window's results, spread over time) and filter_mode (the integrator aligns
    the causal delays)."""
    out = []
    pace = LIVE_PACE * float(rate) if live_pace is None else float(live_pace)
    if rate > 0 and pace > 0:
        out.append(_p('live_pace', pace))
    if filter_mode:
        out.append(_p('filter_mode', filter_mode))
    return out


def separate_subscriptions(recorded: Sequence[str] | None = ()) -> dict[str, int]:
    """The separate layout's own subscriptions of the data topics: the integrator's of
    /rollover/imu_filtered and the recorder's of each of `recorded` (None: not known)."""
    own = {outputs.IMU_FILTERED_TOPIC: 1}
    for topic in recorded or ():
        own[topic] = own.get(topic, 0) + 1
    return own


#: the error of a node that failed only because a consumer did (stream_node.downstream_problems)
CONSEQUENCE = re.compile(r'consumer \S+ (went away after taking|reported a problem at the end)')


class Graph:
    """Child processes of one graph, their output and their orderly stop."""

    def __init__(self, commands: dict[str, list[str]], env: dict[str, str], echo: bool = True,
                 log_dir: Path | None = None, require_end: bool = False,
                 node_env: dict[str, dict[str, str]] | None = None):
        """require_end: a node that exits 0 without having logged the end of its stream
        (stopped by SIGINT/SIGTERM from outside) is a failure too. node_env: extra
        environment variables of single nodes.

        Every node is told this process's pid (PARENT_PID_VAR): it stops as on SIGTERM
        when this process is gone (node_main: PR_SET_PDEATHSIG, and a check of its
        parent pid), so that a SIGKILLed `run` leaves no node behind. `start` must
        therefore run on the thread that lives as long as the graph (the main thread):
        Linux sends the death signal when the thread that started the child exits."""
        self.commands = commands
        self.node_env = node_env or {}
        self.require_end = require_end
        self.env = env
        self.echo = echo
        self.log_dir = log_dir
        self.procs: dict[str, subprocess.Popen] = {}
        self.tails: dict[str, deque] = {}
        self.threads: list[threading.Thread] = []
        self.pumps: dict[str, threading.Thread] = {}
        self.lock = threading.Lock()
        self.shm: dict[str, set[str]] = {}      # node -> Fast DDS segments it uses
        self._shm_t = 0.0
        self.removed_shm: list[str] = []
        self._ended: set[str] = set()

    def start(self) -> None:
        for name, argv in self.commands.items():
            env = {**self.env, **self.node_env.get(name, {}), PARENT_PID_VAR: str(os.getpid())}
            proc = subprocess.Popen(argv, env=env, stdin=subprocess.DEVNULL,
                                    stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                    start_new_session=True)
            self.procs[name] = proc
            self.tails[name] = deque(maxlen=200)
            thread = threading.Thread(target=self._pump, args=(name, proc), daemon=True)
            thread.start()
            self.threads.append(thread)
            self.pumps[name] = thread

    def _pump(self, name: str, proc: subprocess.Popen) -> None:
        log = (self.log_dir / f'{name}.log').open('w') if self.log_dir else None
        assert proc.stdout is not None      # started with stdout=PIPE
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
        """Until every node has exited 0; else the graph is stopped and RunError names
        the node that failed (`failure`)."""
        deadline = time.monotonic() + timeout_s
        while True:
            running = []
            for name, proc in self.procs.items():
                code = proc.poll()
                if code is None:
                    running.append(name)
                elif code != 0:
                    self.settle(SETTLE_S)   # the others may be ending their stream too
                    self.stop()
                    raise self.failure(name)
                elif self.require_end and not self.ended(name):
                    self.stop()
                    raise RunError(f'node {name} exited (status 0) before the end of the '
                                   'stream: stopped by SIGINT/SIGTERM?')
            if not running:
                return
            if time.monotonic() > deadline:
                self.stop()
                raise RunError(f'timed out after {timeout_s:g} s waiting for '
                               f'{", ".join(running)}')
            self._note_shm()
            if poll is not None:
                poll()
            time.sleep(0.05)

    def settle(self, timeout_s: float) -> None:
        """Wait (at most `timeout_s`) for every node to exit by itself."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and any(p.poll() is None for p in self.procs.values()):
            time.sleep(0.05)

    def failure(self, first: str) -> RunError:
        """The RunError of a stopped graph in which node `first` failed first: a node that
        refused its input (exit status 2) is named before the others (they fail because
        of it; `first` if it is one of them), with its one-line reason and exit status 2; else
        `first`, status 1."""
        codes = {name: proc.poll() for name, proc in self.procs.items()}
        # the first to exit first among those that refused (a player that met a damaged
        # chunk, before the pipeline it left with too short a stream)
        refused = sorted((name for name, code in codes.items() if code == 2),
                         key=lambda name: name != first)
        # a node whose only complaint is a consumer that failed (a full disk in the
        # consumer's recording) is not the cause: the consumer is named instead
        causes = [name for name, code in codes.items() if code not in (None, 0)
                  and not CONSEQUENCE.search(self.last_error(name))]
        name = refused[0] if refused else first if first in causes or not causes \
            else causes[0]
        code = codes[name]
        status = 2 if code == 2 else 1
        # a killed node printed no reason: its last line (any INFO) is not quoted as one
        reason = self.last_error(name, any_line=code is None or code >= 0)
        return RunError(f'node {name} {exit_text(code)}' + (f': {reason}' if reason else ''),
                        status)

    def _note_shm(self, force: bool = False) -> None:
        """Remember the shared-memory segments of the running nodes (to clean up after a
        node that is killed: Fast DDS cannot remove its own segments then)."""
        now = time.monotonic()
        if not force and now - self._shm_t < SHM_REFRESH_S:
            return
        self._shm_t = now
        for name, proc in self.procs.items():
            if proc.poll() is None:
                self.shm.setdefault(name, set()).update(fastdds_shm_names(proc.pid))

    def ended(self, name: str) -> bool:
        """Whether the node logged the end of its stream ('end of stream: ...' or
        'end of stream (complete|timeout)')."""
        if name in self._ended:
            return True
        pump = self.pumps.get(name)
        if pump is not None and self.procs[name].poll() is not None:
            pump.join(timeout=5.0)       # the rest of its output
        if any(END_LINE.search(line) for line in self.tails.get(name, ())):
            self._ended.add(name)
            return True
        return False

    def last_error(self, name: str, any_line: bool = True) -> str:
        """The node's one-line reason: its last '<prog>: error: reason' line (run_main
        prints it last), else its last line mentioning an error, else (`any_line`) its
        last line, or ''."""
        pump = self.pumps.get(name)
        if pump is not None and self.procs[name].poll() is not None:
            pump.join(timeout=5.0)       # the rest of its output
        lines = [line for line in self.tails.get(name, ()) if line.strip()]
        for line in reversed(lines):
            match = ERROR_LINE.match(line.strip())
            if match:
                return match.group(2)
        for line in reversed(lines):
            if 'error' in line.lower() or 'Error' in line:
                return line.strip()
        if not any_line:
            return ''
        return lines[-1].strip() if lines else '(no output)'

    def stop(self) -> None:
        """SIGINT, then SIGTERM, then SIGKILL, each with a grace period.

        Then the Fast DDS shared-memory segments of the nodes that did not exit by
        themselves (killed by a signal) are removed, unless another process still uses
        them.
        """
        self._note_shm(force=True)
        for sig, grace in ((signal.SIGINT, STOP_GRACE_S), (signal.SIGTERM, 5.0),
                           (signal.SIGKILL, 5.0)):
            alive = [p for p in self.procs.values() if p.poll() is None]
            if not alive:
                break
            if sig == signal.SIGKILL:
                self._note_shm(force=True)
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
        # segments of nodes that could not remove their own: killed, crashed, or ended
        # by node_main's exit guard; remove_dead_shm takes only those nobody uses
        noted = set().union(*self.shm.values()) if self.shm else set()
        if noted and all(p.poll() is not None for p in self.procs.values()):
            self.removed_shm += remove_dead_shm(noted)


def exit_text(code: int | None) -> str:
    """'exited with status 1' or 'was killed by SIGKILL (exit status -9)' ('is still
    running' for None)."""
    if code is None:
        return 'is still running'
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f'signal {-code}'
        return f'was killed by {name} (exit status {code})'
    return f'exited with status {code}'


def child_env(domain_id: int | None = None) -> dict[str, str]:
    env = loopback_ros_env(domain_id=domain_id)
    path = env.get('PYTHONPATH', '')
    env['PYTHONPATH'] = os.pathsep.join([str(PACKAGE_PARENT)] + ([path] if path else []))
    env['PYTHONUNBUFFERED'] = '1'
    env.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
    return env


def check_input(source: Path, imu_topic: str) -> None:
    """RunError (status 2) unless `source` is a readable bag with `imu_topic` as
    sensor_msgs/Imu: checked before any node starts, so that nothing is left behind."""
    from rollover_kinematics.errors import BagError
    from rollover_kinematics.io.bag import list_topics
    from rollover_kinematics.io.cdr import IMU
    if not source.exists():
        raise RunError(f'{source}: input bag does not exist', 2)
    try:
        topics = list_topics(source)
    except BagError as error:
        raise RunError(str(error), 2) from None
    if imu_topic not in topics:
        raise RunError(f'{source}: no topic {imu_topic!r}; topics present: '
                       f'{", ".join(sorted(topics)) or "none"}', 2)
    msgtype, count = topics[imu_topic]
    if msgtype != IMU:
        raise RunError(f'{source} {imu_topic}: {msgtype}, not {IMU}', 2)
    if count == 0:
        raise RunError(f'{source} {imu_topic}: no messages', 2)


def foxglove_address(text: str) -> str:
    """'HOST:PORT' of `run --foxglove [HOST:]PORT` (host 127.0.0.1 unless given); RunError
    (status 2) for anything else."""
    host, sep, port = str(text).rpartition(':')
    if not (port.isdigit() and 0 <= int(port) <= 65535) or (sep and not host):
        raise RunError(f'--foxglove must be [HOST:]PORT (port 0..65535), got {text!r}', 2)
    return f'{host or "127.0.0.1"}:{int(port)}'


def check_options(rate: float, publish_rate: float, timeout_s: float,
                  domain_id: int | None, foxglove: str | None = None,
                  live_pace: float | None = None) -> None:
    """RunError (status 2) for an option out of range (named as on the command line)."""
    import math
    checked = [('--rate', rate, 0.0), ('--publish-rate', publish_rate, 0.0)]
    if live_pace is not None:
        checked.append(('--live-pace', live_pace, 0.0))
    for option, value, low in checked:
        if not (math.isfinite(value) and value >= low):
            raise RunError(f'{option} must be a number >= {low:g}, got {value:g}', 2)
    if not (timeout_s > 0):
        raise RunError(f'--timeout must be > 0 s, got {timeout_s:g}', 2)
    if domain_id is not None and not 0 <= domain_id <= 232:
        raise RunError(f'--domain-id must be in 0..232, got {domain_id}', 2)
    if foxglove is not None:
        foxglove_address(foxglove)


def run_graph(source: Path, out: Path, params: Path | None = None, rate: float = 0.0,
              filter_mode: str | None = None, publish_rate: float = 0.0,
              layout: str = 'composed', imu_topic: str = '/imu/data_raw',
              overwrite: bool = False, timeout_s: float = 600.0, echo: bool = True,
              extra: dict[str, list[str]] | None = None, domain_id: int | None = None,
              on_start=None, foxglove: str | None = None,
              downstream: Downstream = NO_DOWNSTREAM,
              live_pace: float | None = None) -> Path:
    """Run the graph from bag `source` to bag `out`; RunError if anything fails.

    The recorder writes into a staging folder beside `out`; only a run that ends well
    puts its bag at `out` (replacing a previous one with `overwrite`, io/fsutil.py), so a
    failed run leaves a previous output as it was, and an output that appeared while
    this run ran (a second run to the same `out`) is not replaced without `overwrite`.
    The bag gets its provenance record (io/provenance.py: parameters, source, T0 of
    `source`) before it is published.
    A run that fails otherwise, or is stopped by a signal (KeyboardInterrupt, e.g.
    commands/main.Interrupted), leaves what was recorded at `OUT.incomplete`; bad input
    (exit status 2) leaves nothing. A `run` that is SIGKILLed has its nodes stop by
    themselves and the recorder move its bag there. `domain_id`: join this ROS_DOMAIN_ID
    (default: a private one); `on_start(env)` is called with the nodes' environment
    before they start. `foxglove` ([HOST:]PORT): also serve the outputs live to Foxglove
    (foxglove_bridge); the stream starts when a viewer subscribes, or after FOXGLOVE_WAIT_S.
    `downstream` (graph/downstream.py): the stream starts only once the subscriptions and
    ack topics' publishers it names are matched; after `downstream.wait_s` run fails with
    exit status 2 naming the topic (`live_pace`: graph_commands')."""
    import json
    import shutil
    import tempfile

    source, out = Path(source), Path(out)
    check_options(rate, publish_rate, timeout_s, domain_id, foxglove, live_pace)
    recorder_topics = _check_run(source, out, params, imu_topic, overwrite, layout,
                                 downstream)
    env = child_env(domain_id)
    staging: Path | None = None
    graph: Graph | None = None
    try:
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            staging = Path(tempfile.mkdtemp(prefix=f'.{out.name}.run-', dir=out.parent))
        except OSError as error:
            raise RunError(f'{out}: cannot write there: {error.strerror or error}', 2) from None
        recorded = staging / out.name
        aside = out.with_name(out.name + '.incomplete')
        commands = graph_commands(source, recorded, params, rate, filter_mode, publish_rate,
                                  layout, imu_topic, False, extra=extra, foxglove=foxglove,
                                  downstream=downstream, live_pace=live_pace,
                                  recorded=recorder_topics)
        graph = Graph(commands, env, echo, require_end=True)
        # if `run` dies, the recorder itself moves its bag to OUT.incomplete (node_main)
        # (the recorder process, or imu_pipeline recording in its own process)
        move = {ORPHAN_MOVE_VAR: json.dumps([str(recorded), str(aside), str(staging)])}
        graph.node_env = {'bag_recorder': move, 'imu_pipeline': move}
        if on_start is not None:
            on_start(env)
        graph.start()
        graph.wait(timeout_s)
        if not (recorded / 'metadata.yaml').is_file():
            raise RunError(f'{out}: the recorder exited but no complete bag is there')
        provenance.add_to_bag(recorded, 'run', source, params)   # before it is published
        # never over an output that appeared meanwhile (a second run): OutputError
        publish_dir(recorded, out, overwrite, not_a_bag_dir)
    except BaseException as error:
        if graph is not None:
            graph.stop()
        if staging is not None:
            text = error.args[0] if isinstance(error, RunError) else ''
            text, notes = _clean_up(staging, out, text,
                                    bad_input=getattr(error, 'exit_status', 1) == 2)
            if notes and isinstance(error, RunError):
                error.args = (f"{text} ({'; '.join(notes)})",)
            elif notes:
                earlier = getattr(error, 'notes', None)    # e.g. commands/main.Interrupted
                if isinstance(earlier, list):
                    earlier.extend(notes)
        raise
    shutil.rmtree(staging, ignore_errors=True)
    return out


def _check_run(source: Path, out: Path, params: Path | None, imu_topic: str, overwrite: bool,
               layout: str, downstream: Downstream) -> tuple[str, ...] | None:
    """run_graph's checks of its input, output, parameter file and options before anything
    starts: one line each, exit status 2. Returns the topics the recorder records (None:
    the parameter file chooses them)."""
    check_input(source, imu_topic)
    check_output(out, (source, params), overwrite, not_a_bag_dir)   # OutputError, exit 2
    reconstruction, node_values = load_params(params)   # checked: one line naming file, key
    downstream.check(reconstruction.point_names)
    if layout not in LAYOUTS:
        raise RunError(f'--layout must be one of {", ".join(LAYOUTS)}', 2)
    if 'topics' in node_values:
        return None
    return tuple(recorded_topics(reconstruction.point_names))


def _clean_up(staging: Path, out: Path, text: str, bad_input: bool) -> tuple[str, list[str]]:
    """After a failed or stopped run: the recorded bag to OUT.incomplete (not for bad
    input: nothing of it is a result), an unfinished recording (killed, or the disk is
    full: its node's error says which) moved beside OUT for `recover`, the staging folder
    removed. Returns the error text naming where things are now, and notes on what was
    left where."""
    import shutil
    notes = []
    recorded = staging / out.name
    # The recorder closes a valid bag when it is stopped; a failed run's output is
    # not the stream's result, so it goes to OUT.incomplete, not to `out`.
    if (recorded / 'metadata.yaml').is_file() and not bad_input:
        notes.append(f'incomplete output moved to {_move_aside(recorded, out)}')
    partials = sorted(staging.glob(f'{out.name}.partial-*'))
    left = _move_partial(partials[-1], out) if partials and not bad_input else None
    if left is not None:
        # the node's error names the staging folder: name where things are now
        text = text.replace(str(partials[-1]), str(left)).replace(str(recorded), str(out))
        notes.append(f'the unfinished recording is in {left}: '
                     f'`rollover-kinematics recover {left}` makes it readable')
    if bad_input or ((left is None or left.parent != staging)
                     and not (recorded / 'metadata.yaml').is_file()):
        shutil.rmtree(staging, ignore_errors=True)   # else: a bag that could not be moved
    return text, notes


def _move_partial(partial: Path, out: Path) -> Path:
    """Move a partial bag (OUT.partial-*) from the staging folder to beside OUT."""
    target = out.with_name(partial.name)
    try:
        partial.rename(target)
    except OSError:
        return partial
    return target


def _move_aside(recorded: Path, out: Path) -> Path:
    """Move a bag that a failed run recorded to OUT.incomplete (replacing an older bag
    there); where that cannot be, it stays where it is."""
    try:
        return publish_dir(recorded, out.with_name(out.name + '.incomplete'), True,
                           not_a_bag_dir)
    except (RolloverError, OSError):
        return recorded
