"""Issue 9, part 6: the graph across two machines: two Linux network namespaces joined by
a veth pair, unicast UDP only (config/fastdds_veth_unicast.xml filled in with the two
addresses: no shared memory, no multicast, initial peers = the other address).

The player runs in one namespace, imu_pipeline and the recorder in the other; the stream
must arrive complete, end of stream included (the nodes exit by themselves), several
runs in a row (on main about 1 run in 3 lost the end-of-stream message: the pipeline
kept its look-ahead and waited forever while the player exited 0). Needs root and
`ip netns`; skipped with the reason otherwise. The namespaces are removed in a finalizer.
"""
from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

import pytest

pytest.importorskip('rclpy')

from test_stream_faults import PARAMS, REPO, _check_bag

from rollover_kinematics.graph.runner import Graph, RunError, child_env, graph_commands

pytestmark = pytest.mark.ros       # ROS 2 nodes on DDS (or rclpy itself)

TEMPLATE = REPO / 'config' / 'fastdds_veth_unicast.xml'
RUNS = 3
SAMPLES = 10001
TIMEOUT_S = 240


def _ip(*args: str, ns: str | None = None) -> None:
    argv = ['ip', *(['-n', ns] if ns else []), *args]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=30)
    if proc.returncode:
        raise OSError(f'{" ".join(argv)}: {proc.stderr.strip()}')


def _wait_link_up(ns: str, dev: str, addr: str, timeout_s: float = 30.0) -> None:
    """Until the veth end has carrier (LOWER_UP) and its address: a participant started
    before that finds no interface for its whitelisted address and cannot create its
    readers ('Problem creating associated Reader'; seen on a loaded machine)."""
    deadline = time.monotonic() + timeout_s
    while True:
        show = subprocess.run(['ip', '-n', ns, '-o', 'addr', 'show', 'dev', dev],
                              capture_output=True, text=True, timeout=30).stdout
        state = subprocess.run(['ip', '-n', ns, '-o', 'link', 'show', 'dev', dev],
                               capture_output=True, text=True, timeout=30).stdout
        if 'LOWER_UP' in state and f'inet {addr}/' in show:
            return
        if time.monotonic() > deadline:
            raise OSError(f'{ns}/{dev} not up with {addr} after {timeout_s:g} s: {state}{show}')
        time.sleep(0.05)


@pytest.fixture(scope='module')
def link(tmp_path_factory, request):
    """{side: (namespace, address, profile)} for sides 'a' and 'b'."""
    if os.geteuid() != 0:
        pytest.skip('needs root (ip netns add)')
    tag = f'rk{os.getpid() % 100000}'
    octet = 1 + os.getpid() % 250
    sides = {'a': (f'{tag}a', f'10.231.{octet}.1'), 'b': (f'{tag}b', f'10.231.{octet}.2')}
    made: list[str] = []

    def remove():
        for ns in made:
            subprocess.run(['ip', 'netns', 'del', ns], capture_output=True, timeout=30)
    request.addfinalizer(remove)
    try:
        for ns, _ in sides.values():
            _ip('netns', 'add', ns)
            made.append(ns)
        ns_a, ns_b = sides['a'][0], sides['b'][0]
        _ip('link', 'add', f'{tag}va', 'netns', ns_a, 'type', 'veth', 'peer', 'name',
            f'{tag}vb', 'netns', ns_b)
        for (ns, addr), dev in ((sides['a'], f'{tag}va'), (sides['b'], f'{tag}vb')):
            _ip('addr', 'add', f'{addr}/24', 'dev', dev, ns=ns)
            _ip('link', 'set', dev, 'up', ns=ns)
            _ip('link', 'set', 'lo', 'up', ns=ns)
        for (ns, addr), dev in ((sides['a'], f'{tag}va'), (sides['b'], f'{tag}vb')):
            _wait_link_up(ns, dev, addr)
    except (OSError, subprocess.SubprocessError) as error:
        pytest.skip(f'cannot set up network namespaces: {error}')
    base = tmp_path_factory.mktemp('netns')
    out = {}
    template = TEMPLATE.read_text()
    for side, other in (('a', 'b'), ('b', 'a')):
        profile = base / f'profile_{side}.xml'
        profile.write_text(template.replace('LOCAL_ADDRESS', sides[side][1])
                           .replace('PEER_ADDRESS', sides[other][1]))
        out[side] = (sides[side][0], sides[side][1], profile)
    return out


@pytest.fixture(scope='module')
def sim(sim_bag):
    return sim_bag                   # conftest: 1 s at 10 kHz


def _split_graph(link, sim: Path, out: Path) -> Graph:
    commands = graph_commands(sim, out, PARAMS, 0.0, None, 0.0, 'composed')
    where = {'bag_player': 'a', 'imu_pipeline': 'b', 'bag_recorder': 'b'}
    node_env = {}
    for name, side in where.items():
        if name not in commands:        # composed: imu_pipeline records in process
            continue
        ns, _, profile = link[side]
        commands[name] = ['ip', 'netns', 'exec', ns, *commands[name]]
        node_env[name] = {'FASTRTPS_DEFAULT_PROFILES_FILE': str(profile),
                          'FASTDDS_DEFAULT_PROFILES_FILE': str(profile)}
    return Graph(commands, child_env(), echo=False, require_end=True, node_env=node_env)


def test_the_profile_template_is_unicast_only():
    import xml.etree.ElementTree as ET
    ns = '{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}'
    root = ET.parse(TEMPLATE).getroot()
    assert [t.text for t in root.iter(ns + 'type')] == ['UDPv4']          # no SHM
    assert [t.text for t in root.iter(ns + 'useBuiltinTransports')] == ['false']
    assert not list(root.iter(ns + 'metatrafficMulticastLocatorList'))
    assert not list(root.iter(ns + 'multicastLocatorList'))
    peers = [a.text for a in root.iter(ns + 'initialPeersList') for a in a.iter(ns + 'address')]
    assert peers == ['PEER_ADDRESS', 'LOCAL_ADDRESS']
    assert [a.text for a in root.iter(ns + 'interfaceWhiteList')
            for a in a.iter(ns + 'address')] == ['LOCAL_ADDRESS']


@pytest.mark.ros
@pytest.mark.slow
def test_the_stream_crosses_two_network_namespaces_complete(link, sim, tmp_path):
    for k in range(RUNS):
        out = tmp_path / f'out{k}'
        graph = _split_graph(link, sim, out)
        graph.start()
        try:
            graph.wait(TIMEOUT_S)
        except RunError as error:
            tails = {n: list(t)[-8:] for n, t in graph.tails.items()}
            pytest.fail(f'run {k + 1} of {RUNS}: {error}\n{tails}')
        finally:
            graph.stop()
        counts = _check_bag(out, SAMPLES)
        assert set(counts.values()) == {SAMPLES}, (k, counts)
        assert any('end of stream from /bag_player' in x for x in graph.tails['imu_pipeline'])
