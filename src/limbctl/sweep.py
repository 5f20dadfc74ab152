"""Parallel sweeps: many independent runs on local processes or a Dask cluster.

Each task is a pure function call ``fn(task)`` whose randomness comes only
from the task's own seed (``numpy.random.SeedSequence.spawn``), so the results
are identical, seed for seed, whichever way and in whatever order they run.
"""

from __future__ import annotations

import enum
import multiprocessing
import os
import signal
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Callable, Sequence

import numpy as np
from tqdm import tqdm

from limbctl.errors import LimbctlError


class Backend(enum.Enum):
    PROCESSES = "processes"
    """Local worker processes (the default): one per core."""
    SERIAL = "serial"
    """In this process (for debugging and tiny sweeps)."""
    DASK = "dask"
    """An existing Dask distributed cluster (``--dask-scheduler ADDRESS``)."""


def task_seeds(seed: int, n: int) -> list[np.random.SeedSequence]:
    """``n`` independent seed sequences derived from one integer seed."""
    return np.random.SeedSequence(seed).spawn(n)


def _ignore_sigint() -> None:
    """Worker initializer: Ctrl-C is the parent's to handle (it cancels the sweep); a worker
    that took it too would print its own traceback."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def check_dask_address(address: str) -> str:
    """``address`` if it looks like a Dask scheduler address (``[PROTOCOL://]HOST:PORT``), else
    :class:`LimbctlError` naming ``--dask-scheduler``; nothing is contacted."""
    text = str(address).strip()
    rest = text.split("://", 1)[1] if "://" in text else text
    host, _, port = rest.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise LimbctlError(f"--dask-scheduler must be an address [PROTOCOL://]HOST:PORT with a port in 1..65535 "
                           f"(e.g. tcp://127.0.0.1:8786), got {address!r}")
    return text


def run(fn: Callable, tasks: Sequence, backend: Backend = Backend.PROCESSES, address: str | None = None,
        progress: bool = True, workers: int | None = None, desc: str = "sweep") -> list:
    """``[fn(t) for t in tasks]``, in parallel; results keep the order of ``tasks``."""
    results = [None] * len(tasks)
    bar = tqdm(total=len(tasks), disable=not progress, desc=desc, unit="run", leave=False)
    try:
        if backend is Backend.SERIAL:
            for i, t in enumerate(tasks):
                results[i] = fn(t)
                bar.update()
        elif backend is Backend.PROCESSES:
            # spawned workers, not forked: a fork of this threaded process (tqdm's monitor, the executor's
            # own threads) can leave a worker blocked for ever on a lock another thread held at the fork
            # (seen under load: a worker at 0 s of CPU in futex_wait, the sweep and its Ctrl-C hung)
            pool = ProcessPoolExecutor(max_workers=workers or os.cpu_count(), initializer=_ignore_sigint,
                                       mp_context=multiprocessing.get_context("spawn"))
            try:
                # the workers start during submit: they inherit SIGINT blocked (a signal mask survives the
                # spawn's exec) until they ignore it, so a Ctrl-C then is the parent's alone (delivered here
                # once unblocked)
                signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
                try:
                    futs = {pool.submit(fn, t): i for i, t in enumerate(tasks)}
                finally:
                    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
                for f in as_completed(futs):
                    results[futs[f]] = f.result()
                    bar.update()
            except BaseException:
                # Ctrl-C or a failed task: drop the queued tasks, wait only for the running ones
                pool.shutdown(wait=True, cancel_futures=True)
                raise
            pool.shutdown(wait=True)
        else:
            try:
                from distributed import Client, as_completed as dask_completed
            except ImportError:
                raise LimbctlError("--dask-scheduler needs dask: pip install -e '.[dask]'") from None
            if not address:
                raise LimbctlError("--dask-scheduler needs an address, e.g. tcp://127.0.0.1:8786")
            address = check_dask_address(address)
            try:
                client = Client(address, timeout="10s")
            except (OSError, TimeoutError, ValueError) as exc:
                raise LimbctlError(f"--dask-scheduler: cannot reach {address!r} ({exc})") from None
            with client:
                futs = client.map(fn, list(tasks), pure=False)
                index = {f.key: i for i, f in enumerate(futs)}
                for f in dask_completed(futs):
                    results[index[f.key]] = f.result()
                    bar.update()
    finally:
        bar.close()
    return results
