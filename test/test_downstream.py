"""graph/downstream.Downstream and runner.separate_subscriptions: run's downstream options
turned into the nodes' gate parameters, the separate layout's own subscriptions added to
what the user asks (its recorder's subscription is not the downstream node's)."""
from __future__ import annotations

from pathlib import Path

import pytest

from rollover_kinematics.errors import RunError
from rollover_kinematics.graph.downstream import Downstream
from rollover_kinematics.graph.runner import graph_commands, separate_subscriptions


def _gate(argv: list[str]) -> list[str]:
    return [a for a in argv if a.startswith(('wait_for_subscribers', 'ack_'))]


def test_nothing_asked_means_no_gate_except_the_separate_layouts_own():
    assert Downstream().gate_params() == []
    commands = graph_commands(Path('in'), Path('out'), None, 0.0, None, 0.0, 'composed')
    assert _gate(commands['imu_pipeline']) == []
    commands = graph_commands(Path('in'), Path('out'), None, 0.0, None, 0.0, 'separate',
                              point_names=('head',))
    own = ("wait_for_subscribers:=['/rollover/imu_filtered=2', '/rollover/odometry=1', "
           "'/rollover/accel=1', '/rollover/accel_body=1', '/rollover/euler=1', "
           "'/rollover/points/head/odometry=1', '/rollover/points/head/accel=1']")
    for node in ('imu_conditioner', 'kinematics_integrator'):
        assert _gate(commands[node]) == ['wait_for_subscribers_s:=60.0', own]


def test_the_users_counts_come_on_top_of_the_graphs_own():
    downstream = Downstream(('/rollover/odometry', '/rollover/accel=2'), 5.0,
                            ('/probe/out',), 8)
    own = separate_subscriptions()
    assert downstream.gate_params(own) == [
        ('wait_for_subscribers_s', 5.0),
        ('wait_for_subscribers', ['/rollover/imu_filtered=2', '/rollover/odometry=2',
                                  '/rollover/accel=3', '/rollover/accel_body=1',
                                  '/rollover/euler=1'])]
    assert downstream.gate_params() == [
        ('wait_for_subscribers_s', 5.0),
        ('wait_for_subscribers', ['/rollover/odometry=1', '/rollover/accel=2'])]
    assert downstream.ack_params() == [('ack_topics', ['/probe/out']), ('ack_window', 8)]
    commands = graph_commands(Path('in'), Path('out'), None, 1.0, None, 0.0, 'composed',
                              downstream=downstream)
    assert _gate(commands['imu_pipeline']).count("ack_topics:=['/probe/out']") == 1
    assert "ack_window:=8" in commands['imu_pipeline']


def test_ack_topics_alone_still_set_the_timeout():
    assert Downstream(ack_topics=('/probe/out',)).gate_params() == [
        ('wait_for_subscribers_s', 60.0)]


@pytest.mark.parametrize('downstream, reason', [
    (Downstream(('/rollover/odom',)), '--wait-for-subscribers: /rollover/odom is not a topic'),
    (Downstream(ack_topics=('probe',)), "--ack-topic: 'probe' is not an absolute topic name"),
    (Downstream(ack_topics=('/rollover/odometry',)), 'is a topic of the graph itself'),
    (Downstream(ack_topics=('/a',), ack_window=0), '--ack-window must be >= 1, got 0'),
    (Downstream(ack_topics=('/a',), wait_s=0.0), '--wait-for-subscribers-timeout must be > 0'),
])
def test_bad_options_are_refused_naming_the_option(downstream, reason):
    with pytest.raises(RunError, match=reason) as caught:
        downstream.check()
    assert caught.value.exit_status == 2


def test_a_recorder_given_other_topics_is_not_waited_for():
    commands = graph_commands(Path('in'), Path('out'), None, 0.0, None, 0.0, 'separate',
                              extra={'bag_recorder': ['-p', 'topics:=["/rollover/euler"]']})
    assert _gate(commands['imu_conditioner']) == [
        'wait_for_subscribers_s:=60.0', "wait_for_subscribers:=['/rollover/imu_filtered=1']"]
