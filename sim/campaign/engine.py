"""Where the runs go and where they come back: the Dask engine and the result store.

Engine. :class:`DaskEngine` starts a ``distributed.LocalCluster(n_workers=K, threads_per_worker=1)`` (K = the
machine's cores by default) and stops it at the end, or connects to an existing scheduler by its address. Work is
shipped as batches of runs (:func:`sim.campaign.runs.run_batch`): the spec and certificate travel with each task
(a few kB), the closed loop is built once per worker process from them and cached by their hash. A batch whose
worker dies is redone: Dask reschedules it (``retries``), and a batch that still fails with a lost worker is
resubmitted by the client, so a dead worker costs only its batches. :class:`LocalEngine` runs the same batches
in this process, one after the other (``--workers 0``; the benchmark's baseline).

Store. Rows are written as they arrive, one parquet part file per batch (``DIR/parts/``, each written to a
temporary name and renamed, so a part is either whole or absent). A re-run reads ``DIR/runs.parquet`` and the parts
and reuses every run already there; the final ``runs.parquet`` is written atomically and the parts are removed
after it. ``DIR/campaign.json`` records what the runs depend on, so a folder is never continued with another
campaign's runs.
"""

from __future__ import annotations

import json
import os
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from verify.certificate import write_atomic

from ..errors import SimError
from .runs import run_batch

__all__ = ["LocalEngine", "DaskEngine", "Store", "RESUBMITS"]

RESUBMITS = 3
"""Times the client resubmits a batch lost with its worker (on top of Dask's own retries)."""


class LocalEngine:
    """Run batches in this process (no Dask)."""

    workers = 1

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def info(self) -> dict[str, Any]:
        return {"kind": "in-process", "scheduler": None, "workers": 1}

    def map(self, ctx: dict[str, Any], batches: list[tuple[list[int], list[dict]]]) -> Iterator[list[dict]]:
        for runs, points in batches:
            yield run_batch(ctx, runs, points)


class DaskEngine:
    """Batches on a Dask cluster: an embedded LocalCluster, or an existing scheduler at ``address``."""

    def __init__(self, workers: int | None = None, address: str | None = None, timeout: float = 10.0):
        self.requested, self.address, self.timeout = workers, address, timeout
        self.cluster = self.client = None

    def __enter__(self):
        from distributed import Client, LocalCluster

        if self.address is None:
            n = self.requested or os.cpu_count() or 1
            # one thread per worker: CasADi's CVODES calls hold the GIL, threads would only take turns
            # loopback only; the dashboard on a free port (none is needed, but the scheduler serves one)
            self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                        dashboard_address="127.0.0.1:0")
            self.client = Client(self.cluster)
        else:
            try:
                self.client = Client(self.address, timeout=self.timeout)
            except (OSError, TimeoutError, ValueError) as exc:
                raise SimError(f"--scheduler {self.address}: cannot connect: {str(exc).splitlines()[0]}") from None
        return self

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        return False

    @property
    def workers(self) -> int:
        return max(1, len(self.client.scheduler_info()["workers"]))

    def info(self) -> dict[str, Any]:
        return {"kind": "local-cluster" if self.cluster is not None else "scheduler",
                "scheduler": self.client.scheduler.address, "workers": self.workers}

    def map(self, ctx: dict[str, Any], batches: list[tuple[list[int], list[dict]]]) -> Iterator[list[dict]]:
        """Yield each batch's rows as soon as it is done (in completion order)."""
        from distributed import as_completed

        def submit(batch, attempt):
            runs, points = batch
            fut = self.client.submit(run_batch, ctx, runs, points, pure=False, retries=2,
                                     key=f"runs-{runs[0]}-{runs[-1]}-{uuid.uuid4().hex[:8]}")
            origin[fut.key] = (batch, attempt)
            return fut

        origin: dict[str, tuple] = {}
        pending = as_completed([submit(b, 0) for b in batches])
        for fut in pending:
            batch, attempt = origin.pop(fut.key)
            try:
                rows = fut.result()
            except Exception as exc:  # a lost worker (KilledWorker, closed comm): redo the batch
                if attempt >= RESUBMITS:
                    raise SimError(f"batch of runs {batch[0][0]}..{batch[0][-1]} failed {attempt + 1} times: "
                                   f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}") from None
                pending.add(submit(batch, attempt + 1))
                continue
            finally:
                fut.release()
            yield rows


class Store:
    """The results of one campaign folder (see the module docstring)."""

    def __init__(self, out: str | Path):
        self.out = Path(out)
        self.parts = self.out / "parts"

    def check_identity(self, identity: dict[str, Any]) -> None:
        """Refuse a folder that holds another campaign (nothing is written)."""
        path = self.out / "campaign.json"
        if path.exists():
            try:
                theirs = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, json.JSONDecodeError) as exc:
                raise SimError(f"--out {self.out}: campaign.json unreadable: {exc}") from None
            if theirs != identity:
                diff = sorted(k for k in set(theirs) | set(identity) if theirs.get(k) != identity.get(k))
                raise SimError(f"--out {self.out}: holds another campaign (differs in {', '.join(diff)}); "
                               f"use another folder")

    def start(self, identity: dict[str, Any]) -> None:
        self.parts.mkdir(parents=True, exist_ok=True)
        write_atomic(self.out / "campaign.json", json.dumps(identity, indent=1, sort_keys=True) + "\n")

    def load(self) -> dict[int, dict[str, Any]]:
        """Every stored run by index (a later part replaces an earlier copy of the same run)."""
        rows: dict[int, dict[str, Any]] = {}
        files = [self.out / "runs.parquet"] if (self.out / "runs.parquet").exists() else []
        files += sorted(self.parts.glob("part-*.parquet")) if self.parts.exists() else []
        for path in files:
            try:
                table = pq.read_table(path)
            except (OSError, pa.ArrowInvalid):
                continue  # cannot happen with atomic writes; a foreign broken file is simply not reused
            for row in table.to_pylist():
                rows[int(row["run"])] = row
        return rows

    def add(self, rows: list[dict[str, Any]]) -> None:
        """Store one batch's rows as a new part (names sort in arrival order)."""
        buf = pa.BufferOutputStream()
        pq.write_table(pa.Table.from_pylist(rows), buf)
        write_atomic(self.parts / f"part-{time.time_ns():020d}-{uuid.uuid4().hex[:6]}.parquet",
                     buf.getvalue().to_pybytes())

    def merge(self, rows: list[dict[str, Any]]) -> Path:
        """Write runs.parquet (``rows`` sorted by run) atomically, then drop the parts it supersedes."""
        buf = pa.BufferOutputStream()
        pq.write_table(pa.Table.from_pylist(sorted(rows, key=lambda r: r["run"])), buf)
        path = self.out / "runs.parquet"
        write_atomic(path, buf.getvalue().to_pybytes())
        for part in self.parts.glob("part-*.parquet"):
            part.unlink()
        return path


def batches_of(runs: list[int], points: list[dict], size: int) -> list[tuple[list[int], list[dict]]]:
    """Consecutive batches of at most ``size`` runs."""
    return [(runs[k:k + size], points[k:k + size]) for k in range(0, len(runs), size)]


ProgressFn = Callable[[int, float], None]
