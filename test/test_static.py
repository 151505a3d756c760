"""Static checks run by `make test`: ruff (ruff.toml) on the package, tests, benches and
examples; mypy ([mypy] in setup.cfg) on the whole package."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
RUFF_PATHS = ['rollover_kinematics', 'test', 'bench', 'examples']


def _tool(name: str) -> str:
    script = Path(sys.executable).with_name(name)
    if script.is_file():
        return str(script)
    found = shutil.which(name)
    if found is None:
        pytest.skip(f'{name} is not installed (make test installs it from requirements-dev.txt)')
    return found


def _ruff(*args: str, cwd: Path = REPO) -> subprocess.CompletedProcess:
    return subprocess.run([_tool('ruff'), 'check', '--no-cache', '--config',
                           str(REPO / 'ruff.toml'), *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def test_ruff_finds_nothing():
    proc = _ruff(*RUFF_PATHS)
    assert proc.returncode == 0, proc.stdout[-6000:] + proc.stderr[-2000:]


def test_ruff_reports_a_defect(tmp_path):
    """The configuration is read and can fail: an unused import and a blind except: pass."""
    bad = tmp_path / 'bad.py'
    bad.write_text('import os\n\ntry:\n    x = 1\nexcept Exception:\n    pass\n')
    proc = _ruff(str(bad), cwd=tmp_path)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert 'F401' in proc.stdout and 'S110' in proc.stdout, proc.stdout


def _mypy(*args: str) -> subprocess.CompletedProcess:
    # The cache in the repository (.mypy_cache, ignored by git) makes reruns fast.
    return subprocess.run([_tool('mypy'), '--config-file', str(REPO / 'setup.cfg'), *args],
                          cwd=REPO, capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_mypy_finds_nothing_in_the_package():
    proc = _mypy()       # the files= of setup.cfg's [mypy]
    assert proc.returncode == 0, proc.stdout[-6000:] + proc.stderr[-2000:]
    assert _mypy_files() == 'rollover_kinematics'     # every layer, nodes and commands too


def _mypy_files() -> str:
    import configparser
    config = configparser.ConfigParser()
    config.read(REPO / 'setup.cfg')
    return config['mypy']['files']


def test_mypy_reports_a_type_error(tmp_path):
    """The configuration's checks fail on a defect (check_untyped_defs: an untyped body)."""
    bad = tmp_path / 'bad.py'
    bad.write_text('def f():\n    x: int = "text"\n    return x\n')
    proc = _mypy('--cache-dir', str(tmp_path / 'cache'), str(bad))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert 'bad.py:2: error: Incompatible types in assignment' in proc.stdout, proc.stdout
