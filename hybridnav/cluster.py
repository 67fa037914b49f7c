"""Episodes and trainings as tasks on a Ray cluster (``hybridnav eval --ray``, ``hybridnav train --sweep --ray``).

Nothing here imports Ray until :func:`connect` is called, and nothing calls it unless ``--ray`` is
given: the embedded default (local worker processes, :func:`hybridnav.evaluation.run_episodes`)
does not need Ray installed.

Episodes travel in *chunks*: consecutive seeds of one run, one Ray task each, on one CPU with one
torch thread.  Every episode is seeded and independent, and :func:`play_runs` hands the records
back in seed order, so a run's records (and so every figure) are those of one local process.

Scheduling: all runs of a job (``--paper`` plays ~60) go in one queue, the run with the largest
estimated cost first, each run's chunks in seed order; the driver keeps ``2 x CPUs`` tasks in
flight and submits the next one as one ends, so the order holds and the cluster stays busy until
the small runs at the end.

Faults: a task whose worker process or node dies (SIGKILL, Ray's out-of-memory killer, a lost
machine) is sent again by the driver, up to :data:`MAX_ATTEMPTS` times; the episodes it had
played were never returned, so none is lost or counted twice.  Each retry is kept in the run's
report (``"ray": {"retries": [...]}``).  An exception from the episode code itself is not retried.
"""

from __future__ import annotations

import os
import socket
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from hybridnav import checks
from hybridnav.errors import HybridnavError

#: the Ray release this project is tested with (``pip install 'hybridnav[ray]'``)
RAY_PIN = "ray==2.60.0"
#: episodes per Ray task by default: ~10-60 s of work for most runs, a few ms of Ray overhead
DEFAULT_CHUNK = 10
#: tries per chunk (the first and two retries) when its worker or node dies
MAX_ATTEMPTS = 3
#: seconds to wait for the cluster's address to accept a connection before giving up
CONNECT_TIMEOUT_S = 5.0


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise HybridnavError("playing on a Ray cluster needs Ray installed: pip install 'hybridnav[ray]' "
                             f"(that is {RAY_PIN})") from None
    return ray


def _probe(address: str) -> None:
    """Refuse an address no one listens on: ``ray.init`` would wait on it for minutes."""
    host, sep, port = address.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise HybridnavError(f"the Ray address must be HOST:PORT of a head node (e.g. 127.0.0.1:6379) or 'auto', "
                             f"got {address!r}")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT_S):
            pass
    except OSError as e:
        raise HybridnavError(f"Ray cluster {address}: no Ray cluster answers there ({e.strerror or e}); start one with "
                             "`ray start --head` (see README, Running on a cluster)") from None


def connect(address: str) -> int:
    """Join the running cluster at ``address`` ('auto': the one this machine's ``ray start`` made);
    returns its CPUs.  A cluster that cannot be reached is a :class:`HybridnavError`."""
    ray = _import_ray()
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if ray.is_initialized():
        return int(ray.cluster_resources().get("CPU", 1))
    if address != "auto":
        _probe(address)
    try:
        ray.init(address=address, logging_level="ERROR", log_to_driver=False, configure_logging=False)
    except (ConnectionError, RuntimeError, ValueError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        cause: BaseException | None = e
        while cause is not None and not isinstance(cause, ray.exceptions.AuthenticationError):
            cause = cause.__cause__ or cause.__context__
        if cause is not None:
            # Ray 2.60's head turns token authentication on when it finds ~/.ray/auth_token, and a
            # driver given an address does not follow by itself.
            first += ("; the cluster asks for Ray's authentication token: set RAY_AUTH_MODE=token here, with the "
                      "head's ~/.ray/auth_token in this machine's ~/.ray/ (or RAY_AUTH_TOKEN)")
        raise HybridnavError(f"Ray cluster {address}: cannot join the Ray cluster ({first})") from None
    cpus = int(ray.cluster_resources().get("CPU", 0))
    if cpus < 1:
        raise HybridnavError(f"Ray cluster {address}: the cluster has no CPU to run tasks on")
    return cpus


def disconnect() -> None:
    if "ray" in sys.modules and sys.modules["ray"].is_initialized():
        sys.modules["ray"].shutdown()


def _retryable(ray: Any) -> tuple[type[BaseException], ...]:
    ex = ray.exceptions
    return (ex.WorkerCrashedError, ex.NodeDiedError, ex.ObjectLostError, ex.OutOfMemoryError)


def _task_error(e: Exception) -> HybridnavError:
    """What a task raised, as the one-line error the CLI prints."""
    cause = getattr(e, "cause", None)
    if isinstance(cause, HybridnavError):
        return cause
    return HybridnavError(f"a Ray task failed: {type(cause or e).__name__}: {cause or e}")


# ----- the episode task (runs in a Ray worker) ------------------------------------------------------
#: policies built in this worker process, by run id (a worker plays many chunks of few runs)
_POLICIES: dict[str, Any] = {}


def play_chunk(run_id: str, config: Any, controller: str, source: Any, seeds: Sequence[int]) -> dict[str, Any]:
    """Ray task: play ``seeds`` of one run; the records and the seconds it took."""
    from hybridnav.evaluation import play_episode

    t0 = time.perf_counter()
    if run_id not in _POLICIES:
        if len(_POLICIES) >= 8:
            _POLICIES.pop(next(iter(_POLICIES)))
        _POLICIES[run_id] = source.build(config) if controller in ("hybrid", "learned") else None
        if "torch" in sys.modules:
            # One thread per task: the cluster's CPUs are already each given one task.
            sys.modules["torch"].set_num_threads(1)
    policy = _POLICIES[run_id]
    records = [play_episode(config, controller, s, policy) for s in seeds]
    import ray

    return {"records": records, "seconds": time.perf_counter() - t0, "pid": os.getpid(),
            "node": ray.get_runtime_context().get_node_id()}


# ----- the driver -------------------------------------------------------------------------------------
@dataclass
class RunSpec:
    """One run to play: what plays it, its seeds, what is already done, and its estimated cost."""

    run_id: str
    config: Any
    controller: str
    source: Any
    seeds: list[int]
    #: estimated seconds per episode (only the order of runs depends on it)
    cost: float = 1.0
    #: records already played (chunks an interrupted job left), by seed
    done: dict[int, dict[str, Any]] = field(default_factory=dict)
    #: runs of a higher priority go first whatever their cost (the oracles others compare with)
    priority: int = 0
    #: called with (seeds, records, seconds) as each chunk ends, e.g. to persist it
    on_chunk: Callable[[list[int], list[dict[str, Any]], float], None] | None = None
    #: called with the run's result as soon as its last chunk is in
    on_done: Callable[[RunResult], None] | None = None


@dataclass
class RunResult:
    records: list[dict[str, Any]]
    #: seconds of the tasks summed (CPU-seconds of episodes, Ray's overhead excluded)
    task_seconds: float
    chunks: int
    resumed_episodes: int
    retries: list[dict[str, Any]]
    #: Ray nodes that played its chunks
    nodes: int = 0

    def report(self, chunk: int) -> dict[str, Any]:
        """The ``"ray"`` entry of the run's report."""
        return {"chunk_episodes": chunk, "chunks": self.chunks, "task_seconds": round(self.task_seconds, 3),
                "resumed_episodes": self.resumed_episodes, "nodes": self.nodes, "retries": self.retries}


def chunks_of(seeds: Sequence[int], size: int) -> list[list[int]]:
    """``seeds`` cut into runs of at most ``size`` consecutive ones."""
    out: list[list[int]] = []
    for s in seeds:
        if out and len(out[-1]) < size and out[-1][-1] + 1 == s:
            out[-1].append(s)
        else:
            out.append([s])
    return out


def check_chunk(chunk: Any) -> int:
    """``chunk`` (episodes per Ray task) as an int >= 1, else the one-line error."""
    return checks.integer("chunk", chunk, 1)


def play_runs(runs: Sequence[RunSpec], chunk: int = DEFAULT_CHUNK, progress: bool = True,
              desc: str = "ray") -> dict[str, RunResult]:
    """Play every run's missing seeds on the connected cluster (see the module docstring).

    One tqdm bar on stderr counts the job's episodes.  Returns each run's records in seed order.
    """
    ray = _import_ray()
    from tqdm import tqdm

    chunk = check_chunk(chunk)
    task = ray.remote(num_cpus=1, max_retries=0)(play_chunk)
    retryable = _retryable(ray)
    by_id = {r.run_id: r for r in runs}
    if len(by_id) != len(runs):
        raise HybridnavError("two runs of one job have the same id")
    # Longest run first (estimated cost of what is left), each run's chunks in seed order.
    queue: list[tuple[str, list[int]]] = []
    for r in sorted(runs, key=lambda r: (-r.priority, -r.cost * sum(s not in r.done for s in r.seeds))):
        queue += [(r.run_id, c) for c in chunks_of([s for s in r.seeds if s not in r.done], chunk)]
    queue.reverse()  # popped from the end
    records: dict[str, dict[int, dict[str, Any]]] = {r.run_id: dict(r.done) for r in runs}
    seconds = dict.fromkeys(by_id, 0.0)
    nchunks = dict.fromkeys(by_id, 0)
    nodes: dict[str, set[str]] = {k: set() for k in by_id}
    retries: dict[str, list[dict[str, Any]]] = {k: [] for k in by_id}
    refs = {r.run_id: (ray.put(r.config), ray.put(r.source)) for r in runs}
    window = 2 * max(1, int(ray.cluster_resources().get("CPU", 1)))
    total = sum(len(r.seeds) for r in runs)
    bar = tqdm(total=total, initial=sum(len(r.done) for r in runs), desc=desc, unit="ep", file=sys.stderr,
               disable=not progress, leave=False)
    pending: dict[Any, tuple[str, list[int], int]] = {}

    def result(run_id: str) -> RunResult:
        r = by_id[run_id]
        return RunResult(records=[records[run_id][s] for s in r.seeds], task_seconds=seconds[run_id],
                         chunks=nchunks[run_id], resumed_episodes=len(r.done), retries=retries[run_id],
                         nodes=len(nodes[run_id]))

    def finish_if_complete(run_id: str) -> None:
        r = by_id[run_id]
        if r.on_done is not None and len(records[run_id]) == len(r.seeds):
            r.on_done(result(run_id))

    def submit(run_id: str, seeds: list[int], attempt: int) -> None:
        r = by_id[run_id]
        cfg_ref, src_ref = refs[run_id]
        pending[task.remote(run_id, cfg_ref, r.controller, src_ref, seeds)] = (run_id, seeds, attempt)

    try:
        for r in runs:
            if len(r.done) == len(r.seeds):
                finish_if_complete(r.run_id)
        while queue or pending:
            while queue and len(pending) < window:
                submit(*queue.pop(), 1)
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                run_id, seeds, attempt = pending.pop(ref)
                try:
                    out = ray.get(ref)
                except retryable as e:
                    if attempt >= MAX_ATTEMPTS:
                        raise HybridnavError(f"seeds {seeds[0]}-{seeds[-1]} of {run_id} failed {attempt} times on "
                                             f"the cluster, last: {type(e).__name__}") from None
                    retries[run_id].append({"seeds": [seeds[0], seeds[-1]], "attempt": attempt,
                                            "error": type(e).__name__})
                    print(f"hybridnav: note: a Ray worker died playing seeds {seeds[0]}-{seeds[-1]} of {run_id} "
                          f"({type(e).__name__}); playing them again", file=sys.stderr)
                    submit(run_id, seeds, attempt + 1)
                    continue
                except ray.exceptions.RayTaskError as e:
                    raise _task_error(e) from None
                got = out["records"]
                if [g["seed"] for g in got] != seeds:
                    raise HybridnavError(f"a Ray task returned seeds other than {seeds[0]}-{seeds[-1]} of {run_id}")
                for g in got:
                    records[run_id][g["seed"]] = g
                seconds[run_id] += float(out["seconds"])
                nchunks[run_id] += 1
                nodes[run_id].add(str(out["node"]))
                cb = by_id[run_id].on_chunk
                if cb is not None:
                    cb(seeds, got, float(out["seconds"]))
                bar.update(len(seeds))
                finish_if_complete(run_id)
    finally:
        bar.close()
        for ref in pending:
            ray.cancel(ref, force=True)
    return {k: result(k) for k in by_id}
