"""`report` builds for each of the five simulated scenarios (simulate -> reconstruct -> report,
from the command line), with the impacts that the scenario's own truth has."""
from __future__ import annotations

import re

import numpy as np
import pytest

from rollover_kinematics.commands.main import main
from rollover_kinematics.core.cfc import cfc_filter
from rollover_kinematics.core.constants import STANDARD_GRAVITY
from rollover_kinematics.core.impacts import detect_impacts
from rollover_kinematics.io.outputs import read_truth
from rollover_kinematics.sim.scenarios import SCENARIOS

pytest.importorskip('matplotlib')
pytestmark = pytest.mark.slow          # five reports: about 40 s on this 2-core machine

# Short records (s) that still hold at least one impact of each (sim/scenarios.py).
DURATION_S = {'dolly': 1.5, 'curb_trip': 1.5, 'soil_trip': 1.5, 'ditch': 2.0, 'corkscrew': 1.6}
RATE_HZ = 10000.0        # the lowest rate the scenarios' gyro CFC 1000 allows


def _truth_impacts(sim) -> np.ndarray:
    """Impact times (s from the first sample) of the bag's truth: |a_world + g z| at CFC 60."""
    truth = read_truth(sim)
    t = (truth.stamps_ns - truth.stamps_ns[0]) * 1e-9
    force = truth.accel_world + np.array([0.0, 0.0, STANDARD_GRAVITY])
    return detect_impacts(t, cfc_filter(force, 60.0, RATE_HZ)).times_s


@pytest.mark.parametrize('name', list(SCENARIOS))
def test_report_of_each_scenario(name, tmp_path):
    assert set(DURATION_S) == set(SCENARIOS)
    sim, rec, params, out = (tmp_path / n for n in ('sim', 'rec', 'params.yaml', 'report'))
    assert main(['simulate', '--scenario', name, '--duration', str(DURATION_S[name]),
                 '--rate', str(RATE_HZ), '--noise', 'realistic', '-o', str(sim),
                 '--params-out', str(params)]) == 0
    assert main(['reconstruct', str(sim), '-o', str(rec), '--params', str(params),
                 '--quiet']) == 0
    assert main(['report', str(rec), '-o', str(out), '--truth', str(sim)]) == 0
    assert len(list(out.glob('*.png'))) == 9                   # with truth_errors.png
    html = (out / 'index.html').read_text()
    found = [float(t) for t in re.findall(
        r'<tr><td class="num">\d+</td><td class="num">([0-9.]+)</td>', html)]
    expected = _truth_impacts(sim)
    assert expected.size >= 1
    np.testing.assert_allclose(found, expected, atol=0.002)
    assert '<th>bias window</th><td class="num">[0.000, ' in html
