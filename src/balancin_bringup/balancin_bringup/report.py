"""balancin_report: a recorded run -> plots, metrics.json and report.md.

``python -m balancin_bringup.report BAG_DIR --out RUN_DIR [--settle S] [--force]``

Pure (rosbags + numpy + matplotlib Agg, no rclpy).  A *chain* is every topic
prefix P with ``P imu/data_raw`` in the bag (``/`` for the default graph,
``/gx1/`` for a namespaced one).  Per chain, against the simulator's
``balancin/ground_truth`` (interpolated at each stamp):

* theta_M = atan2(f_y, f_z) of imu/data_raw, the pure gyro integration
  (theta_true(t0) + sum of omega_x dt, bias not removed), the Kalman estimate
  (``P balancin/estimate``) with sigma = sqrt(orientation_covariance[0]) of
  ``P imu/data``, the complementary estimate (``P complementary/...``);
* metrics after the convergence cut t >= t0 + ``--settle`` (default 10 s, or
  half the run if shorter than 2x that): RMS and max |error|, the Farrenkopf
  steady-state sigma for the chain's profile (balancin_kf.farrenkopf with
  balancin_kf.noise.filter_noise at the measured dt) and RMS / sigma, bias
  error (imu/gyro_bias - imu/gyro_bias_true), innovations theta_M - theta_pred
  and their normalised square (reconstructed from consecutive estimates, the
  gyro and the published covariance), the KF's own mean NIS from /diagnostics;
* per topic: messages, lost messages (gaps in the stamp sequence at the median
  period), and the pipeline latency: wall receive time (recv_times.csv) of the
  estimate minus that of the ground truth with the same stamp.

Profile of a chain: ``run.json`` next to the bag (``{"chains": {"/gx1/": "3dm_gx1"}}``
or ``{"profile": ...}``), else a namespace equal to a catalog name, else 3dm_gx1.
Bad input (missing/corrupt bag, no IMU topic, unknown --chains) exits 1 with
the reason and writes nothing; outputs are built in a temporary directory and
moved into RUN_DIR only when complete.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

from balancin_bringup import bagio
from balancin_bringup.consistency import nees_band
from balancin_bringup.replay import replay
from balancin_common import graph
from balancin_common.constants import STANDARD_GRAVITY
from balancin_common.stamps import header_seconds
from balancin_imu.catalog import load_profile, profile_names
from balancin_kf.farrenkopf import steady_state
from balancin_kf.kinds import KINDS, TILT_BIAS
from balancin_kf.noise import filter_noise

RAW = graph.IMU_RAW.name
TRUTH = graph.GROUND_TRUTH.name

DEFAULT_PROFILE = '3dm_gx1'
OUTPUTS = (
    'metrics.json',
    'report.md',
    'theta.png',
    'error.png',
    'bias.png',
    'innovation.png',
    'chains.png',
)
#: written when the chain has a bias-aware filter and the accelerometer-bias truth
ACCEL_BIAS_PNG = 'accel_bias.png'
#: largest |theta_replay - theta_published| [rad] for the replayed covariance to be used
REPLAY_TOLERANCE = 1e-6
#: a filter whose fraction within +-3 sigma is below this gets an explanation
IN3SIGMA_FLOOR = 0.97
IMU_TYPE = graph.IMU_RAW.type_name
#: plot colours of external estimators, in turn (those of no filter kind)
EXTERNAL_COLORS = ('tab:brown', 'tab:red', 'tab:olive', 'tab:pink', 'gold', 'navy', 'teal')
#: largest | |q| - 1 | of an external estimate's quaternion that is still used
UNIT_TOLERANCE = 1e-3
#: why a sample of an external estimate is left out, in the order checked
REJECT_REASONS = ('no_orientation', 'nonfinite', 'non_unit_quaternion', 'no_truth')
#: an estimate whose usable samples end/start more raw periods than this inside the run
GAP_PERIODS = 10


class ReportError(Exception):
    """Input the report cannot use (message for the user)."""


_t = header_seconds


def _series(msgs, fn):
    if not msgs:
        return np.zeros(0), np.zeros(0)
    t = np.array([_t(m) for _, m in msgs])
    v = np.array([fn(m) for _, m in msgs], dtype=float)
    return t, v


def _rms(x):
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if len(x) else float('nan')


def lost_messages(stamps) -> tuple[int, float]:
    """(lost, nominal period): gaps > 1.5 periods of the median stamp step."""
    t = np.sort(np.asarray(stamps, float))
    if len(t) < 3:
        return 0, float('nan')
    d = np.diff(t)
    period = float(np.median(d))
    if not period > 0:
        return 0, period
    gaps = d[d > 1.5 * period]
    return int(np.sum(np.round(gaps / period) - 1)), period


def latency_ms(r_est: dict, r_truth: dict) -> dict | None:
    """Pipeline latency [ms]: wall receive time of each estimate minus that of the truth
    with the same bag time (= stamp), from recv_times.csv; None without common stamps."""
    common = sorted(set(r_est) & set(r_truth))
    if not common:
        return None
    lat = np.array([r_est[k] - r_truth[k] for k in common]) * 1e-6
    return {
        'samples': len(lat),
        'mean': float(lat.mean()),
        'p50': float(np.percentile(lat, 50)),
        'p95': float(np.percentile(lat, 95)),
        'max': float(lat.max()),
    }


def chain_prefixes(topics) -> list[str]:
    return sorted(t[: -len(RAW)] for t in topics if t.endswith('/' + RAW))


def farrenkopf_sigma(noise, dt: float) -> float:
    """The course model's steady-state tilt sigma [rad] (farrenkopf.py) for ``noise`` at
    the sample period ``dt`` [s]: the bound every estimate is compared with."""
    ss = steady_state(noise.sigma_v, noise.sigma_u, noise.sigma_theta_level(), dt)
    return math.sqrt(ss.P_plus[0, 0])


def course_filter(filters) -> str | None:
    """The first of ``filters`` with the course model's states (theta, gyro bias) and a
    scalar innovation: the one whose innovations the report reconstructs."""
    return next(
        (f for f in filters if KINDS[f].states == TILT_BIAS and KINDS[f].nis_dof == 1), None
    )


def filter_prefixes(run: dict, chain: str) -> list[tuple[str, str]]:
    """(filter_type, topic prefix) of every filter of a chain, the main one first."""
    filters = run.get('filters') or graph.DEFAULT_FILTERS
    return [(kind, chain + prefix) for kind, _, prefix in graph.filter_places(filters)]


def _labels(s: dict) -> list[str]:
    """The filter labels present in a chain's plot series, main filter first."""
    return [k for k in s.get('filters', ()) if k in s]


def _last_status(diagnostics) -> dict[str, dict]:
    """status name -> its last key/values (the final report a node publishes when it stops)."""
    last: dict[str, dict] = {}
    for _, arr in diagnostics:
        for st in arr.status:
            last[st.name] = {k.key: k.value for k in st.values}
    return last


def final_counts(diagnostics, kind: str = 'published') -> dict[str, int]:
    """topic -> messages its publisher says it sent (``published.<topic>`` keys)."""
    return _counts(_last_status(diagnostics), kind)


def _counts(last: dict[str, dict], kind: str) -> dict[str, int]:
    sent: dict[str, int] = {}
    for kv in last.values():
        for key, value in kv.items():
            if key.startswith(kind + '.'):
                topic = key[len(kind) + 1 :]
                sent[topic] = max(sent.get(topic, 0), int(value))
    return sent


def reader_counts(diagnostics) -> dict[str, tuple[str, int]]:
    """'<status> <- <topic>' -> (topic, messages that node's reader says it received)."""
    return {label: (t, got) for label, t, got, _ in _reader_rows(_last_status(diagnostics))}


def _reader_rows(last: dict[str, dict]):
    """(label '<status> <- <topic>', topic, received, missing) per graph reader; missing:
    the input samples that node found missing from its input's stamps (``input_missing``,
    whatever lost them), None if it does not say."""
    for name, kv in last.items():
        missing = kv.get('input_missing')
        for key, value in kv.items():
            if key.startswith('received.'):
                topic = key[len('received.') :]
                label = f'{name.split(":")[0]} <- {topic}'
                yield label, topic, int(value), None if missing is None else int(missing)


def _not_final(last: dict[str, dict]) -> list[str]:
    """Nodes with counts whose last /diagnostics in the bag is not their final report
    (no ``final: true``): the bag closed before they stopped, so their counts are a
    lower bound."""
    return sorted(
        name.split(':')[0]
        for name, kv in last.items()
        if any(k.startswith(('published.', 'received.')) for k in kv)
        and kv.get(graph.FINAL_REPORT_KEY) != 'true'
    )


def delivery_check(rd, data) -> dict:
    """Sent (final /diagnostics counts) against recorded, per topic; the shortfalls;
    the nodes whose final report is not in the bag."""
    last = _last_status(data.get(graph.DIAGNOSTICS.name, []))
    sent = _counts(last, 'published')
    per_topic, shortfall = {}, {}
    for topic, n in sorted(sent.items()):
        got = len(data.get(topic, []))
        per_topic[topic] = {'sent': n, 'recorded': got, 'lost': n - got}
        if got < n:
            shortfall[topic] = per_topic[topic]
    # the graph's own readers: what each filter / IMU node took of its input
    readers = {}
    for label, topic, got, missing in sorted(_reader_rows(last), key=lambda r: r[0]):
        if topic not in sent:
            continue
        n = sent[topic]
        extra = {} if missing is None else {'missing': missing}  # the node's own count
        readers[label] = {'sent': n, 'received': got, 'lost': n - got, **extra}
        if got < n:
            shortfall[label] = {'sent': n, 'recorded': got, 'lost': n - got, **extra}
    return {
        'sent': per_topic,
        'readers': readers,
        'shortfall': shortfall,
        'not_final': _not_final(last),
    }


def chain_profile(prefix: str, run: dict) -> str:
    chains = run.get('chains') or {}
    for key in (prefix, prefix.strip('/'), '/' + prefix.strip('/') + '/'):
        if key in chains:
            return chains[key]
    ns = prefix.strip('/')
    if ns in profile_names():
        return ns
    return run.get('profile') or DEFAULT_PROFILE


def accel_bias_check(data, kind, chain, prefix, raw, est, profile, t_cut):
    """(metrics, plot series) of a bias-aware filter's accelerometer-bias
    estimate against ``imu/accel_bias_true``, or None if either is missing.

    Error e = b_hat - b_true per axis (y, z) after the cut [m/s^2]; sigma from
    a replay of the raw IMU (replay.py), used only if its tilt matches the
    published one within REPLAY_TOLERANCE."""
    est_msgs = data.get(prefix + graph.ACCEL_BIAS.name, [])
    true_msgs = data.get(chain + graph.ACCEL_BIAS_TRUE.name, [])
    if not est_msgs or not true_msgs:
        return None
    tb, by = _series(est_msgs, lambda m: m.vector.y)
    _, bz = _series(est_msgs, lambda m: m.vector.z)
    tt, ty = _series(true_msgs, lambda m: m.vector.y)
    _, tz = _series(true_msgs, lambda m: m.vector.z)
    b_hat = np.column_stack([by, bz])
    b_true = np.column_stack([np.interp(tb, tt, ty), np.interp(tb, tt, tz)])
    err = b_hat - b_true
    late = tb >= t_cut
    mg = 1e3 / STANDARD_GRAVITY
    out = {
        'rms_error_mg': [_rms(err[late, i]) * mg for i in (0, 1)],
        'final_error_mg': [float(err[-1, i]) * mg for i in (0, 1)],
        'true_mean_mg': [float(np.mean(b_true[late, i])) * mg for i in (0, 1)]
        if late.any()
        else None,
    }
    series = {'t': tb, 'b': b_hat, 'true': b_true, 't_cut': t_cut, 'kind': kind}
    tr, wx, fy, fz = raw
    try:
        r = replay(kind, profile, tr, wx, fy, fz)
    except Exception as exc:  # noqa: BLE001 - unknown profile, degenerate data: no sigma
        out['replay_error'] = str(exc)
        return out, series
    te, the = est
    ok = r['accepted']
    diff = np.interp(te, tr[ok], r['theta'][ok]) - the
    out['replay_max_theta_diff_rad'] = float(np.max(np.abs(diff))) if len(diff) else float('nan')
    if not out['replay_max_theta_diff_rad'] <= REPLAY_TOLERANCE:
        return out, series
    var = np.diagonal(r['P_full'], axis1=1, axis2=2)[:, 2:4]
    sigma = np.column_stack([np.interp(tb, tr[ok], np.sqrt(var[ok, i])) for i in (0, 1)])
    series['sigma'] = sigma
    inside = np.abs(err[late]) <= 3.0 * sigma[late]
    out['fraction_within_3sigma'] = [float(np.mean(inside[:, i])) for i in (0, 1)]
    out['final_sigma_mg'] = [float(sigma[-1, i]) * mg for i in (0, 1)]
    return out, series


# --------------------------------------------------------------------------- external estimators
def quaternion_theta(qx, qw):
    """Tilt [rad] of orientation quaternions: the rotation about x (imu_link's pivot axis),
    2 atan2(q_x, q_w), wrapped to (-pi, pi]."""
    return wrap_angle(2.0 * np.arctan2(qx, qw))


def wrap_angle(a):
    """Angles [rad] wrapped to (-pi, pi]."""
    return math.pi - np.mod(math.pi - np.asarray(a, float), 2.0 * math.pi)


def own_imu_topics(topics, prefixes, run: dict) -> set[str]:
    """The graph's own Imu topics: every ``imu/data_raw``, ``balancin/ground_truth/imu``,
    and each filter's ``imu/data`` under a chain prefix and a filter prefix (of the run's
    filters or any kind) or beside a ``balancin/estimate`` (bags of older layouts)."""
    filters = [*(run.get('filters') or graph.DEFAULT_FILTERS), *KINDS]
    places = {pfx for _, _, pfx in graph.filter_places(filters)}
    under = {p + f for p in prefixes for f in places}
    own = set()
    for t in topics:
        base = t[: -len(graph.IMU_FILTERED.name)]
        if t.endswith(('/' + RAW, '/' + graph.GROUND_TRUTH_IMU.name)):
            own.add(t)
        elif t.endswith('/' + graph.IMU_FILTERED.name) and (
            base in under or base + graph.ESTIMATE.name in topics
        ):
            own.add(t)
    return own


def _carries_orientation(msgs) -> bool:
    """Any message with an orientation: covariance[0] != -1 (REP-145) and q not all zero."""
    for _, m in msgs:
        q = m.orientation
        if m.orientation_covariance[0] != -1.0 and any(v != 0.0 for v in (q.x, q.y, q.z, q.w)):
            return True
    return False


def _absolute(topic: str) -> str:
    return topic if topic.startswith('/') else '/' + topic


def estimator_topics(topics, data, prefixes, run: dict, named=()) -> list[tuple[str, bool]]:
    """(topic, named) of each external estimator: the ``--estimator`` topics (named, in
    their order), then every other Imu topic that carries an orientation and is not one
    of the graph's own (:func:`own_imu_topics`)."""
    named = list(dict.fromkeys(_absolute(t) for t in named or ()))
    own = own_imu_topics(topics, prefixes, run)
    found = [
        t
        for t, info in sorted(topics.items())
        if info.msgtype == IMU_TYPE
        and t not in own
        and t not in named
        and _carries_orientation(data.get(t, []))
    ]
    return [(t, True) for t in named] + [(t, False) for t in found]


def estimator_chain(topic: str, prefixes) -> str:
    """The chain of an estimator topic: the longest chain prefix of its name, else the
    root chain ``/``, else the first chain."""
    match = [p for p in prefixes if topic.startswith(p)]
    return max(match, key=len) if match else ('/' if '/' in prefixes else sorted(prefixes)[0])


def external_color(i: int) -> str:
    """The plot colour of the i-th external estimator: one no filter kind uses, in turn."""
    used = {k.color for k in KINDS.values()}
    palette = [c for c in EXTERNAL_COLORS if c not in used] or list(EXTERNAL_COLORS)
    return palette[i % len(palette)]


def _estimate_samples(msgs, tt):
    """(stamp [s], theta [rad], published variance of theta [rad^2], reason) per message;
    reason 0 = usable, else 1 + the index in REJECT_REASONS of its first failed check."""
    t = np.array([_t(m) for _, m in msgs])
    q = np.array(
        [(m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w) for _, m in msgs],
        dtype=float,
    ).reshape(-1, 4)
    var = np.array([m.orientation_covariance[0] for _, m in msgs], dtype=float)
    with np.errstate(invalid='ignore', over='ignore'):
        checks = (
            var == -1.0,  # REP-145: no orientation
            ~np.all(np.isfinite(q), axis=1),
            ~(np.abs(np.linalg.norm(q, axis=1) - 1.0) <= UNIT_TOLERANCE),
            (t < tt[0]) | (t > tt[-1]),  # no ground truth to interpolate
        )
        theta = quaternion_theta(q[:, 0], q[:, 3])
    why = np.zeros(len(t), dtype=int)
    for code, bad in enumerate(checks, 1):
        why[(why == 0) & bad] = code
    return t, theta, var, why


def _span(t, ctx: dict) -> dict:
    """Stamps [s] of the usable samples against the chain's raw IMU span: stopped_early_s
    (started_late_s) when they end (start) more than GAP_PERIODS raw periods inside it."""
    out = {'first_stamp_s': float(t.min()), 'last_stamp_s': float(t.max())}
    slack = GAP_PERIODS * ctx['dt']
    if ctx['t1'] - t.max() > slack:
        out['stopped_early_s'] = float(ctx['t1'] - t.max())
    if t.min() - ctx['t0'] > slack:
        out['started_late_s'] = float(t.min() - ctx['t0'])
    return out


def _sigma_checks(err, var, late) -> dict:
    """Fraction of |error| within +-3 sigma and tilt NEES over the samples after the cut
    whose published variance [rad^2] is finite and > 0 (none: no such keys)."""
    with np.errstate(invalid='ignore'):
        has = late & np.isfinite(var) & (var > 0.0)
    out = {'covariance_samples': int(has.sum())}
    if has.any():
        out['fraction_within_3sigma'] = float(np.mean(np.abs(err[has]) <= 3 * np.sqrt(var[has])))
        out['nees_theta'] = nees_band(err[has] ** 2 / var[has], 1)
    return out


def score_estimator(topic: str, msgs, ctx: dict, r_est: dict) -> tuple[dict, dict | None]:
    """(metrics row, plot series or None) of one external estimator against the chain's
    truth (``ctx``: tt, th, t_cut, t0, t1, dt [s, rad], bound [rad], raw_n, r_truth).

    Samples failing a check are left out and counted per reason under ``rejected``; with
    no usable sample after the cut the row has ``error`` and no error figures."""
    row = {'topic': topic, 'messages': len(msgs), 'raw_messages': ctx['raw_n']}
    row['missing_vs_raw'] = ctx['raw_n'] - len(msgs)
    if not msgs:
        row['error'] = 'no messages in the bag'
        return row, None
    t, theta, var, why = _estimate_samples(msgs, ctx['tt'])
    row['lost'] = lost_messages(t[np.isfinite(t)])[0]
    row['rejected'] = {k: int(np.sum(why == i)) for i, k in enumerate(REJECT_REASONS, 1)}
    row['rejected'] = {k: n for k, n in row['rejected'].items() if n}
    ok = why == 0
    late = ok & (t >= ctx['t_cut'])
    row.update(usable=int(ok.sum()), scored=int(late.sum()))
    lat = latency_ms(r_est, ctx['r_truth'])
    if lat:
        row['latency_ms'] = lat
    if not ok.any():
        why_txt = ', '.join(f'{n} {k}' for k, n in row['rejected'].items())
        row['error'] = f'no usable sample ({why_txt})'
        return row, None
    row.update(_span(t[ok], ctx))
    if not late.any():
        row['error'] = f'no usable sample after the convergence cut at {ctx["t_cut"]:.3g} s'
        return row, None
    err = np.full(len(t), np.nan)
    err[ok] = wrap_angle(theta[ok] - np.interp(t[ok], ctx['tt'], ctx['th']))
    row['rms_error_rad'] = _rms(err[late])
    row['max_abs_error_rad'] = float(np.max(np.abs(err[late])))
    b = ctx['bound']
    row['rms_over_farrenkopf'] = row['rms_error_rad'] / b if b > 0 else float('nan')
    row.update(_sigma_checks(err, var, late))
    return row, {'t': t[ok], 'theta': theta[ok], 'err': err[ok]}


def score_estimators(found, data, ctx: dict, recv: dict, first_color: int = 0):
    """({topic: row}, {topic: series}) of a chain's external estimators ``found``
    [(topic, named)], a bag topic of another type giving an ``error`` row."""
    rows, series = {}, {}
    for i, (topic, named) in enumerate(found):
        info = ctx['topics'].get(topic)
        if info is None:
            row, s = {'topic': topic, 'messages': 0, 'error': 'not in the bag'}, None
        elif info.msgtype != IMU_TYPE:
            row, s = {'topic': topic, 'error': f'type {info.msgtype}, not {IMU_TYPE}'}, None
        else:
            row, s = score_estimator(topic, data.get(topic, []), ctx, recv.get(topic, {}))
        row['named'] = named
        row['color'] = external_color(first_color + i)
        rows[topic] = row
        if s is not None:
            series[topic] = {**s, 'color': row['color']}
    return rows, series


def _warn(metrics: dict, text: str) -> None:
    """Append ``text`` to the metrics' warning."""
    metrics['warning'] = f'{metrics["warning"]}; {text}' if metrics['warning'] else text


def _delivery_warnings(metrics: dict, delivery: dict) -> None:
    """Mark the bag not complete, with the reason, for shortfalls, missing final counts
    and nodes whose final report is not in the bag."""
    if delivery['shortfall']:
        metrics['complete'] = False
        short = '; '.join(
            f'{t}: {d["recorded"]} of {d["sent"]} '
            + ('received by that node' if ' <- ' in t else 'in the bag')
            + (f' ({d["missing"]} missing from its stamps)' if 'missing' in d else '')
            for t, d in delivery['shortfall'].items()
        )
        _warn(metrics, f'messages lost: {short}')
    elif not delivery['sent']:
        metrics['complete'] = False
        _warn(
            metrics,
            'no final published counts in /diagnostics: delivery cannot be checked '
            '(the publishers were not stopped before the recorder?)',
        )
    if delivery['not_final']:
        metrics['complete'] = False
        _warn(
            metrics,
            f'final /diagnostics of {", ".join(delivery["not_final"])} not in the bag: '
            'their counts, from an earlier report, are a lower bound',
        )


def analyze(
    bag, run: dict | None = None, settle: float = 10.0, chains=None, estimators=None
) -> tuple[dict, dict]:
    """(metrics, series for the plots) of a bag; raises ReportError.

    ``estimators``: topics of external estimators to score besides those found
    (:func:`estimator_topics`); their rows go to ``metrics['chains'][p]['external']``."""
    run = run or {}
    try:
        rd, data = bagio.read_typed(bag)
    except bagio.BagError as exc:
        raise ReportError(str(exc)) from None
    except Exception as exc:  # noqa: BLE001 - rosbags deserialisation of a corrupt bag
        raise ReportError(f'cannot read {bag}: {exc}') from None
    prefixes = all_prefixes = chain_prefixes(rd.topics)
    if not prefixes:
        raise ReportError(
            f'{bag} has no */{RAW} topic ({graph.IMU_RAW.type_name}); topics: '
            + (', '.join(sorted(rd.topics)) or 'none')
        )
    if chains:
        want = ['/' + c.strip('/') + '/' if c.strip('/') else '/' for c in chains]
        unknown = [c for c in want if c not in prefixes]
        if unknown:
            raise ReportError(f'chain(s) {unknown} not in the bag; it has: {prefixes}')
        prefixes = want
    recv = rd.recv_times()
    named = [*run.get('estimators', ()), *(estimators or ())]  # the launcher's, then --estimator
    found = estimator_topics(rd.topics, data, all_prefixes, run, named)
    metrics = {
        'bag': str(bag),
        'complete': rd.complete,
        'warning': rd.warning,
        'settle_s': settle,
        'topics': {},
        'chains': {},
    }
    metrics['delivery'] = delivery = delivery_check(rd, data)
    _delivery_warnings(metrics, delivery)
    for topic, info in sorted(rd.topics.items()):
        msgs = data.get(topic, [])
        entry = {'type': info.msgtype, 'messages': len(msgs)}
        if msgs and bagio.stamp_kind(info.msgtype) == 'header' and topic != graph.DIAGNOSTICS.name:
            lost, period = lost_messages([_t(m) for _, m in msgs])
            entry.update(lost=lost, nominal_period_s=period)
        metrics['topics'][topic] = entry
    truth_topics = [t for t in rd.topics if t.endswith(TRUTH)]
    series = {}
    for p in prefixes:
        truth_topic = p + TRUTH
        if truth_topic not in data:
            truth_topic = (
                '/' + TRUTH if '/' + TRUTH in data else (truth_topics[0] if truth_topics else None)
            )
        if truth_topic is None or not data.get(truth_topic):
            raise ReportError(f'{bag} has no {TRUTH} messages to compare with')
        tt, th = _series(data[truth_topic], lambda m: m.position[0])
        raw = data.get(p + RAW, [])
        if len(raw) < 3:
            raise ReportError(f'{p}{RAW} has {len(raw)} messages; need at least 3')
        tr, fy = _series(raw, lambda m: m.linear_acceleration.y)
        _, fz = _series(raw, lambda m: m.linear_acceleration.z)
        _, wx = _series(raw, lambda m: m.angular_velocity.x)
        dt = float(np.median(np.diff(tr)))
        theta_m = np.arctan2(fy, fz)
        theta_true_r = np.interp(tr, tt, th)
        gyro_int = theta_true_r[0] + np.concatenate([[0.0], np.cumsum(wx[:-1] * np.diff(tr))])
        t0, t1 = float(tr[0]), float(tr[-1])
        cut = settle if (t1 - t0) >= 2 * settle else 0.5 * (t1 - t0)
        t_cut = t0 + cut
        profile = chain_profile(p, run)
        ch = {
            'filters': [k for k, _ in filter_prefixes(run, p)],
            'profile': profile,
            'truth_topic': truth_topic,
            'dt_s': dt,
            'convergence_cut_s': cut,
            't_start_s': t0,
            't_end_s': t1,
        }
        try:
            noise = filter_noise(load_profile(profile), dt)
            bound = farrenkopf_sigma(noise, dt)
        except Exception as exc:  # noqa: BLE001 - unknown profile / degenerate noise
            bound, noise = float('nan'), None
            ch['farrenkopf_error'] = str(exc)
        ch['farrenkopf_sigma_rad'] = bound
        s = {
            'filters': [k for k, _ in filter_prefixes(run, p)],
            't_raw': tr,
            'theta_true_raw': theta_true_r,
            'theta_m': theta_m,
            'gyro_int': gyro_int,
            'tt': tt,
            'th': th,
            't_cut': t_cut,
        }
        late = tr >= t_cut
        ch['accel_only'] = {'rms_error_rad': _rms((theta_m - theta_true_r)[late])}
        ch['gyro_integration'] = {'final_error_rad': float(gyro_int[-1] - theta_true_r[-1])}
        for label, prefix in filter_prefixes(run, p):
            est_topic, imu_topic, bias_topic = (
                prefix + t.name for t in (graph.ESTIMATE, graph.IMU_FILTERED, graph.GYRO_BIAS)
            )
            est = data.get(est_topic, [])
            if not est:
                continue
            te, the = _series(est, lambda m: m.position[0])
            err = the - np.interp(te, tt, th)
            m = te >= t_cut
            e = {
                'topic': est_topic,
                'messages': len(est),
                'rms_error_rad': _rms(err[m]),
                'max_abs_error_rad': float(np.max(np.abs(err[m]))) if m.any() else float('nan'),
            }
            e['rms_over_farrenkopf'] = e['rms_error_rad'] / bound if bound > 0 else float('nan')
            s[label] = {'t': te, 'theta': the, 'err': err}
            imu = data.get(imu_topic, [])
            if imu:
                ti, var = _series(imu, lambda m: m.orientation_covariance[0])
                s[label]['sigma'] = np.interp(te, ti, np.sqrt(np.maximum(var, 0.0)))
                inside = np.abs(err[m]) <= 3 * s[label]['sigma'][m]
                e['fraction_within_3sigma'] = float(np.mean(inside)) if m.any() else float('nan')
                with np.errstate(divide='ignore', invalid='ignore'):
                    z2 = err[m] ** 2 / s[label]['sigma'][m] ** 2
                e['nees_theta'] = nees_band(z2[np.isfinite(z2)], 1)
            bias = data.get(bias_topic, [])
            btrue = data.get(p + graph.GYRO_BIAS_TRUE.name, [])
            if bias:
                tb, bb = _series(bias, lambda m: m.vector.x)
                s[label]['tb'], s[label]['b'] = tb, bb
                if btrue:
                    tbt, bt = _series(btrue, lambda m: m.vector.x)
                    s['tbt'], s['bt'] = tbt, bt
                    berr = bb - np.interp(tb, tbt, bt)
                    mb = tb >= t_cut
                    e['bias_rms_error_rad_s'] = _rms(berr[mb])
                    e['bias_final_error_rad_s'] = float(berr[-1])
            if KINDS[label].accel_bias:
                ab = accel_bias_check(
                    data, label, p, prefix, (tr, wx, fy, fz), (te, the), profile, t_cut
                )
                if ab:
                    e['accel_bias'], s['accel_bias'] = ab
            # innovations: theta_M - (previous estimate + (gyro - bias) dt)
            # (of the first two-state filter with scalar innovations: the course filter's)
            if course_filter(ch['filters']) == label and bias and noise is not None:
                th_i = np.interp(tr, te, the)
                b_i = np.interp(tr, s[label]['tb'], s[label]['b'])
                pred = th_i[:-1] + (wx[1:] - b_i[:-1]) * np.diff(tr)
                nu = theta_m[1:] - pred
                sig = np.interp(tr[:-1], te, s[label].get('sigma', np.zeros_like(te)))
                S = sig**2 + noise.sigma_v**2 * dt + noise.sigma_theta_level() ** 2
                nis = nu**2 / S
                mi = tr[1:] >= t_cut
                s['innov'] = {'t': tr[1:], 'nu': nu, 'nis': nis}
                e['innovation_rms_rad'] = _rms(nu[mi])
                e['innovation_mean_rad'] = float(np.mean(nu[mi])) if mi.any() else float('nan')
                e['nis_mean_reconstructed'] = float(np.mean(nis[mi])) if mi.any() else float('nan')
            # pipeline latency: receive of the estimate vs the truth with the same stamp
            lat = latency_ms(recv.get(est_topic, {}), recv.get(truth_topic, {}))
            if lat:
                e['latency_ms'] = lat
            ch[label] = e
        nis_diag = []
        for _, d in data.get(graph.DIAGNOSTICS.name, []):
            for st in d.status:
                kv = {k.key: k.value for k in st.values}
                kind = kv.get('filter_type')
                if kind == course_filter(ch['filters']) and kv.get('mean_nis', 'nan') != 'nan':
                    nis_diag.append(float(kv['mean_nis']))
        if nis_diag:
            ch['kalman_diagnostics_mean_nis'] = nis_diag
        ctx = dict(tt=tt, th=th, t_cut=t_cut, t0=t0, t1=t1, dt=dt, bound=bound, raw_n=len(raw))
        ctx.update(r_truth=recv.get(truth_topic, {}), topics=rd.topics)
        mine = [f for f in found if estimator_chain(f[0], all_prefixes) == p]
        if mine:
            n = sum(len(c.get('external', ())) for c in metrics['chains'].values())
            ch['external'], s['external'] = score_estimators(mine, data, ctx, recv, n)
        metrics['chains'][p] = ch
        series[p] = s
    skipped = [
        t for t, named in found if named and estimator_chain(t, all_prefixes) not in prefixes
    ]
    if skipped:
        _warn(metrics, f'estimator {", ".join(skipped)}: chain not analysed (--chains)')
    return metrics, series


def _plots(series: dict, metrics: dict, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    deg = 180.0 / math.pi
    files = []

    def save(fig, name):
        fig.tight_layout()
        fig.savefig(out / name, dpi=90)
        plt.close(fig)
        files.append(name)

    p0 = sorted(series)[0]
    s = series[p0]
    fig, ax = plt.subplots(figsize=(10, 4.5))
    ax.plot(s['tt'], s['th'] * deg, 'k', lw=2, label='true')
    ax.plot(
        s['t_raw'],
        s['theta_m'] * deg,
        '.',
        ms=1.5,
        color='0.6',
        label='accelerometer atan2(f_y, f_z)',
    )
    ax.plot(s['t_raw'], s['gyro_int'] * deg, color='tab:orange', lw=1, label='gyro integration')
    for label in _labels(s):
        ax.plot(s[label]['t'], s[label]['theta'] * deg, color=KINDS[label].color, lw=1, label=label)
    for topic, x in s.get('external', {}).items():
        ax.plot(x['t'], x['theta'] * deg, color=x['color'], lw=1, ls='--', label=topic)
    ax.set(xlabel='simulation time [s]', ylabel='tilt theta [deg]', title=f'tilt, chain {p0}')
    ax.legend(loc='upper right', fontsize=8)
    ax.grid(alpha=0.3)
    save(fig, 'theta.png')

    fig, ax = plt.subplots(figsize=(10, 4))
    for label in _labels(s):
        ax.plot(
            s[label]['t'],
            s[label]['err'] * deg,
            color=KINDS[label].color,
            lw=0.8,
            label=f'{label} error',
        )
    for topic, x in s.get('external', {}).items():
        ax.plot(x['t'], x['err'] * deg, color=x['color'], lw=0.8, ls='--', label=f'{topic} error')
    main = _labels(s)[0] if _labels(s) else None
    if main is not None and 'sigma' in s[main]:
        k = s[main]
        ax.fill_between(
            k['t'],
            -3 * k['sigma'] * deg,
            3 * k['sigma'] * deg,
            color=KINDS[main].color,
            alpha=0.15,
            label=f'{main} +/-3 sigma (published P)',
        )
    ax.axvline(s['t_cut'], color='k', ls='--', lw=0.8, label='convergence cut')
    sig = metrics['chains'][p0].get('farrenkopf_sigma_rad', float('nan'))
    if math.isfinite(sig):
        ax.axhline(3 * sig * deg, color='tab:red', ls=':', lw=0.8, label='+/-3 sigma Farrenkopf')
        ax.axhline(-3 * sig * deg, color='tab:red', ls=':', lw=0.8)
    ax.set(
        xlabel='simulation time [s]',
        ylabel='estimate - true [deg]',
        title=f'estimation error, chain {p0}',
    )
    rows = [s[lb] for lb in _labels(s)] + list(s.get('external', {}).values())
    errs = [np.abs(x['err'][x['t'] >= s['t_cut']]) for x in rows if np.any(x['t'] >= s['t_cut'])]
    if errs:
        lim = (
            1.3
            * max(
                max(float(np.nanpercentile(e, 99)) for e in errs),
                3 * sig if math.isfinite(sig) else 0.0,
                1e-6,
            )
            * deg
        )
        ax.set_ylim(-lim, lim)
    ax.legend(loc='upper right', fontsize=8)
    ax.grid(alpha=0.3)
    save(fig, 'error.png')

    fig, ax = plt.subplots(figsize=(10, 4))
    if 'bt' in s:
        ax.plot(s['tbt'], s['bt'] * deg, 'k', lw=2, label='true gyro bias (x)')
    for label in _labels(s):
        if 'b' in s[label]:
            ax.plot(
                s[label]['tb'],
                s[label]['b'] * deg,
                color=KINDS[label].color,
                lw=1,
                label=f'{label} b_hat',
            )
    ax.set(xlabel='simulation time [s]', ylabel='gyro bias [deg/s]', title=f'gyro bias, chain {p0}')
    ax.legend(loc='upper right', fontsize=8)
    ax.grid(alpha=0.3)
    save(fig, 'bias.png')

    if 'accel_bias' in s:
        _accel_bias_plot(s['accel_bias'], p0, save)

    if 'innov' in s:
        inn = s['innov']
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
        a1.plot(inn['t'], inn['nu'] * deg, lw=0.5)
        a1.set(ylabel='innovation theta_M - theta_pred [deg]', title=f'innovations, chain {p0}')
        w = max(1, min(100, len(inn['nis']) // 10))
        roll = np.convolve(inn['nis'], np.ones(w) / w, mode='same')
        a2.plot(inn['t'], roll, lw=1, label=f'NIS, {w}-sample mean (reconstructed)')
        a2.axhline(1.0, color='k', ls='--', lw=0.8, label='expected 1')
        a2.set(
            xlabel='simulation time [s]',
            ylabel='NIS [-]',
            ylim=(0, max(3, float(np.nanpercentile(roll, 99)))),
        )
        a2.legend(fontsize=8)
        for a in (a1, a2):
            a.grid(alpha=0.3)
        save(fig, 'innovation.png')

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    names, rms, bounds = [], [], []
    for p in sorted(series):
        ch, sp = metrics['chains'][p], series[p]
        for label in _labels(sp):
            if label in sp:
                a1.plot(sp[label]['t'], sp[label]['err'] * deg, lw=0.6, label=f'{p} {label}')
                names.append(f'{p}\n{label}')
                rms.append(ch[label]['rms_error_rad'] * deg)
                bounds.append(ch.get('farrenkopf_sigma_rad', float('nan')) * deg)
        for topic, x in sp.get('external', {}).items():
            a1.plot(x['t'], x['err'] * deg, lw=0.6, ls='--', label=f'{p} {topic}')
            names.append(f'{p}\n{topic}')
            rms.append(ch['external'][topic]['rms_error_rad'] * deg)
            bounds.append(ch.get('farrenkopf_sigma_rad', float('nan')) * deg)
    a1.set(xlabel='simulation time [s]', ylabel='error [deg]', title='error per chain')
    if rms:
        lim = 3 * max(max(rms), 1e-6)
        a1.set_ylim(-lim, lim)
        a1.legend(fontsize=7)
        x = np.arange(len(names))
        a2.bar(x, rms, color='tab:blue', label='RMS after cut')
        a2.plot(x, bounds, 'r_', ms=30, mew=2, label='Farrenkopf sigma')
        a2.set_xticks(x, names, fontsize=7)
        a2.set(ylabel='tilt error [deg]', title='RMS error vs steady-state bound')
        a2.legend(fontsize=8)
    for a in (a1, a2):
        a.grid(alpha=0.3)
    save(fig, 'chains.png')
    return files


def _accel_bias_plot(ab: dict, chain: str, save) -> None:
    """Estimate vs truth per axis with the +-3 sigma band, and sigma over time
    (log scale: it falls at each tilt change, where the bias is observable)."""
    import matplotlib.pyplot as plt

    mg = 1e3 / STANDARD_GRAVITY
    rows = 3 if 'sigma' in ab else 2
    fig, axes = plt.subplots(rows, 1, figsize=(10, 2.6 * rows), sharex=True)
    for i, (ax, name) in enumerate(zip(axes, ('y', 'z'))):
        ax.plot(ab['t'], ab['true'][:, i] * mg, 'k', lw=2, label=f'true b_a{name}')
        ax.plot(ab['t'], ab['b'][:, i] * mg, color=KINDS[ab['kind']].color, lw=1, label='estimate')
        if 'sigma' in ab:
            ax.fill_between(
                ab['t'],
                (ab['b'][:, i] - 3 * ab['sigma'][:, i]) * mg,
                (ab['b'][:, i] + 3 * ab['sigma'][:, i]) * mg,
                color=KINDS[ab['kind']].color,
                alpha=0.15,
                label='+/-3 sigma',
            )
        ax.axvline(ab['t_cut'], color='k', ls='--', lw=0.8)
        ax.set(ylabel=f'b_a{name} [mg]')
        ax.legend(loc='upper right', fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].set_title(f'accelerometer bias ({ab["kind"]}), chain {chain}')
    if 'sigma' in ab:
        for i, name in enumerate(('y', 'z')):
            axes[2].semilogy(ab['t'], ab['sigma'][:, i] * mg, lw=1, label=f'sigma b_a{name}')
        axes[2].set(ylabel='sigma [mg]')
        axes[2].legend(loc='upper right', fontsize=8)
        axes[2].grid(alpha=0.3, which='both')
    axes[-1].set_xlabel('simulation time [s]')
    save(fig, ACCEL_BIAS_PNG)


def _accel_terms(profile: str) -> str:
    """The profile's accelerometer nonlinearity and scale factor, as text."""
    try:
        a = load_profile(profile).accel
    except ValueError:
        return f'unknown for profile {profile!r}'
    nl, sf = np.max(np.abs(a.nonlinearity)), np.max(np.abs(a.scale_factor))
    return (
        f'{profile}: nonlinearity {100 * nl:.3g} % of full scale, scale factor {1e6 * sf:.3g} ppm'
    )


def explanations(metrics: dict) -> list[str]:
    """One sentence per non-complete or inconsistent figure (report.md)."""
    out = []
    for p, ch in metrics['chains'].items():
        for label in ch.get('filters', graph.DEFAULT_FILTERS):
            e = ch.get(label) or {}
            frac = e.get('fraction_within_3sigma')
            if frac is not None and math.isfinite(frac) and frac < IN3SIGMA_FLOOR:
                out.append(
                    f'`{p}` {label}: only {100 * frac:.1f} % of its errors lie within its '
                    'own +-3 sigma, so its published covariance leaves out an error it makes '
                    '(for the plain course filter, kind `kalman`, the accelerometer bias: '
                    'docs/estimation.md section 1).'
                )
            nt = e.get('nees_theta') or {}
            lo, hi = nt.get('band', (None, None))
            m = nt.get('mean')
            if m is not None and lo is not None and math.isfinite(m) and not lo <= m <= hi:
                if m > hi:
                    side = 'above its band: the error is larger than P says'
                elif 'gyro_bias' not in KINDS[label].states:
                    side = (
                        'below its band: its P holds the spread of the offsets b tau and '
                        'h_c b_a over every sensor of the model, and on one sensor they are '
                        'two fixed numbers that may cancel; one run cannot test that part '
                        'of P, the Monte Carlo over seeds does (docs/estimation.md)'
                    )
                else:
                    side = (
                        'below its band: P is larger than the error (conservative), as '
                        'when a random-walk bias model stands for a Gauss-Markov bias'
                    )
                out.append(
                    f'`{p}` {label}: tilt NEES {m:.3g} is {side} '
                    f'(95 % band [{lo:.3g}, {hi:.3g}] for {nt["n_eff"]:.0f} effective samples).'
                )
            ab = e.get('accel_bias') or {}
            fr = ab.get('fraction_within_3sigma')
            if fr and min(fr) < IN3SIGMA_FLOOR:
                out.append(
                    f'`{p}` {label}: accelerometer-bias error within +-3 sigma '
                    f'{100 * fr[0]:.1f} % (y), {100 * fr[1]:.1f} % (z).  The truth topic carries '
                    'the additive bias only; the bias states also absorb what acts like a bias '
                    'but is not one: the nonlinearity (k f^2 on f_z ~ g) and scale factor, '
                    f'here {_accel_terms(ch["profile"])}.'
                )
            if ab and 'fraction_within_3sigma' not in ab:
                out.append(
                    f'`{p}` {label}: no accelerometer-bias sigma (the replay of the raw IMU '
                    f'did not reproduce the published tilt: '
                    f'{ab.get("replay_error") or ab.get("replay_max_theta_diff_rad")}), '
                    'e.g. the node ran with non-default parameters or lost input.'
                )
    out += _external_notes(metrics)
    if not metrics['complete']:
        out.append(f'The bag is not complete: {metrics["warning"]}.')
    return out


def _external_notes(metrics: dict) -> list[str]:
    """One sentence per external estimator whose published variance is inconsistent."""
    out = []
    for p, ch in metrics['chains'].items():
        for topic, e in ch.get('external', {}).items():
            frac = e.get('fraction_within_3sigma')
            nt = e.get('nees_theta') or {}
            m, (lo, hi) = nt.get('mean'), nt.get('band', (None, None))
            if frac is not None and math.isfinite(frac) and frac < IN3SIGMA_FLOOR:
                out.append(
                    f'`{p}` `{topic}` (external): only {100 * frac:.1f} % of its errors lie '
                    'within its own +-3 sigma: its orientation_covariance[0] is too small.'
                )
            if m is not None and lo is not None and math.isfinite(m) and not lo <= m <= hi:
                side = 'above' if m > hi else 'below'
                what = 'smaller' if m > hi else 'larger (conservative)'
                out.append(
                    f'`{p}` `{topic}` (external): tilt NEES {m:.3g} is {side} its 95 % band '
                    f'[{lo:.3g}, {hi:.3g}]: its published variance is {what} than its error.'
                )
    return out


def _fmt(x, scale=1.0, nd=4):
    try:
        return f'{float(x) * scale:.{nd}g}'
    except (TypeError, ValueError):
        return '-'


def _external_table_row(p: str, ch: dict, topic: str, e: dict) -> str:
    """The estimation-table row of an external estimator (no bias column; '-' if unscored)."""
    deg = 180.0 / math.pi
    lat = e.get('latency_ms') or {}
    nt = e.get('nees_theta') or {}
    band = nt.get('band') or [float('nan')] * 2
    nees = f'{_fmt(nt.get("mean"), 1, 3)} [{_fmt(band[0], 1, 3)}, {_fmt(band[1], 1, 3)}]'
    return (
        f'| `{p}` | {ch["profile"]} | `{topic}` (external) | '
        f'{_fmt(e.get("rms_error_rad"), deg)} | {_fmt(e.get("max_abs_error_rad"), deg)} | '
        f'{_fmt(ch["farrenkopf_sigma_rad"], deg)} | {_fmt(e.get("rms_over_farrenkopf"))} | '
        f'{_fmt(e.get("fraction_within_3sigma"))} | {nees if nt else "-"} | - | '
        f'{_fmt(lat.get("p50"), 1, 3)}/{_fmt(lat.get("p95"), 1, 3)} |'
    )


def _external_section(metrics: dict) -> list[str]:
    """report.md lines on the external estimators: what they are, and per topic the
    messages, the samples left out and why, and whether it was scored."""
    rows = [
        (p, t, e) for p, ch in metrics['chains'].items() for t, e in ch.get('external', {}).items()
    ]
    if not rows:
        return []
    lines = [
        '',
        '## External estimators',
        '',
        'Rows `(external)` above: each sensor_msgs/Imu topic that carries an orientation '
        "(orientation_covariance[0] != -1, quaternion not zero) and is not the graph's own, "
        'and each `--estimator` topic, scored in the chain of its namespace '
        '(metrics.json: `chains.<chain>.external.<topic>`).  theta = 2 atan2(q_x, q_w) '
        'against the truth interpolated at its stamps; within 3 sigma and NEES use its '
        'orientation_covariance[0] where it is finite and > 0; latency against the truth '
        'of the same stamp.  Samples with no orientation, a non-finite or non-unit '
        f"(| |q| - 1 | > {UNIT_TOLERANCE:g}) quaternion, or a stamp outside the truth's span "
        'are left out and counted.',
        '',
        '| chain | topic | messages | raw input | lost (stamp gaps) | scored after cut | '
        'left out | stopped early [s] | status |',
        '|---|---|---|---|---|---|---|---|---|',
    ]
    for p, t, e in rows:
        rej = ', '.join(f'{k} {n}' for k, n in (e.get('rejected') or {}).items()) or '-'
        lines.append(
            f'| `{p}` | `{t}` | {e.get("messages", "-")} | {e.get("raw_messages", "-")} | '
            f'{e.get("lost", "-")} | {e.get("scored", "-")} | {rej} | '
            f'{_fmt(e.get("stopped_early_s"), 1, 3)} | {e.get("error", "scored")} |'
        )
    return lines


def _markdown(metrics: dict, files: list[str]) -> str:
    deg = 180.0 / math.pi
    lines = ['# balancin run report', '', f'Bag: `{metrics["bag"]}`', '']
    if metrics['warning']:
        lines += [f'**Warning:** {metrics["warning"]}', '']
    lines += [
        '## Estimation (after the convergence cut)',
        '',
        '| chain | profile | filter | RMS [deg] | max [deg] | Farrenkopf sigma [deg] | '
        'RMS/sigma | within 3 sigma | tilt NEES [95 % band] | bias RMS [deg/s] | '
        'latency p50/p95 [ms] |',
        '|---|---|---|---|---|---|---|---|---|---|---|',
    ]
    for p, ch in metrics['chains'].items():
        for label in ch.get('filters', graph.DEFAULT_FILTERS):
            e = ch.get(label)
            if not e:
                continue
            lat = e.get('latency_ms', {})
            nt = e.get('nees_theta') or {}
            band = nt.get('band') or [float('nan')] * 2
            nees = f'{_fmt(nt.get("mean"), 1, 3)} [{_fmt(band[0], 1, 3)}, {_fmt(band[1], 1, 3)}]'
            lines.append(
                f'| `{p}` | {ch["profile"]} | {label} | {_fmt(e["rms_error_rad"], deg)} | '
                f'{_fmt(e["max_abs_error_rad"], deg)} | {_fmt(ch["farrenkopf_sigma_rad"], deg)} | '
                f'{_fmt(e["rms_over_farrenkopf"])} | {_fmt(e.get("fraction_within_3sigma"))} | '
                f'{nees} | {_fmt(e.get("bias_rms_error_rad_s"), deg)} | '
                f'{_fmt(lat.get("p50"), 1, 3)}/{_fmt(lat.get("p95"), 1, 3)} |'
            )
        lines += [_external_table_row(p, ch, t, e) for t, e in ch.get('external', {}).items()]
        lines.append(
            f'| `{p}` | {ch["profile"]} | accelerometer only | '
            f'{_fmt(ch["accel_only"]["rms_error_rad"], deg)} | | | | | | | |'
        )
    for p, ch in metrics['chains'].items():
        for label in ch.get('filters', graph.DEFAULT_FILTERS):
            ab = (ch.get(label) or {}).get('accel_bias')
            if not ab:
                continue
            fr = ab.get('fraction_within_3sigma') or [float('nan')] * 2
            sg = ab.get('final_sigma_mg') or [float('nan')] * 2
            lines.append(
                f'\nAccelerometer bias (`{p}` {label}): RMS error y {_fmt(ab["rms_error_mg"][0], 1, 3)}'
                f' mg, z {_fmt(ab["rms_error_mg"][1], 1, 3)} mg; final sigma y {_fmt(sg[0], 1, 3)} mg,'
                f' z {_fmt(sg[1], 1, 3)} mg; within +-3 sigma y {_fmt(fr[0], 1, 3)}, z '
                f'{_fmt(fr[1], 1, 3)} (sigma from a replay of the raw IMU through the same core).'
            )
    lines += _external_section(metrics)
    notes = explanations(metrics)
    if notes:
        lines += ['', '**Why some figures are not what a consistent filter gives:**', '']
        lines += [f'- {n}' for n in notes]
    cut = [ch['convergence_cut_s'] for ch in metrics['chains'].values()]
    lines += [
        '',
        f'Convergence cut: the first {_fmt(cut[0] if cut else float("nan"))} s of each '
        'chain are excluded (10 s, about 5 time constants of the bias estimate '
        'for the 3DM-GX1 defaults; half the run if shorter).',
        '',
    ]
    for f in files:
        lines += [f'![{f}]({f})', '']
    sent = metrics.get('delivery', {}).get('sent', {})
    lines += [
        '## Messages',
        '',
        f'Complete: **{"yes" if metrics["complete"] else "no"}** (every topic holds what its '
        'publisher says it sent, in its final /diagnostics).',
        '',
        '| topic | type | sent | recorded | lost (stamp gaps) |',
        '|---|---|---|---|---|',
    ]
    for t, e in metrics['topics'].items():
        n = sent.get(t, {}).get('sent', '-')
        lines.append(f'| `{t}` | {e["type"]} | {n} | {e["messages"]} | {e.get("lost", "-")} |')
    return '\n'.join(lines) + '\n'


def json_safe(o):
    if isinstance(o, dict):
        return {k: json_safe(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [json_safe(v) for v in o]
    if isinstance(o, (float, np.floating)):
        return float(o) if math.isfinite(o) else None
    if isinstance(o, np.integer):
        return int(o)
    return o


def write_report(
    bag, out, settle=10.0, chains=None, force=False, run=None, estimators=None
) -> dict:
    """Analyse ``bag`` and write the report files into ``out``; returns the metrics.
    ``estimators``: external estimator topics to score besides those found."""
    bag, out = Path(bag), Path(out)
    if run is None:
        rj = (bag if bag.is_dir() else bag.parent).parent / 'run.json'
        rj2 = (bag if bag.is_dir() else bag.parent) / 'run.json'
        run = {}
        for f in (rj2, rj):
            if f.is_file():
                try:
                    run = json.loads(f.read_text())
                except ValueError as exc:
                    raise ReportError(f'{f} is not valid JSON: {exc}') from None
                break
    if not force and out.is_dir():
        clash = [f for f in (*OUTPUTS, ACCEL_BIAS_PNG) if (out / f).exists()]
        if clash:
            raise ReportError(
                f'{out} already has report files {clash}; use --force to replace them'
            )
    metrics, series = analyze(bag, run, settle, chains, estimators)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix='.report-', dir=out.parent))
    try:
        files = _plots(series, metrics, tmp)
        metrics['plots'] = files
        (tmp / 'metrics.json').write_text(json.dumps(json_safe(metrics), indent=2) + '\n')
        (tmp / 'report.md').write_text(_markdown(metrics, files))
        out.mkdir(parents=True, exist_ok=True)
        for f in tmp.iterdir():
            f.replace(out / f.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return metrics


def main(argv=None) -> int:
    """Console script ``balancin_report``."""
    p = argparse.ArgumentParser(prog='balancin_report', description=__doc__.split('\n\n')[0])
    p.add_argument('bag', help='bag directory (or .mcap file)')
    p.add_argument('--out', required=True, metavar='RUN_DIR', help='directory for the report files')
    p.add_argument(
        '--settle',
        type=float,
        default=10.0,
        metavar='S',
        help='convergence cut: seconds excluded from the metrics (default 10)',
    )
    p.add_argument('--chains', nargs='+', metavar='NS', help='only these chain namespaces')
    p.add_argument('--force', action='store_true', help='replace existing report files')
    p.add_argument(
        '--estimator',
        action='append',
        default=[],
        metavar='TOPIC',
        help='also score this sensor_msgs/Imu topic as an external estimator (repeatable; '
        "every Imu topic with an orientation that is not the graph's own is scored anyway)",
    )
    a = p.parse_args(argv)
    try:
        m = write_report(a.bag, a.out, a.settle, a.chains, a.force, estimators=a.estimator)
    except ReportError as exc:
        print(f'balancin_report: error: {exc}', file=sys.stderr, flush=True)
        return 1
    if m['warning']:
        print(f'balancin_report: warning: {m["warning"]}', file=sys.stderr)
    deg = 180 / math.pi
    for pfx, ch in m['chains'].items():
        rms = ', '.join(
            f'{k} {_fmt(ch[k]["rms_error_rad"], deg)} deg' for k in ch['filters'] if k in ch
        )
        print(
            f'chain {pfx} ({ch["profile"]}): RMS {rms}; '
            f'Farrenkopf sigma {_fmt(ch["farrenkopf_sigma_rad"], deg)} deg'
        )
        for topic, e in ch.get('external', {}).items():
            got = e.get('error') or f'RMS {_fmt(e["rms_error_rad"], deg)} deg'
            print(f'  external {topic}: {got}')
    print(f'report: {Path(a.out) / "report.md"}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
