"""Produce the pipeline's chunks in a child process, handed over in shared memory.

``pipeline.run(overlap='process')`` simulates and corrupts chunk i + 1 in a
forked child while the parent filters chunk i.  A second *thread* gains little
there: the producer's numpy work holds the GIL between its array operations,
so the two threads wait for each other.  A process has its own interpreter.

Hand-over: two slots of one shared-memory block, each a (COLUMNS, chunk)
float64 array.  The child writes chunk i into slot i % 2 and reports it on a
queue; the parent copies the slot into fresh arrays and gives it back.  The
child is the only one to advance the simulator and the error model, in chunk
order, so the data are the same bits as in the serial run.  Linux (fork) only:
elsewhere ``available()`` is False and the pipeline overlaps on a thread.

Columns: t [s], theta [rad], the measured gyro (3) [rad/s] and specific force
(3) [m/s^2], and the true gyro (3) and accelerometer (3) biases.
"""

from __future__ import annotations

import multiprocessing as mp
import queue
import traceback
from multiprocessing.shared_memory import SharedMemory

import numpy as np

#: rows of a slot: t, theta, w(3), f(3), bias_gyro(3), bias_accel(3)
COLUMNS = 14
#: first row of each (n, 3) array in a slot: w, f, bias_gyro, bias_accel
_TRIADS = (2, 5, 8, 11)
SLOTS = 2
#: wall seconds between two checks that the child is still alive
POLL_S = 1.0


def available() -> bool:
    """True where a child can be forked (it inherits the producer's state)."""
    return 'fork' in mp.get_all_start_methods()


def _pack(slot: np.ndarray, s: dict, w, f, bg, ba) -> int:
    n = len(s['t'])
    slot[0, :n] = s['t']
    slot[1, :n] = s['theta']
    for row, a in zip(_TRIADS, (w, f, bg, ba)):
        slot[row : row + 3, :n] = a.T
    return n


def _unpack(slot: np.ndarray, n: int):
    """Fresh C-contiguous arrays with the values the producer returned."""
    s = {'t': slot[0, :n].copy(), 'theta': slot[1, :n].copy()}
    w, f, bg, ba = (np.ascontiguousarray(slot[r : r + 3, :n].T) for r in _TRIADS)
    return s, w, f, bg, ba


def _child(produce, n_chunks: int, shm_name: str, shape, free_q, ready_q) -> None:
    shm = SharedMemory(name=shm_name)
    slots = np.ndarray(shape, dtype=np.float64, buffer=shm.buf)
    try:
        for i in range(n_chunks):
            k = free_q.get()
            s, w, f, bg, ba, t_sim, t_imu = produce(i)
            n = _pack(slots[k], s, w, f, bg, ba)
            ready_q.put((k, n, t_sim, t_imu, None))
    except BaseException:  # noqa: BLE001 - reported to the parent, which raises it
        ready_q.put((None, 0, 0.0, 0.0, traceback.format_exc()))
    finally:
        del slots
        shm.close()


def produced(produce, n_chunks: int, chunk: int):
    """Yield ``(s, w, f, bg, ba, t_sim, t_imu)`` of ``produce(i)`` for i = 0 ..
    n_chunks - 1, computed in a forked child one chunk ahead of the consumer.

    ``produce(i)`` returns the simulator fields dict ``s`` ('t', 'theta'), the
    (n, 3) arrays w, f, bg, ba with n <= chunk + 1 (the first chunk also holds
    the initial sample), and its two stage times [s]."""
    ctx = mp.get_context('fork')
    shape = (SLOTS, COLUMNS, chunk + 1)
    shm = SharedMemory(create=True, size=int(np.prod(shape)) * 8)
    slots = np.ndarray(shape, dtype=np.float64, buffer=shm.buf)
    free_q, ready_q = ctx.Queue(), ctx.Queue()
    for k in range(SLOTS):
        free_q.put(k)
    child = ctx.Process(
        target=_child, args=(produce, n_chunks, shm.name, shape, free_q, ready_q), daemon=True
    )
    child.start()
    try:
        for _ in range(n_chunks):
            k, n, t_sim, t_imu, err = _next(ready_q, child)
            if err is not None:
                raise RuntimeError(f'pipeline producer failed in its child process:\n{err}')
            item = _unpack(slots[k], n)
            free_q.put(k)
            yield (*item, t_sim, t_imu)
    finally:
        child.join(timeout=5.0)
        if child.is_alive():
            child.kill()
            child.join()
        del slots
        shm.close()
        shm.unlink()
        for q in (free_q, ready_q):
            q.close()
            q.join_thread()


def _next(ready_q, child):
    while True:
        try:
            return ready_q.get(timeout=POLL_S)
        except queue.Empty:
            if not child.is_alive():
                raise RuntimeError(
                    f'pipeline producer process died (exit code {child.exitcode})'
                ) from None
