"""`rollover-kinematics export`: CSV and MADYMO files of a reconstructed simulated bag."""
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from rollover_kinematics.commands.main import main
from rollover_kinematics.commands.reconstruct import reconstruct_bag
from rollover_kinematics.commands.simulate import simulate_bag
from rollover_kinematics.core import quaternion as quat
from rollover_kinematics.io import cdr, outputs
from rollover_kinematics.io import exporters as ex
from rollover_kinematics.io.bag import read_topic_raw
from rollover_kinematics.io.params import default_config_path

PAPER_Q0 = (0.9799247, -0.1993679, 0.0, 0.0)   # paper's value, sign of q1 for REP-103 roll +23


@pytest.fixture(scope='module')
def bags(sim_bag, rec_bag):
    return sim_bag, rec_bag      # conftest: 1 s at 10 kHz, reconstructed with j2114_dolly


def _export(tmp_path, rec, name, *args):
    out = tmp_path / name
    assert main(['export', str(rec), '-o', str(out), *args]) == 0
    return out


def test_csv_parsed_back_equals_bag_arrays(bags, tmp_path):
    _, rec = bags
    out = _export(tmp_path, rec, 'rec.csv', '--format', 'csv')
    text = out.read_text()
    header = [ln for ln in text.splitlines() if ln.startswith('#')]
    assert any('source bag:' in ln and str(rec) in ln for ln in header)
    assert any('REP-103' in ln for ln in header) and any('m/s^2' in ln for ln in header)
    names, data = ex.read_csv(out)
    col = {n: data[:, i] for i, n in enumerate(names)}
    assert names[:8] == ['t_s', 'x_m', 'y_m', 'z_m', 'q0', 'q1', 'q2', 'q3']

    odom = cdr.decode_odometry(read_topic_raw(rec, outputs.ODOMETRY_TOPIC)[1])
    acc = cdr.decode_accel_stamped(read_topic_raw(rec, outputs.ACCEL_TOPIC)[1])
    acc_b = cdr.decode_accel_stamped(read_topic_raw(rec, outputs.ACCEL_BODY_TOPIC)[1])
    euler = cdr.decode_vector3_stamped(read_topic_raw(rec, outputs.EULER_TOPIC)[1])
    n = odom.stamps_ns.size
    assert data.shape[0] == n == 10001
    np.testing.assert_array_equal(col['t_s'], (odom.stamps_ns - odom.stamps_ns[0]) / 1e9)
    pos = np.column_stack([col['x_m'], col['y_m'], col['z_m']])
    np.testing.assert_array_equal(pos, odom.position)
    q_paper = np.column_stack([col[f'q{i}'] for i in range(4)])
    np.testing.assert_allclose(q_paper, quat.conjugate(outputs.wxyz(odom.orientation)),
                               rtol=0, atol=1e-14)
    # degrees in the file: exactly np.degrees of the bag's radians
    np.testing.assert_array_equal(np.column_stack(
        [col['roll_deg'], col['pitch_deg'], col['yaw_deg']]), np.degrees(euler.vector))
    v_world = quat.rotate(outputs.wxyz(odom.orientation), odom.linear)
    np.testing.assert_allclose(np.column_stack([col['vx_m_s'], col['vy_m_s'], col['vz_m_s']]),
                               v_world, rtol=0, atol=1e-12)
    for frame, msg in (('world', acc), ('body', acc_b)):
        np.testing.assert_array_equal(
            np.column_stack([col[f'a{a}_{frame}_m_s2'] for a in 'xyz']), msg.linear)
    np.testing.assert_array_equal(
        np.column_stack([col[f'w{a}_body_deg_s'] for a in 'xyz']), np.degrees(odom.angular))
    np.testing.assert_array_equal(
        np.column_stack([col[f'alpha{a}_body_deg_s2'] for a in 'xyz']),
        np.degrees(acc_b.angular))
    # the simulated dolly: 3 s = 0 ... 1.0 s, rolling away from the dolly after 0.5 s
    assert col['t_s'][-1] == 1.0
    assert col['roll_unwrapped_deg'][-1] > 100.0


def test_paper_euler_parameters_on_the_dolly(bags):
    _, rec = bags
    series = ex.read_results(rec)
    # q_world_base of roll +23 deg is (cos 11.5, +sin 11.5, 0, 0); the paper's is its conjugate
    np.testing.assert_allclose(series.q_world_base[0], [PAPER_Q0[0], -PAPER_Q0[1], 0, 0],
                               atol=1e-7)
    np.testing.assert_allclose(series.paper_euler_parameters[0], PAPER_Q0, atol=1e-7)
    np.testing.assert_allclose(np.abs(series.paper_euler_parameters[0]),
                               (0.9799247, 0.1993679, 0, 0), atol=1e-7)   # paper's magnitudes
    for s in (series, ex.to_j211(series)):
        np.testing.assert_allclose(np.linalg.norm(s.paper_euler_parameters, axis=1), 1.0,
                                   atol=1e-12)
    # roll is about x, which both axis sets share: the same Euler parameters in J211
    np.testing.assert_allclose(ex.to_j211(series).paper_euler_parameters[0], PAPER_Q0,
                               atol=1e-7)
    # paper's eq. 6 with the paper's q maps world to body: gravity direction on the dolly
    m = quat.to_rotation_matrix(series.paper_euler_parameters[0])
    np.testing.assert_allclose(m @ [0, 0, 1.0], [0, np.sin(np.radians(23)),
                                                 np.cos(np.radians(23))], atol=1e-7)


def test_j211_axes_round_trip_and_rotation(bags, tmp_path):
    _, rec = bags
    s = ex.read_results(rec)
    j = ex.to_j211(s)
    back = ex.to_j211(j)
    assert j.axes == 'j211' and back.axes == 'rep103'
    for name in ('position_world', 'q_world_base', 'rpy', 'velocity_world', 'velocity_base',
                 'accel_world', 'accel_base', 'gyro_base', 'alpha_base', 'alpha_world',
                 'specific_force_base'):
        np.testing.assert_array_equal(getattr(back, name), getattr(s, name), err_msg=name)
    # q_j211 = r q r* rotates J211 body vectors into the J211 world frame
    rng = np.random.default_rng(1)
    v_base = rng.normal(size=(len(s.t), 3))
    flip = np.array([1.0, -1.0, -1.0])
    np.testing.assert_allclose(quat.rotate(j.q_world_base, v_base * flip),
                               quat.rotate(s.q_world_base, v_base) * flip, atol=1e-12)
    # body velocity and world velocity stay consistent in J211
    np.testing.assert_allclose(quat.rotate(j.q_world_base, j.velocity_base), j.velocity_world,
                               atol=1e-12)
    # Euler angles of J211 are those of its quaternion (roll same, pitch and yaw negated)
    np.testing.assert_allclose(np.sin(quat.to_rpy(j.q_world_base) - j.rpy), 0, atol=1e-9)
    # gravity-free vertical acceleration: J211 z is down
    np.testing.assert_array_equal(j.accel_world[:, 2], -s.accel_world[:, 2])
    out = _export(tmp_path, rec, 'j211.csv', '--format', 'csv', '--axes', 'j211',
                  '--angles', 'rad')
    names, data = ex.read_csv(out)
    col = {n: data[:, i] for i, n in enumerate(names)}
    np.testing.assert_array_equal(col['y_m'], -s.position_world[:, 1])
    np.testing.assert_array_equal(col['z_m'], -s.position_world[:, 2])
    np.testing.assert_array_equal(col['pitch_rad'], -s.rpy[:, 1])
    assert '# axes: SAE J211' in out.read_text()[:3000]


def test_madymo_include_parses_with_right_tables(bags, tmp_path):
    _, rec = bags
    s = ex.read_results(rec)
    out = _export(tmp_path, rec, 'motion.xml', '--format', 'madymo', '--rate', '1000',
                  '--with-angles', '--id-start', '101')
    root = ET.parse(out).getroot()
    assert root.tag == 'MADYMO_INCLUDE' and root.get('RELEASE', '').startswith('R20')
    text = out.read_text()
    assert 'mtd_3d.dtd' in text and 'conjugate' in text
    funcs = root.findall('FUNCTION.XY')
    names = [f.get('NAME') for f in funcs]
    assert names == ['CG_D1_X', 'CG_D2_Y', 'CG_D3_Z', 'CG_EP0', 'CG_EP1', 'CG_EP2', 'CG_EP3',
                     'CG_ROLL', 'CG_PITCH', 'CG_YAW']
    assert [int(f.get('ID')) for f in funcs] == list(range(101, 111))
    idx = ex.decimation_indices(s.t, rate_hz=1000.0)
    assert len(idx) == 1001 and idx[-1] == len(s.t) - 1
    tables = ex.read_madymo(out)
    ep = s.paper_euler_parameters
    expected = {'CG_D1_X': s.position_world[:, 0], 'CG_D2_Y': s.position_world[:, 1],
                'CG_D3_Z': s.position_world[:, 2], 'CG_EP0': ep[:, 0], 'CG_EP1': ep[:, 1],
                'CG_EP2': ep[:, 2], 'CG_EP3': ep[:, 3], 'CG_ROLL': np.unwrap(s.rpy[:, 0]),
                'CG_PITCH': s.rpy[:, 1], 'CG_YAW': s.rpy[:, 2]}
    for f in funcs:
        assert f.find('TABLE').get('TYPE') == 'XY_PAIR'
        assert f.find('TABLE').text.lstrip().startswith('| XI YI |')
    for name, values in expected.items():
        _, table = tables[name]
        assert table.shape == (1001, 2), name
        np.testing.assert_array_equal(table[:, 0], s.t[idx])
        np.testing.assert_array_equal(table[:, 1], values[idx])
    eps = np.column_stack([tables[f'CG_EP{i}'][1][:, 1] for i in range(4)])
    np.testing.assert_allclose(np.linalg.norm(eps, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(eps[0], PAPER_Q0, atol=1e-7)


@pytest.mark.slow
def test_madymo_without_decimation_has_every_row(bags, tmp_path):
    _, rec = bags
    out = _export(tmp_path, rec, 'all.xml', '--format', 'madymo')
    tables = ex.read_madymo(out)
    assert sorted(tables) == sorted(['CG_D1_X', 'CG_D2_Y', 'CG_D3_Z', 'CG_EP0', 'CG_EP1',
                                     'CG_EP2', 'CG_EP3'])
    assert all(t.shape == (10001, 2) for _, t in tables.values())
    every = _export(tmp_path, rec, 'every.xml', '--format', 'madymo', '--every', '3')
    assert all(t.shape == (3335, 2) for _, t in ex.read_madymo(every).values())


def test_export_errors(bags, tmp_path, capsys):
    sim, rec = bags
    out = tmp_path / 'x.csv'
    assert main(['export', str(sim), '--format', 'csv', '-o', str(out)]) == 2
    err = capsys.readouterr().err
    assert 'not a reconstruction output bag' in err and '/rollover/odometry' in err
    assert str(sim) in err and not out.exists()
    assert main(['export', str(tmp_path / 'nope'), '--format', 'csv', '-o', str(out)]) == 2
    assert 'does not exist' in capsys.readouterr().err
    out.write_text('keep me')
    assert main(['export', str(rec), '--format', 'csv', '-o', str(out)]) == 2
    assert 'exists already' in capsys.readouterr().err and out.read_text() == 'keep me'
    assert main(['export', str(rec), '--format', 'csv', '-o', str(out), '--force']) == 0
    assert out.read_text().startswith('# rollover_kinematics')
    assert main(['export', str(rec), '--format', 'csv', '-o', str(out), '--force',
                     '--every', '0']) == 2
    assert '--every' in capsys.readouterr().err
    assert main(['export', str(rec), '--format', 'csv', '-o',
                     str(tmp_path / 'no' / 'dir.csv')]) == 2
    assert [p.name for p in tmp_path.iterdir()] == ['x.csv']   # no partial files left


def test_a_cut_recording_is_exported_at_the_stamps_all_topics_have(bags, tmp_path, capsys):
    """A recorder killed mid-run leaves topics of different lengths (each its last chunk)."""
    from rollover_kinematics.io.bag import list_topics, read_topic_raw
    from rollover_kinematics.io.cdr import CdrBlock
    from rollover_kinematics.io.mcap_writer import TopicArrays, write_rosbag2_mcap
    _, rec = bags
    cut = {'/rollover/odometry': 9000, '/rollover/accel': 7000, '/rollover/accel_body': 8000,
           '/rollover/euler': 10001}
    topics = []
    for topic, (msgtype, _) in list_topics(rec).items():
        log, payloads, _ = read_topic_raw(rec, topic)
        n = cut.get(topic, len(payloads))
        topics.append(TopicArrays(topic, msgtype, log[:n], CdrBlock.from_messages(payloads[:n])))
    write_rosbag2_mcap(tmp_path / 'cut', topics)
    from rollover_kinematics.io.exporters import read_results
    series = read_results(tmp_path / "cut")
    full = read_results(rec)
    assert series.stamps_ns.size == 7000
    np.testing.assert_array_equal(series.stamps_ns, full.stamps_ns[:7000])
    np.testing.assert_array_equal(series.position_world, full.position_world[:7000])
    assert 'using the 7000 stamps all of them have' in capsys.readouterr().err


def test_kinematics_from_bag_is_read_results(tmp_path):
    """One reader of an output bag: the core's Kinematics come from `read_results`."""
    sim, rec = tmp_path / 'sim', tmp_path / 'rec'
    simulate_bag(sim, 10000.0, 0.5, 'none', 0)
    written = reconstruct_bag(sim, rec, default_config_path('j2114_dolly.yaml'),
                              '/imu/data_raw', quiet=True).kinematics
    kin = ex.kinematics_from_bag(rec)
    series = ex.read_results(rec)
    assert all(np.array_equal(a, b) for a, b in zip(kin, series.kinematics()))
    for name in ('stamps_ns', 'rpy', 'position_world', 'velocity_base', 'accel_world',
                 'accel_base', 'gyro_base'):
        np.testing.assert_array_equal(getattr(kin, name), getattr(written, name), err_msg=name)
    np.testing.assert_allclose(kin.q_world_base, written.q_world_base, rtol=0, atol=1e-15)
    np.testing.assert_allclose(kin.velocity_world, written.velocity_world, rtol=0, atol=1e-12)
    with pytest.raises(ex.ExportError, match='REP-103'):
        ex.to_j211(series).kinematics()


# --------------------------------------------------------------------------- time from T0
@pytest.fixture(scope='module')
def imported_rec(tmp_path_factory):
    """A lab's CSV of the dolly with 0.2 s before T0 (t from -0.2 s), imported (T0 at the
    default stamp base 2026-01-01T00:00:00Z) and reconstructed."""
    from fixtures_import import dolly_csv_columns, write_csv

    from rollover_kinematics.sim import DollyScenario, simulate_dolly

    root = tmp_path_factory.mktemp('t0')
    columns = dolly_csv_columns(simulate_dolly(DollyScenario(duration_s=1.0)))
    columns['time [s]'] = columns['time [s]'] - 0.2
    write_csv(root / 'dolly.csv', columns)
    assert main(['import', str(root / 'dolly.csv'), '-o', str(root / 'imu'), '--quiet',
                 '--accel-columns', 'ax,ay,az', '--gyro-columns', 'wx,wy,wz']) == 0
    assert main(['reconstruct', str(root / 'imu'), '-o', str(root / 'rec'), '--params',
                 str(default_config_path('j2114_dolly.yaml')), '--quiet']) == 0
    return root / 'rec'


def test_exports_count_from_t0_with_pre_trigger_samples_negative(imported_rec, tmp_path):
    t0 = 1_767_225_600_000_000_000
    series = ex.read_results(imported_rec)
    assert series.timing.from_t0 and series.timing.origin_ns == t0
    np.testing.assert_array_equal(series.t, (series.stamps_ns - t0) / 1e9)
    assert series.t[0] == pytest.approx(-0.2, abs=1e-9) and series.t[-1] == pytest.approx(0.8)
    out = _export(tmp_path, imported_rec, 'rec.csv', '--format', 'csv')
    header = [ln[2:] for ln in out.read_text().splitlines() if ln.startswith('#')]
    assert header[2].startswith("t_s: s from T0 (2026-01-01T00:00:00Z): the test's time zero "
                                f'(header stamp {t0} ns, from the import); samples before T0 '
                                '(pre-trigger) are negative')
    assert '  t_s: s, s from T0 (2026-01-01T00:00:00Z)' in header
    assert f'T0 (test time zero): header stamp {t0} ns = 2026-01-01T00:00:00Z' in header
    assert any(ln.startswith('command: rollover-kinematics reconstruct ') for ln in header)
    assert any(ln.startswith(f'  {imported_rec.parent}/imu/imu.mcap: sha256 ') for ln in header)
    assert any(ln.startswith('imported from (csv, axes j211: x -> +x, y -> -y, z -> -z): ')
               for ln in header)
    assert '      initial_orientation_rpy_deg: [23.0, 0.0, 0.0]' in header   # the parameters
    assert '      # point_names: []   (empty: the default; ROS 2 reads [] as not set)' in header
    _, data = ex.read_csv(out)
    np.testing.assert_array_equal(data[:, 0], series.t)
    xml = _export(tmp_path, imported_rec, 'rec.xml', '--format', 'madymo')
    table = ex.read_madymo(xml)['CG_D1_X'][1]
    np.testing.assert_array_equal(table[:, 0], series.t)
    text = xml.read_text()
    assert 'XI = time, s from T0 (2026-01-01T00:00:00Z)' in text
    assert 'command: rollover-kinematics reconstruct ' in text and '- -params' in text


def test_without_t0_exports_count_from_the_first_sample_and_say_so(bags, tmp_path):
    _, rec = bags
    series = ex.read_results(rec)
    assert not series.timing.from_t0 and series.t[0] == 0.0
    header = [ln[2:] for ln in _export(tmp_path, rec, 'a.csv', '--format', 'csv')
              .read_text().splitlines() if ln.startswith('#')]
    assert header[2].startswith('t_s: s from the first sample (2026-01-01T00:00:00Z): the bag '
                                'records no T0')
    assert 'T0: not known (no import record in the input)' in header
    stamp = int(series.stamps_ns[0])
    assert f'first sample stamp: {stamp} ns (t_s = 0.0)' in header       # no numpy repr
    madymo = _export(tmp_path, rec, 'a.xml', '--format', 'madymo').read_text()
    assert f'first sample stamp: {stamp} ns = time 0.0 s' in madymo
    bare = series._replace(provenance=None, time=None)        # a bag without any record
    ex.write_csv(bare, tmp_path / 'b.csv')
    text = (tmp_path / 'b.csv').read_text()
    assert '# provenance: none recorded in the bag' in text
    assert '# t_s: s from the first sample' in text


def whole_table_rows(cols, idx, sep):
    """The number rows as the exporters wrote them before they wrote by blocks: one table of
    the whole record, each number its Python repr."""
    table = np.column_stack([np.asarray(c, dtype=float)[idx] for c in cols]).tolist()
    return ''.join(sep.join(map(repr, row)) + '\n' for row in table)


def test_numbers_are_written_as_their_shortest_repr():
    table = np.array([[0.0, -0.0, 0.1, 1e-05], [1e16, 0.1 + 0.2, -123456.789, 5e-324],
                      [np.nan, np.inf, -np.inf, 2.0 ** 0.5]])
    assert ex.format_rows(table, ',') == ('0.0,-0.0,0.1,1e-05\n'
                                          '1e+16,0.30000000000000004,-123456.789,5e-324\n'
                                          'nan,inf,-inf,1.4142135623730951\n')
    assert ex.format_rows(table[:, :2], ' ') == '0.0 -0.0\n1e+16 0.30000000000000004\nnan inf\n'
    assert ex.format_rows(np.empty((0, 3)), ',') == ''
    rng = np.random.default_rng(5)
    values = rng.normal(size=(500, 7)) * 10.0 ** rng.integers(-20, 20, size=(500, 7))
    assert ex.format_rows(values, ',') == whole_table_rows(values.T, np.arange(500), ',')


@pytest.mark.parametrize('args', [('--format', 'csv'),
                                  ('--format', 'csv', '--axes', 'j211', '--angles', 'rad'),
                                  ('--format', 'csv', '--every', '3')])
def test_csv_rows_by_blocks_are_those_of_the_whole_table(bags, tmp_path, args):
    """Over more than one block (BLOCK_ROWS): the data rows of the file are those of the
    whole-table writer over the whole record's columns."""
    _, rec = bags
    series = ex.in_axes(ex.read_results(rec), 'j211' if 'j211' in args else 'rep103')
    assert len(series.t) > ex.BLOCK_ROWS
    idx = ex.decimation_indices(series.t, 3 if '--every' in args else None)
    cols = ex.export_columns(series, 'rad' if 'rad' in args else 'deg')
    lines = _export(tmp_path, rec, 'a.csv', *args).read_text().splitlines(keepends=True)
    body = [ln for ln in lines if not ln.startswith('#')]
    assert body[0] == ','.join(c.name for c in cols) + '\n'
    assert ''.join(body[1:]) == whole_table_rows([c.values for c in cols], idx, ',')


def test_madymo_tables_by_blocks_are_those_of_the_whole_table(bags, tmp_path):
    _, rec = bags
    series = ex.read_results(rec)
    text = _export(tmp_path, rec, 'a.xml', '--format', 'madymo', '--with-angles').read_text()
    idx = np.arange(len(series.t))
    tables = text.split('<![CDATA[| XI YI |\n')[1:]
    functions = ex.madymo_functions(series, with_angles=True)
    assert len(tables) == len(functions) == 10
    for table, (name, _, values) in zip(tables, functions):
        assert table.split(']]>')[0] == whole_table_rows([series.t, values], idx, ' '), name
