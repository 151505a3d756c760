"""docs/consuming.md ("Consuming the stream") cannot drift from the code.

Its topic table is generated from io/outputs.OUTPUTS (`topic_table`): the test fails when a
row is added, removed or reworded without the doc. Regenerate it from the repository root
with `PYTHONPATH=. python test/test_foxglove_consuming.py --write`. The protocol constants it quotes
(topics, depth, periods) are checked against nodes/stream_node.py and nodes/qos.py.
"""
from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

from rollover_kinematics.io import outputs

DOC = Path(__file__).resolve().parents[1] / 'docs' / 'consuming.md'
BEGIN = '<!-- topics: generated from io/outputs.OUTPUTS by test/test_foxglove_consuming.py -->'
END = '<!-- end of topics -->'
NODES = {outputs.CONDITIONER: '`imu_conditioner`', outputs.INTEGRATOR: '`kinematics_integrator`',
         outputs.BATCH: 'none: in the bags'}


def topic_table() -> str:
    """The doc's table: one line per row of OUTPUTS, in table order."""
    lines = ['| topic | type | published on DDS by | recorded by `run` | what it holds |',
             '|---|---|---|---|---|']
    for row in outputs.OUTPUTS:
        name = row.name.replace('{point}', '<point>')
        lines.append(f'| `{name}` | {row.msgtype} | {NODES[row.publisher]} | '
                     f'{"yes" if row.recorded else "no"} | {row.description} |')
    return '\n'.join(lines)


def _section(text: str) -> str:
    rest = text.partition(BEGIN + '\n')[2]
    return rest.partition('\n' + END)[0]


def test_the_doc_lists_every_output_topic_as_the_table_says():
    text = DOC.read_text()
    assert BEGIN in text and END in text
    assert _section(text) == topic_table(), (
        'docs/consuming.md is out of date: PYTHONPATH=. python test/test_foxglove_consuming.py '
        '--write')
    for row in outputs.OUTPUTS:
        assert f"`{row.name.replace('{point}', '<point>')}`" in text


@pytest.mark.ros     # imports the nodes (rclpy)
def test_the_doc_quotes_the_protocol_as_the_nodes_implement_it():
    pytest.importorskip('rclpy')
    from rollover_kinematics.nodes import qos, stream_node
    text = DOC.read_text()
    for topic in (stream_node.EOS_TOPIC, stream_node.PROGRESS_TOPIC,
                  outputs.INITIAL_ORIENTATION_TOPIC):
        assert f'`{topic}`' in text, topic
    assert f'keep last {qos.DATA_DEPTH}' in text
    assert f'every {stream_node.PROGRESS_PERIOD_S * 1000:g} ms' in text
    assert f'silent for {stream_node.SILENT_WARN_S:g} s' in text
    assert f'taken everything for {stream_node.END_GRACE_S:g} s' in text
    assert re.search(r'`end of stream`', text)


def write() -> None:
    text = DOC.read_text()
    head, _, rest = text.partition(BEGIN + '\n')
    _, _, tail = rest.partition('\n' + END)
    DOC.write_text(f'{head}{BEGIN}\n{topic_table()}\n{END}{tail}')


if __name__ == '__main__':
    if sys.argv[1:] == ['--write']:
        write()
    else:
        print(topic_table())
