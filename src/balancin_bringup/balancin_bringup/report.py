"""balancin_report: a recorded run -> plots, metrics.json and report.md (no rclpy).

A *chain* is every topic prefix P with ``P imu/data_raw`` in the bag (``/``, ``/gx1/``).
Per chain, against the ground truth interpolated at each stamp, after the convergence
cut t >= t0 + ``--settle`` (10 s, or half a shorter run):

* theta_M = atan2(f_y, f_z) and the gyro integration theta_true(t0) + sum omega_x dt;
* a row per filter of the run (balancin_kf.kinds) and per external estimator (any
  other sensor_msgs/Imu with an orientation, theta = 2 atan2(q_x, q_w)): RMS and max
  of e = theta_hat - theta_true [rad], RMS / Farrenkopf sigma, fraction within +-3 sigma
  and tilt NEES e^2 / P_thth of the published variance, latency (receive time of the
  estimate minus that of the truth of the same stamp), bias errors; the course
  filter's innovations and NIS reconstructed, and its NIS from /diagnostics;
* per topic: messages, lost ones (stamp gaps) and what its publisher says it sent.

A chain's profile: ``run.json`` beside the bag (``{"chains": {"/gx1/": ...}}`` or
``{"profile": ...}``), else a namespace equal to a catalog name, else 3dm_gx1.  Bad
input exits 1 with the reason and writes nothing (files move into RUN_DIR whole).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
import traceback
from pathlib import Path

import numpy as np

from balancin_analysis.bound import tilt_bound
from balancin_analysis.consistency import nees_band
from balancin_bringup import bagio, columns, envelope
from balancin_bringup.replay import replay
from balancin_common import graph
from balancin_common.constants import STANDARD_GRAVITY
from balancin_imu.catalog import load_profile, profile_names
from balancin_kf.farrenkopf import steady_sigma
from balancin_kf.kinds import KINDS, TILT_BIAS
from balancin_kf.noise import filter_noise

RAW = graph.IMU_RAW.name
TRUTH = graph.GROUND_TRUTH.name
IMU_TYPE = graph.IMU_RAW.type_name
DEFAULT_PROFILE = '3dm_gx1'
OUTPUTS = ('metrics.json', 'report.md', 'theta.png', 'error.png', 'bias.png')
OUTPUTS += ('innovation.png', 'chains.png')
#: written when the chain has a bias-aware filter and the accelerometer-bias truth
ACCEL_BIAS_PNG = 'accel_bias.png'
#: largest |theta_replay - theta_published| [rad] for the replayed covariance to be used
REPLAY_TOLERANCE = 1e-6
#: a filter whose fraction within +-3 sigma is below this gets an explanation
IN3SIGMA_FLOOR = 0.97
#: plot colours of external estimators, in turn (those of no filter kind)
EXTERNAL_COLORS = ('tab:brown', 'tab:red', 'tab:olive', 'tab:pink', 'gold', 'navy', 'teal')
#: largest | |q| - 1 | of an external estimate's quaternion that is still used
UNIT_TOLERANCE = 1e-3
#: why a sample of an external estimate is left out, in the order checked
REJECT_REASONS = ('no_orientation', 'nonfinite', 'non_unit_quaternion', 'no_truth')
#: an estimate whose usable samples end/start more raw periods than this inside the run
GAP_PERIODS = 10
DEG = 180.0 / math.pi
MG = 1e3 / STANDARD_GRAVITY  # m/s^2 -> mg
NAN = float('nan')

_RAW_FIELDS = ('angular_velocity.x', 'linear_acceleration.y', 'linear_acceleration.z')
_VECTOR_YZ = ('vector.y', 'vector.z')
COV0 = 'orientation_covariance[0]'
THETA = 'position[0]'  # of a sensor_msgs/JointState: the seesaw joint's angle [rad]


class ReportError(Exception):
    """Input the report cannot use (message for the user)."""


def _series(table, *fields):
    """(header stamps [s], a float array per field path) of a topic's columns.Table."""
    return (table.seconds(), *(np.array(table[f], float) for f in fields))


def _rms(x):
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if len(x) else NAN


def _mean(x) -> float:
    return float(np.mean(x)) if len(x) else NAN


def lost_messages(stamps) -> tuple[int, float]:
    """(lost, nominal period): gaps > 1.5 periods of the median stamp step."""
    t = np.sort(np.asarray(stamps, float))
    if len(t) < 3:
        return 0, NAN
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
    p50, p95 = np.percentile(lat, (50, 95))
    stats = dict(mean=lat.mean(), p50=p50, p95=p95, max=lat.max())
    return {'samples': len(lat)} | {k: float(v) for k, v in stats.items()}


def chain_prefixes(topics) -> list[str]:
    return sorted(t[: -len(RAW)] for t in topics if t.endswith('/' + RAW))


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


def chain_profile(prefix: str, run: dict) -> str:
    chains = run.get('chains') or {}
    for key in (prefix, prefix.strip('/'), '/' + prefix.strip('/') + '/'):
        if key in chains:
            return chains[key]
    ns = prefix.strip('/')
    return ns if ns in profile_names() else run.get('profile') or DEFAULT_PROFILE


# --------------------------------------------------------------------------- delivery
def _last_status(diagnostics) -> dict[str, dict]:
    """status name -> its last key/values (the final report a node publishes when it stops)."""
    return {st.name: {k.key: k.value for k in st.values} for _, a in diagnostics for st in a.status}


def final_counts(diagnostics, kind: str = 'published') -> dict[str, int]:
    """topic -> messages its publisher says it sent (``published.<topic>`` keys)."""
    return _counts(_last_status(diagnostics), kind)


def _keyed(last: dict[str, dict], kind: str):
    """(status name, topic, count) of every ``<kind>.<topic>`` key of the last statuses."""
    for name, kv in last.items():
        for key, value in kv.items():
            if key.startswith(kind + '.'):
                yield name, key[len(kind) + 1 :], int(value)


def _counts(last: dict[str, dict], kind: str) -> dict[str, int]:
    sent: dict[str, int] = {}
    for _, topic, n in _keyed(last, kind):
        sent[topic] = max(sent.get(topic, 0), n)
    return sent


def reader_counts(diagnostics) -> dict[str, tuple[str, int]]:
    """'<node> <- <topic>' -> (topic, messages that node's reader says it received)."""
    return {label: (t, got) for label, t, got, _ in _reader_rows(_last_status(diagnostics))}


def _reader_rows(last: dict[str, dict]):
    """(label '<node> <- <topic>', topic, received, missing) per graph reader; missing: the
    input samples that node found missing from its input's stamps (``input_missing``,
    whatever lost them), None if it does not say."""
    for name, topic, n in _keyed(last, 'received'):
        missing = last[name].get('input_missing')
        label = f'{name.split(":")[0]} <- {topic}'
        yield label, topic, n, None if missing is None else int(missing)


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
    """Sent (final /diagnostics counts) against recorded, per topic and per graph reader
    (what each filter / IMU node took of its input); the shortfalls; the nodes whose
    final report is not in the bag."""
    last = _last_status(data.get(graph.DIAGNOSTICS.name, []))
    sent = _counts(last, 'published')
    per_topic, readers, shortfall = {}, {}, {}
    for topic, n in sorted(sent.items()):
        got = len(data.get(topic, []))
        per_topic[topic] = {'sent': n, 'recorded': got, 'lost': n - got}
        if got < n:
            shortfall[topic] = per_topic[topic]
    for label, topic, got, missing in sorted(_reader_rows(last), key=lambda r: r[0]):
        if topic not in sent:
            continue
        n = sent[topic]
        extra = {} if missing is None else {'missing': missing}  # the node's own count
        readers[label] = {'sent': n, 'received': got, 'lost': n - got, **extra}
        if got < n:
            shortfall[label] = {'sent': n, 'recorded': got, 'lost': n - got, **extra}
    return dict(sent=per_topic, readers=readers, shortfall=shortfall, not_final=_not_final(last))


def _warn(metrics: dict, text: str) -> None:
    """Append ``text`` to the metrics' warning."""
    metrics['warning'] = f'{metrics["warning"]}; {text}' if metrics['warning'] else text


def _delivery_warnings(metrics: dict, delivery: dict) -> None:
    """Mark the bag not complete, with the reason, for shortfalls, missing final counts
    and nodes whose final report is not in the bag."""
    why = []
    if delivery['shortfall']:
        why.append('messages lost: ' + '; '.join(
            f'{t}: {d["recorded"]} of {d["sent"]} '
            + ('received by that node' if ' <- ' in t else 'in the bag')
            + (f' ({d["missing"]} missing from its stamps)' if 'missing' in d else '')
            for t, d in delivery['shortfall'].items()
        ))  # fmt: skip
    elif not delivery['sent']:
        why.append('no final published counts in /diagnostics: delivery cannot be checked '
                   '(the publishers were not stopped before the recorder?)')  # fmt: skip
    if delivery['not_final']:
        why.append(f'final /diagnostics of {", ".join(delivery["not_final"])} not in the bag: '
                   'their counts, from an earlier report, are a lower bound')  # fmt: skip
    for text in why:
        _warn(metrics, text)
    metrics['complete'] = metrics['complete'] and not why


def _topic_table(topics, data) -> dict:
    """topic -> type, messages and, for stamped topics, lost messages and nominal period."""
    out = {}
    for topic, info in sorted(topics.items()):
        msgs = data.get(topic, [])
        out[topic] = {'type': info.msgtype, 'messages': len(msgs) or info.count}  # unknown type
        if isinstance(msgs, columns.Table) and bagio.stamp_kind(info.msgtype) == 'header':
            lost, period = lost_messages(msgs.seconds())
            out[topic].update(lost=lost, nominal_period_s=period)
    return out


# --------------------------------------------------------------------------- accelerometer bias
def accel_bias_check(data, kind: str, prefix: str, ctx: dict, est):
    """(metrics, plot series) of a bias-aware filter's accelerometer-bias estimate
    against the chain's ``imu/accel_bias_true``, or None if either is missing.

    Error e = b_hat - b_true per axis (y, z) after the cut [m/s^2, reported in mg];
    sigma from a replay of the raw IMU (:func:`_replayed_sigma`)."""
    est_msgs = data.get(prefix + graph.ACCEL_BIAS.name, [])
    true_msgs = data.get(ctx['chain'] + graph.ACCEL_BIAS_TRUE.name, [])
    if not est_msgs or not true_msgs:
        return None
    tb, *b = _series(est_msgs, *_VECTOR_YZ)
    tt, *bt = _series(true_msgs, *_VECTOR_YZ)
    b_hat = np.column_stack(b)
    b_true = np.column_stack([np.interp(tb, tt, v) for v in bt])
    t_cut = ctx['t_cut']
    err, late = b_hat - b_true, tb >= t_cut
    out = {
        'rms_error_mg': [_rms(e) * MG for e in err[late].T],
        'final_error_mg': (err[-1] * MG).tolist(),
        'true_mean_mg': [float(np.mean(v)) * MG for v in b_true[late].T] if late.any() else None,
    }
    series = {'t': tb, 'b': b_hat, 'true': b_true, 't_cut': t_cut, 'kind': kind}
    sigma = _replayed_sigma(kind, ctx['profile'], ctx['raw'], est, tb, out)
    if sigma is not None:
        series['sigma'] = sigma
        out['fraction_within_3sigma'] = (np.abs(err[late]) <= 3.0 * sigma[late]).mean(0).tolist()
        out['final_sigma_mg'] = (sigma[-1] * MG).tolist()
    return out, series


def _replayed_sigma(kind, profile, raw, est, tb, out: dict):
    """sigma (N, 2) [m/s^2] of the accelerometer biases at ``tb`` from a replay of the raw
    IMU ``raw`` = (t, omega_x, f_y, f_z) through the same core (replay.py); None when the
    replay fails or its tilt differs from the published ``est`` = (t, theta) by more
    than REPLAY_TOLERANCE (the figures go into ``out``)."""
    tr, wx, fy, fz = raw
    try:
        r = replay(kind, profile, tr, wx, fy, fz)
    except Exception as exc:  # noqa: BLE001 - unknown profile, degenerate data: no sigma
        out['replay_error'] = str(exc)
        return None
    te, the = est
    ok = r['accepted']
    diff = np.abs(np.interp(te, tr[ok], r['theta'][ok]) - the)
    out['replay_max_theta_diff_rad'] = float(diff.max()) if len(diff) else NAN
    if not out['replay_max_theta_diff_rad'] <= REPLAY_TOLERANCE:
        return None
    var = np.diagonal(r['P_full'], axis1=1, axis2=2)[ok, 2:4]
    return np.column_stack([np.interp(tb, tr[ok], np.sqrt(v)) for v in var.T])


# --------------------------------------------------------------------------- external estimators
def _wrap(a):
    """Angles [rad] wrapped to (-pi, pi]."""
    return math.pi - np.mod(math.pi - np.asarray(a, float), 2.0 * math.pi)


def own_imu_topics(topics, prefixes, run: dict) -> set[str]:
    """The graph's own Imu topics: every ``imu/data_raw`` and ``balancin/ground_truth/imu``,
    and ``imu/data`` under a chain prefix and the output prefix of one of the run's
    filters or of any kind."""
    filters = [*(run.get('filters') or graph.DEFAULT_FILTERS), *KINDS]
    places = {pfx for _, _, pfx in graph.filter_places(filters)}
    filtered = {p + f + graph.IMU_FILTERED.name for p in prefixes for f in places}
    ends = ('/' + RAW, '/' + graph.GROUND_TRUTH_IMU.name)
    return {t for t in topics if t.endswith(ends) or t in filtered}


def _has_orientation(table) -> bool:
    """An orientation in some message of an Imu topic: covariance[0] != -1 (REP-145) and
    q not all zero."""
    q = np.column_stack([table[f'orientation.{a}'] for a in 'xyzw'])
    return bool(np.any((table[COV0] != -1.0) & np.any(q != 0.0, axis=1)))


def estimator_topics(topics, data, prefixes, run: dict, named=()) -> list[tuple[str, bool]]:
    """(topic, named) of each external estimator: the ``--estimator`` topics (named, made
    absolute, in their order), then every other Imu topic that carries an orientation
    and is not one of the graph's own (:func:`own_imu_topics`)."""
    named = list(dict.fromkeys(t if t.startswith('/') else '/' + t for t in named or ()))
    own = own_imu_topics(topics, prefixes, run)
    found = [
        t
        for t, info in sorted(topics.items())
        if info.msgtype == IMU_TYPE
        and t not in own
        and t not in named
        and t in data
        and _has_orientation(data[t])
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
    t, *q, var = _series(msgs, *(f'orientation.{a}' for a in 'xyzw'), COV0)
    q = np.column_stack(q)
    with np.errstate(invalid='ignore', over='ignore'):
        checks = (
            var == -1.0,  # REP-145: no orientation
            ~np.all(np.isfinite(q), axis=1),
            ~(np.abs(np.linalg.norm(q, axis=1) - 1.0) <= UNIT_TOLERANCE),
            (t < tt[0]) | (t > tt[-1]),  # no ground truth to interpolate
        )
        theta = _wrap(2.0 * np.arctan2(q[:, 0], q[:, 3]))  # rotation about x (pivot axis)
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


def _error_figures(err, late, ctx: dict) -> dict:
    """RMS and max |error| [rad] after the cut, and RMS over the Farrenkopf sigma and
    over the tilt PCRB (the chain's ``ctx``)."""
    rms, bound, pcrb = _rms(err[late]), ctx['bound'], ctx['pcrb']
    return {
        'rms_error_rad': rms,
        'max_abs_error_rad': float(np.max(np.abs(err[late]))) if late.any() else NAN,
        'rms_over_farrenkopf': rms / bound if bound > 0 else NAN,
        'rms_over_pcrb': rms / pcrb if pcrb > 0 else NAN,
    }


def _sigma_checks(err, var, late) -> dict:
    """Fraction of |error| within +-3 sigma and tilt NEES e^2 / var over the samples after
    the cut whose published variance [rad^2] is finite and > 0 (none: no such keys)."""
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
    rejected = {k: int(np.sum(why == i)) for i, k in enumerate(REJECT_REASONS, 1)}
    row['rejected'] = {k: n for k, n in rejected.items() if n}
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
    err = np.full(len(t), NAN)
    err[ok] = _wrap(theta[ok] - np.interp(t[ok], ctx['tt'], ctx['th']))
    row.update(_error_figures(err, late, ctx), **_sigma_checks(err, var, late))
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
        rows[topic] = row | {'named': named, 'color': external_color(first_color + i)}
        if s is not None:
            series[topic] = {**s, 'color': rows[topic]['color']}
    return rows, series


# --------------------------------------------------------------------------- built-in filters
def _truth_topic(bag, p: str, data, topics) -> str:
    """The chain's ground-truth topic: its own, else the root one, else any in the bag."""
    for t in (p + TRUTH, '/' + TRUTH, *(t for t in topics if t.endswith(TRUTH))):
        if t in data:
            if not data[t]:
                break
            return t
    raise ReportError(f'{bag} has no {TRUTH} messages to compare with')


def _chain(bag, p: str, rd, data, run: dict, recv: dict, settle: float):
    """(metrics, plot series, scoring context) of chain ``p`` before its estimator rows:
    truth, raw IMU, convergence cut, profile, Farrenkopf sigma and tilt PCRB
    (analysis.bound, on the bag's true trajectory), the accelerometer-only tilt and the
    gyro integration."""
    truth_topic = _truth_topic(bag, p, data, rd.topics)
    tt, th = _series(data[truth_topic], THETA)
    raw = data.get(p + RAW, [])
    if len(raw) < 3:
        raise ReportError(f'{p}{RAW} has {len(raw)} messages; need at least 3')
    tr, wx, fy, fz = _series(raw, *_RAW_FIELDS)
    dt, t0, t1 = float(np.median(np.diff(tr))), float(tr[0]), float(tr[-1])
    cut = settle if (t1 - t0) >= 2 * settle else 0.5 * (t1 - t0)
    filters = [k for k, _ in filter_prefixes(run, p)]
    profile = chain_profile(p, run)
    ch = dict(filters=filters, profile=profile, truth_topic=truth_topic, dt_s=dt)
    ch.update(convergence_cut_s=cut, t_start_s=t0, t_end_s=t1)
    prof = profile  # the loaded profile once it loads (the replay takes either)
    try:
        prof = load_profile(profile)
        noise = filter_noise(prof, dt)
        bound = steady_sigma(noise, dt)
        pcrb = tilt_bound(prof, noise, dt, np.interp(tr[1:] - 0.5 * dt, tt, th), (fy[0], fz[0]))
    except Exception as exc:  # noqa: BLE001 - unknown profile / degenerate noise
        bound, noise, pcrb = NAN, None, np.full(len(tr) - 1, NAN)
        ch['farrenkopf_error'] = str(exc)
    ch['farrenkopf_sigma_rad'] = bound
    ch['pcrb_rms_rad'] = math.sqrt(float(np.mean(pcrb[tr[1:] >= t0 + cut])))
    theta_m, theta_true = np.arctan2(fy, fz), np.interp(tr, tt, th)
    gyro_int = theta_true[0] + np.concatenate([[0.0], np.cumsum(wx[:-1] * np.diff(tr))])
    ch['accel_only'] = {'rms_error_rad': _rms((theta_m - theta_true)[tr >= t0 + cut])}
    ch['gyro_integration'] = {'final_error_rad': float(gyro_int[-1] - theta_true[-1])}
    s = dict(filters=filters, t_raw=tr, theta_m=theta_m, gyro_int=gyro_int, tt=tt, th=th)
    s['t_cut'], s['pcrb'] = t0 + cut, (tr[1:], np.sqrt(pcrb))
    ctx = dict(chain=p, tt=tt, th=th, t_cut=t0 + cut, t0=t0, t1=t1, dt=dt, bound=bound)
    ctx['pcrb'] = ch['pcrb_rms_rad']
    ctx.update(noise=noise, profile=prof, raw=(tr, wx, fy, fz), theta_m=theta_m)
    ctx.update(raw_n=len(raw), r_truth=recv.get(truth_topic, {}), topics=rd.topics)
    bias_true = data.get(p + graph.GYRO_BIAS_TRUE.name, [])
    if bias_true:
        ctx['bias_true'] = _series(bias_true, 'vector.x')
        s['tbt'], s['bt'] = ctx['bias_true']
    return ch, s, ctx


def filter_row(kind: str, prefix: str, data, ctx: dict, recv: dict):
    """(metrics row, plot series) of one filter of a chain, None if it published no
    estimate: the error figures, +-3 sigma and NEES from its ``imu/data``, the gyro-bias
    error, the latency and, for a bias-aware kind, the accelerometer bias."""
    topic = prefix + graph.ESTIMATE.name
    if not data.get(topic):
        return None
    te, the = _series(data[topic], THETA)
    err = the - np.interp(te, ctx['tt'], ctx['th'])
    late = te >= ctx['t_cut']
    e = {'topic': topic, 'messages': len(te), **_error_figures(err, late, ctx)}
    s = {'t': te, 'theta': the, 'err': err}
    imu = data.get(prefix + graph.IMU_FILTERED.name, [])
    if imu:
        ti, var = _series(imu, COV0)
        s['sigma'] = np.interp(te, ti, np.sqrt(np.maximum(var, 0.0)))
        e.update(_sigma_checks(err, s['sigma'] ** 2, late))
    bias = data.get(prefix + graph.GYRO_BIAS.name, [])
    if bias:
        s['tb'], s['b'] = _series(bias, 'vector.x')
        if 'bias_true' in ctx:
            berr = s['b'] - np.interp(s['tb'], *ctx['bias_true'])
            e['bias_rms_error_rad_s'] = _rms(berr[s['tb'] >= ctx['t_cut']])
            e['bias_final_error_rad_s'] = float(berr[-1])
    if KINDS[kind].accel_bias:
        ab = accel_bias_check(data, kind, prefix, ctx, (te, the))
        if ab:
            e['accel_bias'], s['accel_bias'] = ab
    lat = latency_ms(recv.get(topic, {}), ctx['r_truth'])
    if lat:
        e['latency_ms'] = lat
    return e, s


def innovations(ctx: dict, s: dict) -> tuple[dict, dict]:
    """(metrics, series) of the course filter's innovations, reconstructed from its
    consecutive estimates ``s`` and the raw IMU (dt = t_k - t_k-1, sigma of P_thth)::

        nu_k = theta_M,k - (theta_k-1 + (omega_k - b_k-1) dt)     [rad]
        NIS_k = nu_k^2 / (sigma_k-1^2 + sigma_v^2 dt + sigma_a,level^2)
    """
    tr, wx = ctx['raw'][:2]
    noise, late = ctx['noise'], tr[1:] >= ctx['t_cut']
    th_i, b_i = np.interp(tr, s['t'], s['theta']), np.interp(tr, s['tb'], s['b'])
    nu = ctx['theta_m'][1:] - (th_i[:-1] + (wx[1:] - b_i[:-1]) * np.diff(tr))
    sig = np.interp(tr[:-1], s['t'], s.get('sigma', np.zeros_like(s['t'])))
    nis = nu**2 / (sig**2 + noise.sigma_v**2 * ctx['dt'] + noise.sigma_theta_level() ** 2)
    e = {'innovation_rms_rad': _rms(nu[late]), 'innovation_mean_rad': _mean(nu[late])}
    e['nis_mean_reconstructed'] = _mean(nis[late])
    return e, {'t': tr[1:], 'nu': nu, 'nis': nis}


def diagnostics_nis(data, kind: str | None) -> list[float]:
    """Every mean NIS that the ``kind`` filter's node published in /diagnostics."""
    out = []
    for _, d in data.get(graph.DIAGNOSTICS.name, []) if kind else ():
        for st in d.status:
            kv = {k.key: k.value for k in st.values}
            if kv.get('filter_type') == kind and kv.get('mean_nis', 'nan') != 'nan':
                out.append(float(kv['mean_nis']))
    return out


def _filter_rows(ch: dict, s: dict, ctx: dict, data, run: dict, recv: dict) -> None:
    """Add each filter's row and series to a chain's ``ch`` and ``s``, with the course
    filter's innovations and its NIS from /diagnostics."""
    course = course_filter(ch['filters'])
    for kind, prefix in filter_prefixes(run, ctx['chain']):
        got = filter_row(kind, prefix, data, ctx, recv)
        if got is None:
            continue
        ch[kind], s[kind] = got
        if kind == course and 'b' in s[kind] and ctx['noise'] is not None:
            figures, s['innov'] = innovations(ctx, s[kind])
            ch[kind].update(figures)
    nis = diagnostics_nis(data, course)
    if nis:
        ch['kalman_diagnostics_mean_nis'] = nis


def _read(bag):
    """(reader, {topic: columns.Table, /diagnostics: [(bag time, message)]}) of a bag;
    ReportError if it cannot be read."""
    try:
        return columns.read(bag, typed=(graph.DIAGNOSTICS.name,))
    except bagio.BagError as exc:
        raise ReportError(str(exc)) from None
    except Exception as exc:  # noqa: BLE001 - rosbags deserialisation of a corrupt bag
        raise ReportError(f'cannot read {bag}: {exc}') from None


def _chosen_chains(bag, topics, prefixes, chains) -> list[str]:
    """The chain prefixes to analyse: all, or the namespaces ``chains``."""
    if not prefixes:
        raise ReportError(
            f'{bag} has no */{RAW} topic ({IMU_TYPE}); topics: '
            + (', '.join(sorted(topics)) or 'none')
        )
    if not chains:
        return prefixes
    want = ['/' + c.strip('/') + '/' if c.strip('/') else '/' for c in chains]
    unknown = [c for c in want if c not in prefixes]
    if unknown:
        raise ReportError(f'chain(s) {unknown} not in the bag; it has: {prefixes}')
    return want


def analyze(bag, run=None, settle: float = 10.0, chains=None, estimators=None):
    """(metrics, series for the plots) of a bag; raises ReportError.

    ``estimators``: topics of external estimators to score besides those found
    (:func:`estimator_topics`); their rows go to ``metrics['chains'][p]['external']``."""
    run = run or {}
    rd, data = _read(bag)
    all_prefixes = chain_prefixes(rd.topics)
    prefixes = _chosen_chains(bag, rd.topics, all_prefixes, chains)
    named = [*run.get('estimators', ()), *(estimators or ())]  # the launcher's, then --estimator
    found = estimator_topics(rd.topics, data, all_prefixes, run, named)
    timed = {t for t in rd.topics if t.endswith((TRUTH, graph.ESTIMATE.name))}
    recv = rd.recv_times(timed | {t for t, _ in found})  # the latency's topics
    metrics = dict(bag=str(bag), complete=rd.complete, warning=rd.warning, settle_s=settle)
    metrics.update(topics=_topic_table(rd.topics, data), chains={})
    metrics['delivery'] = delivery_check(rd, data)
    _delivery_warnings(metrics, metrics['delivery'])
    series = {}
    for p in prefixes:
        ch, s, ctx = _chain(bag, p, rd, data, run, recv, settle)
        _filter_rows(ch, s, ctx, data, run, recv)
        mine = [f for f in found if estimator_chain(f[0], all_prefixes) == p]
        if mine:
            n = sum(len(c.get('external', ())) for c in metrics['chains'].values())
            ch['external'], s['external'] = score_estimators(mine, data, ctx, recv, n)
        metrics['chains'][p], series[p] = ch, s
    skipped = [t for t, nm in found if nm and estimator_chain(t, all_prefixes) not in prefixes]
    if skipped:
        _warn(metrics, f'estimator {", ".join(skipped)}: chain not analysed (--chains)')
    return metrics, series


# --------------------------------------------------------------------------- plots
T_LABEL = 'simulation time [s]'
#: resolution of the PNGs [pixels per inch]
DPI = 90
#: zlib level 1: the same pixels as the default 6, encoded in a third of the time
PNG_OPTIONS = {'compress_level': 1}
#: envelope bins per pixel column: a line thinner than a pixel darkens the pixels its
#: strokes cross, so four strokes per column cover it as the full line does
LINE_BINS = 4


def _figure(figsize, *grid, **kw):
    """A new Figure and its axes (object API: no pyplot state, Agg when saved)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    return fig, fig.subplots(*grid, **kw)


def _pixels(ax, per_pixel: int = 1) -> tuple[int, int]:
    """(columns, rows) of the whole figure's PNG (at least the axes' own), times
    ``per_pixel``."""
    w, h = ax.figure.get_size_inches() * DPI * per_pixel
    return int(w), int(h)


def _line(ax, x, y, *fmt, **kw):
    """``ax.plot`` of line (x, y) drawn from what a screen can show of it (envelope.line)."""
    keep = envelope.line(x, y, _pixels(ax, LINE_BINS)[0])
    return ax.plot(x[keep], y[keep], *fmt, **kw)


def _band(ax, x, lo, hi, **kw):
    """``ax.fill_between`` over the per-column extremes of both edges."""
    keep = np.union1d(*(envelope.line(x, v, _pixels(ax, LINE_BINS)[0]) for v in (lo, hi)))
    return ax.fill_between(x[keep], lo[keep], hi[keep], **kw)


def _finish(ax) -> None:
    ax.legend(loc='upper right', fontsize=8)
    ax.grid(alpha=0.3)


def _labels(s: dict) -> list[str]:
    """The filter labels present in a chain's plot series, main filter first."""
    return [k for k in s.get('filters', ()) if k in s]


def _estimates(s: dict, ch: dict):
    """(series, metrics row, name, colour, line style) of each estimate of a chain: the
    filters solid, the external estimators dashed."""
    for k in _labels(s):
        yield s[k], ch[k], k, KINDS[k].color, '-'
    for topic, x in s.get('external', {}).items():
        yield x, ch['external'][topic], topic, x['color'], '--'


def _theta_figure(s: dict, ch: dict, p: str):
    fig, ax = _figure((10, 4.5))
    _line(ax, s['tt'], s['th'] * DEG, 'k', lw=2, label='true')
    dots = envelope.dots(s['t_raw'], s['theta_m'], *_pixels(ax))
    label = 'accelerometer atan2(f_y, f_z)'
    ax.plot(s['t_raw'][dots], s['theta_m'][dots] * DEG, '.', ms=1.5, color='0.6', label=label)
    _line(ax, s['t_raw'], s['gyro_int'] * DEG, color='tab:orange', lw=1, label='gyro integration')
    for x, _, name, color, ls in _estimates(s, ch):
        _line(ax, x['t'], x['theta'] * DEG, color=color, lw=1, ls=ls, label=name)
    ax.set(xlabel=T_LABEL, ylabel='tilt theta [deg]', title=f'tilt, chain {p}')
    _finish(ax)
    return fig


def _error_figure(s: dict, ch: dict, p: str):
    """Each estimate's error, the main filter's published and the Farrenkopf +-3 sigma;
    y limits from the 99th percentile of the errors after the cut."""
    fig, ax = _figure((10, 4))
    for x, _, name, color, ls in _estimates(s, ch):
        _line(ax, x['t'], x['err'] * DEG, color=color, lw=0.8, ls=ls, label=f'{name} error')
    main = next(iter(_labels(s)), None)
    if main is not None and 'sigma' in s[main]:
        t, band = s[main]['t'], 3 * s[main]['sigma'] * DEG
        label = f'{main} +/-3 sigma (published P)'
        _band(ax, t, -band, band, color=KINDS[main].color, alpha=0.15, label=label)
    ax.axvline(s['t_cut'], color='k', ls='--', lw=0.8, label='convergence cut')
    tb, sb = s['pcrb']
    if np.isfinite(sb).any():
        _line(ax, tb, 3 * sb * DEG, color='k', lw=0.8, ls='-.', label='+/-3 sigma PCRB (the best)')
        _line(ax, tb, -3 * sb * DEG, color='k', lw=0.8, ls='-.')
    sig = ch.get('farrenkopf_sigma_rad', NAN)
    if math.isfinite(sig):
        ax.axhline(3 * sig * DEG, color='tab:red', ls=':', lw=0.8, label='+/-3 sigma Farrenkopf')
        ax.axhline(-3 * sig * DEG, color='tab:red', ls=':', lw=0.8)
    late = [np.abs(x['err'][x['t'] >= s['t_cut']]) for x, *_ in _estimates(s, ch)]
    p99 = [float(np.nanpercentile(e, 99)) for e in late if len(e)]
    if p99:
        lim = 1.3 * max(*p99, 3 * sig if math.isfinite(sig) else 0.0, 1e-6) * DEG
        ax.set_ylim(-lim, lim)
    ax.set(xlabel=T_LABEL, ylabel='estimate - true [deg]', title=f'estimation error, chain {p}')
    _finish(ax)
    return fig


def _bias_figure(s: dict, ch: dict, p: str):
    fig, ax = _figure((10, 4))
    if 'bt' in s:
        _line(ax, s['tbt'], s['bt'] * DEG, 'k', lw=2, label='true gyro bias (x)')
    for k in _labels(s):
        if 'b' in s[k]:
            _line(ax, s[k]['tb'], s[k]['b'] * DEG, color=KINDS[k].color, lw=1, label=f'{k} b_hat')
    ax.set(xlabel=T_LABEL, ylabel='gyro bias [deg/s]', title=f'gyro bias, chain {p}')
    _finish(ax)
    return fig


def _accel_bias_series(s: dict) -> dict | None:
    return next((s[k]['accel_bias'] for k in _labels(s) if 'accel_bias' in s[k]), None)


def _accel_bias_figure(s: dict, ch: dict, p: str):
    """Estimate vs truth per axis with the +-3 sigma band, and sigma over time (log
    scale: it falls at each tilt change, where the bias is observable)."""
    ab = _accel_bias_series(s)
    color, rows = KINDS[ab['kind']].color, 3 if 'sigma' in ab else 2
    fig, axes = _figure((10, 2.6 * rows), rows, 1, sharex=True)
    for i, (ax, name) in enumerate(zip(axes, 'yz')):
        _line(ax, ab['t'], ab['true'][:, i] * MG, 'k', lw=2, label=f'true b_a{name}')
        _line(ax, ab['t'], ab['b'][:, i] * MG, color=color, lw=1, label='estimate')
        if 'sigma' in ab:
            lo, hi = (ab['b'][:, i] + k * 3 * ab['sigma'][:, i] for k in (-1, 1))
            _band(ax, ab['t'], lo * MG, hi * MG, color=color, alpha=0.15, label='+/-3 sigma')
        ax.axvline(ab['t_cut'], color='k', ls='--', lw=0.8)
        ax.set(ylabel=f'b_a{name} [mg]')
        _finish(ax)
    axes[0].set_title(f'accelerometer bias ({ab["kind"]}), chain {p}')
    if 'sigma' in ab:
        for i, name in enumerate('yz'):
            _line(axes[2], ab['t'], ab['sigma'][:, i] * MG, lw=1, label=f'sigma b_a{name}')
        axes[2].set(ylabel='sigma [mg]', yscale='log')
        axes[2].legend(loc='upper right', fontsize=8)
        axes[2].grid(alpha=0.3, which='both')
    axes[-1].set_xlabel(T_LABEL)
    return fig


def _innovation_figure(s: dict, ch: dict, p: str):
    """The course filter's innovations and their NIS, a running mean against 1."""
    inn = s['innov']
    fig, (a1, a2) = _figure((10, 6), 2, 1, sharex=True)
    _line(a1, inn['t'], inn['nu'] * DEG, lw=0.5)
    a1.set(ylabel='innovation theta_M - theta_pred [deg]', title=f'innovations, chain {p}')
    w = max(1, min(100, len(inn['nis']) // 10))
    roll = np.convolve(inn['nis'], np.ones(w) / w, mode='same')
    _line(a2, inn['t'], roll, lw=1, label=f'NIS, {w}-sample mean (reconstructed)')
    a2.axhline(1.0, color='k', ls='--', lw=0.8, label='expected 1')
    a2.set(xlabel=T_LABEL, ylabel='NIS [-]', ylim=(0, max(3, float(np.nanpercentile(roll, 99)))))
    a2.legend(fontsize=8)
    a1.grid(alpha=0.3)
    a2.grid(alpha=0.3)
    return fig


def _chains_figure(series: dict, metrics: dict):
    """Every chain's errors, and each estimate's RMS against the Farrenkopf sigma."""
    fig, (a1, a2) = _figure((11, 4), 1, 2)
    names, rms, bounds = [], [], []
    for p in sorted(series):
        ch = metrics['chains'][p]
        for x, row, name, _, ls in _estimates(series[p], ch):
            _line(a1, x['t'], x['err'] * DEG, lw=0.6, ls=ls, label=f'{p} {name}')
            names.append(f'{p}\n{name}')
            rms.append(row['rms_error_rad'] * DEG)
            bounds.append(ch.get('farrenkopf_sigma_rad', NAN) * DEG)
    a1.set(xlabel=T_LABEL, ylabel='error [deg]', title='error per chain')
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
    a1.grid(alpha=0.3)
    a2.grid(alpha=0.3)
    return fig


def plots(series: dict, metrics: dict, out: Path) -> list[str]:
    """Write the first chain's figures and the all-chains one into ``out``; their names.
    With two CPUs a forked child draws every other figure (Agg draws on one thread);
    should it fail, this process draws them too."""
    p = sorted(series)[0]
    s, ch = series[p], metrics['chains'][p]
    figures = [('theta.png', _theta_figure), ('error.png', _error_figure)]
    figures.append(('bias.png', _bias_figure))
    if _accel_bias_series(s):
        figures.append((ACCEL_BIAS_PNG, _accel_bias_figure))
    if 'innov' in s:
        figures.append(('innovation.png', _innovation_figure))
    jobs = [(name, lambda draw=draw: draw(s, ch, p)) for name, draw in figures]
    jobs.append(('chains.png', lambda: _chains_figure(series, metrics)))
    sys.stdout.flush()
    sys.stderr.flush()
    child = os.fork() if hasattr(os, 'fork') and (os.cpu_count() or 1) > 1 else -1
    if child == 0:  # the child: the odd figures, then out without Python's exit handlers
        try:
            _save(jobs[1::2], out)
        except BaseException:
            traceback.print_exc()
            os._exit(1)
        os._exit(0)
    try:
        _save(jobs if child < 0 else jobs[0::2], out)
    finally:
        failed = child > 0 and os.waitpid(child, 0)[1] != 0
    if failed:
        _save(jobs[1::2], out)
    return [name for name, _ in jobs]


def _save(jobs, out: Path) -> None:
    """Draw and write each (file name, figure maker) of ``jobs``."""
    for name, draw in jobs:
        fig = draw()
        fig.tight_layout()
        fig.savefig(out / name, dpi=DPI, pil_kwargs=PNG_OPTIONS)


# --------------------------------------------------------------------------- report.md
def _consistency_notes(who: str, e: dict, kind: str | None = None) -> list[str]:
    """Why a row's +-3 sigma fraction or tilt NEES is not that of a consistent estimate;
    ``kind``: the filter kind of a built-in row (None: external)."""
    out = []
    frac = e.get('fraction_within_3sigma')
    if frac is not None and math.isfinite(frac) and frac < IN3SIGMA_FLOOR:
        out.append(
            f'{who}: only {100 * frac:.1f} % of its errors lie within its own +-3 sigma'
            + (', so its published covariance leaves out an error it makes (for the plain '
               'course filter, kind `kalman`, the accelerometer bias: docs/estimation.md '
               'section 1).' if kind else ': its orientation_covariance[0] is too small.')
        )  # fmt: skip
    nt = e.get('nees_theta') or {}
    m, (lo, hi) = nt.get('mean'), nt.get('band', (None, None))
    if m is None or lo is None or not math.isfinite(m) or lo <= m <= hi:
        return out
    if kind is None:
        side, what = ('above', 'smaller') if m > hi else ('below', 'larger (conservative)')
        why = f'{side} its 95 % band [{lo:.3g}, {hi:.3g}]: its published variance is {what} than its error'
    elif m > hi:
        why = 'above its band: the error is larger than P says'
    elif 'gyro_bias' not in KINDS[kind].states:
        why = (
            'below its band: its P holds the spread of the offsets b tau and h_c b_a over '
            'every sensor of the model, and on one sensor they are two fixed numbers that '
            'may cancel; one run cannot test that part of P, the Monte Carlo over seeds '
            'does (docs/estimation.md)'
        )
    else:
        why = 'below its band: P is larger than the error (conservative), as when a '
        why += 'random-walk bias model stands for a Gauss-Markov bias'
    if kind is not None:
        why += f' (95 % band [{lo:.3g}, {hi:.3g}] for {nt["n_eff"]:.0f} effective samples)'
    return out + [f'{who}: tilt NEES {m:.3g} is {why}.']


def _accel_bias_notes(who: str, ab: dict, profile: str) -> list[str]:
    """Why a bias-aware filter's accelerometer-bias figures are missing or inconsistent."""
    fr = ab.get('fraction_within_3sigma')
    if fr and min(fr) < IN3SIGMA_FLOOR:
        try:
            a = load_profile(profile).accel
            nl, sf = np.max(np.abs(a.nonlinearity)), np.max(np.abs(a.scale_factor))
            terms = f'{profile}: nonlinearity {100 * nl:.3g} % of full scale, scale factor {1e6 * sf:.3g} ppm'
        except ValueError:
            terms = f'unknown for profile {profile!r}'
        return [
            f'{who}: accelerometer-bias error within +-3 sigma {100 * fr[0]:.1f} % (y), '
            f'{100 * fr[1]:.1f} % (z).  The filter estimates the additive bias the truth topic '
            f"carries, with the catalog's transfer curve in its h ({terms}): a low figure on one "
            'run is a weakly observed b_y (few tilt changes), or data the profile does not '
            "describe (an IMU node's overrides or enable flags the filter does not know)."
        ]
    if ab and fr is None:
        why = ab.get('replay_error') or ab.get('replay_max_theta_diff_rad')
        return [
            f'{who}: no accelerometer-bias sigma (the replay of the raw IMU did not reproduce '
            f'the published tilt: {why}), e.g. the node ran with non-default parameters or '
            'lost input.'
        ]
    return []


def explanations(metrics: dict) -> list[str]:
    """One sentence per non-complete or inconsistent figure (report.md)."""
    out = []
    for p, ch in metrics['chains'].items():
        for kind in ch.get('filters', graph.DEFAULT_FILTERS):
            e = ch.get(kind) or {}
            out += _consistency_notes(f'`{p}` {kind}', e, kind)
            out += _accel_bias_notes(f'`{p}` {kind}', e.get('accel_bias') or {}, ch['profile'])
    for p, ch in metrics['chains'].items():
        for topic, e in ch.get('external', {}).items():
            out += _consistency_notes(f'`{p}` `{topic}` (external)', e)
    if not metrics['complete']:
        out.append(f'The bag is not complete: {metrics["warning"]}.')
    return out


def _fmt(x, scale=1.0, nd=4):
    try:
        return f'{float(x) * scale:.{nd}g}'
    except (TypeError, ValueError):
        return '-'


def _estimation_row(p: str, ch: dict, name: str, e: dict, bias: str = '-') -> str:
    """A row of the estimation table ('-' where a figure is missing)."""
    lat, nt = e.get('latency_ms') or {}, e.get('nees_theta') or {}
    lo, hi = nt.get('band') or (NAN, NAN)
    nees = f'{_fmt(nt.get("mean"), 1, 3)} [{_fmt(lo, 1, 3)}, {_fmt(hi, 1, 3)}]' if nt else '-'
    return (
        f'| `{p}` | {ch["profile"]} | {name} | {_fmt(e.get("rms_error_rad"), DEG)} | '
        f'{_fmt(e.get("max_abs_error_rad"), DEG)} | {_fmt(ch["farrenkopf_sigma_rad"], DEG)} | '
        f'{_fmt(e.get("rms_over_farrenkopf"))} | {_fmt(ch.get("pcrb_rms_rad"), DEG)} | '
        f'{_fmt(e.get("rms_over_pcrb"))} | {_fmt(e.get("fraction_within_3sigma"))} | '
        f'{nees} | {bias} | {_fmt(lat.get("p50"), 1, 3)}/{_fmt(lat.get("p95"), 1, 3)} |'
    )


def _estimation_table(metrics: dict) -> list[str]:
    lines = [
        '## Estimation (after the convergence cut)',
        '',
        '| chain | profile | filter | RMS [deg] | max [deg] | Farrenkopf sigma [deg] | '
        'RMS/sigma | PCRB [deg] | RMS/PCRB | within 3 sigma | tilt NEES [95 % band] | bias RMS [deg/s] | '
        'latency p50/p95 [ms] |',
        '|---|---|---|---|---|---|---|---|---|---|---|---|---|',
    ]
    for p, ch in metrics['chains'].items():
        for kind in ch.get('filters', graph.DEFAULT_FILTERS):
            if e := ch.get(kind):
                lines.append(
                    _estimation_row(p, ch, kind, e, _fmt(e.get('bias_rms_error_rad_s'), DEG))
                )
        for topic, e in ch.get('external', {}).items():
            lines.append(_estimation_row(p, ch, f'`{topic}` (external)', e))
        rms = _fmt(ch['accel_only']['rms_error_rad'], DEG)
        lines.append(f'| `{p}` | {ch["profile"]} | accelerometer only | {rms} | | | | | | | |')
    for p, ch in metrics['chains'].items():
        for kind in ch.get('filters', graph.DEFAULT_FILTERS):
            if ab := (ch.get(kind) or {}).get('accel_bias'):
                rms = ab['rms_error_mg']
                sg = ab.get('final_sigma_mg') or [NAN] * 2
                fr = ab.get('fraction_within_3sigma') or [NAN] * 2
                lines.append(
                    f'\nAccelerometer bias (`{p}` {kind}): RMS error y {_fmt(rms[0], 1, 3)} mg, '
                    f'z {_fmt(rms[1], 1, 3)} mg; final sigma y {_fmt(sg[0], 1, 3)} mg, '
                    f'z {_fmt(sg[1], 1, 3)} mg; within +-3 sigma y {_fmt(fr[0], 1, 3)}, '
                    f'z {_fmt(fr[1], 1, 3)} (sigma from a replay of the raw IMU through the '
                    'same core).'
                )
    return lines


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
        'Rows `(external)` above: every sensor_msgs/Imu topic with an orientation that is not '
        "the graph's own, and each `--estimator` topic, in the chain of its namespace "
        '(metrics.json `chains.<chain>.external.<topic>`): theta = 2 atan2(q_x, q_w), sigma^2 = '
        'orientation_covariance[0] where finite and > 0.  Samples with no orientation, a '
        f'non-finite or non-unit (| |q| - 1 | > {UNIT_TOLERANCE:g}) quaternion, or a stamp '
        "outside the truth's span are left out and counted.",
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


def _messages_section(metrics: dict) -> list[str]:
    sent = metrics.get('delivery', {}).get('sent', {})
    lines = [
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
    return lines


def _markdown(metrics: dict, files: list[str]) -> str:
    lines = ['# balancin run report', '', f'Bag: `{metrics["bag"]}`', '']
    if metrics['warning']:
        lines += [f'**Warning:** {metrics["warning"]}', '']
    lines += _estimation_table(metrics) + _external_section(metrics)
    if notes := explanations(metrics):
        lines += ['', '**Why some figures are not what a consistent filter gives:**', '']
        lines += [f'- {n}' for n in notes]
    cut = [ch['convergence_cut_s'] for ch in metrics['chains'].values()]
    lines += [
        '',
        f'Convergence cut: the first {_fmt(cut[0] if cut else NAN)} s of each chain are '
        'excluded (10 s, about 5 time constants of the bias estimate for the 3DM-GX1 '
        'defaults; half the run if shorter).',
        '',
    ]
    for f in files:
        lines += [f'![{f}]({f})', '']
    return '\n'.join(lines + _messages_section(metrics)) + '\n'


def json_safe(o):
    """``o`` with numpy scalars as Python numbers and non-finite floats as None."""
    if isinstance(o, dict):
        return {k: json_safe(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [json_safe(v) for v in o]
    if isinstance(o, (float, np.floating)):
        return float(o) if math.isfinite(o) else None
    return int(o) if isinstance(o, np.integer) else o


# --------------------------------------------------------------------------- files and CLI
def _run_info(bag: Path) -> dict:
    """run.json in the bag's directory or its parent; {} if there is none."""
    d = bag if bag.is_dir() else bag.parent
    for f in (d / 'run.json', d.parent / 'run.json'):
        if f.is_file():
            try:
                return json.loads(f.read_text())
            except ValueError as exc:
                raise ReportError(f'{f} is not valid JSON: {exc}') from None
    return {}


def write_report(bag, out, settle=10.0, chains=None, force=False, run=None, estimators=None):
    """Analyse ``bag`` and write the report files into ``out``; returns the metrics.
    ``estimators``: external estimator topics to score besides those found."""
    bag, out = Path(bag), Path(out)
    run = _run_info(bag) if run is None else run
    clash = [f for f in (*OUTPUTS, ACCEL_BIAS_PNG) if (out / f).exists()]
    if clash and not force:
        raise ReportError(f'{out} already has report files {clash}; use --force to replace them')
    metrics, series = analyze(bag, run, settle, chains, estimators)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix='.report-', dir=out.parent))
    try:
        metrics['plots'] = files = plots(series, metrics, tmp)
        (tmp / 'metrics.json').write_text(json.dumps(json_safe(metrics), indent=2) + '\n')
        (tmp / 'report.md').write_text(_markdown(metrics, files))
        out.mkdir(parents=True, exist_ok=True)
        for f in tmp.iterdir():
            f.replace(out / f.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return metrics


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='balancin_report', description=__doc__.split('\n\n')[0])
    p.add_argument('bag', help='bag directory (or .mcap file)')
    p.add_argument('--out', required=True, metavar='RUN_DIR', help='directory for the report files')
    p.add_argument(
        '--settle', type=float, default=10.0, metavar='S',
        help='convergence cut: seconds excluded from the metrics (default 10)',
    )  # fmt: skip
    p.add_argument('--chains', nargs='+', metavar='NS', help='only these chain namespaces')
    p.add_argument('--force', action='store_true', help='replace existing report files')
    p.add_argument(
        '--estimator', action='append', default=[], metavar='TOPIC',
        help='also score this sensor_msgs/Imu topic as an external estimator (repeatable; '
        "every Imu topic with an orientation that is not the graph's own is scored anyway)",
    )  # fmt: skip
    return p


def main(argv=None) -> int:
    """Console script ``balancin_report``."""
    a = _parser().parse_args(argv)
    try:
        m = write_report(a.bag, a.out, a.settle, a.chains, a.force, estimators=a.estimator)
    except ReportError as exc:
        print(f'balancin_report: error: {exc}', file=sys.stderr, flush=True)
        return 1
    if m['warning']:
        print(f'balancin_report: warning: {m["warning"]}', file=sys.stderr)
    for pfx, ch in m['chains'].items():
        rms = ', '.join(
            f'{k} {_fmt(ch[k]["rms_error_rad"], DEG)} deg' for k in ch['filters'] if k in ch
        )
        sigma, pcrb = _fmt(ch['farrenkopf_sigma_rad'], DEG), _fmt(ch.get('pcrb_rms_rad'), DEG)
        print(
            f'chain {pfx} ({ch["profile"]}): RMS {rms}; Farrenkopf sigma {sigma} deg; PCRB {pcrb} deg'
        )
        for topic, e in ch.get('external', {}).items():
            got = e.get('error') or f'RMS {_fmt(e["rms_error_rad"], DEG)} deg'
            print(f'  external {topic}: {got}')
    print(f'report: {Path(a.out) / "report.md"}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
