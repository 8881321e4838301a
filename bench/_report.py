"""Shared output of the bench scripts: figures on stdout, one SUMMARY line, and a
JSON file of the figures when BENCH_JSON names one (bench/run_all.py sets it)."""

import json
import os
import platform


def machine() -> dict:
    """nproc, load average, CPU model and Python: what a figure was measured on."""
    cpu = ''
    try:
        with open('/proc/cpuinfo') as fh:
            cpu = next(
                (ln.split(':', 1)[1].strip() for ln in fh if ln.startswith('model name')), ''
            )
    except OSError:
        pass
    return dict(
        nproc=os.cpu_count(),
        loadavg=list(os.getloadavg()),
        cpu=cpu,
        python=platform.python_version(),
    )


def emit(name: str, figures: dict, summary: str) -> None:
    """Print the one-line summary and store the figures (no assertions anywhere)."""
    print(f'SUMMARY {name}: {summary}')
    path = os.environ.get('BENCH_JSON')
    if path:
        with open(path, 'w') as fh:
            json.dump(
                dict(name=name, summary=summary, figures=figures, machine=machine()),
                fh,
                indent=1,
                default=float,
            )
