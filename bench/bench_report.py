"""balancin_report's time on a bag: read / analyse / plot, and the whole CLI (prints
figures, asserts nothing).

In-process (this tree, a fresh interpreter): ``import`` (balancin_bringup.report and
what it pulls in), ``read`` (report._read: columns.read of every topic), ``analyse``
(the rest of report.analyze), ``plot`` (report._plots: the PNGs) and ``write``
(metrics.json, report.md, the move into the output directory); wall and CPU seconds.
``--old-read`` also times bagio.read_typed on the same bag, the decoding the report
used before columns.py (a rosbags message per sample).

CLI: ``python -m balancin_bringup.report BAG`` in a subprocess, ``--repeat`` times,
wall and CPU (user + sys) of each run, min and median; with ``--baseline SRC`` (a
checkout of an older commit, e.g. ``git worktree add /tmp/base 2a2faf5``) the same CLI
from SRC's packages, alternating with this tree's so both see the same load, and the
ratio of the medians.  Run ``uptime`` beside it: the machine's load moves every figure.

Run: OPENBLAS_NUM_THREADS=1 ./env.sh python bench/bench_report.py runs/latest/bag
     [--repeat 3] [--baseline /tmp/base] [--old-read]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _report import emit  # noqa: E402


def _clock():
    return time.perf_counter(), time.process_time()


def in_process(bag: Path, old_read: bool) -> dict:
    """{phase: (wall s, cpu s)} of one report in this interpreter."""
    out = {}
    w0, c0 = _clock()
    from balancin_bringup import bagio, report

    w1, c1 = _clock()
    out['import'] = (w1 - w0, c1 - c0)
    timed = {}

    def wrap(name, fn):
        def run(*args, **kw):
            a = _clock()
            try:
                return fn(*args, **kw)
            finally:
                b = _clock()
                timed[name] = (b[0] - a[0], b[1] - a[1])

        return run

    report.columns.read = wrap('read', report.columns.read)
    report.plots = wrap('plot', report.plots)
    report.analyze = wrap('analyze', report.analyze)
    with tempfile.TemporaryDirectory() as tmp:
        a = _clock()
        report.write_report(bag, Path(tmp) / 'out')
        b = _clock()
    total = (b[0] - a[0], b[1] - a[1])
    out['read'] = timed['read']
    out['analyse'] = tuple(x - y for x, y in zip(timed['analyze'], timed['read']))
    out['plot'] = timed['plot']
    out['write'] = tuple(t - x - y for t, x, y in zip(total, timed['analyze'], timed['plot']))
    if old_read:
        a = _clock()
        bagio.read_typed(bag)
        b = _clock()
        out['old read (read_typed)'] = (b[0] - a[0], b[1] - a[1])
    return out


def cli(bag: Path, src: Path | None) -> tuple[float, float]:
    """(wall s, cpu s) of one ``python -m balancin_bringup.report`` run, this tree's or
    from the packages under ``src``/src."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS='1')
    if src is not None:
        paths = [str(p) for p in sorted((src / 'src').glob('balancin_*'))]
        env['PYTHONPATH'] = os.pathsep.join([*paths, env.get('PYTHONPATH', '')])
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, '-m', 'balancin_bringup.report', str(bag), '--out', tmp + '/o']
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        r = subprocess.run(cmd, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode:
        raise SystemExit(f'{" ".join(cmd)} failed:\n{r.stderr}')
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def _stats(runs) -> str:
    walls, cpus = zip(*runs)
    return (
        f'wall min {min(walls):6.2f} median {statistics.median(walls):6.2f} s   '
        f'cpu min {min(cpus):6.2f} median {statistics.median(cpus):6.2f} s'
    )


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('bag', type=Path)
    ap.add_argument('--repeat', type=int, default=3, help='CLI runs per tree (default 3)')
    ap.add_argument('--baseline', type=Path, metavar='SRC', help='older checkout to compare')
    ap.add_argument('--old-read', action='store_true', help='also time bagio.read_typed')
    a = ap.parse_args(argv)
    print(f'bag {a.bag}; load average {os.getloadavg()[0]:.2f}')
    phases = in_process(a.bag, a.old_read)
    for phase, (wall, cpu) in phases.items():
        print(f'  {phase:22s} wall {wall:6.3f} s   cpu {cpu:6.3f} s')
    trees = {'this tree': None} | ({'baseline': a.baseline} if a.baseline else {})
    runs: dict = {name: [] for name in trees}
    for _ in range(a.repeat):
        for name, src in trees.items():
            runs[name].append(cli(a.bag, src))
    for name, r in runs.items():
        print(f'CLI {name:10s} {_stats(r)}')
    if a.baseline:
        med = {k: statistics.median(w for w, _ in r) for k, r in runs.items()}
        cpu = {k: statistics.median(c for _, c in r) for k, r in runs.items()}
        print(
            f'baseline / this tree: wall {med["baseline"] / med["this tree"]:.2f}x, '
            f'cpu {cpu["baseline"] / cpu["this tree"]:.2f}x; load average {os.getloadavg()[0]:.2f}'
        )
    wall = statistics.median(w for w, _ in runs['this tree'])
    figures = {f'{k}_wall_s': w for k, (w, _) in phases.items()} | {'cli_wall_median_s': wall}
    emit(
        'bench_report', figures, f'report CLI {wall:.2f} s median (read {phases["read"][0]:.2f} s)'
    )


if __name__ == '__main__':
    main()
