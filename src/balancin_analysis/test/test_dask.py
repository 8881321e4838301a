"""Monte Carlo and the Q/R map on a local Dask cluster (127.0.0.1): the same bits as the
process pool, the same progress bar, loopback-only sockets, and a worker killed mid-run
either rerun (complete, correct results) or a one-line error with no montecarlo.json."""

import ipaddress
import json
import os
import signal
import threading
import time

import dask
import numpy as np
import psutil
import pytest
from distributed import Client

from balancin_analysis import cluster, montecarlo, qrmap
from balancin_analysis.pipeline import Scenario

SEEDS = (0, 1, 2)
SCEN = Scenario(duration=12.0, cut=2.0, filters=('kalman', 'complementary')).to_dict()
SCEN.pop('seed')
QR_SCEN = Scenario(duration=12.0, cut=2.0).to_dict()
SCALES = (0.5, 1.0, 2.0)


@pytest.fixture(scope='module')
def local_dask():
    with cluster.executor(2, 'local') as ex:
        yield ex


def _figures(results):
    """Every per-seed output but the wall times (wall, timing), by seed."""
    by_seed = sorted(results, key=lambda r: r['scenario']['seed'])
    return [{k: v for k, v in r.items() if k not in ('wall', 'timing')} for r in by_seed]


def test_monte_carlo_on_dask_equals_process_pool_with_the_same_bar(local_dask, capsys):
    pool = montecarlo.run_many(SEEDS, SCEN, workers=2)
    bar_pool = capsys.readouterr().err
    on_dask = cluster.map_tasks(
        montecarlo.run_seed, [(s,) for s in SEEDS], local_dask, scenario=SCEN
    )
    bar_dask = capsys.readouterr().err
    assert [r['scenario']['seed'] for r in on_dask] == list(SEEDS)  # input order
    np.testing.assert_equal(_figures(on_dask), _figures(pool))  # exact, NaN == NaN
    for err in (bar_pool, bar_dask):
        assert [f'{i}/3 seeds' in err for i in (1, 2, 3)] == [True] * 3
        assert err.count('\r[') == 3 and err.endswith('\n')


def test_qr_map_on_dask_equals_process_pool(local_dask, capsys):
    with cluster.executor(2) as pool:
        here = qrmap.qr_map(QR_SCEN, pool, scales=SCALES)
    on_dask = qrmap.qr_map(QR_SCEN, local_dask, scales=SCALES)
    assert on_dask == here
    assert capsys.readouterr().err.count('9/9 runs') == 2


def test_local_cluster_listens_on_loopback_only(local_dask):
    procs = [psutil.Process(), *psutil.Process().children(recursive=True)]
    listening = [
        c.laddr.ip
        for p in procs
        for c in p.net_connections(kind='inet')
        if c.status == psutil.CONN_LISTEN
    ]
    assert len(listening) >= 3  # scheduler, and each worker (+ its nanny)
    assert all(ipaddress.ip_address(ip).is_loopback for ip in listening), listening


def test_unreachable_scheduler_is_one_line_naming_the_option():
    with (
        dask.config.set({'distributed.comm.timeouts.connect': '2s'}),
        pytest.raises(SystemExit, match=r'^--dask tcp://127.0.0.1:1: Timed out trying to connect'),
        cluster.executor(dask='tcp://127.0.0.1:1'),
    ):
        pass


def _kill_a_busy_worker(client: Client, deadline_s: float = 120.0) -> None:
    """SIGKILL one worker process while the scheduler has tasks assigned to it."""
    pids = client.run(os.getpid)
    deadline = time.monotonic() + deadline_s
    while time.monotonic() < deadline:
        busy = [w for w, keys in client.processing().items() if keys]
        if busy:
            os.kill(pids[busy[0]], signal.SIGKILL)
            return
        time.sleep(0.02)
    pytest.fail('no task reached a worker')


@pytest.mark.slow
@pytest.mark.parametrize('allowed_failures', [3, 0])
def test_worker_killed_mid_run_reruns_its_seeds_or_fails_writing_nothing(
    allowed_failures, tmp_path
):
    """4 seeds on 2 workers; one worker is killed as soon as it holds tasks (while it
    still imports the task's module).  Dask's default (3 failures allowed per task) reruns
    them; with none allowed the tool stops with the KilledWorker line and writes nothing."""
    seeds, args = 4, ['--duration', '120', '--rate', '1000', '--cut', '2']
    args += ['--filters', 'kalman,complementary', '--seeds', str(seeds), '--no-plots']
    outcome = {}

    def run(address):
        try:
            outcome['rc'] = montecarlo.main([*args, '--dask', address, '--out', str(tmp_path)])
        except SystemExit as e:
            outcome['exit'] = str(e)

    with (
        dask.config.set({'distributed.scheduler.allowed-failures': allowed_failures}),
        cluster.local_cluster(2) as lc,
        Client(lc) as watcher,
    ):
        tool = threading.Thread(target=run, args=(lc.scheduler_address,))
        tool.start()
        _kill_a_busy_worker(watcher)
        tool.join(timeout=300)
    assert not tool.is_alive()
    out = tmp_path / 'montecarlo.json'
    if allowed_failures:
        assert outcome == {'rc': 0}
        got = json.loads(out.read_text())
        scen = Scenario(duration=120.0, rate=1000.0, cut=2.0, filters=('kalman', 'complementary'))
        scen = {k: v for k, v in scen.to_dict().items() if k != 'seed'}
        assert got['scenario'] == json.loads(json.dumps(scen))
        ref = montecarlo.summarise(montecarlo.run_many(range(seeds), scen, 2, False), scen)
        assert got['seeds'] == list(range(seeds))
        for k, f in ref['filters'].items():
            assert got['filters'][k]['rms_deg'] == f['rms_deg']
            assert got['filters'][k]['nees_mean'] == f['nees_mean']
            assert got['filters'][k]['nis_mean'] == f['nis_mean']
    else:
        assert set(outcome) == {'exit'}
        assert (
            'died while running it' in outcome['exit'] and 'no results written' in outcome['exit']
        )
        assert not out.exists() and list(tmp_path.iterdir()) == []
