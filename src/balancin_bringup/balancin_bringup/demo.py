"""balancin_demo (``make demo``): run the graph with recording, then the report.

Steps: ``balancin_launch --duration D --real-time-factor X --seed S --profile P
--lockstep --record RUN/bag`` (simulator, IMU, graph.DEFAULT_FILTERS, recorder),
``RUN/run.json`` (options, profile, seed, versions), ``balancin_report RUN/bag --out
RUN``, then the ``<out-root>/latest`` symlink; RUN = ``<out-root>/<UTC timestamp>``.

Lockstep (the default) runs as fast as the slowest consumer, so the bag is complete
at any CPU load; ``--no-lockstep`` paces by ``--real-time-factor``, where an
overloaded machine loses samples (counted, and named by the report).  Ctrl-C stops
the graph early; the report then covers what was recorded.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import importlib
import json
import math
import os
import platform
import signal
import subprocess
import sys
import time
import traceback
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from balancin_bringup import bagio, forked, launcher, report
from balancin_common import graph, jit, process_exit
from balancin_imu.catalog import profile_names

DEG = 180.0 / math.pi


def _versions() -> dict:
    out = {'python': platform.python_version()}
    for pkg in ('rosbags', 'numpy', 'matplotlib'):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            pass
    try:
        git = ['git', 'rev-parse', '--short', 'HEAD']
        here = Path(__file__).resolve().parent
        out['git'] = subprocess.run(
            git, capture_output=True, text=True, timeout=5, cwd=here
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return out | {'ros_distro': os.environ.get('ROS_DISTRO', 'jazzy')}


def headline(ch: dict) -> str:
    """One line: every estimator's RMS after the cut, most accurate first."""
    rms = {k: (ch.get(k) or {}).get('rms_error_rad') for k in ch['filters']}
    rms['accelerometer only'] = ch['accel_only']['rms_error_rad']
    ranked = sorted((v, k) for k, v in rms.items() if v is not None)
    text = ', '.join(f'{k} {v * DEG:.3f} deg' for v, k in ranked)
    return f'tilt RMS {text}' + (f' -> {ranked[0][1]} ahead' if ranked else '')


def parse_args(argv=None):
    p = argparse.ArgumentParser(prog='balancin_demo', description=__doc__.split('\n\n')[0])
    p.add_argument('--duration', type=float, default=120.0, help='simulated seconds (default 120)')
    p.add_argument(
        '--real-time-factor', type=float, default=0.0,
        help='simulated seconds per wall second, an upper bound in lockstep (default 0: no bound)',
    )  # fmt: skip
    p.add_argument(
        '--no-lockstep', dest='lockstep', action='store_false',
        help='real-time mode: pace by --real-time-factor, lose what the CPU cannot keep up with',
    )  # fmt: skip
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--profile', default='3dm_gx1', help='IMU catalog profile (default 3dm_gx1)')
    p.add_argument(
        '--out-root', default='runs', help='parent of the run directories (default runs/)'
    )
    a = p.parse_args(argv)
    if not a.duration > 0:
        p.error('--duration must be > 0')
    if not a.real_time_factor >= 0:
        p.error('--real-time-factor must be >= 0 (0 = as fast as possible)')
    if not a.lockstep and a.real_time_factor == 0:
        p.error('--no-lockstep needs a --real-time-factor > 0 (unpaced real time loses data)')
    return a


def _run_dir(root: Path) -> tuple[Path, str]:
    """A new directory ``root/<UTC timestamp>[-k]``, and the timestamp."""
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime('%Y%m%d-%H%M%S')
    run, k = root / stamp, 1
    while run.exists():
        run, k = root / f'{stamp}-{k}', k + 1
    run.mkdir(parents=True)
    return run, stamp


def _link_latest(root: Path, run: Path) -> Path:
    """Point ``root/latest`` at ``run`` (atomically; a real directory there is kept)."""
    latest = root / 'latest'
    if latest.is_symlink() or not latest.exists():
        tmp = root / '.latest.tmp'
        if tmp.is_symlink():
            tmp.unlink()
        tmp.symlink_to(run.name)
        os.replace(tmp, latest)
    return latest


def _summary(m: dict) -> None:
    for p, ch in m['chains'].items():
        print(f'[balancin_demo] chain {p}: {headline(ch)}')
        for label in ch['filters']:
            e = ch.get(label) or {}
            if e.get('rms_error_rad') is not None:
                within = 100 * e.get('fraction_within_3sigma', float('nan'))
                print(
                    f'[balancin_demo]   {label}: RMS {e["rms_error_rad"] * DEG:.3f} deg, '
                    f'{within:.1f} % within its +/-3 sigma '
                    f'(RMS/PCRB {e.get("rms_over_pcrb", math.nan):.2f}, PCRB '
                    f'{ch.get("pcrb_rms_rad", math.nan) * DEG:.3f} deg: the best possible)'
                )
    print(f'[balancin_demo] bag complete: {"yes" if m["complete"] else "no"}')
    if m['warning']:
        print(f'[balancin_demo] warning: {m["warning"]}')


def _launch(argv: list[str]) -> int:
    """Exit code of ``balancin_launch argv``, run in a fork of this process, which has
    imported the launcher and the report (a new interpreter would import them again, ~1 s).
    Numba's CPU target is set up before the fork, for both; then this process loads what
    the report needs (matplotlib, the message definitions) while the graph runs.  A Ctrl-C
    stops the graph through the launcher, and this process waits for it."""
    jit.warm()
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            forked.name_process('balancin_launch')
            launcher.main(argv)  # ends the process itself
        except SystemExit as exc:  # argparse: the message is printed
            code = exc.code if isinstance(exc.code, int) else 1
        except BaseException:  # noqa: BLE001 - reported as the console script would
            traceback.print_exc()
        finally:
            process_exit.exit_now(code)
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        importlib.import_module('matplotlib.figure')  # report.py imports it when it draws
        bagio.typestore()
        return os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])
    finally:
        signal.signal(signal.SIGINT, previous)


def main(argv=None) -> int:
    """Console script ``balancin_demo``."""
    a = parse_args(argv)
    if a.profile not in profile_names():
        print(
            f'balancin_demo: unknown profile {a.profile!r}; valid: {profile_names()}',
            file=sys.stderr,
        )
        return 2
    root = Path(a.out_root)
    run, stamp = _run_dir(root)
    bag = run / 'bag'
    info = dict(created_utc=stamp, duration_s=a.duration, real_time_factor=a.real_time_factor)
    info.update(lockstep=a.lockstep, seed=a.seed, profile=a.profile, chains={'/': a.profile})
    info.update(filters=list(graph.DEFAULT_FILTERS), bag='bag', versions=_versions())

    def save_info(**kw):
        info.update(kw)
        (run / 'run.json').write_text(json.dumps(info, indent=2) + '\n')

    save_info()
    argv = [
        '--duration', str(a.duration), '--real-time-factor', str(a.real_time_factor),
        '--seed', str(a.seed), '--profile', a.profile, '--record', str(bag),
    ] + (['--lockstep'] if a.lockstep else [])  # fmt: skip
    print('[balancin_demo] balancin_launch ' + ' '.join(argv), flush=True)
    t0 = time.monotonic()
    rc = _launch(argv)
    t_graph = time.monotonic() - t0
    save_info(graph_wall_s=round(t_graph, 2), launcher_exit_code=rc)
    if not bag.exists():
        print(f'[balancin_demo] no bag was recorded (launcher exit {rc})', file=sys.stderr)
        return rc or 1
    t1 = time.monotonic()
    try:
        m = report.write_report(bag, run, run=info)
    except report.ReportError as exc:
        print(f'[balancin_demo] report failed: {exc}', file=sys.stderr)
        return 1
    t_rep = time.monotonic() - t1
    save_info(report_wall_s=round(t_rep, 2))
    latest = _link_latest(root, run)
    print(
        f'[balancin_demo] graph {t_graph:.1f} s ({a.duration / t_graph:.1f}x real time, launch '
        f'to exit), report {t_rep:.1f} s (wall)'
    )
    _summary(m)
    print(
        f'[balancin_demo] run directory: {run}\n  bag: {bag}\n  report: {run / "report.md"}\n'
        f'  metrics: {run / "metrics.json"}\n  latest: {latest} -> {run.name}',
        flush=True,
    )
    return rc


if __name__ == '__main__':
    raise SystemExit(main())
