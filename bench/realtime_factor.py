"""Faster than real time (issue 11 item 5): the highest real_time_factor at 100 Hz with zero loss.

    ./env.sh python bench/realtime_factor.py [--modes multi,multi_norec,single,lockstep]
        [--factors 5,10,20,30,50,80] [--duration 120] [--profile 20] [--lock FILE]

The whole graph (simulator, IMU, three filters; the recorder where a mode has
it) at ``--rate 100`` for ``--duration`` simulated seconds, at each factor of
the ladder until two factors in a row lose messages.  Modes:

* ``multi``: every node its own process, recording a bag (``--record``); zero
  loss = the launcher's run.json delivery table is clean (every publisher's final
  count equals the bag's and every graph reader's received count) and the probe
  got every /imu/data sample;
* ``multi_norec``: the same without the recorder (graph readers + probe);
* ``single``: ``--single-process`` (one executor; the recorder cannot run there):
  graph readers (their /diagnostics) + probe;
* ``lockstep``: ``--lockstep --real-time-factor 0 --record``, one run: the
  simulator waits for its slowest consumer, so nothing may be lost; the figure
  is the achieved ratio.

Achieved ratio = simulated seconds per wall second of the /imu/data stream at
the probe (first to last sample).  A factor the CPU cannot reach shows as an
achieved ratio below it: the simulator then runs as fast as it can.
``--profile F`` adds a multi-process run at factor F with py-spy on the
simulator (raw stacks; top functions printed).  Nothing is asserted.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import _graph  # noqa: E402
from _report import emit, machine  # noqa: E402
from graph_sweep import cpu_lock, print_profile, worst  # noqa: E402

RATE = 100.0
FACTORS = (5, 10, 20, 30, 50, 80)
MODES = {
    'multi': (['--rate', '100'], True),
    'multi_norec': (['--rate', '100'], False),
    'single': (['--rate', '100', '--single-process'], False),
    'lockstep': (['--rate', '100', '--lockstep'], True),
}


def one(mode, factor, a, workdir, profile=None):
    args, record = MODES[mode]
    with cpu_lock(a.lock):
        load0 = [round(x, 2) for x in os.getloadavg()]
        args = args + ['--drain', str(a.drain)] + (['--filters', a.filters] if a.filters else [])
        res = _graph.run_graph(args, a.duration, factor, workdir, record, profile)
    s = _graph.summarise(res, RATE, a.duration, factor)
    s.update(mode=mode, load_start=load0)
    if profile:
        s['profile_top'] = _graph.profile_top(res.get('profile', {}).get('raw'))
    return s


def row(s):
    bag = (
        '-'
        if s.get('bag_lost') is None
        else f'{s["bag_lost_total"]} (worst {worst(s["bag_lost"])})'
    )
    return (
        f'{s["mode"]:>11} {s["rtf"]:6g} achieved {s["achieved_ratio"]:6.1f}x'
        f' sim {s["sim_published"]:6d}/{s["expected"]:<6d} readers {worst(s["readers_lost"]):<30}'
        f' probe miss {s["probe_imu_data"]["missing"]:<5d}'
        f' (tail {s["probe_imu_data"]["missing_tail"]:<4d}) bag {bag:<36}'
        f' {"ZERO LOSS" if s["zero_loss"] else "lossy":9} wall {s["wall_s"]:5.1f} s'
        f' load {s["load_start"][0]:.2f}->{s["load_end"][0]:.2f} rc={s["rc"]}'
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--modes', default=','.join(MODES))
    ap.add_argument('--factors', default=','.join(map(str, FACTORS)))
    ap.add_argument('--duration', type=float, default=120.0, help='simulated s per run')
    ap.add_argument('--drain', type=float, default=3.0, help='launcher --drain [s]')
    ap.add_argument(
        '--profile', type=float, help='factor of an extra run with py-spy on the simulator'
    )
    ap.add_argument('--filters', help="launcher --filters (default: the launcher's, three filters)")
    ap.add_argument('--lock', help='flock file taken around each graph run')
    ap.add_argument('--keep', help='directory for the runs (default: a temporary one)')
    a = ap.parse_args(argv)
    _graph.domain_env()
    root = Path(a.keep or _graph.tempdir('realtime_factor_'))
    m0 = machine()
    print(
        f'real-time factor at {RATE:g} Hz: nproc {m0["nproc"]}, load {m0["loadavg"]}, '
        f'{a.duration:g} simulated s per run, runs in {root}'
    )
    runs, best, achieved = [], {}, {}  # per mode: requested and achieved zero-loss factors
    for mode in a.modes.split(','):
        factors = [0.0] if mode == 'lockstep' else [float(f) for f in a.factors.split(',')]
        fails = 0
        for f in factors:
            s = one(mode, f, a, root / f'{mode}_{f:g}')
            runs.append(s)
            print(row(s), flush=True)
            if s['zero_loss']:
                best[mode] = max(best.get(mode, 0.0), f if f > 0 else s['achieved_ratio'])
                achieved[mode] = max(achieved.get(mode, 0.0), s['achieved_ratio'])
                fails = 0
            else:
                fails += 1
                if fails == 2:
                    break
    profiles = []
    if a.profile:
        secs = min(15.0, 0.6 * a.duration / a.profile)
        s = one('multi_norec', a.profile, a, root / 'profile_sim', ('balancin_sim', max(secs, 2.0)))
        profiles.append(s)
        print(row(s))
        print_profile(s)
    lock = next((s for s in runs if s['mode'] == 'lockstep'), None)
    parts = [
        f'{m} {achieved[m]:.1f}x achieved ({best[m]:g}x requested)' if m in best else f'{m} none'
        for m in a.modes.split(',')
        if m != 'lockstep'
    ]
    if lock:
        parts.append(
            f'lockstep achieved {lock["achieved_ratio"]:.1f}x ({"zero loss" if lock["zero_loss"] else "LOSSY"})'
        )
    figures = dict(
        machine_start=m0,
        rate_hz=RATE,
        filters=a.filters,
        duration_s=a.duration,
        runs=runs,
        best=best,
        best_achieved=achieved,
        profiles=profiles,
    )
    emit('realtime_factor', figures, 'highest zero-loss factor at 100 Hz: ' + ', '.join(parts))


if __name__ == '__main__':
    raise SystemExit(main())
