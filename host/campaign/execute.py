"""Executors: where a campaign's runs happen, behind one interface.

Every executor takes a list of :class:`Job` and calls ``on_done(result)`` in
the calling thread as each run finishes, in whatever order they finish:

- :class:`LocalExecutor`: offline runs in local processes (``--workers N``;
  1 runs them in this process);
- :class:`DaskExecutor`: offline runs on a Dask distributed cluster, sent as
  batches (chunks of the batch path's groups), scored on the workers;
- :class:`LiveExecutor`: runs on live targets over Zenoh, spread over them;
  each run is load, set, start, wait, stop, pull the log, score;
- :class:`BatchExecutor`: runs that differ only in float parameters stepped
  together as one numpy batch (the engine's batch path), scored in memory.

A result is a plain dict (``key, index, seed, status, metrics, failed, error,
log, wall_s, executor``); ``status`` is ``passed``, ``failed`` (a criterion)
or ``error`` (the run itself failed; ``error`` says why in one line).
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import pickle
import queue
import tempfile
import threading
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from auvrig.shared.errors import AuvrigError
from auvrig.shared.model import Engine, ModelSpec, parse_model
from auvrig.shared.runlog import read_run

from .metrics import MetricSpec, Trace, score

OnDone = Callable[[dict[str, Any]], None]


@dataclass(frozen=True)
class Job:
    """One run, as sent to an executor (picklable: plain data only)."""

    key: str
    index: int
    model_text: str
    model_source: str
    values: dict[str, Any]
    scales: dict[str, float]
    duration_s: float
    seed: int
    metrics: tuple[MetricSpec, ...]


@functools.lru_cache(maxsize=8)
def _parsed(text: str, source: str) -> ModelSpec:
    return parse_model(text, source)


def job_spec(job: Job) -> ModelSpec:
    """The job's model with its overrides applied (validated)."""
    return _parsed(job.model_text, job.model_source).with_params(job.values, job.scales)


def _result(job: Job, status: str, executor: str, **kw) -> dict[str, Any]:
    return {"key": job.key, "index": job.index, "seed": job.seed, "status": status,
            "metrics": kw.get("metrics", {}), "failed": kw.get("failed", []),
            "error": kw.get("error"), "log": kw.get("log"), "wall_s": kw.get("wall_s", 0.0),
            "executor": executor}


def error_text(exc: BaseException) -> str:
    """A run's error in one line: the project's own errors as they are, anything else (a
    bug in a block) with its type, so it reads as what it is."""
    return str(exc) if isinstance(exc, AuvrigError) else f"{type(exc).__name__}: {exc}"


def _scored(job: Job, tr: Trace, executor: str, **kw) -> dict[str, Any]:
    values, failed = score(tr, list(job.metrics))
    return _result(job, "failed" if failed else "passed", executor, metrics=values,
                   failed=failed, **kw)


def run_offline_job(job: Job, log_dir: str | None = None) -> dict[str, Any]:
    """Run one job offline, log it to MCAP, read the log back and score it.

    The log goes to ``log_dir/<key>.mcap`` (a temporary file, removed, without
    ``log_dir``). Never raises: a failure is a result.
    """
    from auvrig.target.offline import run_offline

    t0 = time.perf_counter()
    tmp = None
    try:
        spec = job_spec(job)
        if log_dir is None:
            tmp = tempfile.mkdtemp(prefix="auvrig-run-")
            path = Path(tmp) / f"{job.key}.mcap"
        else:
            path = Path(log_dir) / f"{job.key}.mcap"
        made_with = {"auvrig.campaign": {"run_key": job.key, "index": job.index,
                                         "set": json.dumps(job.values, default=str),
                                         "scale": json.dumps(job.scales)}}
        run_offline(spec, job.duration_s, seed=job.seed, out=path, inline_log=True,
                    metadata=made_with)
        tr = Trace.from_log(read_run(path), job.duration_s)
        return _scored(job, tr, "local", wall_s=time.perf_counter() - t0,
                       log=None if tmp else str(path))
    except Exception as exc:  # a bug in a block must not take the campaign down
        return _result(job, "error", "local", error=error_text(exc),
                       wall_s=time.perf_counter() - t0)
    finally:
        if tmp is not None:
            for p in Path(tmp).glob("*"):
                p.unlink()
            os.rmdir(tmp)


#: most vehicles a batch steps together (the batch path's and Dask's groups)
MAX_BATCH = 1000


def one_blas_thread_in_children() -> None:
    """Worker processes started from now on load their BLAS with one thread (unless the
    user set otherwise), as Dask's nanny does for its workers. OpenBLAS's idle threads
    spin for about 0.1 s after every call (the LQR block's Riccati solve at each
    engine build): N workers with N threads each take that from one another, which
    slowed every run ~3x on a 2-core machine. This process's own BLAS, loaded
    already, is unchanged."""
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


class LocalExecutor:
    """Offline runs in ``workers`` local processes (1: in this process)."""

    name = "local"

    def __init__(self, workers: int = 1):
        if workers < 1:
            raise AuvrigError(f"--workers must be at least 1, got {workers}")
        self.workers = workers

    def run(self, jobs: list[Job], log_dir: Path, on_done: OnDone) -> None:
        if self.workers == 1:
            for job in jobs:
                on_done(run_offline_job(job, str(log_dir)))
            return
        import multiprocessing as mp

        one_blas_thread_in_children()  # inherited by the fork server at its start
        # forkserver: workers start clean (no threads, no Zenoh session inherited).
        with ProcessPoolExecutor(self.workers, mp_context=mp.get_context("forkserver")) as pool:
            pending = [pool.submit(run_offline_job, job, str(log_dir)) for job in jobs]
            try:
                for fut in as_completed(pending):
                    on_done(fut.result())
            except BrokenProcessPool as exc:
                raise AuvrigError(f"a campaign worker process died ({exc}); finished runs "
                                  "are kept, rerun to resume") from None
            except BaseException:
                for fut in pending:
                    fut.cancel()
                raise


class DaskExecutor:
    """Offline runs on a Dask distributed cluster at ``address`` (``tcp://host:8786``),
    or on a cluster of this machine's own: ``local`` (one worker process per core) or
    ``local:N`` (N worker processes, one thread each).

    The runs go as batches (:func:`batch_groups`, split by :func:`dask_chunks` for the
    cluster's threads), each stepped and scored on a worker as the batch path does
    (:func:`run_batch`): the same metrics as every other executor, bit for bit, and
    no per-run log. Results come back as each chunk finishes."""

    name = "dask"

    def __init__(self, address: str, max_batch: int = MAX_BATCH):
        self.address = address
        self.max_batch = max_batch
        self.local_workers: int | None = None
        if address == "local" or address.startswith("local:"):
            n = address.partition(":")[2]
            if n and (not n.isdigit() or not 1 <= int(n) <= 256):
                raise AuvrigError(f"--dask {address}: local:N with N from 1 to 256")
            self.local_workers = int(n) if n else (os.cpu_count() or 1)

    def _connect(self):
        from distributed import Client, LocalCluster

        cluster = None
        if self.local_workers is not None:
            # The scheduler's HTTP server (health, metrics) on a free loopback port: with
            # no address it takes 8787, a user's own Dask dashboard's, and warns.
            cluster = LocalCluster(n_workers=self.local_workers, threads_per_worker=1,
                                   processes=True, host="127.0.0.1",
                                   dashboard_address="127.0.0.1:0", scheduler_port=0)
            return Client(cluster), cluster
        try:
            return Client(self.address, timeout="10s"), None
        except (OSError, TimeoutError) as exc:
            raise AuvrigError(f"cannot reach the Dask scheduler at {self.address}: "
                              f"{exc}") from None

    @staticmethod
    def check_workers(client) -> None:
        """Every worker has the project, at this host's version: else one clear error
        (not a pickling traceback at the first run)."""
        import importlib.metadata

        def worker_auvrig() -> str | None:
            # A local function: cloudpickle sends it by value, so it runs on a worker
            # that lacks the project too.
            import importlib.metadata
            import importlib.util

            try:  # a missing parent package raises rather than answering None
                if importlib.util.find_spec("auvrig.host.campaign") is None:
                    return None
            except ImportError:
                return None
            try:
                return importlib.metadata.version("auvrig")
            except importlib.metadata.PackageNotFoundError:
                return "unknown"

        found = client.run(worker_auvrig)
        if not found:
            raise AuvrigError("the Dask cluster has no workers")
        here = importlib.metadata.version("auvrig")
        missing = sorted(w for w, v in found.items() if v is None)
        if missing:
            raise AuvrigError(f"{len(missing)} of {len(found)} Dask workers lack auvrig "
                              f"({', '.join(missing[:3])}): start them in this environment "
                              "(dask worker SCHEDULER) or from the project's Docker image")
        other = sorted({v for v in found.values() if v not in (here, "unknown")})
        if other:
            raise AuvrigError(f"Dask workers run auvrig {', '.join(other)}, this host "
                              f"{here}: install the same version on both")

    def run(self, jobs: list[Job], log_dir: Path, on_done: OnDone) -> None:
        try:
            from distributed import as_completed
        except ImportError:
            raise AuvrigError("--dask needs the 'distributed' package "
                              "(pip install 'auvrig[dask]')") from None
        client, cluster = self._connect()
        try:
            self.check_workers(client)
            threads = sum(client.nthreads().values())
            chunks = dask_chunks(batch_groups(jobs, self.max_batch), threads)
            futures = [client.submit(run_packed_batch, pickle.dumps(chunk, protocol=5),
                                     pure=False, key=f"auvrig-batch-{chunk[0].key}-{i}")
                       for i, chunk in enumerate(chunks)]
            try:
                for fut in as_completed(futures):
                    for res in pickle.loads(fut.result()):
                        on_done(res)
            except BaseException:
                client.cancel(futures)
                raise
        finally:
            client.close()
            if cluster is not None:
                cluster.close()


def run_packed_batch(chunk: bytes) -> bytes:
    """:func:`run_batch` on a Dask worker, its chunk and its results each one pickle.

    Dask walks a task's list arguments and results item by item (looking for keys
    and futures to substitute); a chunk of 1000 jobs as a list cost 60-140 ms a round
    trip on the 2-core machine, as one ``bytes`` 10-20 ms. The cluster's client and
    workers trust each other already: Dask itself pickles every task."""
    return pickle.dumps(run_batch(pickle.loads(chunk), "dask"), protocol=5)


def dask_chunks(groups: list[list[Job]], threads: int,
                per_thread: int = 1, least: int = 32) -> list[list[Job]]:
    """Split batch groups into chunks for ``threads`` worker threads: about
    ``per_thread`` chunks a thread over the whole campaign, none smaller than
    ``least`` runs where the group allows, largest first.

    One a thread by default: much of a batch's cost is per tick, not per vehicle
    (on the fin loop a 50-run batch costs a third of a 1000-run one), so every
    extra chunk pays that again; a campaign larger than ``threads`` groups (each at
    most the batch size) has many chunks anyway, and those even out between threads."""
    total = sum(len(g) for g in groups)
    # not rounded up: 976 runs on 25 threads is 39.04 a chunk, and a size of 40 would
    # make 24 chunks (found by the property test on a fresh clone)
    size = max(least, total / max(1, threads * per_thread))
    out = []
    for g in groups:
        n = max(1, round(len(g) / size))   # n chunks as even as can be
        out += [g[i * len(g) // n:(i + 1) * len(g) // n] for i in range(n)]
    return sorted(out, key=len, reverse=True)


class LiveExecutor:
    """Runs on live targets over Zenoh: one thread per target, runs spread over them.

    Each run: load the model (a fresh parameter store at nominal values), set
    the run's values (read-only ones are allowed before start), start with the
    run's seed, wait until the target has ticked ``duration_s``, stop, pull the
    log, score its first ``duration_s``.
    """

    name = "live"

    def __init__(self, targets: list[str], connect: str | list[str] | None,
                 timeout_s: float = 10.0, zenoh: dict[str, Any] | None = None):
        if not targets:
            raise AuvrigError("the live executor needs at least one --target")
        self.zenoh = dict(zenoh or {})
        self.targets = list(dict.fromkeys(targets))
        self.connect = connect
        self.timeout_s = timeout_s
        #: one line per target that could not be used (its runs went to the others)
        self.notes: list[str] = []

    @staticmethod
    def values_to_set(job: Job) -> dict[str, Any]:
        """The run's overrides and factors as absolute values that differ from nominal."""
        base = _parsed(job.model_text, job.model_source)
        spec = base.with_params(job.values, job.scales)
        out = {}
        for name in _touched(job.model_text, job.model_source, tuple(job.values),
                             tuple(job.scales)):
            v = spec.param_value(name)
            if v != base.param_value(name) or name in job.values:
                out[name] = v.item() if isinstance(v, np.generic) else v
        return out

    def _one(self, t, job: Job, log_dir: Path) -> dict[str, Any]:
        from auvrig.target.offline import ticks_for

        t0 = time.perf_counter()
        spec = _parsed(job.model_text, job.model_source)
        t.load_text(job.model_text, job.model_source)
        values = self.values_to_set(job)
        if values:
            t.set_params(values)
        # The target ends the run itself after the scenario's duration (the same ticks
        # an offline run makes), so nothing depends on when a stop would arrive.
        started = t.start(seed=job.seed, duration_s=job.duration_s)
        n = ticks_for(job.duration_s, spec.rate_hz)
        deadline = time.monotonic() + job.duration_s * 3 + 30
        ended = False
        try:
            while not ended:
                st = t.status()
                if st.get("run") == started["run"] and st.get("state") != "running":
                    if st.get("stop_reason") != "duration" or st.get("ticks", 0) < n:
                        raise AuvrigError(f"target '{t.name}' ended the run early (state "
                                          f"{st.get('state')!r}: {st.get('stop_reason')})")
                    ended = True
                elif time.monotonic() > deadline:
                    raise AuvrigError(f"target '{t.name}' did not reach {n} ticks in time")
                else:
                    remaining = (n - st.get("ticks", 0)) / spec.rate_hz
                    time.sleep(min(0.2, max(0.01, remaining)))
        finally:
            if not ended:
                with contextlib.suppress(AuvrigError):
                    t.stop()
        pulled = t.pull(started["run"], log_dir)
        path = log_dir / f"{job.key}.mcap"
        pulled.replace(path)
        tr = Trace.from_log(read_run(path), job.duration_s)
        res = _scored(job, tr, f"live:{t.name}", log=str(path),
                      wall_s=time.perf_counter() - t0)
        res["target_run"] = started["run"]
        return res

    def run(self, jobs: list[Job], log_dir: Path, on_done: OnDone) -> None:
        from auvrig.host.client import Target

        todo: queue.Queue[Job] = queue.Queue()
        for job in jobs:
            todo.put(job)
        results: queue.Queue = queue.Queue()
        stop = threading.Event()

        def worker(name: str):
            try:
                with Target(name, self.connect, self.timeout_s, zenoh=self.zenoh) as t:
                    t.wait_alive(self.timeout_s)
                    while not stop.is_set():
                        try:
                            job = todo.get_nowait()
                        except queue.Empty:
                            return
                        try:
                            results.put(self._one(t, job, log_dir))
                        except AuvrigError as exc:
                            results.put(_result(job, "error", f"live:{name}", error=str(exc)))
            except AuvrigError as exc:
                results.put(("target-error", name, str(exc)))

        threads = [threading.Thread(target=worker, args=(n,), daemon=True, name=f"live-{n}")
                   for n in self.targets]
        for th in threads:
            th.start()
        done = 0
        dead: list[str] = []
        try:
            while done < len(jobs):
                try:
                    item = results.get(timeout=0.5)
                except queue.Empty:
                    if not any(th.is_alive() for th in threads) and results.empty():
                        break
                    continue
                if isinstance(item, tuple):
                    dead.append(f"{item[1]}: {item[2]}")
                    self.notes.append(f"target {item[1]} left the campaign: {item[2]}")
                    continue
                done += 1
                on_done(item)
        finally:
            stop.set()
            for th in threads:
                th.join(timeout=60)
        if done < len(jobs):
            why = "; ".join(dead) or "the targets went away"
            raise AuvrigError(f"{len(jobs) - done} runs not made: {why}")


class BatchExecutor:
    """Runs stepped together as numpy batches of up to ``max_batch`` vehicles.

    Runs are grouped by everything that cannot be a batch array (non-float
    values, parameters that are not ``per_vehicle``, scenario, duration);
    within a group the float values and factors become per-member arrays, and
    each member keeps its own seed: its noise is the noise of its own run. Each
    run is scored on what its log would hold (the logged ticks, the log's 12
    digits), so its metrics are those of the same run made offline and scored
    from its log, bit for bit. No per-run log is written.
    """

    name = "batch"

    def __init__(self, max_batch: int = MAX_BATCH):
        self.max_batch = max_batch

    def run(self, jobs: list[Job], log_dir: Path, on_done: OnDone) -> None:
        for members in batch_groups(jobs, self.max_batch):
            for res in run_batch(members):
                on_done(res)


@functools.lru_cache(maxsize=256)
def _touched(text: str, source: str, names: tuple[str, ...], patterns: tuple[str, ...]
             ) -> tuple[str, ...]:
    """The parameters of the model that values for ``names`` and factors on
    ``patterns`` can change, in the model's order."""
    from fnmatch import fnmatchcase

    return tuple(n for n in _parsed(text, source).param_names()
                 if n in names or any(fnmatchcase(n, p) for p in patterns))


def batch_groups(jobs: list[Job], max_batch: int) -> list[list[Job]]:
    """``jobs`` as groups that can be stepped together (at most ``max_batch`` each), in
    order of first appearance. Grouped by what cannot be a batch array (the model,
    the duration, values and factors of parameters that are not per vehicle), read
    off the jobs as they are: no model is built here (the workers build them)."""
    groups: dict[tuple, list[Job]] = {}
    for job in jobs:
        groups.setdefault(_group_key(job), []).append(job)
    return [members[i:i + max_batch] for members in groups.values()
            for i in range(0, len(members), max_batch)]


def _group_key(job: Job) -> tuple:
    base = _parsed(job.model_text, job.model_source)
    fixed = tuple(sorted((k, repr(v)) for k, v in job.values.items()
                         if not _known_per_vehicle(base, k)))
    shaping = tuple(sorted((p, f) for p, f in job.scales.items()
                           if _scales_a_shape(job.model_text, job.model_source, p)))
    return (job.model_text, job.duration_s, fixed, shaping)


def _known_per_vehicle(spec, name: str) -> bool:
    try:
        return _per_vehicle(spec, name)
    except AuvrigError:  # an unknown name: a group of its own, where it fails alone
        return False


@functools.lru_cache(maxsize=1024)
def _scales_a_shape(text: str, source: str, pattern: str) -> bool:
    """Whether a factor ``pattern`` scales a float parameter that is not per vehicle."""
    from fnmatch import fnmatchcase

    spec = _parsed(text, source)
    return any(fnmatchcase(name, pattern) and spec.param_spec(name).type == "float"
               and not spec.param_spec(name).per_vehicle for name in spec.param_names())


def _vehicle_values(job: Job) -> dict[str, float] | None:
    """The run's values, if every one is of a per-vehicle float parameter: computed as
    :meth:`ModelSpec.with_params` would (the value, then each factor in turn), without
    building a model (the batch's engine checks them); None otherwise."""
    names = _touched(job.model_text, job.model_source, tuple(job.values), tuple(job.scales))
    base = _parsed(job.model_text, job.model_source)
    if not all(_per_vehicle(base, n) for n in names) \
            or not all(isinstance(v, float | int) and not isinstance(v, bool)
                       for v in job.values.values()):
        return None
    from fnmatch import fnmatchcase

    out = {}
    for n in names:
        v = float(job.values.get(n, base.param_value(n)))
        for pattern, factor in job.scales.items():
            if fnmatchcase(n, pattern):
                v = v * factor
        out[n] = v
    return out


def _per_vehicle(spec, name: str) -> bool:
    """Whether ``name`` can take one value per vehicle of a batch."""
    pspec = spec.param_spec(name)
    return pspec.type == "float" and pspec.per_vehicle


def run_batch(jobs: list[Job], executor: str = "batch") -> list[dict[str, Any]]:
    """Step ``jobs`` (one group of :func:`batch_groups`) as one batch and score each on
    what its log would hold. Never raises: a run whose values are refused is an
    error by itself, and a batch that fails is run again run by run, so a failing
    run fails alone, not its batch."""
    from auvrig.shared.runlog import as_logged
    from auvrig.target.offline import logged_ticks, ticks_for

    t0 = time.perf_counter()
    base = _parsed(jobs[0].model_text, jobs[0].model_source)
    out: list[dict[str, Any]] = []
    members: list[tuple[Job, dict[str, float]]] = []
    fixed: dict[str, Any] | None = None
    others: list[Job] = []
    for job in jobs:
        try:
            values = _vehicle_values(job)
            if values is None:
                values = LiveExecutor.values_to_set(job)
        except Exception as exc:
            out.append(_result(job, "error", executor, error=error_text(exc)))
            continue
        mine = {k: v for k, v in values.items() if not _per_vehicle(base, k)}
        if fixed is None:
            fixed = mine
        if mine != fixed:  # not of this batch after all: its own
            others.append(job)
            continue
        members.append((job, {k: float(v) for k, v in values.items()
                              if _per_vehicle(base, k)}))
    if others:
        out += run_batch(others, executor)
    if not members:
        return out
    job0 = members[0][0]
    names = sorted({k for _, a in members for k in a})
    try:
        spec = base.with_params(fixed or {})
        batch_params = {k: np.array([a.get(k, spec.param_value(k)) for _, a in members])
                        for k in names}
        eng = Engine(spec, seed=job0.seed, batch=len(members), batch_params=batch_params,
                     seeds=[job.seed for job, _ in members])
        sigs = sorted({s for m in job0.metrics for s in m.signals_needed()})
        n = ticks_for(job0.duration_s, spec.rate_hz)
        rec = eng.record(sigs, n)
    except Exception as exc:
        if len(members) > 1:
            return out + [r for job, _ in members for r in run_batch([job], executor)]
        return out + [_result(job0, "error", executor, error=error_text(exc))]
    logged, t_s = logged_ticks(spec, job0.duration_s)  # what its log would hold
    values = as_logged(rec[:, logged, :])
    wall = (time.perf_counter() - t0) / len(members)
    nominal = {r["name"]: r["value"] for r in spec.param_table()}
    for b, (job, arrays) in enumerate(members):
        tr = Trace(t_s=t_s, signals={s: values[j, :, b] for j, s in enumerate(sigs)},
                   params={**nominal, **arrays})
        try:
            out.append(_scored(job, tr, executor, wall_s=wall))
        except Exception as exc:
            out.append(_result(job, "error", executor, error=error_text(exc)))
    return out
