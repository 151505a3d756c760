"""README.md cannot drift from the code.

Two tables in it are generated: the output topics from io/outputs.OUTPUTS (the same
generator as docs/consuming.md's, test_foxglove_consuming.topic_table) and the
reconstruction parameters from core/params.py (ReconstructionParams defaults and
PARAM_DESCRIPTIONS). Each test fails when the code changes and the README does not.
Regenerate both from the repository root with `PYTHONPATH=. python test/test_readme.py --write`.
The commands quoted in the README's code blocks use only options their subcommand has.
"""
from __future__ import annotations

import re
import shlex
import sys
from dataclasses import fields
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from test_foxglove_consuming import topic_table

from rollover_kinematics.core.params import PARAM_DESCRIPTIONS, ReconstructionParams

README = Path(__file__).resolve().parents[1] / 'README.md'
TOPICS = ('<!-- topics: generated from io/outputs.OUTPUTS by test/test_readme.py -->',
          '<!-- end of topics -->')
PARAMS = ('<!-- parameters: generated from core/params.py by test/test_readme.py -->',
          '<!-- end of parameters -->')


def _yaml(value) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, tuple):
        return '[' + ', '.join(_yaml(v) for v in value) + ']'
    if isinstance(value, str):
        return f"'{value}'" if value == '' else value
    return repr(value)


def param_table() -> str:
    """One line per field of ReconstructionParams, in declaration order."""
    lines = ['| parameter | default | meaning |', '|---|---|---|']
    for field in fields(ReconstructionParams):
        text = PARAM_DESCRIPTIONS[field.name].replace('|', '\\|')
        lines.append(f'| `{field.name}` | `{_yaml(field.default)}` | {text} |')
    return '\n'.join(lines)


GENERATED = ((TOPICS, topic_table), (PARAMS, param_table))


def _section(text: str, markers: tuple[str, str]) -> str:
    begin, end = markers
    return text.partition(begin)[2].partition(end)[0].strip('\n')


def test_readme_topic_table_is_generated_from_outputs():
    text = README.read_text()
    assert TOPICS[0] in text and TOPICS[1] in text
    assert _section(text, TOPICS) == topic_table(), (
        'README.md topic table is out of date: PYTHONPATH=. python test/test_readme.py --write')


def test_readme_parameter_table_is_generated_from_params():
    text = README.read_text()
    assert PARAMS[0] in text and PARAMS[1] in text
    assert _section(text, PARAMS) == param_table(), (
        'README.md parameter table is out of date: PYTHONPATH=. python test/test_readme.py '
        '--write')


def _code_lines(text: str):
    """Lines of the fenced code blocks, continuation lines joined."""
    block, out, pending = False, [], ''
    for line in text.splitlines():
        if line.startswith('```'):
            block = not block
            continue
        if not block:
            continue
        line = pending + line.split('  #')[0]
        if line.endswith('\\'):
            pending = line[:-1] + ' '
            continue
        pending = ''
        out.append(line)
    return out


def test_readme_commands_use_existing_options():
    from rollover_kinematics.commands.main import build_parser
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == 'command')
    commands = sub.choices
    seen = set()
    for line in _code_lines(README.read_text()):
        match = re.search(r'(?:rollover-kinematics|-m rollover_kinematics) ([a-z_]+)(.*)', line)
        if match is None:
            continue
        name, rest = match.groups()
        assert name in commands, f'README quotes a command that does not exist: {line!r}'
        seen.add(name)
        options = {s for a in commands[name]._actions for s in a.option_strings}
        for word in shlex.split(rest.replace('$(', ' ').replace(')"', ' '), comments=True):
            flag = word.split('=')[0]
            if flag.startswith('--'):
                assert flag in options, f'{name} has no option {flag}: {line!r}'
    assert seen == set(commands), f'commands without an example: {set(commands) - seen}'


def write() -> None:
    text = README.read_text()
    for (begin, end), generate in GENERATED:
        head, found, rest = text.partition(begin)
        _, found_end, tail = rest.partition(end)
        assert found and found_end, f'README.md lacks the markers {begin} ... {end}'
        text = f'{head}{begin}\n{generate()}\n{end}{tail}'
    README.write_text(text)


if __name__ == '__main__':
    if sys.argv[1:] == ['--write']:
        write()
    else:
        print(topic_table() + '\n\n' + param_table())
