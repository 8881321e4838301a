"""Where the offline tools' tasks run: this process, a local process pool, or a Dask cluster.

``executor(workers, dask)`` opens a ``concurrent.futures.Executor``: a
``ProcessPoolExecutor`` of ``workers`` processes (default every core), or the
executor of a Dask ``Client``; ``dask='local'`` starts a ``LocalCluster`` of
``workers`` single-threaded worker processes bound to 127.0.0.1 with no
dashboard, any other value is a scheduler address (``tcp://HOST:8786``).
``map_tasks`` runs a plain top-level task over argument tuples on it, with a
progress bar, and returns the results in input order once every task is done.

A task draws only from its own seeded streams, so its result is the same bits
wherever it runs.  A Dask worker lost mid-run has its tasks rerun on the
others, up to ``distributed.scheduler.allowed-failures`` times per task; past
that the run stops with one line (``KilledWorker``) and returns nothing.
``write_json`` writes a tool's output whole or not at all.
"""

from __future__ import annotations

import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager, nullcontext
from pathlib import Path

from distributed import Client, KilledWorker, LocalCluster


def _one_blas_thread() -> None:
    """One BLAS thread per worker: the pool already uses every core."""
    for var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
        os.environ[var] = '1'


def local_cluster(n: int) -> LocalCluster:
    """n single-threaded Dask worker processes, every socket on 127.0.0.1, no dashboard."""
    # dashboard off; the scheduler's health/metrics HTTP server on an ephemeral port
    return LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        host='127.0.0.1',
        dashboard_address=None,
        scheduler_kwargs={'dashboard_address': '127.0.0.1:0'},
    )


@contextmanager
def executor(workers: int | None = None, dask: str | None = None):
    """The executor of the tasks (None: this process, for ``workers=1`` without Dask)."""
    if dask is None:
        pool = ProcessPoolExecutor(workers, initializer=_one_blas_thread) if workers != 1 else None
        with pool or nullcontext():
            yield pool
        return
    local = local_cluster(workers or os.cpu_count()) if dask == 'local' else nullcontext()
    with local as cluster:
        try:
            client = Client(cluster or dask)
        except OSError as e:  # no scheduler there
            raise SystemExit(f'--dask {dask}: {e}') from None
        with client:
            try:
                yield client.get_executor()
            except KilledWorker as e:
                raise SystemExit(f'Dask: {e}\nno results written') from None


def bar(done: int, total: int, t0: float, label: str = 'seeds', width: int = 30) -> None:
    """``[#####.....] 5/10 seeds  12.3 s`` on stderr, redrawn in place."""
    fill = int(width * done / total)
    el = time.perf_counter() - t0
    sys.stderr.write(f'\r[{"#" * fill}{"." * (width - fill)}] {done}/{total} {label}  {el:5.1f} s')
    if done == total:
        sys.stderr.write('\n')
    sys.stderr.flush()


def map_tasks(fn, args, ex=None, label: str = 'seeds', progress: bool = True, **kw) -> list:
    """``[fn(*a, **kw) for a in args]`` on executor ``ex`` (None: in this process)."""
    args, t0 = list(args), time.perf_counter()
    if ex is None:
        out = []
        for a in args:
            out.append(fn(*a, **kw))
            if progress:
                bar(len(out), len(args), t0, label)
        return out
    futs = [ex.submit(fn, *a, **kw) for a in args]
    for i, fut in enumerate(as_completed(futs)):
        fut.result()  # the first failure stops the run
        if progress:
            bar(i + 1, len(args), t0, label)
    return [f.result() for f in futs]


def write_json(path: Path, obj) -> None:
    """``obj`` as JSON in ``path``, atomically (a temporary file renamed over it)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(obj, indent=1)
    tmp = path.with_name(f'.{path.name}.{os.getpid()}.tmp')
    tmp.write_text(text)
    os.replace(tmp, path)
