"""Shared test helpers and the session's simulated and reconstructed bags."""
import hashlib
from pathlib import Path

import numpy as np
import pytest

from rollover_kinematics.core.constants import DEFAULT_STAMP_BASE_NS
from rollover_kinematics.core.pipeline import ImuSamples
from rollover_kinematics.core.record import reconstruct
from rollover_kinematics.io.params import default_config_path, load_params
from rollover_kinematics.sim import DollyScenario, simulate_dolly

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / 'shared'


@pytest.fixture
def repo() -> Path:
    return REPO


def pytest_collection_modifyitems(config, items):
    """For pytest-xdist's --dist loadgroup (`make test`): every `ros` test in one group, so
    one worker runs the ROS graphs one at a time while the other runs the rest, each other
    module in a group of its own (its module fixtures made once). Two graphs at once on
    this 2-core machine made their timing races fail (a consumer counted gone 2 messages
    before its end, a kill -9 partial without metadata, hangs past the run timeout)."""
    for item in items:
        group = 'ros' if item.get_closest_marker('ros') else item.module.__name__
        item.add_marker(pytest.mark.xdist_group(group))


# --------------------------------------------------------------------------- session bags
# Made once per session (per xdist worker) in a tmp_path_factory directory and shared by
# every module that reads them: READ ONLY. A test that changes a bag copies it first
# (shutil.copytree); the session ends with an error naming a shared bag that changed.

def _digest(bag: Path) -> dict[str, str]:
    return {p.relative_to(bag).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(bag.rglob('*')) if p.is_file()}


def _shared(request, bag: Path) -> Path:
    before = _digest(bag)

    def unchanged() -> None:
        assert _digest(bag) == before, (
            f'a test changed the shared session bag {bag}: copy it (shutil.copytree) before '
            'changing it')
    request.addfinalizer(unchanged)
    return bag


@pytest.fixture(scope='session')
def sim_bag(request, tmp_path_factory) -> Path:
    """The dolly rollover simulated for 1 s at 10 kHz, no noise, seed 0 (`simulate_bag`)."""
    from rollover_kinematics.commands.simulate import simulate_bag
    bag = tmp_path_factory.mktemp('session_sim') / 'sim'
    simulate_bag(bag, 10000.0, 1.0, 'none', 0)
    return _shared(request, bag)


@pytest.fixture(scope='session')
def rec_bag(request, tmp_path_factory, sim_bag) -> Path:
    """`sim_bag` reconstructed offline with config/j2114_dolly.yaml (`reconstruct_bag`)."""
    from rollover_kinematics.commands.reconstruct import reconstruct_bag
    bag = tmp_path_factory.mktemp('session_rec') / 'rec'
    reconstruct_bag(sim_bag, bag, default_config_path('j2114_dolly.yaml'), '/imu/data_raw',
                    quiet=True)
    return _shared(request, bag)


@pytest.fixture(scope='session')
def sim_bag_3s(request, tmp_path_factory) -> Path:
    """As `sim_bag` for 3 s (the streaming graph's fault and signal cases)."""
    from rollover_kinematics.commands.simulate import simulate_bag
    bag = tmp_path_factory.mktemp('session_sim3') / 'sim'
    simulate_bag(bag, 10000.0, 3.0, 'none', 0)
    return _shared(request, bag)


# A 3 s simulated rollover and its direct reconstruction (import round trips; a test file
# may define its own `sim`).

@pytest.fixture(scope='module')
def sim():
    return simulate_dolly(DollyScenario(duration_s=3.0))


@pytest.fixture(scope='module')
def params():
    return load_params(default_config_path('j2114_dolly.yaml'))[0]


@pytest.fixture(scope='module')
def direct(sim, params):
    stamps = DEFAULT_STAMP_BASE_NS + np.round(sim.t * 1e9).astype(np.int64)
    return reconstruct(ImuSamples(stamps, sim.gyro_body, sim.accel_body), params)
