"""The package's structure: layers point down (import-linter contracts in setup.cfg)."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _lint_imports() -> str:
    script = Path(sys.executable).with_name('lint-imports')
    if script.is_file():
        return str(script)
    found = shutil.which('lint-imports')
    if found is None:
        pytest.skip('import-linter is not installed (make test installs it)')
    return found


def test_import_contracts_are_kept():
    proc = subprocess.run([_lint_imports(), '--config', str(REPO / 'setup.cfg')], cwd=REPO,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]
    assert 'broken' in proc.stdout and ' 0 broken' in proc.stdout, proc.stdout[-2000:]


def test_an_upward_import_breaks_the_layers(tmp_path):
    """The contract can fail: a copy of the package whose core imports commands is refused."""
    copy = tmp_path / 'rollover_kinematics'
    shutil.copytree(REPO / 'rollover_kinematics', copy,
                    ignore=shutil.ignore_patterns('__pycache__'))
    target = copy / 'core' / 'constants.py'
    target.write_text(target.read_text() + '\nimport rollover_kinematics.commands.main\n')
    shutil.copy(REPO / 'setup.cfg', tmp_path / 'setup.cfg')
    proc = subprocess.run([_lint_imports(), '--config', str(tmp_path / 'setup.cfg')],
                          cwd=tmp_path, capture_output=True, text=True, timeout=300,
                          env={'PYTHONPATH': str(tmp_path), 'PATH': '/usr/bin:/bin'})
    assert proc.returncode != 0, proc.stdout[-2000:]
    assert 'rollover_kinematics.core.constants -> rollover_kinematics.commands.main' \
        in proc.stdout, proc.stdout[-3000:]


MODULE_LINES, FUNCTION_LINES = 600, 80     # the limits the team keeps (README "Layout")


def size_findings(package: Path) -> list[str]:
    """Modules over MODULE_LINES lines and functions over FUNCTION_LINES, read from source."""
    import ast
    found = []
    for path in sorted(package.rglob('*.py')):
        source = path.read_text()
        lines = len(source.splitlines())
        if lines > MODULE_LINES:
            found.append(f'{path.relative_to(package.parent)}: {lines} lines')
        for node in ast.walk(ast.parse(source)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                if length > FUNCTION_LINES:
                    found.append(f'{path.relative_to(package.parent)}:{node.lineno} '
                                 f'{node.name}: {length} lines')
    return found


def test_modules_and_functions_stay_under_their_size_limits():
    assert size_findings(REPO / 'rollover_kinematics') == []


def test_the_size_limits_can_fail(tmp_path):
    package = tmp_path / 'pkg'
    package.mkdir()
    body = '\n'.join(f'    x{i} = {i}' for i in range(FUNCTION_LINES))
    (package / 'long.py').write_text(f'def long():\n{body}\n' + '\n' * MODULE_LINES)
    assert size_findings(package) == [f'pkg/long.py: {FUNCTION_LINES + 1 + MODULE_LINES} lines',
                                      f'pkg/long.py:1 long: {FUNCTION_LINES + 1} lines']
