"""Where a study's runs execute: a local process pool, or a Ray cluster.

Both take a list of :class:`~csa_cli.study.worker.Job` and yield each run's result as it
ends (in the order they end). A run depends only on its job, so the engine changes when
and where a run happens, never what it gives.

- :class:`LocalPool`: ``workers`` processes of this machine (``concurrent.futures``,
  started by ``spawn``: a fresh interpreter each, nothing inherited from the parent). A
  worker process that dies (a crash of the simulator, the out-of-memory killer) breaks
  the pool; the runs it held are tried once more in a fresh pool, then recorded as
  crashed. On Linux a worker is told to end when the study's process does (SIGTERM,
  SIGKILL): no orphan goes on writing into a study that is being resumed.
- :class:`RayEngine`: the runs as Ray tasks of one CPU each, on the cluster at
  ``address``, or on a local Ray instance of ``workers`` CPUs started for the study and
  stopped after it.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import signal
import socket
import sys
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from ..errors import CsaError
from .worker import Job, run_job

ENGINES = ("local", "ray")
#: s to wait for a Ray cluster's address to answer before refusing it.
RAY_CONNECT_TIMEOUT_S = 3.0


#: prctl(2)'s option that sends this process a signal when its parent ends (Linux)
PR_SET_PDEATHSIG = 1


def _worker_init() -> None:
    """A local worker's start: end with the study's process (Linux), and take SIGTERM's
    default action whatever the parent had installed."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def _crashed(job: Job, why: str) -> dict:
    return {"name": job.name, "status": "crashed", "passed": None, "total_time_s": None,
            "error": why, "wall_s": 0.0}  # fmt: skip


class LocalPool:
    """Runs on ``workers`` local processes (see the module docstring)."""

    name = "local"

    def __init__(self, workers: int):
        self.workers = workers

    def describe(self) -> str:
        return f"{self.workers} local worker{'s' if self.workers != 1 else ''}"

    def run(self, jobs: list[Job]) -> Iterator[dict]:
        tries = {j.name: 0 for j in jobs}
        todo = list(jobs)
        while todo:
            broken: list[Job] = []
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx,
                                     initializer=_worker_init) as pool:  # fmt: skip
                futures = {pool.submit(run_job, j): j for j in todo}
                pending = set(futures)
                while pending:
                    done, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for f in done:
                        job = futures[f]
                        try:
                            yield f.result()
                        except BrokenProcessPool:
                            broken.append(job)
            todo = []
            for job in broken:
                tries[job.name] += 1
                if tries[job.name] >= 2:
                    yield _crashed(job, "its worker process died (twice)")
                else:
                    todo.append(job)

    def close(self) -> None:
        pass


def check_ray_address(address: str) -> None:
    """Refuse (``error: ray: ...``) an address that no server answers at."""
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        raise CsaError("ray", f"expected an address HOST:PORT, got '{address}'")
    try:
        with socket.create_connection((host, int(port)), timeout=RAY_CONNECT_TIMEOUT_S):
            pass
    except OSError as exc:
        raise CsaError(
            "ray", f"no Ray cluster answers at {address} ({exc.strerror or exc}): start one "
            "with 'ray start --head' or leave out --address for a local instance",
        ) from None  # fmt: skip


class RayEngine:
    """Runs as Ray tasks (see the module docstring)."""

    name = "ray"

    def __init__(self, workers: int, address: str | None = None):
        try:
            import ray
        except ImportError:
            raise CsaError(
                "ray", "Ray is not installed: pip install 'csa[study]' (or ray)"
            ) from None
        if address is not None:
            check_ray_address(address)
        self.ray, self.workers, self.address = ray, workers, address
        kw = dict(include_dashboard=False, log_to_driver=False, configure_logging=False)
        try:
            if address is None:
                ray.init(num_cpus=workers, **kw)
            else:
                ray.init(address=address, **kw)
        except Exception as exc:  # noqa: BLE001 - whatever Ray says, one line
            raise CsaError("ray", f"cannot start or join the cluster: {exc}") from None
        self.cpus = int(ray.cluster_resources().get("CPU", 0))
        self.task = ray.remote(num_cpus=1, max_retries=1)(run_job)

    def describe(self) -> str:
        where = self.address or "a local instance"
        return f"Ray ({where}, {self.cpus} CPU{'s' if self.cpus != 1 else ''})"

    def run(self, jobs: list[Job]) -> Iterator[dict]:
        ray = self.ray
        refs = {self.task.remote(j): j for j in jobs}
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                try:
                    yield ray.get(ref)
                except ray.exceptions.RayError as exc:
                    yield _crashed(refs[ref], f"Ray: {type(exc).__name__}: {exc}")

    def close(self) -> None:
        self.ray.shutdown()


def make_engine(engine: str, workers: int, address: str | None):
    """The engine ``csa study run --engine`` names (refusing a bad choice first)."""
    if engine not in ENGINES:
        raise CsaError("--engine", f"expected one of {', '.join(ENGINES)}, got '{engine}'")
    if address is not None and engine != "ray":
        raise CsaError("--address", "applies to --engine ray only")
    if engine == "ray":
        return RayEngine(workers, address)
    return LocalPool(workers)
