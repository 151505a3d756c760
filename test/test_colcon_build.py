"""`colcon build` of this package, as on a ROS 2 workspace, and its installed executables.

The repository is copied to a temporary workspace first (so the build never writes into
the work tree, and concurrent edits cannot break it half-way), then built with
build/install/log outside the copy. Checked afterwards:

* every console script declared in setup.py's entry_points exists in
  install/rollover_kinematics/lib/rollover_kinematics/ (where `ros2 run` looks, thanks to
  setup.cfg's script_dir) and the installed entry_points.txt declares the same ones;
* each starts with `--help` and exits 0 after `source install/setup.bash`;
* the Fast DDS loopback profile is installed to share/rollover_kinematics/config/ and
  `ros_env.fastdds_profile_path()` finds that installed copy when run from the install.

Skipped (not failed) when colcon (colcon-core + colcon-ros + colcon-bash) is not installed.
Takes about 10 s on the 2-core machine.
"""
from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = 'rollover_kinematics'
BUILD_TIMEOUT_S = 600
RUN_TIMEOUT_S = 120

_COPY_IGNORE = shutil.ignore_patterns(
    '.git', '.venv', 'build', 'install', 'log', 'out', '__pycache__', '*.egg-info',
    '.pytest_cache', '.hypothesis', '*.mcap', '*.db3')


def _find_colcon() -> str | None:
    # Prefer the colcon of the interpreter running the tests (a venv need not be on PATH).
    beside = Path(sys.executable).parent / 'colcon'
    if beside.is_file() and os.access(beside, os.X_OK):
        return str(beside)
    return shutil.which('colcon')


def console_scripts_from_setup_py(setup_py: Path) -> dict[str, str]:
    """name -> 'module:function' of entry_points['console_scripts'] in a setup.py.

    Parsed with ast, not executed: module-level constant assignments (PACKAGE = '...')
    are the only names the entry point strings may use (f-strings included).
    """
    tree = ast.parse(setup_py.read_text(), str(setup_py))
    consts: dict[str, object] = {}
    for node in tree.body:
        if (isinstance(node, ast.Assign) and len(node.targets) == 1
                and isinstance(node.targets[0], ast.Name)):
            try:
                consts[node.targets[0].id] = ast.literal_eval(node.value)
            except ValueError:
                pass
    for node in ast.walk(tree):
        if (isinstance(node, ast.Call) and getattr(node.func, 'id', None) == 'setup'):
            for kw in node.keywords:
                if kw.arg == 'entry_points':
                    code = compile(ast.Expression(kw.value), str(setup_py), 'eval')
                    entry_points = eval(code, {'__builtins__': {}}, dict(consts))
                    break
            else:
                return {}
            break
    else:
        raise AssertionError(f'no setup(...) call in {setup_py}')
    scripts = {}
    for spec in entry_points.get('console_scripts', []):
        name, _, target = spec.partition('=')
        scripts[name.strip()] = target.strip()
    return scripts


def _installed_console_scripts(prefix: Path) -> dict[str, str]:
    found = list(prefix.glob('lib/python*/site-packages/*.egg-info/entry_points.txt'))
    found += list(prefix.glob('lib/python*/site-packages/*.dist-info/entry_points.txt'))
    assert found, f'no entry_points.txt installed under {prefix}'
    scripts, section = {}, None
    for line in found[0].read_text().splitlines():
        line = line.strip()
        if line.startswith('['):
            section = line.strip('[]')
        elif '=' in line and section == 'console_scripts':
            name, _, target = line.partition('=')
            scripts[name.strip()] = target.strip()
    return scripts


def _bash(script: str, env: dict[str, str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(['bash', '-c', script], env=env, cwd=cwd, capture_output=True,
                          text=True, timeout=RUN_TIMEOUT_S)


def test_console_scripts_parse():
    scripts = console_scripts_from_setup_py(REPO / 'setup.py')
    assert scripts, 'setup.py declares no console_scripts'
    for name, target in scripts.items():
        assert name and ':' in target and target.startswith(f'{PACKAGE}.'), (name, target)


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory):
    colcon = _find_colcon()
    if colcon is None:
        pytest.skip('colcon is not installed (pip install colcon-core colcon-ros colcon-bash '
                    'ros-ament-package)')
    if shutil.which('bash') is None:
        pytest.skip('bash is not available')
    ws = tmp_path_factory.mktemp('colcon_ws')
    src = ws / 'src' / PACKAGE
    shutil.copytree(REPO, src, ignore=_COPY_IGNORE)
    env = dict(os.environ)
    env['COLCON_HOME'] = str(ws / 'colcon_home')   # no user colcon config/mixins
    env.pop('COLCON_DEFAULTS_FILE', None)
    # The interpreter of the tests first on PATH: colcon's python builds the package.
    env['PATH'] = os.pathsep.join([str(Path(sys.executable).parent), env.get('PATH', '')])
    cmd = [colcon, '--log-base', str(ws / 'log'), 'build',
           '--base-paths', str(ws / 'src'),
           '--build-base', str(ws / 'build'),
           '--install-base', str(ws / 'install')]
    t0 = time.monotonic()
    proc = subprocess.run(cmd, cwd=ws, env=env, capture_output=True, text=True,
                          timeout=BUILD_TIMEOUT_S)
    seconds = time.monotonic() - t0
    print(f'\ncolcon build took {seconds:.1f} s')
    assert proc.returncode == 0, (
        f'colcon build failed ({proc.returncode}):\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}')
    assert (ws / 'install' / PACKAGE).is_dir(), f'{PACKAGE} not built:\n{proc.stdout[-2000:]}'
    return {'ws': ws, 'install': ws / 'install', 'env': env, 'seconds': seconds}


def test_colcon_build_installs_declared_console_scripts(colcon_install):
    declared = console_scripts_from_setup_py(REPO / 'setup.py')
    prefix = colcon_install['install'] / PACKAGE
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE).is_file()
    assert (prefix / 'share' / PACKAGE / 'package.xml').is_file()
    assert _installed_console_scripts(prefix) == declared
    libexec = prefix / 'lib' / PACKAGE
    for name in declared:
        exe = libexec / name
        assert exe.is_file(), f'{exe} missing (setup.cfg script_dir?)'
        assert os.access(exe, os.X_OK), f'{exe} not executable'


@pytest.mark.ros     # the node scripts import rclpy
def test_installed_console_scripts_start_with_help(colcon_install):
    declared = console_scripts_from_setup_py(REPO / 'setup.py')
    setup_bash = colcon_install['install'] / 'setup.bash'
    assert setup_bash.is_file()
    libexec = colcon_install['install'] / PACKAGE / 'lib' / PACKAGE
    failures = []
    for name, target in declared.items():
        exe = libexec / name
        # Run from an unrelated directory so that nothing is imported from the source tree.
        proc = _bash(f'source "{setup_bash}" && "{exe}" --help',
                     colcon_install['env'], cwd=colcon_install['ws'])
        if proc.returncode != 0:
            failures.append(f'{name} ({target}) --help exited {proc.returncode}:\n'
                            f'{proc.stdout[-1500:]}{proc.stderr[-1500:]}')
        elif not (proc.stdout + proc.stderr).strip():
            failures.append(f'{name} --help printed nothing')
    assert not failures, '\n\n'.join(failures)


def test_installed_package_finds_installed_fastdds_profile(colcon_install):
    share_xml = (colcon_install['install'] / PACKAGE / 'share' / PACKAGE / 'config'
                 / 'fastdds_loopback.xml')
    assert share_xml.is_file(), 'config/*.xml not installed to share/<pkg>/config'
    proc = _bash(
        f'source "{colcon_install["install"] / "setup.bash"}" && "{sys.executable}" -c '
        '"import rollover_kinematics.graph.ros_env as r; print(r.__file__); '
        'print(r.fastdds_profile_path())"',
        colcon_install['env'], cwd=colcon_install['ws'])
    assert proc.returncode == 0, proc.stderr[-3000:]
    module_file, profile = proc.stdout.split()[-2:]
    install = str(colcon_install['install'].resolve())
    assert module_file.startswith(install), f'imported {module_file}, not the installed module'
    assert Path(profile) == share_xml.resolve()


def test_installed_scenario_parameter_files(colcon_install):
    """config/scenarios/*.yaml (simulate --scenario's parameter files) are installed."""
    share = colcon_install['install'] / PACKAGE / 'share' / PACKAGE / 'config' / 'scenarios'
    shipped = sorted(p.name for p in (REPO / 'config' / 'scenarios').glob('*.yaml'))
    assert shipped and sorted(p.name for p in share.glob('*.yaml')) == shipped
    for name in shipped:
        assert (share / name).read_text() == (REPO / 'config' / 'scenarios' / name).read_text()
