"""The whole graph in real time: losses, latency and CPU per IMU rate, and what
``--compose`` buys.

    ./env.sh python bench/graph_sweep.py [--rates 100,500,1000,2000,4000] [--duration 60]
        [--recorder on,off] [--compose-at 1000] [--profile balancin_kf@2000] [--lock FILE]

For each rate R [Hz] and recorder setting, one ``balancin_launch --rate R
--duration D --real-time-factor 1 [--record DIR]`` run, every node in its own
process (simulator, IMU, three filters, recorder), plus a probe subscriber in
another process (bench/_graph.py, which says how each figure is measured):

* lost messages per topic: the launcher's ``run.json`` delivery table (each
  publisher's final count against the bag and against every graph reader's
  received count); without the recorder the same reader table from the
  probe's /diagnostics; and the probe's own /imu/data (unique stamps against
  R * D);
* latency from the truth stamp to the probe's receipt of /imu/data: receipt
  (CLOCK_MONOTONIC) - (the simulator's wall origin + stamp / rtf): p50, p99, max;
* CPU per node: utime + stime of each process over the simulated interval, % of one core.

``--compose-at R`` (default 1000, 0 = none) adds one run at R without the recorder
with ``--compose`` (simulator and IMU node in one process) and prints its graph
CPU and p99 latency against the same run without it.  This is also the delivery
check: a run is ``zero_loss`` when every message sent was received.

The simulator integrates at its default 1 kHz physics rate, or at the output
rate above 1 kHz (an output rate must divide the physics rate).

``--profile NODE@RATE[:S]`` adds a run at RATE during which py-spy samples
the process of NODE for S seconds (``py-spy record --nonblocking``, raw
stacks; ``--native`` adds the C/C++ frames below rclpy and pauses the process
at each sample): the functions with the largest self and inclusive shares are
printed.  ``--rates ''`` runs the profiles only.  ``--lock FILE`` takes that
flock around each graph run (not around the whole sweep).  Nothing is
asserted; one SUMMARY line; figures to $BENCH_JSON.
"""

from __future__ import annotations

import argparse
import fcntl
import os
import sys
from contextlib import contextmanager
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import _graph  # noqa: E402
from _report import emit, machine  # noqa: E402

RATES = (100, 500, 1000, 2000, 4000)
PHYSICS_RATE = 1000.0  # Hz: the simulator's default; raised to the output rate above it


@contextmanager
def cpu_lock(path):
    """Hold flock ``path`` (exclusive) for the block; no-op when path is None."""
    if not path:
        yield
        return
    with open(path, 'a') as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def one(rate, duration, record, a, workdir, profile=None, compose=False):
    """One graph run at ``rate``; its figures (see _graph.summarise)."""
    with cpu_lock(a.lock):
        load0 = [round(x, 2) for x in os.getloadavg()]
        args = ['--rate', str(rate), '--drain', str(a.drain)]
        if a.filters:
            args += ['--filters', a.filters]
        if compose or a.compose:
            args += ['--compose']
        if rate > PHYSICS_RATE:  # the output rate must divide the physics rate
            workdir.mkdir(parents=True, exist_ok=True)
            yaml = workdir / 'physics.yaml'
            yaml.write_text(f'balancin_sim:\n  ros__parameters:\n    physics_rate: {rate:g}\n')
            args += ['--params', str(yaml)]
        res = _graph.run_graph(args, duration, 1.0, workdir, record=record, profile=profile)
    s = _graph.summarise(res, rate, duration, 1.0)
    s.update(recorder=record, load_start=load0, compose=compose or a.compose)
    nodes = {k: v for k, v in s.get('cpu_pct', {}).items() if k != 'launcher'}
    if nodes:  # every node and the probe: what one sample costs the machine
        s['cpu_total_pct'] = round(sum(nodes.values()), 1)
        s['cpu_ms_per_sample'] = round(10.0 * s['cpu_total_pct'] / rate, 3)
    if profile:
        s['profile_top'] = _graph.profile_top(res.get('profile', {}).get('raw'))
    return s


def worst(d):
    """'name lost' of the largest entry of {name: lost}, or '-'."""
    if not d:
        return '-'
    k = max(d, key=d.get)
    return f'{d[k]} ({k})' if d[k] else '0'


def row(s):
    lat = s.get('latency_ms', {})
    cpu = ' '.join(
        f'{k.replace("balancin_", "")}={v:g}' for k, v in sorted(s.get('cpu_pct', {}).items())
    )
    bag = (
        '-'
        if s.get('bag_lost') is None
        else f'{s["bag_lost_total"]} (worst {worst(s["bag_lost"])})'
    )
    return (
        f'{s["rate_hz"]:6g} {"on" if s["recorder"] else "off":>4} {s["sim_published"]:7d}/{s["expected"]:<7d}'
        f' readers {worst(s["readers_lost"]):<28} probe miss {s["probe_imu_data"]["missing"]:<6d}'
        f' bag {bag:<40} lat p50/p99/max {lat.get("p50", float("nan")):.2f}/'
        f'{lat.get("p99", float("nan")):.2f}/{lat.get("max", float("nan")):.2f} ms'
        f' load {s["load_start"][0]:.2f}->{s["load_end"][0]:.2f} rc={s["rc"]}\n         cpu% {cpu}'
        f' | graph {s.get("cpu_total_pct", float("nan")):.0f} % = '
        f'{s.get("cpu_ms_per_sample", float("nan")):.2f} ms of CPU per sample'
    )


def print_profile(s):
    top = s.get('profile_top') or {}
    print(
        f'--- py-spy of {s["profile"]["node"]} at {s["rate_hz"]:g} Hz: {top.get("samples", 0)} samples'
    )
    for kind in ('self', 'inclusive'):
        print(f'  {kind}:')
        for f, share in top.get(kind, []):
            print(f'    {share:6.1%}  {f}')


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--rates', default=','.join(map(str, RATES)))
    ap.add_argument('--duration', type=float, default=60.0, help='simulated (= wall) s per run')
    ap.add_argument('--recorder', default='on,off', help='comma list of on/off')
    ap.add_argument('--drain', type=float, default=3.0, help='launcher --drain [s]')
    ap.add_argument('--profile', action='append', default=[], metavar='NODE@RATE[:S]')
    ap.add_argument('--filters', help="launcher --filters (default: the launcher's, three filters)")
    ap.add_argument('--compose', action='store_true', help='launcher --compose (containers)')
    ap.add_argument(
        '--compose-at',
        type=float,
        default=1000.0,
        metavar='RATE',
        help='one more run at RATE (recorder off) with --compose, against the same run without '
        '(0: none): what composition buys',
    )
    ap.add_argument('--native', action='store_true', help='py-spy --native (C/C++ frames too)')
    ap.add_argument('--lock', help='flock file taken around each graph run')
    ap.add_argument('--keep', help='directory for the runs (default: a temporary one)')
    a = ap.parse_args(argv)
    _graph.domain_env()
    rates = [float(r) for r in a.rates.split(',') if r.strip()]
    recs = [r.strip() == 'on' for r in a.recorder.split(',')]
    root = Path(a.keep or _graph.tempdir('graph_sweep_'))
    m0 = machine()
    print(
        f'graph sweep: nproc {m0["nproc"]}, load {m0["loadavg"]}, {a.duration:g} s per run, '
        f'domain {os.environ["ROS_DOMAIN_ID"]}, runs in {root}'
    )
    print('  rate  rec  sim published   losses: graph readers (worst) / probe /imu/data / bag')
    runs = []
    for rec in recs:
        for r in rates:
            s = one(r, a.duration, rec, a, root / f'{r:g}_{"rec" if rec else "norec"}')
            runs.append(s)
            print(row(s), flush=True)
    compose = {}
    base = next((s for s in runs if s['rate_hz'] == a.compose_at and not s['recorder']), None)
    if a.compose_at and not a.compose and base and base['rc'] == 0:
        s = one(a.compose_at, a.duration, False, a, root / f'{a.compose_at:g}_compose', None, True)
        print(row(s), flush=True)
        if s['rc'] == 0:
            compose = compose_figures(base, s)
            print(
                f'--compose at {a.compose_at:g} Hz, recorder off: graph CPU '
                f'{compose["cpu_pct"][1]:.0f} vs {compose["cpu_pct"][0]:.0f} % '
                f'(x{compose["cpu_ratio"]:.2f}), p99 {compose["p99_ms"][1]:.1f} vs '
                f'{compose["p99_ms"][0]:.1f} ms (x{compose["p99_ratio"]:.2f})'
            )
    profiles = []
    for p in a.profile:
        node, _, rest = p.partition('@')
        rate, _, secs = rest.partition(':')
        secs = float(secs or min(15.0, a.duration * 0.6))
        prof = (node, secs, a.native)
        s = one(float(rate), a.duration, recs[0], a, root / f'profile_{node}_{rate}', prof)
        profiles.append(s)
        print(row(s))
        print_profile(s)
    figures = dict(
        machine_start=m0,
        duration_s=a.duration,
        filters=a.filters,
        runs=runs,
        profiles=profiles,
        compose=compose,
    )
    line = summary_line(runs)
    if compose:
        line += (
            f'; --compose: graph CPU x{compose["cpu_ratio"]:.2f}, p99 x{compose["p99_ratio"]:.2f}'
        )
    emit('graph_sweep', figures, line)


def compose_figures(base, comp):
    """Graph CPU and p99 latency with ``--compose`` (comp) against without (base)."""
    p99 = [x.get('latency_ms', {}).get('p99', float('nan')) for x in (base, comp)]
    cpu = (base['cpu_total_pct'], comp['cpu_total_pct'])
    return dict(
        rate_hz=comp['rate_hz'], run=comp, cpu_pct=cpu, cpu_ratio=cpu[1] / cpu[0], p99_ms=p99,
        p99_ratio=p99[1] / p99[0],
    )  # fmt: skip


def summary_line(runs):
    parts = []
    for rec in (False, True):
        rs = [s for s in runs if s['recorder'] == rec]
        if not rs:
            continue
        ok = [s['rate_hz'] for s in rs if s['zero_loss']]
        k = next((s for s in rs if s['rate_hz'] == 1000), None)
        txt = f'recorder {"on" if rec else "off"}: highest zero-loss {max(ok) if ok else "none"} Hz'
        if k:
            lat = k.get('latency_ms', {})
            txt += f', 1 kHz lost {k["graph_lost"] + (k.get("bag_lost_total") or 0)} p99 {lat.get("p99", float("nan")):.2f} ms'
        parts.append(txt)
    return '; '.join(parts)


if __name__ == '__main__':
    raise SystemExit(main())
