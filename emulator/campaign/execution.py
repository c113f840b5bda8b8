"""Flies a campaign's missing runs on dask.distributed and stores each result as it finishes.

The cluster is a ``LocalCluster`` of single-threaded worker processes bound
to 127.0.0.1 (the simulation is pure Python, so threads would only share one
GIL), or an existing scheduler given by address. A run that raises becomes
an ``error`` record on its worker; a run whose worker dies becomes a
``crashed`` record here; neither stops the campaign.
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import dask
from distributed import Client, KilledWorker, LocalCluster, as_completed

from emulator.campaign.result_store import STATUS_CRASHED, STATUS_ERROR, STATUS_OK, ResultStore
from emulator.campaign.variants import RunSpec
from emulator.scenario_loader import parse_scenario

Task = Callable[[Mapping[str, Any], str, str], dict[str, Any]]
"""What a worker runs for one landing: (scenario dict, source name, run id) -> record."""

ALLOWED_FAILURES = 1
"""Worker deaths a run may cause before it is recorded as crashed (one retry absorbs a
death that was not the run's fault, without letting a crashing run kill worker after worker)."""


def fly(scenario: Mapping[str, Any], source: str, run_id: str) -> dict[str, Any]:
    """One fast-mode landing on a worker: a record whether it lands, fails or raises."""
    from emulator.fast_runner import run_fast  # imported on the worker, once per process

    start = time.perf_counter()
    record: dict[str, Any] = {"run_id": run_id, "seed": scenario.get("seed"), "scenario": scenario}
    try:
        result, _trace = run_fast(parse_scenario(scenario, source))
    except Exception as exc:  # any failure of one run is that run's result, not the campaign's
        record.update(status=STATUS_ERROR, error=f"{type(exc).__name__}: {exc}", result=None)
    else:
        record.update(status=STATUS_OK, error=None, result=result.to_json())
    record["wall_time_s"] = time.perf_counter() - start
    return record


@dataclass(frozen=True)
class Session:
    """What one invocation measured: the throughput figure of SPEC-style reports."""

    scheduler: str
    workers: int
    runs: int
    wall_time_s: float
    interrupted: bool

    @property
    def runs_per_s(self) -> float | None:
        return self.runs / self.wall_time_s if self.runs and self.wall_time_s > 0 else None

    def to_json(self) -> dict[str, Any]:
        return {
            "scheduler": self.scheduler,
            "workers": self.workers,
            "runs": self.runs,
            "wall_time_s": round(self.wall_time_s, 3),
            "runs_per_s": None if self.runs_per_s is None else round(self.runs_per_s, 3),
            "interrupted": self.interrupted,
        }


@contextlib.contextmanager
def connect(workers: int | None, scheduler: str | None) -> Iterator[tuple[Client, str]]:
    """A client on a fresh loopback LocalCluster, or on the scheduler at ``scheduler``.

    Yields the client and a description of the cluster for the report. The
    LocalCluster and its worker processes are closed when the block exits,
    even on Ctrl-C, so no worker outlives the campaign.
    """
    # One run per worker thread at a time (no prefetch): runs are uniform and long next
    # to a scheduler round trip, and a dying worker then takes only its own run with it.
    config = {
        "distributed.scheduler.allowed-failures": ALLOWED_FAILURES,
        "distributed.scheduler.worker-saturation": 1.0,
    }
    with dask.config.set(config):
        if scheduler:
            with Client(scheduler, timeout="30s") as client:
                client.wait_for_workers(1, timeout=60)
                yield client, scheduler
            return
        n = workers or os.cpu_count() or 1
        with (
            LocalCluster(
                n_workers=n,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                # No dashboard, and the scheduler's HTTP endpoints on a loopback port
                # of the system's choice (left alone, it would try :8787).
                scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"},
                silence_logs=logging.ERROR,
            ) as cluster,
            Client(cluster) as client,
        ):
            client.wait_for_workers(n, timeout=120)
            yield client, "LocalCluster"


def execute(
    client: Client,
    todo: Sequence[RunSpec],
    store: ResultStore,
    *,
    scheduler: str,
    on_record: Callable[[dict[str, Any]], None] | None = None,
    task: Task = fly,
) -> Session:
    """Submit every run in ``todo``, store each record as it arrives, return the throughput.

    Runs sharing an id (identical scenarios) are flown once. On
    KeyboardInterrupt the futures are cancelled and the session is returned
    marked interrupted; every record stored so far stays.
    """
    unique = list({run.run_id: run for run in todo}.values())
    workers = len(client.scheduler_info().get("workers", {}))
    start = time.perf_counter()
    done = 0
    futures = [
        client.submit(task, run.scenario, run.source, run.run_id, key=f"coopland-run-{run.run_id}")
        for run in unique
    ]
    by_key = {f.key: run for f, run in zip(futures, unique, strict=True)}
    interrupted = False
    try:
        for future in as_completed(futures):
            run = by_key[future.key]
            try:
                record = future.result()
            except Exception as exc:  # the worker died, or the task failed outside ``fly``
                record = {
                    "run_id": run.run_id,
                    "seed": run.seed,
                    "scenario": dict(run.scenario),
                    "status": STATUS_CRASHED if isinstance(exc, KilledWorker) else STATUS_ERROR,
                    "error": f"{type(exc).__name__}: {exc}",
                    "result": None,
                    "wall_time_s": None,
                }
            future.release()
            store.save(record)
            done += 1
            if on_record is not None:
                on_record(record)
    except KeyboardInterrupt:
        interrupted = True
        client.cancel(futures)
    return Session(scheduler, workers, done, time.perf_counter() - start, interrupted)
