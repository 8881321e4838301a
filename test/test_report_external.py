"""balancin_report scoring EXTERNAL estimators (sensor_msgs/Imu topics with an
orientation that are not the graph's own, and ``--estimator TOPIC``) on synthetic
bags whose figures the test computes itself from the data it writes."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from geometry_msgs.msg import Vector3Stamped
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu, JointState

from balancin_bringup import bagio

RATE, N, G = 100.0, 3000, 9.80665  # 30 s at 100 Hz
SETTLE = 10.0  # the report's default --settle
FILTERS = ['kalman', 'bias_kalman']  # run.json: kalman on the root names, bias_kalman/...
SIG_EXT = 0.0015  # sqrt(orientation_covariance[0]) of the external estimator [rad]
N_AFTER = 100  # samples the no-truth estimator publishes after the truth has ended
DEG = 180.0 / math.pi
EXT = '/external/imu/data'
CAMERA = '/camera/imu'  # an Imu without orientation (orientation_covariance[0] = -1)
ZEROQ = '/zeroq/imu'  # covariance 0 but an all-zero quaternion: no orientation either
OWN_WITH_ORIENTATION = (  # the graph's own Imu topics, all given a real orientation here
    'imu/data',
    'bias_kalman/imu/data',
    'consider/imu/data',  # a filter kind not in run.json's filters
    'balancin/ground_truth/imu',
)


# --------------------------------------------------------------------------- the synthetic data
def stamp_of(i):
    return divmod(int(round(i * 1e9 / RATE)), 1_000_000_000)


def t_of(i):
    """The stamp of sample i in seconds, as the report reads it (sec + 1e-9 nanosec)."""
    sec, nsec = stamp_of(i)
    return sec + 1e-9 * nsec


def stamp(m, i):
    m.header.stamp.sec, m.header.stamp.nanosec = stamp_of(i)


def truth(chain, i):
    """(theta, omega) of the chain's ground truth at sample i."""
    t = i / RATE
    if chain == '/':
        return 0.1 * math.sin(0.5 * t), 0.05 * math.cos(0.5 * t)
    return 0.08 * math.sin(0.7 * t + 0.3), 0.056 * math.cos(0.7 * t + 0.3)


def kalman_error(i):
    return 0.002 * math.sin(1.3 * i / RATE) + 0.001


def ext_error(i):
    """Error of the external estimator [rad]: |e| exceeds 3 SIG_EXT = 4.5 mrad on part
    of each period (e > 4.5 mrad where sin > 0.875)."""
    return 0.004 * math.sin(1.7 * i / RATE) + 0.001


def gx1_ext_error(i):
    return -0.003 * math.cos(0.9 * i / RATE) - 0.0005


def latency_ns(i):
    """Wall receive time of the external estimate minus that of the truth [ns]."""
    return 2_000_000 + (i % 4) * 1_000_000 + (i % 7) * 100_000


def recv_truth(i):
    return 10**9 + i * 10**7


def quat(theta, scale=1.0):
    """(x, y, z, w) of a rotation theta about x (the pivot axis), times ``scale``."""
    return tuple(scale * v for v in (math.sin(theta / 2), 0.0, 0.0, math.cos(theta / 2)))


NAN, INF = float('nan'), float('inf')


def is_nan_sample(i):
    return i % 20 in (3, 13)


def is_non_unit_sample(i):
    return i % 7 == 0


def is_slightly_off_sample(i):
    # | |q| - 1 | = 5e-4: within the tolerance 1e-3 of a unit quaternion, still used
    return i % 7 == 1


GAP = range(1500, 1550)
WARMUP = 200


def ext_sample(chain='/', err=ext_error, var=SIG_EXT**2, first=0, last=N, skip=()):
    """A clean estimator: theta_true + err(i) for first <= i < last, i not in skip."""

    def sample(i):
        if not first <= i < last or i in skip:
            return None
        return (*quat(truth(chain, i)[0] + err(i)), var)

    return sample


def nan_sample(i):
    if i >= N:
        return None
    x, y, z, w = quat(truth('/', i)[0] + ext_error(i))
    if i % 20 == 3:
        x = NAN
    elif i % 20 == 13:
        w = INF
    return x, y, z, w, SIG_EXT**2


def non_unit_sample(i):
    if i >= N:
        return None
    scale = 1.1 if is_non_unit_sample(i) else (1.0005 if is_slightly_off_sample(i) else 1.0)
    return (*quat(truth('/', i)[0] + ext_error(i), scale), SIG_EXT**2)


def no_truth_sample(i):
    # N + N_AFTER samples: the last N_AFTER are stamped after the last truth stamp
    return (*quat(truth('/', min(i, N - 1))[0] + ext_error(i)), SIG_EXT**2)


def all_bad_sample(i):
    if i >= N:
        return None
    q = (NAN, 0.0, 0.0, 1.0) if i % 2 == 0 else quat(truth('/', i)[0], 1.1)
    return (*q, SIG_EXT**2)


YAW = math.radians(250.0)  # cos(YAW / 2) < 0: q and -q, the same rotation


def yawed_sample(i):
    """q_z(YAW) * q_x(theta): the estimator's heading is arbitrary, its tilt that of EXT."""
    if i >= N:
        return None
    sx, _, _, cx = quat(truth('/', i)[0] + ext_error(i))
    sz, cz = math.sin(YAW / 2), math.cos(YAW / 2)
    return cz * sx, sz * sx, sz * cx, cz * cx, SIG_EXT**2


def zeroq_sample(i):
    return (0.0, 0.0, 0.0, 0.0, 0.0) if i < N else None


def warmup_sample(i):
    """No orientation (REP-145) for the first 2 s, then as EXT."""
    if i >= N:
        return None
    return (0.0, 0.0, 0.0, 1.0, -1.0) if i < WARMUP else ext_sample()(i)


def camera_sample(i):
    # REP-145: no orientation; the quaternion is left at identity (not zero)
    return (0.0, 0.0, 0.0, 1.0, -1.0) if i < N else None


def write_bag(path, externals=None, chains=('/',), n_extra=0):
    """The graph's topics per chain (truth, raw IMU, the kalman and bias_kalman outputs
    with real orientations, a consider filter's imu/data, the ground-truth IMU), and
    ``externals`` {topic: sample(i) -> None | (qx, qy, qz, qw, var)} for
    i < N + n_extra, received latency_ns(i) after the truth of the same stamp."""
    externals = externals or {}
    rngs = {p: np.random.default_rng(1 + k) for k, p in enumerate(chains)}  # root: as alone
    w = bagio.BagWriter(path)
    for p in chains:
        w.add_topic(p + 'balancin/ground_truth', 'sensor_msgs/msg/JointState')
        w.add_topic(p + 'balancin/estimate', 'sensor_msgs/msg/JointState')
        w.add_topic(p + 'bias_kalman/balancin/estimate', 'sensor_msgs/msg/JointState')
        w.add_topic(p + 'imu/data_raw', 'sensor_msgs/msg/Imu')
        for t in OWN_WITH_ORIENTATION:
            w.add_topic(p + t, 'sensor_msgs/msg/Imu')
        for t in ('imu/gyro_bias', 'bias_kalman/imu/gyro_bias', 'imu/gyro_bias_true'):
            w.add_topic(p + t, 'geometry_msgs/msg/Vector3Stamped')
    for topic in externals:
        w.add_topic(topic, 'sensor_msgs/msg/Imu')

    m, raw = Imu(), Imu()  # reused: a new Imu costs 5x its serialisation
    raw.orientation_covariance[0] = -1.0

    def imu(i, q, var):
        stamp(m, i)
        m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w = q
        m.orientation_covariance[0] = var
        return serialize_message(m)

    def joint(i, th, om):
        js = JointState(name=['seesaw_joint'], position=[th], velocity=[om], effort=[0.0])
        stamp(js, i)
        return serialize_message(js)

    for i in range(N + n_extra):
        for p in chains if i < N else ():
            th, om = truth(p, i)
            w.write(p + 'balancin/ground_truth', joint(i, th, om), recv_ns=recv_truth(i))
            stamp(raw, i)
            raw.angular_velocity.x = om + 0.01
            raw.linear_acceleration.y = G * math.sin(th) + rngs[p].normal(0, 0.05)
            raw.linear_acceleration.z = G * math.cos(th) + rngs[p].normal(0, 0.05)
            w.write(p + 'imu/data_raw', serialize_message(raw))
            for prefix, e, sig in (
                ('', kalman_error(i), 0.002),
                ('bias_kalman/', -0.5 * kalman_error(i), 0.003),
            ):
                w.write(
                    p + prefix + 'balancin/estimate',
                    joint(i, th + e, om),
                    recv_ns=recv_truth(i) + 3_000_000,
                )
                w.write(p + prefix + 'imu/data', imu(i, quat(th + e), sig**2))
                v = Vector3Stamped()
                stamp(v, i)
                v.vector.x = 0.009
                w.write(p + prefix + 'imu/gyro_bias', serialize_message(v))
            w.write(p + 'consider/imu/data', imu(i, quat(th + 0.0007), 1e-6))
            w.write(p + 'balancin/ground_truth/imu', imu(i, quat(th), 0.0))
            v = Vector3Stamped()
            stamp(v, i)
            v.vector.x = 0.01
            w.write(p + 'imu/gyro_bias_true', serialize_message(v))
        for topic, sample in externals.items():
            s = sample(i)
            if s is not None:
                w.write(topic, imu(i, s[:4], s[4]), recv_ns=recv_truth(i) + latency_ns(i))
    w.close()


# --------------------------------------------------------------------------- what the report must give
T0, T1 = t_of(0), t_of(N - 1)  # the raw IMU's span
CUT = SETTLE if (T1 - T0) >= 2 * SETTLE else 0.5 * (T1 - T0)  # the report's convergence cut
T_CUT = T0 + CUT


def expected(indices, err, var=SIG_EXT**2):
    """The figures of an estimator whose usable samples are ``indices`` with error err(i)."""
    idx = [i for i in indices if t_of(i) >= T_CUT]
    e = np.array([err(i) for i in idx])
    out = {
        'scored': len(idx),
        'usable': len(list(indices)),
        'rms_error_rad': math.sqrt(np.mean(e**2)),
        'max_abs_error_rad': float(np.max(np.abs(e))),
    }
    if var > 0:
        sig = math.sqrt(var)
        # no error lies on the 3 sigma boundary, so the fraction cannot hinge on rounding
        assert np.min(np.abs(np.abs(e) - 3 * sig)) > 1e-8
        out['fraction_within_3sigma'] = float(np.mean(np.abs(e) <= 3 * sig))
        out['nees_mean'] = float(np.mean(e**2 / var))
    return out


def check_figures(row, want):
    assert row['scored'] == want['scored']
    assert row['usable'] == want['usable']
    assert row['rms_error_rad'] == pytest.approx(want['rms_error_rad'], rel=1e-9)
    assert row['max_abs_error_rad'] == pytest.approx(want['max_abs_error_rad'], rel=1e-9)
    if 'fraction_within_3sigma' in want:
        assert row['fraction_within_3sigma'] == pytest.approx(
            want['fraction_within_3sigma'], abs=1e-12
        )
        assert row['nees_theta']['mean'] == pytest.approx(want['nees_mean'], rel=1e-9)
        lo, hi = row['nees_theta']['band']
        assert 0 <= lo < hi
    assert 'error' not in row


def latency_want(indices):
    lat = np.array([latency_ns(i) for i in indices]) * 1e-6
    return {
        'samples': len(lat),
        'mean': float(lat.mean()),
        'p50': float(np.percentile(lat, 50)),
        'p95': float(np.percentile(lat, 95)),
        'max': float(lat.max()),
    }


def farrenkopf_sigma(profile='3dm_gx1', dt=1.0 / RATE):
    from balancin_imu.catalog import load_profile
    from balancin_kf.farrenkopf import steady_state
    from balancin_kf.noise import filter_noise

    nz = filter_noise(load_profile(profile), dt)
    return math.sqrt(steady_state(nz.sigma_v, nz.sigma_u, nz.sigma_theta_level(), dt).P_plus[0, 0])


def builtin(metrics, chain='/'):
    """The chain's figures without its external rows (what must not change)."""
    return {k: v for k, v in metrics['chains'][chain].items() if k != 'external'}


def run_report(*args):
    return subprocess.run(
        [sys.executable, '-m', 'balancin_bringup.report', *map(str, args)],
        env=os.environ,
        capture_output=True,
        text=True,
        timeout=120,
    )


def report(bag, out, *named, new_process=False):
    """Run balancin_report on ``bag`` (its console entry point in this process, or
    ``python -m balancin_bringup.report`` in a new one); (exit code, metrics.json,
    report.md, stderr)."""
    args = [str(bag), '--out', str(out)]
    for t in named:
        args += ['--estimator', t]
    if new_process:
        r = run_report(*args)
        rc, err = r.returncode, r.stderr
    else:
        from balancin_bringup import report as rep

        rc, err = rep.main(args), ''
    if rc != 0:
        return rc, None, None, err
    m = json.loads((out / 'metrics.json').read_text())
    return 0, m, (out / 'report.md').read_text(), err


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope='module')
def base_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp('ext')
    (d / 'run.json').write_text(json.dumps({'profile': '3dm_gx1', 'filters': FILTERS}))
    return d


@pytest.fixture(scope='module')
def clean(base_dir):
    """The bag without any external estimator (the reference for the built-in rows)."""
    from balancin_bringup import report as rep

    write_bag(base_dir / 'clean')
    m, _ = rep.analyze(base_dir / 'clean', json.loads((base_dir / 'run.json').read_text()))
    return json.loads(json.dumps(rep.json_safe(m)))  # as metrics.json holds it


@pytest.fixture(scope='module')
def with_ext(base_dir):
    """The same bag with the external estimator and an Imu topic without orientation."""
    write_bag(base_dir / 'ext', {EXT: ext_sample(), CAMERA: camera_sample, ZEROQ: zeroq_sample})
    rc, m, md, err = report(base_dir / 'ext', base_dir / 'ext_out')
    assert rc == 0, err
    return m, md


BAD = {
    '/bad_nan/imu/data': nan_sample,
    '/bad_norm/imu/data': non_unit_sample,
    '/bad_truth/imu/data': no_truth_sample,
    '/bad_stop/imu/data': ext_sample(last=N // 2),
    '/late/imu/data': ext_sample(first=2 * N // 3),
    '/bad_all/imu/data': all_bad_sample,
    '/vendor/imu/data': ext_sample(var=0.0),  # no covariance published
    '/early/imu/data': ext_sample(last=N // 6),  # every sample before the cut
    '/yawed/imu/data': yawed_sample,  # with a heading: the tilt is the same
    '/gappy/imu/data': ext_sample(skip=GAP),  # loses 50 messages in the middle
    '/warmup/imu/data': warmup_sample,  # no orientation until it has converged
    '/stop9/imu/data': ext_sample(last=N - 9),  # its last 9 samples missing: not flagged
    '/stop11/imu/data': ext_sample(last=N - 11),  # 11 missing: more than 10, stopped early
}
EMPTY = '/empty/imu/data'  # registered in the bag, no message
OWN = '/imu/data'  # the kalman filter's own output, named: scored like any other
NAMED = (CAMERA, '/not/in/bag', '/balancin/estimate', EMPTY, OWN)


@pytest.fixture(scope='module')
def with_bad(base_dir):
    """The clean external estimator beside every kind of bad one, and named topics:
    one without orientation, one not in the bag, one of another type, one without
    messages and one of the graph's own."""
    write_bag(
        base_dir / 'bad',
        {
            EXT: ext_sample(),
            CAMERA: camera_sample,
            ZEROQ: zeroq_sample,
            **BAD,
            EMPTY: lambda i: None,
        },
        n_extra=N_AFTER,
    )
    rc, m, md, err = report(base_dir / 'bad', base_dir / 'bad_out', *NAMED, new_process=True)
    assert rc == 0, err
    return m, md


# --------------------------------------------------------------------------- 1. found and scored
def test_external_estimator_is_found_and_scored_in_the_root_chain(with_ext, clean):
    m, md = with_ext
    ch = m['chains']['/']
    assert ch['convergence_cut_s'] == CUT == 10.0
    # found without being named; the graph's own Imu topics (with orientations here)
    # and the Imu without orientation are not scored
    assert set(ch['external']) == {EXT}
    assert not any('external' in c for p, c in m['chains'].items() if p != '/')
    e = ch['external'][EXT]
    assert e['named'] is False
    assert e['messages'] == N and e['raw_messages'] == N and e['missing_vs_raw'] == 0
    assert e['lost'] == 0 and e['rejected'] == {}
    want = expected(range(N), ext_error)
    check_figures(e, want)
    assert want['scored'] == 2000 and 0.5 < want['fraction_within_3sigma'] < 0.97
    sig = farrenkopf_sigma()
    assert ch['farrenkopf_sigma_rad'] == pytest.approx(sig, rel=1e-9)
    assert e['rms_over_farrenkopf'] == pytest.approx(want['rms_error_rad'] / sig, rel=1e-9)
    assert e['covariance_samples'] == 2000
    assert e['latency_ms'] == pytest.approx(latency_want(range(N)), rel=1e-9)
    assert 'stopped_early_s' not in e and 'started_late_s' not in e
    assert e['first_stamp_s'] == pytest.approx(T0) and e['last_stamp_s'] == pytest.approx(T1)
    # report.md: a row `(external)` in the estimation table, with its figures
    row = next(ln for ln in md.splitlines() if f'`{EXT}` (external)' in ln)
    cells = [c.strip() for c in row.strip('|').split('|')]
    assert cells[:3] == ['`/`', '3dm_gx1', f'`{EXT}` (external)']
    assert float(cells[3]) == pytest.approx(want['rms_error_rad'] * DEG, rel=1e-3)
    assert float(cells[4]) == pytest.approx(want['max_abs_error_rad'] * DEG, rel=1e-3)
    assert float(cells[9]) == pytest.approx(want['fraction_within_3sigma'], rel=1e-3)
    assert float(cells[10].split()[0]) == pytest.approx(want['nees_mean'], rel=1e-2)
    p50, p95 = (float(x) for x in cells[12].split('/'))
    lat = latency_want(range(N))
    assert p50 == pytest.approx(lat['p50'], rel=1e-2) and p95 == pytest.approx(lat['p95'], rel=1e-2)
    assert '## External estimators' in md
    assert f'| `/` | `{EXT}` | {N} | {N} | 0 | 2000 | - | - | scored |' in md
    # too small a published variance is explained
    assert f'`/` `{EXT}` (external): only {100 * want["fraction_within_3sigma"]:.1f} %' in md
    assert f'`{CAMERA}`' not in md.split('## Messages')[0]


def test_builtin_rows_do_not_change_with_an_external_topic(with_ext, clean):
    m, _ = with_ext
    assert builtin(m) == builtin(clean)
    for k in FILTERS:
        assert 'rms_error_rad' in clean['chains']['/'][k]  # the rows compared are there
    assert m['chains']['/']['kalman']['rms_error_rad'] == pytest.approx(
        math.sqrt(np.mean([kalman_error(i) ** 2 for i in range(1000, N)])), rel=1e-9
    )
    for t, e in clean['topics'].items():
        assert m['topics'][t] == e
    assert set(m['topics']) - set(clean['topics']) == {EXT, CAMERA, ZEROQ}


# --------------------------------------------------------------------------- 2. no orientation
def test_imu_without_orientation_is_scored_only_when_named(with_ext, with_bad):
    m, _ = with_ext
    assert CAMERA in m['topics'] and CAMERA not in m['chains']['/']['external']
    mb, md = with_bad
    e = mb['chains']['/']['external'][CAMERA]
    assert e['named'] is True
    assert e['messages'] == N
    assert e['rejected'] == {'no_orientation': N}
    assert e['usable'] == 0 and e['scored'] == 0
    assert 'no usable sample' in e['error'] and 'no_orientation' in e['error']
    assert 'rms_error_rad' not in e
    row = next(ln for ln in md.splitlines() if f'`{CAMERA}` (external)' in ln)
    assert row.split('|')[4].strip() == '-'  # RMS column: not scored


def test_named_topics_are_absolute_and_listed_once(with_bad, base_dir):
    from balancin_bringup import report as rep

    rd = bagio.open_bag(base_dir / 'bad')
    # no data: nothing carries an orientation, only the named topics are listed
    got = rep.estimator_topics(rd.topics, {}, ['/'], {'filters': FILTERS}, ['camera/imu', EXT, EXT])
    assert got == [(CAMERA, True), (EXT, True)]


# --------------------------------------------------------------------------- 3. bad input
def test_bad_bag_exits_0_and_changes_no_other_row(with_bad, with_ext, clean):
    mb, md = with_bad
    m, _ = with_ext
    assert builtin(mb) == builtin(clean)
    for t, e in clean['topics'].items():
        assert mb['topics'][t] == e
    ext = mb['chains']['/']['external']
    assert set(ext) == {EXT, *BAD, *NAMED}
    # the clean external estimator beside the bad ones: as in the bag without them
    strip = lambda e: {k: v for k, v in e.items() if k != 'color'}  # noqa: E731
    assert strip(ext[EXT]) == strip(m['chains']['/']['external'][EXT])
    assert [ext[t]['named'] for t in NAMED] == [True] * len(NAMED)
    assert not any(ext[t]['named'] for t in (EXT, *BAD))
    for t in ext:
        assert f'`{t}` (external)' in md


def test_nan_quaternions_are_left_out(with_bad):
    e = with_bad[0]['chains']['/']['external']['/bad_nan/imu/data']
    bad = [i for i in range(N) if is_nan_sample(i)]
    assert e['messages'] == N and e['rejected'] == {'nonfinite': len(bad)}
    check_figures(e, expected([i for i in range(N) if not is_nan_sample(i)], ext_error))
    assert e['lost'] == 0  # a sample with a bad quaternion is not a lost message
    assert e['latency_ms'] == pytest.approx(latency_want(range(N)), rel=1e-9)
    row = f'| `/` | `/bad_nan/imu/data` | {N} | {N} | 0 | {e["scored"]} | nonfinite {len(bad)} |'
    assert row in with_bad[1]


def test_non_unit_quaternions_are_left_out(with_bad):
    e = with_bad[0]['chains']['/']['external']['/bad_norm/imu/data']
    bad = [i for i in range(N) if is_non_unit_sample(i)]
    assert e['rejected'] == {'non_unit_quaternion': len(bad)}
    # |q| = 1.0005 is within the tolerance: used, and its tilt is that of q / |q|
    check_figures(e, expected([i for i in range(N) if not is_non_unit_sample(i)], ext_error))


def test_stamps_without_ground_truth_are_left_out(with_bad):
    e = with_bad[0]['chains']['/']['external']['/bad_truth/imu/data']
    assert e['messages'] == N + N_AFTER
    assert e['rejected'] == {'no_truth': N_AFTER}
    check_figures(e, expected(range(N), ext_error))
    assert 'stopped_early_s' not in e and 'started_late_s' not in e
    assert e['last_stamp_s'] == pytest.approx(T1)


def test_estimator_that_stops_halfway(with_bad):
    mb, md = with_bad
    e = mb['chains']['/']['external']['/bad_stop/imu/data']
    half = N // 2
    assert e['messages'] == half and e['missing_vs_raw'] == N - half
    assert e['rejected'] == {} and e['lost'] == 0
    # the missing span: samples half .. N-1, i.e. t_of(N - 1) - t_of(half - 1)
    assert e['stopped_early_s'] == pytest.approx((N - half) / RATE, abs=1e-6)
    assert 'started_late_s' not in e
    check_figures(e, expected(range(half), ext_error))  # after the cut: 10 s .. 14.99 s
    assert e['scored'] == half - 1000
    assert e['latency_ms'] == pytest.approx(latency_want(range(half)), rel=1e-9)
    row = next(ln for ln in md.splitlines() if ln.startswith('| `/` | `/bad_stop/imu/data` |'))
    assert row.split('|')[8].strip() == f'{(N - half) / RATE:.3g}'


def test_stopped_early_means_more_than_10_samples(with_bad):
    ext = with_bad[0]['chains']['/']['external']
    assert 'stopped_early_s' not in ext['/stop9/imu/data']
    assert ext['/stop11/imu/data']['stopped_early_s'] == pytest.approx(11 / RATE, abs=1e-6)
    check_figures(ext['/stop11/imu/data'], expected(range(N - 11), ext_error))


def test_estimator_that_starts_late(with_bad):
    e = with_bad[0]['chains']['/']['external']['/late/imu/data']
    first = 2 * N // 3
    assert e['started_late_s'] == pytest.approx(first / RATE, abs=1e-6)
    assert 'stopped_early_s' not in e
    check_figures(e, expected(range(first, N), ext_error))


def test_estimator_whose_every_sample_is_bad(with_bad):
    mb, md = with_bad
    e = mb['chains']['/']['external']['/bad_all/imu/data']
    assert e['rejected'] == {'nonfinite': N // 2, 'non_unit_quaternion': N // 2}
    assert e['usable'] == 0 and e['scored'] == 0
    assert e['error'].startswith('no usable sample')
    assert 'nonfinite' in e['error'] and 'non_unit_quaternion' in e['error']
    assert not {'rms_error_rad', 'max_abs_error_rad', 'fraction_within_3sigma'} & set(e)


def test_estimator_with_every_sample_before_the_cut(with_bad):
    e = with_bad[0]['chains']['/']['external']['/early/imu/data']
    assert e['usable'] == N // 6 and e['scored'] == 0 and e['rejected'] == {}
    assert 'convergence cut' in e['error'] and 'rms_error_rad' not in e
    assert e['stopped_early_s'] == pytest.approx((N - N // 6) / RATE, abs=1e-6)


def test_estimator_that_loses_messages(with_bad):
    mb, _ = with_bad
    e = mb['chains']['/']['external']['/gappy/imu/data']
    assert e['messages'] == N - len(GAP) and e['lost'] == len(GAP)
    assert mb['topics']['/gappy/imu/data']['lost'] == len(GAP)
    assert e['rejected'] == {} and 'stopped_early_s' not in e
    check_figures(e, expected([i for i in range(N) if i not in GAP], ext_error))


def test_estimator_without_orientation_until_it_converged(with_bad):
    e = with_bad[0]['chains']['/']['external']['/warmup/imu/data']
    assert e['named'] is False  # found: later messages carry an orientation
    assert e['rejected'] == {'no_orientation': WARMUP}
    assert e['started_late_s'] == pytest.approx(WARMUP / RATE, abs=1e-6)
    check_figures(e, expected(range(WARMUP, N), ext_error))


def test_estimator_with_a_heading_scores_its_tilt(with_bad):
    e = with_bad[0]['chains']['/']['external']['/yawed/imu/data']
    assert e['rejected'] == {}
    check_figures(e, expected(range(N), ext_error))


def test_estimator_without_covariance_has_no_sigma_figures(with_bad):
    e = with_bad[0]['chains']['/']['external']['/vendor/imu/data']
    check_figures(e, expected(range(N), ext_error, var=0.0))
    assert e['covariance_samples'] == 0
    assert 'fraction_within_3sigma' not in e and 'nees_theta' not in e


def test_named_topic_not_in_the_bag(with_bad):
    e = with_bad[0]['chains']['/']['external']['/not/in/bag']
    assert e['error'] == 'not in the bag' and e['named'] is True
    assert 'rms_error_rad' not in e


def test_named_topic_of_another_type(with_bad):
    mb, _ = with_bad
    e = mb['chains']['/']['external']['/balancin/estimate']
    assert 'sensor_msgs/msg/JointState' in e['error']
    assert 'rms_error_rad' not in e
    assert mb['chains']['/']['kalman']['topic'] == '/balancin/estimate'  # still the filter's


def test_named_topic_without_messages(with_bad):
    e = with_bad[0]['chains']['/']['external'][EMPTY]
    assert e['messages'] == 0 and e['missing_vs_raw'] == N
    assert e['error'] == 'no messages in the bag' and 'rms_error_rad' not in e


def test_named_own_topic_is_scored_like_the_filter(with_bad):
    mb, _ = with_bad
    e, k = mb['chains']['/']['external'][OWN], mb['chains']['/']['kalman']
    want = expected(range(N), kalman_error, var=0.002**2)
    check_figures(e, want)
    assert want['fraction_within_3sigma'] == 1.0
    # the same tilt as the filter's balancin/estimate, the same figures
    assert e['rms_error_rad'] == pytest.approx(k['rms_error_rad'], rel=1e-9)
    assert e['max_abs_error_rad'] == pytest.approx(k['max_abs_error_rad'], rel=1e-9)
    assert e['nees_theta']['mean'] == pytest.approx(k['nees_theta']['mean'], rel=1e-9)
    assert 'latency_ms' not in e  # no receive times were written for /imu/data


# --------------------------------------------------------------------------- 4. chains
@pytest.fixture(scope='module')
def with_chains(base_dir):
    externals = {
        EXT: ext_sample(),
        '/gx1/external/imu/data': ext_sample(chain='/gx1/', err=gx1_ext_error),
    }
    write_bag(base_dir / 'chains', externals, chains=('/', '/gx1/'))
    rc, m, md, err = report(base_dir / 'chains', base_dir / 'chains_out')
    assert rc == 0, err
    return m, md


def test_external_estimator_in_a_chain_namespace(with_chains, with_ext):
    m, md = with_chains
    assert set(m['chains']) == {'/', '/gx1/'}
    assert m['chains']['/gx1/']['truth_topic'] == '/gx1/balancin/ground_truth'
    assert set(m['chains']['/gx1/']['external']) == {'/gx1/external/imu/data'}
    assert set(m['chains']['/']['external']) == {EXT}
    e = m['chains']['/gx1/']['external']['/gx1/external/imu/data']
    # scored against the gx1 chain's truth (the root truth would give another error)
    check_figures(e, expected(range(N), gx1_ext_error))
    assert e['latency_ms'] == pytest.approx(latency_want(range(N)), rel=1e-9)
    strip = lambda e: {k: v for k, v in e.items() if k != 'color'}  # noqa: E731
    assert strip(m['chains']['/']['external'][EXT]) == strip(
        with_ext[0]['chains']['/']['external'][EXT]
    )
    assert '| `/gx1/` | 3dm_gx1 | `/gx1/external/imu/data` (external) |' in md


def test_root_chain_unchanged_by_a_second_chain_and_its_estimator(with_chains, clean):
    assert builtin(with_chains[0]) == builtin(clean)


def test_run_json_estimator_of_a_chain_not_analysed_is_a_warning(base_dir, with_chains):
    from balancin_bringup import report as rep

    # the launcher lists its estimators, one per chain, in run.json
    run = {'filters': FILTERS, 'estimators': [EXT, '/gx1/external/imu/data']}
    m, _ = rep.analyze(base_dir / 'chains', run, chains=['gx1'])
    assert set(m['chains']) == {'/gx1/'}
    e = m['chains']['/gx1/']['external']
    assert set(e) == {'/gx1/external/imu/data'} and e['/gx1/external/imu/data']['named'] is True
    check_figures(e['/gx1/external/imu/data'], expected(range(N), gx1_ext_error))
    assert f'{EXT}: chain not analysed' in m['warning']
