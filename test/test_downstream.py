"""graph/downstream.Downstream and runner.separate_subscriptions: run's downstream options
turned into the nodes' gate parameters; in the separate layout a count asked of a topic
comes on top of the graph's own subscriptions of it (its recorder's subscription is not
the downstream node's)."""
from __future__ import annotations

from pathlib import Path

import pytest

from rollover_kinematics.errors import RunError
from rollover_kinematics.graph.downstream import NO_DOWNSTREAM, Downstream
from rollover_kinematics.graph.runner import graph_commands, separate_subscriptions
from rollover_kinematics.io.recording import recorded_topics


def _gate(argv: list[str]) -> list[str]:
    return [a for a in argv if a.startswith(('wait_for_subscribers', 'ack_'))]


def _commands(layout: str, downstream: Downstream = NO_DOWNSTREAM, **kwargs):
    return graph_commands(Path('in'), Path('out'), None, 0.0, None, 0.0, layout,
                          downstream=downstream, **kwargs)


def test_nothing_asked_means_no_gate_in_any_layout():
    """(so that a parameter file's wait_for_subscribers is not overridden)"""
    assert Downstream().gate_params(separate_subscriptions(list(recorded_topics()))) == []
    for layout, node in (('composed', 'imu_pipeline'), ('single', 'imu_pipeline'),
                         ('separate', 'imu_conditioner'), ('separate', 'kinematics_integrator')):
        assert _gate(_commands(layout, recorded=list(recorded_topics()))[node]) == []


def test_the_users_counts_come_on_top_of_the_graphs_own_in_the_separate_layout():
    downstream = Downstream(('/rollover/odometry', '/rollover/accel=2',
                             '/rollover/imu_filtered', '/rollover/points/head/accel'), 5.0)
    wanted = ["wait_for_subscribers:=['/rollover/odometry=2', '/rollover/accel=3', "
              "'/rollover/imu_filtered=3', '/rollover/points/head/accel=2']"]
    separate = _commands('separate', downstream, recorded=list(recorded_topics(('head',))))
    for node in ('imu_conditioner', 'kinematics_integrator'):
        assert _gate(separate[node]) == ['wait_for_subscribers_s:=5.0', *wanted]
    # the recorder's topics unknown (the parameter file or -p topics:= chooses them):
    # only the integrator's subscription is added
    unknown = ["wait_for_subscribers:=['/rollover/odometry=1', '/rollover/accel=2', "
               "'/rollover/imu_filtered=2', '/rollover/points/head/accel=1']"]
    assert _gate(_commands('separate', downstream)['imu_conditioner'])[1:] == unknown
    custom = _commands('separate', downstream, recorded=list(recorded_topics()),
                       extra={'bag_recorder': ['-p', 'topics:=["/rollover/euler"]']})
    assert _gate(custom['imu_conditioner'])[1:] == unknown
    composed = _commands('composed', downstream)          # recorded in the process
    assert _gate(composed['imu_pipeline'])[1] == (
        "wait_for_subscribers:=['/rollover/odometry=1', '/rollover/accel=2', "
        "'/rollover/imu_filtered=1', '/rollover/points/head/accel=1']")


def test_ack_topics_set_the_timeout_and_go_to_the_integrator():
    downstream = Downstream(ack_topics=('/probe/out',), ack_window=8)
    assert downstream.gate_params() == [('wait_for_subscribers_s', 60.0)]
    assert downstream.ack_params() == [('ack_topics', ['/probe/out']), ('ack_window', 8)]
    composed = _commands('composed', downstream)['imu_pipeline']
    assert "ack_topics:=['/probe/out']" in composed and 'ack_window:=8' in composed
    separate = _commands('separate', downstream)
    assert 'ack_window:=8' in separate['kinematics_integrator']
    assert 'ack_window:=8' not in separate['imu_conditioner']


@pytest.mark.parametrize('downstream, reason', [
    (Downstream(('/rollover/odom',)), '--wait-for-subscribers: /rollover/odom is not a topic'),
    (Downstream(ack_topics=('probe',)), "--ack-topic: 'probe' is not an absolute topic name"),
    (Downstream(ack_topics=('/rollover/odometry',)), 'is a topic of the graph itself'),
    (Downstream(ack_topics=('/a',), ack_window=0), '--ack-window must be >= 1, got 0'),
    (Downstream(ack_topics=('/a',), wait_s=0.0), '--wait-for-subscribers-timeout must be > 0'),
])
def test_bad_options_are_refused_naming_the_option(downstream, reason):
    with pytest.raises(RunError, match=reason) as caught:
        downstream.check(('head',))
    assert caught.value.exit_status == 2
