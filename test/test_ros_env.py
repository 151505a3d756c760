"""The loopback-only ROS 2 environment: the Fast DDS profile, domain ids, and a live check.

The last test starts a real publisher and subscriber (two processes, rclpy) with
loopback_ros_env() and checks from /proc that every inet socket they own is bound to
127.0.0.1; it is skipped when rclpy is not importable.
"""
from __future__ import annotations

import os
import select
import socket
import subprocess
import sys
import textwrap
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from rollover_kinematics.graph import ros_env
from rollover_kinematics.errors import ParamError

NS = '{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}'
REPO = Path(__file__).resolve().parents[1]


def _local(tag: str) -> str:
    return tag.rsplit('}', 1)[-1]


@pytest.fixture(scope='module')
def profile_root():
    return ET.parse(ros_env.fastdds_profile_path()).getroot()


# --- the XML profile -----------------------------------------------------------------

def test_profile_path_is_the_shipped_file():
    path = ros_env.fastdds_profile_path()
    assert path.is_absolute() and path.is_file()
    assert path == (REPO / 'config' / 'fastdds_loopback.xml').resolve()


def test_profile_has_one_default_participant_without_builtin_transports(profile_root):
    assert _local(profile_root.tag) == 'dds'
    participants = list(profile_root.iter(NS + 'participant'))
    assert len(participants) == 1
    part = participants[0]
    assert part.get('is_default_profile') == 'true'
    flags = [e.text.strip() for e in part.iter(NS + 'useBuiltinTransports')]
    assert flags == ['false']


def test_profile_user_transports_are_loopback_udpv4_and_shm_only(profile_root):
    descriptors = {
        d.findtext(NS + 'transport_id').strip(): d
        for d in profile_root.iter(NS + 'transport_descriptor')
    }
    part = next(profile_root.iter(NS + 'participant'))
    used = [t.text.strip() for t in part.find(f'{NS}rtps/{NS}userTransports')]
    assert sorted(used) == sorted(descriptors)       # every descriptor used, none undefined
    kinds = sorted(descriptors[t].findtext(NS + 'type').strip() for t in used)
    assert kinds == ['SHM', 'UDPv4']
    udp = next(d for d in descriptors.values() if d.findtext(NS + 'type').strip() == 'UDPv4')
    whitelist = udp.find(NS + 'interfaceWhiteList')
    assert whitelist is not None
    assert [e.text.strip() for e in whitelist] == ['127.0.0.1']
    # Unicast discovery must reach more than the default 4 participant ids.
    assert int(udp.findtext(NS + 'maxInitialPeersRange')) >= 16


def test_profile_discovery_is_unicast_on_loopback(profile_root):
    builtin = next(profile_root.iter(NS + 'participant')).find(f'{NS}rtps/{NS}builtin')
    assert builtin is not None
    for name in ('metatrafficUnicastLocatorList', 'initialPeersList'):
        lst = builtin.find(NS + name)
        assert lst is not None, name
        addresses = [a.text.strip() for a in lst.iter(NS + 'address')]
        assert addresses == ['127.0.0.1'], name
    # No multicast anywhere (no 239.255.0.1 listeners on 0.0.0.0).
    tags = {_local(e.tag) for e in profile_root.iter()}
    assert not {t for t in tags if 'ulticast' in t and 'Unicast' not in t}
    # Every address in the whole file is the loopback one; no other locator kinds.
    assert {a.text.strip() for a in profile_root.iter(NS + 'address')} == {'127.0.0.1'}
    assert not tags & {'udpv6', 'tcpv4', 'tcpv6', 'wan_addr'}


@pytest.mark.parametrize('name', ['fastdds_loopback.xml', 'fastdds_veth_unicast.xml'])
def test_profile_announces_its_participants_every_half_second(name):
    """Late joiners are found within 0.5 s (Fast DDS's default period is 3 s; see the
    loopback profile's comment): the participant's leaseAnnouncement, in both profiles."""
    root = ET.parse(ros_env.fastdds_profile_path().parent / name).getroot()
    builtin = next(root.iter(NS + 'participant')).find(f'{NS}rtps/{NS}builtin')
    period = builtin.find(f'{NS}discovery_config/{NS}leaseAnnouncement')
    assert period is not None
    seconds = int(period.findtext(NS + 'sec')) + int(period.findtext(NS + 'nanosec')) / 1e9
    assert seconds == 0.5


# --- domain ids ----------------------------------------------------------------------

def test_private_domain_ids_are_in_range_and_distinct_within_a_process():
    ids = [ros_env.private_domain_id() for _ in range(3)]
    assert all(ros_env.DOMAIN_ID_MIN <= i <= ros_env.DOMAIN_ID_MAX for i in ids)
    assert len(set(ids)) == 3


def test_concurrent_processes_get_different_domain_ids():
    code = textwrap.dedent('''
        import sys
        from rollover_kinematics.graph import ros_env
        print(ros_env.private_domain_id(), flush=True)
        sys.stdin.read()   # hold the claim until the test closes stdin
    ''')
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(REPO)] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]))
    procs = [
        subprocess.Popen([sys.executable, '-c', code], stdin=subprocess.PIPE,
                         stdout=subprocess.PIPE, text=True, env=env, cwd=REPO)
        for _ in range(3)
    ]
    try:
        ids = []
        for p in procs:
            ready, _, _ = select.select([p.stdout], [], [], 30)
            assert ready, 'child did not report a domain id'
            ids.append(int(p.stdout.readline()))
    finally:
        for p in procs:
            p.stdin.close()
            p.wait(timeout=30)
    assert len(set(ids)) == 3, ids


# --- the environment -----------------------------------------------------------------

def test_loopback_env_sets_and_removes_variables():
    base = {
        'PATH': '/usr/bin', 'ROS_DOMAIN_ID': '0', 'ROS_LOCALHOST_ONLY': '1',
        'ROS_STATIC_PEERS': '10.1.2.3', 'ROS_DISCOVERY_SERVER': '10.1.2.3:11811',
        'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp',
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET',
    }
    before = dict(base)
    env = ros_env.loopback_ros_env(base, domain_id=42)
    assert base == before                              # input not modified
    profile = str(ros_env.fastdds_profile_path())
    assert env['PATH'] == '/usr/bin'
    assert env['RMW_IMPLEMENTATION'] == 'rmw_fastrtps_cpp'
    assert env['FASTRTPS_DEFAULT_PROFILES_FILE'] == profile
    assert env['FASTDDS_DEFAULT_PROFILES_FILE'] == profile
    assert env['ROS_DOMAIN_ID'] == '42'
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SYSTEM_DEFAULT'
    for gone in ('ROS_LOCALHOST_ONLY', 'ROS_STATIC_PEERS', 'ROS_DISCOVERY_SERVER'):
        assert gone not in env
    assert all(isinstance(k, str) and isinstance(v, str) for k, v in env.items())


def test_loopback_env_defaults_to_os_environ_and_a_private_domain(monkeypatch):
    monkeypatch.setenv('ROLLOVER_TEST_MARKER', 'x')
    monkeypatch.setenv('ROS_DOMAIN_ID', '0')
    a = ros_env.loopback_ros_env()
    b = ros_env.loopback_ros_env()
    assert a['ROLLOVER_TEST_MARKER'] == 'x'
    ids = {int(a['ROS_DOMAIN_ID']), int(b['ROS_DOMAIN_ID'])}
    assert len(ids) == 2 and 0 not in ids


def test_loopback_env_rejects_invalid_domain():
    with pytest.raises(ParamError, match='ROS_DOMAIN_ID'):
        ros_env.loopback_ros_env({}, domain_id=233)


def test_module_does_not_import_rclpy():
    out = subprocess.run(
        [sys.executable, '-c',
         'import sys; import rollover_kinematics.graph.ros_env; print("rclpy" in sys.modules)'],
        cwd=REPO, capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == 'False'


# --- live check: two processes, messages flow, sockets only on 127.0.0.1 -------------

TALKER = '''
import time, rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node('rk_env_talker')
pub = node.create_publisher(String, 'rk_env_chatter', 10)
deadline = time.monotonic() + 60
i = 0
while time.monotonic() < deadline:
    pub.publish(String(data=f'm{i}'))
    i += 1
    rclpy.spin_once(node, timeout_sec=0.05)
'''

LISTENER = '''
import time, rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node('rk_env_listener')
count = 0
def on_msg(msg):
    global count
    count += 1
    print(count, flush=True)
node.create_subscription(String, 'rk_env_chatter', on_msg, 10)
deadline = time.monotonic() + 60
while time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.05)
'''


def _inet_sockets() -> dict[str, tuple[str, str]]:
    """inode -> (proto, local address) for every inet socket in this network namespace."""
    table = {}
    for proto in ('udp', 'udp6', 'tcp', 'tcp6'):
        try:
            lines = Path(f'/proc/net/{proto}').read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            local, inode = fields[1], fields[9]
            addr_hex, port_hex = local.split(':')
            if len(addr_hex) == 8:
                addr = socket.inet_ntop(socket.AF_INET, bytes.fromhex(addr_hex)[::-1])
            else:
                raw = bytes.fromhex(addr_hex)
                raw = b''.join(raw[i:i + 4][::-1] for i in range(0, 16, 4))
                addr = socket.inet_ntop(socket.AF_INET6, raw)
            table[inode] = (proto, f'{addr}:{int(port_hex, 16)}')
    return table


def _socket_inodes(pid: int) -> set[str]:
    inodes = set()
    for fd in Path(f'/proc/{pid}/fd').iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith('socket:['):
            inodes.add(target[len('socket:['):-1])
    return inodes


@pytest.mark.ros
@pytest.mark.skipif(not Path('/proc/net/udp').exists(), reason='needs Linux /proc')
def test_pub_sub_flow_over_loopback_only(tmp_path):
    pytest.importorskip('rclpy', reason='rclpy (ROS 2 Jazzy) is not installed')
    pytest.importorskip('std_msgs.msg', reason='std_msgs is not installed')
    env = ros_env.loopback_ros_env()
    env['ROS_LOG_DIR'] = str(tmp_path / 'ros_log')
    procs = []
    try:
        listener = subprocess.Popen([sys.executable, '-c', LISTENER], env=env,
                                    stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                    text=True)
        procs.append(listener)
        talker = subprocess.Popen([sys.executable, '-c', TALKER], env=env,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
        procs.append(talker)
        received, lines = 0, []
        deadline = time.monotonic() + 30
        while received < 5 and time.monotonic() < deadline:
            ready, _, _ = select.select([listener.stdout], [], [], 1.0)
            if ready:
                line = listener.stdout.readline()
                if not line:
                    break
                lines.append(line)
                if line.strip().isdigit():
                    received = int(line)
        assert received >= 5, f'messages did not flow; listener said: {lines[-20:]}'
        assert listener.poll() is None and talker.poll() is None

        sockets = _inet_sockets()
        for proc in (listener, talker):
            owned = [sockets[i] for i in _socket_inodes(proc.pid) if i in sockets]
            assert any(proto == 'udp' for proto, _ in owned), owned   # DDS is running
            bad = [(proto, addr) for proto, addr in owned
                   if proto != 'udp' or not addr.startswith('127.0.0.1:')]
            assert not bad, f'pid {proc.pid} has non-loopback sockets: {bad}'
        if Path('/dev/shm').is_dir():
            # The SHM transport is active: Fast DDS keeps its port segments there.
            assert any(p.name.startswith('fastrtps_') for p in Path('/dev/shm').iterdir())
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.terminate()
        for proc in procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=10)
        for proc in procs:
            if proc.stdout:
                proc.stdout.close()
