"""Where independent jobs run: here and in local worker processes, or as Ray tasks on a cluster.

    executor = Executor("ray", workers=6, address="auto", gpus=1)
    rows = executor.map(train_and_evaluate, jobs, on_done=lambda i, row: print(i, "done"))

:meth:`Executor.map` is ``[fn(job) for job in jobs]`` with one contract on both executors:

- at most ``workers`` jobs run at once: local spawned processes (one job here when
  ``workers`` is 1), or Ray tasks in flight, each asking the cluster for ``cpus`` CPUs and
  ``gpus`` GPUs, so a cluster runs them where those are free. ``workers`` None sizes them
  from what there is: locally one per ``cpus`` of the CPUs this process may use, on Ray one
  per ``cpus`` of the cluster's CPUs (and per ``gpus`` of its GPUs), counted when the map
  starts (:func:`sized_workers`);
- ``jobs`` is drawn lazily: the next job is taken once a running one has finished and its
  ``on_done(index, result)`` has run here (a tuning loop asks its study for the next trial
  after telling it the last one);
- the results come back in job order; the first job that fails raises its own exception here
  and the other jobs are ended (terminated processes, cancelled tasks), not awaited.

No shared filesystem is assumed. :func:`map_with_files` runs ``fn(job, folder, inputs)`` with
``folder`` a fresh empty folder on whatever machine runs the job; every file the job writes
there comes back with its result (relative path -> bytes) and lands under the driver's ``out``
as the job finishes, so a stopped run keeps the files of the jobs that finished, and both
executors write the same files by the same code. ``inputs`` are the driver's files or folders
every job reads (a dataset): the local pool reads them where they are (same machine), Ray puts
their bytes in its object store once and each task writes them to a folder of its own.

Ray (``pip install 'flymimic[cluster]'``) is imported only for ``kind="ray"``. Its ``address``:
None starts a Ray on this machine for the map (and stops it after); ``auto`` joins the cluster
this machine belongs to (``ray start``); ``ray://HOST:PORT`` connects as a Ray client;
``HOST:PORT`` is a head node's GCS address. A Ray already initialised in this process (a test's)
is used as it is. The cluster's nodes need flymimic and its dependencies installed.
"""

from __future__ import annotations

import re
import tempfile
from collections.abc import Callable, Iterable, Iterator, Mapping, Sized
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from flymimic.common.cli import CommandFailed, UsageError
from flymimic.common.files import atomic_write
from flymimic.common.processes import sigterm_raises

Kind = Literal["local", "ray"]
KINDS = ("local", "ray")
INSTALL_RAY = "pip install 'flymimic[cluster]'"
_ADDRESS = re.compile(r"(auto|ray://[^\s:/]+:\d+|[^\s:/]+:\d+)")


def check_executor(kind: str, address: str | None) -> None:
    """Refuse, in one line, an unknown executor, a malformed Ray address, an address for the
    local executor, Ray asked for where it is not installed, or an address that takes no
    connection (before anything runs)."""
    if kind not in KINDS:
        raise UsageError(f"--executor: expected one of {', '.join(KINDS)}, got {kind!r}")
    if address is not None and kind != "ray":
        raise UsageError("--ray-address needs --executor ray")
    if address is not None and not _ADDRESS.fullmatch(address):
        raise UsageError(
            f"--ray-address: expected auto, ray://HOST:PORT or HOST:PORT, got {address!r}"
        )
    if kind == "ray":
        import_ray()
    if address is not None:
        _probe(address)


def import_ray():
    """The ``ray`` module, or a one-line UsageError naming the extra that installs it."""
    try:
        import ray
    except ImportError:
        raise UsageError(f"--executor ray needs Ray: {INSTALL_RAY}") from None
    return ray


@dataclass(frozen=True)
class Executor:
    """Where :meth:`map` runs its jobs; see the module docstring."""

    kind: Kind = "local"
    workers: int | None = 1
    """jobs at once: local processes, or Ray tasks in flight (None: sized, :meth:`sized`)"""
    address: str | None = None
    """Ray only: None (a Ray on this machine), auto, ray://HOST:PORT or HOST:PORT"""
    cpus: float = 1.0
    """Ray only: CPUs each job asks for"""
    gpus: float = 0.0
    """Ray only: GPUs each job asks for (1 for a job that trains on CUDA)"""

    def map(
        self,
        fn: Callable[..., Any],
        jobs: Iterable[Any],
        on_done: Callable[[int, Any], None] | None = None,
        common: Any = None,
    ) -> list[Any]:
        """``[fn(job) for job in jobs]`` (``fn(job, common)`` when ``common`` is given: one
        value every job receives, put in Ray's object store once); ``fn``, the jobs and the
        results must pickle."""
        on_done = on_done or (lambda index, result: None)
        if self.kind == "ray":  # SIGTERM too cancels the tasks and stops a Ray started here
            with sigterm_raises(), ray_session(self.address) as ray:
                return _map_on_ray(ray, self, fn, jobs, on_done, common)
        call = fn if common is None else _WithCommon(fn, common)
        workers = self.sized()
        if workers <= 1 or (isinstance(jobs, Sized) and len(jobs) <= 1):
            return _map_here(call, jobs, on_done)
        return _map_in_pool(call, jobs, workers, on_done)

    def sized(self, resources: Mapping[str, float] | None = None) -> int:
        """``workers``, or for None the jobs at once that ``resources`` hold (a Ray cluster's
        ``cluster_resources()``; None: this machine's CPUs)."""
        if self.workers is not None:
            return self.workers
        return sized_workers(self.cpus, self.gpus, resources)

    def carry(self, inputs: Mapping[str, Path]) -> dict[str, Carried]:
        """``inputs`` (name -> file or folder here) as a job receives them: the paths
        themselves for the local pool (this machine's filesystem); for Ray, each path as given
        and the file's bytes (a folder's: relative path -> bytes)."""
        if self.kind == "local":
            return dict(inputs)
        return {name: (str(path), _contents(Path(path))) for name, path in inputs.items()}


def sized_workers(
    cpus: float = 1.0, gpus: float = 0.0, resources: Mapping[str, float] | None = None
) -> int:
    """How many jobs asking for ``cpus`` CPUs (and ``gpus`` GPUs) each fit in ``resources``
    ({"CPU": n, "GPU": m}; None: the CPUs this process may run on), at least one. With one
    torch thread per job this keeps every CPU busy and none oversubscribed."""
    have = dict(resources) if resources is not None else {"CPU": available_cpus()}
    fits = have.get("CPU", 0) // cpus
    if gpus > 0:
        fits = min(fits, have.get("GPU", 0) // gpus)
    return max(1, int(fits))


def available_cpus() -> int:
    """The CPUs this process may run on (its affinity; a container's cgroup quota is not
    counted)."""
    import os

    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


Carried = Path | tuple[str, bytes | dict[str, bytes]]
"""An input as a job receives it: a path on this machine, or (the driver's path, contents)."""


def _contents(path: Path) -> bytes | dict[str, bytes]:
    if path.is_dir():
        return read_files(path)
    return path.read_bytes()


@dataclass(frozen=True)
class _WithCommon:
    fn: Callable[[Any, Any], Any]
    common: Any

    def __call__(self, job: Any) -> Any:
        return self.fn(job, self.common)


def _map_here(fn, jobs, on_done) -> list[Any]:
    results = []
    for i, job in enumerate(jobs):
        results.append(fn(job))
        on_done(i, results[-1])
    return results


def _drive(
    jobs: Iterable[Any],
    workers: int,
    submit: Callable[[Any], Any],
    wait_any: Callable[[list[Any]], tuple[Any, Any]],
    end: Callable[[list[Any]], None],
    on_done: Callable[[int, Any], None],
) -> list[Any]:
    """The loop both executors share: keep ``workers`` jobs submitted, draw the next job as
    one finishes; ``wait_any(handles)`` -> (a finished handle, its result) or raises the job's
    error; ``end(handles)`` stops the unfinished ones after an error or an interrupt."""
    todo: Iterator[Any] = iter(jobs)
    index_of: dict[Any, int] = {}
    results: dict[int, Any] = {}
    drawn = 0

    def fill() -> None:
        nonlocal drawn
        while len(index_of) < workers and (job := next(todo, _END)) is not _END:
            index_of[submit(job)] = drawn
            drawn += 1

    try:
        fill()
        while index_of:
            handle, result = wait_any(list(index_of))
            index = index_of.pop(handle)
            results[index] = result
            on_done(index, result)
            fill()
    except BaseException:
        end(list(index_of))
        raise
    return [results[i] for i in range(drawn)]


_END = object()


def _map_in_pool(fn, jobs, workers: int, on_done) -> list[Any]:
    """Spawned processes, not forked: a forked child would inherit the parent's torch thread
    pool and any live GL context. Processes start as jobs need them, up to ``workers``."""
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    def wait_any(futures):
        done, _ = wait(futures, return_when=FIRST_COMPLETED)
        first = min(done, key=futures.index)  # the earliest submitted of those done
        return first, first.result()  # a job's exception is raised here

    def end(futures) -> None:
        # shutdown() alone waits for the running jobs; the executor has no public kill
        # before Python 3.14
        for process in list((pool._processes or {}).values()):
            process.terminate()

    with sigterm_raises():
        pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))
        try:
            return _drive(jobs, workers, lambda job: pool.submit(fn, job), wait_any, end, on_done)
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


@contextmanager
def ray_session(address: str | None) -> Iterator[Any]:
    """Ray, connected: the Ray this process already initialised, else one started or joined
    for the block (and shut down after). One that cannot be reached is one UsageError."""
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    options: dict[str, Any] = {"address": address, "log_to_driver": True}
    if address is None:
        options["include_dashboard"] = False  # seconds of startup for a page nobody opens
    else:
        _probe(address)
    try:
        ray.init(**options)
    except Exception as e:  # noqa: BLE001 - Ray raises ConnectionError, RuntimeError, ValueError
        reason = " ".join(str(e).split())[:200]
        where = "a Ray on this machine" if address is None else f"Ray at {address!r}"
        raise UsageError(f"--ray-address: cannot reach {where} ({reason})") from None
    try:
        yield ray
    finally:
        ray.shutdown()


@contextmanager
def executor_session(kind: Kind, address: str | None = None) -> Iterator[None]:
    """For a command that maps many times (a benchmark's cells, a selection's candidates): one
    Ray for all its maps, started or joined here and shut down after (with ``kind`` local, or
    a Ray already initialised in this process: nothing)."""
    if kind != "ray":
        yield
        return
    with sigterm_raises(), ray_session(address):
        yield


def _probe(address: str, timeout_s: float = 5.0) -> None:
    """Refuse a HOST:PORT (or ray://HOST:PORT) that takes no TCP connection: Ray itself keeps
    retrying such an address for many minutes."""
    import socket

    if address == "auto":
        return
    host, port = address.removeprefix("ray://").rsplit(":", 1)
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as e:
        reason = e.strerror or type(e).__name__
        raise UsageError(f"--ray-address: cannot reach Ray at {address!r} ({reason})") from None


def _refuse_infeasible(ray, executor: Executor) -> None:
    """A job asking for more CPUs or GPUs than the whole cluster has would wait forever."""
    have = ray.cluster_resources()
    for name, wanted in (("CPU", executor.cpus), ("GPU", executor.gpus)):
        if wanted > have.get(name, 0):
            raise UsageError(
                f"each job asks for {wanted:g} {name}(s) and the Ray cluster has "
                f"{have.get(name, 0):g} in all"
            )


def _map_on_ray(ray, executor: Executor, fn, jobs, on_done, common) -> list[Any]:
    _refuse_infeasible(ray, executor)
    task = ray.remote(num_cpus=executor.cpus, num_gpus=executor.gpus)(_call)
    common_ref = ray.put(common) if common is not None else None

    named = task.options(name=_name(fn))  # Ray prefixes a task's printed lines with it

    def submit(job):
        # a top-level ObjectRef argument reaches the task as its value
        return named.remote(fn, job, common_ref is not None, common_ref)

    def wait_any(refs):
        (ref,), _ = ray.wait(refs, num_returns=1)
        try:
            return ref, ray.get(ref)
        except ray.exceptions.RayTaskError as e:  # the job's own exception, not Ray's wrapper
            cause = getattr(e, "cause", None)
            raise (cause if isinstance(cause, BaseException) else e) from e
        except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError) as e:
            raise CommandFailed(
                f"a Ray worker died ({type(e).__name__}); what finished is kept"
            ) from e

    def end(refs) -> None:
        for ref in refs:
            ray.cancel(ref, force=True)

    return _drive(jobs, executor.sized(ray.cluster_resources()), submit, wait_any, end, on_done)


def _name(fn) -> str:
    """The name of the function a job runs (through :class:`ReturningFiles`)."""
    inner = getattr(fn, "fn", fn)
    return getattr(inner, "__name__", type(inner).__name__).lstrip("_")


def _call(fn, job, with_common: bool, common):
    return fn(job, common) if with_common else fn(job)


# --- files that come back to the driver ------------------------------------------------------


def map_with_files(
    executor: Executor,
    fn: Callable[[Any, Path, dict[str, Path]], Any],
    jobs: Iterable[Any],
    out: str | Path,
    inputs: Mapping[str, Path] | None = None,
    on_done: Callable[[int, Any], None] | None = None,
) -> list[Any]:
    """``executor.map`` of ``fn(job, folder, inputs)``: ``folder`` is a fresh empty folder on
    the machine that runs the job, and what the job writes there lands under ``out`` here as
    the job finishes (before its ``on_done``); ``inputs`` maps each name of ``inputs`` given
    here to a readable copy of that file or folder there. Returns the results in job order."""
    out = Path(out)
    on_done = on_done or (lambda index, result: None)

    def land(index: int, returned: tuple[Any, dict[str, bytes]]) -> None:
        result, files = returned
        land_files(files, out)
        on_done(index, result)

    carried = executor.carry(inputs or {})
    returned = executor.map(ReturningFiles(fn, str(out)), jobs, on_done=land, common=carried)
    return [result for result, files in returned]


@dataclass(frozen=True)
class ReturningFiles:
    """``fn(job, folder, inputs)`` in a temporary folder of its own, returning
    ``(result, {relative path: bytes})`` of every file written there; the folder is removed.
    A text file that names a carried input by its copy's path names it by the driver's path
    instead (a run's config.yaml names its dataset), and one that names a place in the
    temporary folder names it under ``out`` (where the file lands: a summary names its run
    folder), so the files are those a local run writes."""

    fn: Callable[[Any, Path, dict[str, Path]], Any]
    out: str | None = None

    def __call__(self, job: Any, carried: Mapping[str, Carried]) -> tuple:
        with tempfile.TemporaryDirectory(prefix="flymimic-job-") as tmp:
            folder, copies = Path(tmp) / "out", Path(tmp) / "inputs"
            folder.mkdir()
            inputs, renames = _unpack_inputs(carried, copies)
            if self.out is not None:
                renames[str(folder)] = self.out
            result = self.fn(job, folder, inputs)
            return result, _renamed(read_files(folder), renames)


def _unpack_inputs(
    carried: Mapping[str, Carried], folder: Path
) -> tuple[dict[str, Path], dict[str, str]]:
    """(name -> a readable path, copy's path -> driver's path): paths stay as they are;
    (driver's path, contents) become a file (or folder) named after its key under ``folder``."""
    inputs, renames = {}, {}
    for name, value in carried.items():
        if isinstance(value, tuple):
            given, data = value
            path = folder / name
            if isinstance(data, dict):
                land_files(data, path)
            else:
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_bytes(data)
            renames[str(path)] = given
            value = path
        inputs[name] = Path(value)
    return inputs, renames


def _renamed(files: dict[str, bytes], renames: Mapping[str, str]) -> dict[str, bytes]:
    """``files`` with each copy's path replaced by the driver's in the files that are text."""
    if not renames:
        return files
    for relative, data in files.items():
        try:
            text = data.decode()
        except UnicodeDecodeError:
            continue  # weights, images: binary
        for copy, given in renames.items():
            text = text.replace(copy, given)
        files[relative] = text.encode()
    return files


def read_files(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder``: its path relative to ``folder`` (with /) -> its bytes."""
    return {
        path.relative_to(folder).as_posix(): path.read_bytes()
        for path in sorted(folder.rglob("*"))
        if path.is_file()
    }


def land_files(files: Mapping[str, bytes], out: Path) -> None:
    """Write each file under ``out`` at its relative path, replacing one already there (each
    through a temporary sibling, so a reader never sees half a file)."""
    for relative, data in files.items():
        if ".." in Path(relative).parts or Path(relative).is_absolute():
            raise ValueError(f"a job returned a file outside its folder: {relative!r}")
        target = out / relative
        target.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(target, lambda tmp, data=data: tmp.write_bytes(data))
