"""Backends: where :func:`parallel_map` runs independent calls, a registry of them.

A backend is a :class:`Backend` subclass registered by name (:func:`register_backend`; the
registry checks the class and refuses a name another class holds unless ``replace=True``):

- ``"local"``: ``workers`` processes (``concurrent.futures.ProcessPoolExecutor``, spawned, BLAS
  limited to one thread each); ``workers=1``: a loop in this process;
- ``"inprocess"``: a loop in this process (one worker; what ``"local"`` does with one);
- ``"dask"``: the same function sent to a Dask cluster (``distributed.Client(scheduler)``,
  ``client.map`` then ``client.gather``; without a scheduler address a ``LocalCluster`` of
  ``workers`` processes is started for the call; reaching a scheduler, TCP connect and Dask
  handshake together, is bounded by :data:`CONNECT_SECONDS`). ``distributed`` is optional
  (``pip install "prru_pin[cluster]"``) and imported only by this backend; the cluster's workers
  need prru_pin (the client's version).

Results come back in the order of the arguments, whatever finished first. Spawned processes
import the caller's main module: a script that runs with ``workers > 1`` needs the
``if __name__ == "__main__":`` guard (the ``prru-pin`` command has it). Errors cross process
boundaries as text (the package's exceptions do not unpickle); the caller gets a
:class:`prru_pin.PrruError` with that text.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import functools
import multiprocessing
import os
import signal
import sys
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence
from typing import Any, ClassVar, TypeVar, overload

from .._registry import Registry
from ..exceptions import InvalidValueError, PrruError

#: Bound on reaching a Dask scheduler [s]: the TCP connect, the handshake and the client's
#: registration together; an unreachable address, or one that accepts and never answers as a Dask
#: scheduler (an HTTP server, a silent port), fails this fast.
CONNECT_SECONDS = 3.0
#: :data:`CONNECT_SECONDS` as the messages and the command's help write it.
CONNECT_TIMEOUT = f"{CONNECT_SECONDS:g}s"
#: The shipped backends (:func:`backends` lists the registered ones).
BACKENDS = ("local", "dask", "inprocess")
CLUSTER_EXTRA = 'pip install "prru_pin[cluster]"'
#: BLAS / OpenMP thread variables set to 1 for local worker processes (Dask's nanny does the same).
_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")

#: ``(True, result)`` of a call, or ``(False, message)`` of a package error it raised.
Outcome = tuple[bool, Any]
#: A new progress bar (``update()``, closed on exit), for a backend to open when it starts.
NewBar = Callable[[], contextlib.AbstractContextManager[Any]]


class Backend(ABC):
    """A way to run independent calls: a subclass per way, registered by ``name``.

    A backend gets module-level functions (workers import them by name) and picklable argument
    tuples; it returns one :data:`Outcome` per call, in the order given, each from
    :func:`outcome` (which turns a package error into its text).
    """

    #: Registry name (``backend=NAME``).
    name: ClassVar[str]
    #: Whether it reaches a scheduler by address (``scheduler=``); the others refuse one.
    takes_scheduler: ClassVar[bool] = False

    def check(self, workers: int, scheduler: str | None) -> None:
        """Raise for options this backend does not take (default: a scheduler, unless
        :attr:`takes_scheduler`).

        Raises:
            InvalidValueError: the option, with what the backend takes.
        """
        if scheduler is not None and not self.takes_scheduler:
            raise InvalidValueError("scheduler", scheduler, f"None with the {self.name} backend")

    @abstractmethod
    def map(
        self,
        function: Callable[..., Any],
        arguments: Sequence[tuple],
        workers: int,
        scheduler: str | None,
        new_bar: NewBar,
    ) -> list[Outcome]:
        """One :func:`outcome` per argument tuple, in order (``len(arguments) >= 1``).

        Args:
            function: a module-level function.
            arguments: its argument tuples.
            workers: processes (what the backend makes of it: see the module doc).
            scheduler: a scheduler's address (backends that take one).
            new_bar: opens the progress bar; ``update()`` it once per finished call.
        """


_REGISTRY: Registry[type[Backend]] = Registry("backend", "name", Backend)
_B = TypeVar("_B", bound=type[Backend])


@overload
def register_backend(cls: _B, *, replace: bool = False) -> _B: ...
@overload
def register_backend(cls: None = None, *, replace: bool = False) -> Callable[[_B], _B]: ...
def register_backend(cls=None, *, replace=False):
    """Class decorator (``@register_backend`` or ``@register_backend(replace=True)``): make a
    backend available to :func:`parallel_map` by its ``name``.

    Raises:
        RegistrationError: not a :class:`Backend`, ``map`` not defined, an empty ``name``, or a
            name another class holds (without ``replace=True``; the message names that class).
    """
    return _REGISTRY.decorator(cls, replace)


def backends() -> tuple[str, ...]:
    """Names of the registered backends."""
    return tuple(_REGISTRY)


def outcome(function: Callable[..., Any], args: tuple) -> Outcome:
    """``(True, function(*args))``, or ``(False, message)`` for a package error: the package's
    exceptions do not survive pickling, their text does."""
    try:
        return True, function(*args)
    except PrruError as exc:
        return False, " ".join(str(exc).split())


class _NoProgress:
    def update(self, n: int = 1) -> None:
        """Nothing to show."""

    def close(self) -> None:
        """Nothing to close."""


@contextlib.contextmanager
def _progress(enabled: bool, total: int, desc: str) -> Iterator[Any]:
    """A tqdm bar on stderr (the ``[demo]`` extra), or nothing when disabled or not installed;
    closed afterwards."""
    bar: Any = _NoProgress()
    if enabled:
        with contextlib.suppress(ImportError):
            from tqdm import tqdm  # type: ignore[import-untyped]  # the [demo] extra, on demand

            bar = tqdm(total=total, desc=desc, file=sys.stderr, leave=False)
    try:
        yield bar
    finally:
        bar.close()


@contextlib.contextmanager
def _single_threaded_children() -> Iterator[None]:
    """BLAS limited to one thread in the processes spawned meanwhile (``workers`` processes on
    ``workers`` cores, not ``workers**2`` threads); variables the user set are kept."""
    saved = {k: os.environ.get(k) for k in _THREAD_VARIABLES}
    try:
        for k, v in saved.items():
            if v is None:
                os.environ[k] = "1"
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)


def _ignore_interrupts() -> None:
    """In a local worker: Ctrl-C is the parent's to handle (it cancels the pending calls, waits
    for the running ones and reports one line); the workers print no traceback of their own."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _in_process(function, arguments: Sequence[tuple], bar) -> list[Outcome]:
    results = []
    for args in arguments:
        results.append(outcome(function, args))
        bar.update()
    return results


@register_backend
class InProcessBackend(Backend):
    """A loop in this process (``workers`` 1)."""

    name: ClassVar[str] = "inprocess"

    def check(self, workers: int, scheduler: str | None) -> None:
        super().check(workers, scheduler)
        if workers != 1:
            raise InvalidValueError("workers", workers, "1 with the inprocess backend")

    def map(self, function, arguments, workers, scheduler, new_bar) -> list[Outcome]:
        with new_bar() as bar:
            return _in_process(function, arguments, bar)


@register_backend
class LocalBackend(Backend):
    """``workers`` spawned processes, BLAS on one thread each; one worker: this process."""

    name: ClassVar[str] = "local"

    def map(self, function, arguments, workers, scheduler, new_bar) -> list[Outcome]:
        with new_bar() as bar:
            if workers == 1 or len(arguments) == 1:
                return _in_process(function, arguments, bar)
            return _pool(function, arguments, workers, bar)


def _pool(function, arguments: Sequence[tuple], workers: int, bar) -> list[Outcome]:
    context = multiprocessing.get_context("spawn")  # no fork of a threaded process
    pool = concurrent.futures.ProcessPoolExecutor(
        max_workers=min(workers, len(arguments)),
        mp_context=context,
        initializer=_ignore_interrupts,
    )
    try:
        with _single_threaded_children():
            futures = [pool.submit(outcome, function, args) for args in arguments]
        for _ in concurrent.futures.as_completed(futures):
            bar.update()
        return [f.result() for f in futures]
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _distributed():
    try:
        import distributed
    except ImportError:
        raise InvalidValueError(
            "backend", "dask", f"the optional Dask scheduler client installed: {CLUSTER_EXTRA}"
        ) from None
    return distributed


@contextlib.contextmanager
def dask_client(scheduler: str | None, workers: int = 1) -> Iterator[Any]:
    """A ``distributed.Client`` of a running scheduler, or of a ``LocalCluster`` for the call.

    Args:
        scheduler: the scheduler's address (``tcp://HOST:PORT``); None starts a local cluster of
            ``workers`` processes (one thread each) and closes it afterwards.
        workers: processes of the local cluster.

    Yields:
        The client (closed afterwards).

    Raises:
        InvalidValueError: ``distributed`` is not installed (names :data:`CLUSTER_EXTRA`), the
            address is not one, or no Dask scheduler there connects and answers within
            :data:`CONNECT_SECONDS` (the client is closed then: nothing prints later).
    """
    distributed = _distributed()
    if scheduler is None:
        cluster = distributed.LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0"
        )
        with cluster, distributed.Client(cluster, set_as_default=False) as client:
            yield client
        return
    try:
        client = _bounded_client(distributed)(
            scheduler, timeout=CONNECT_SECONDS, set_as_default=False
        )
    except Exception as exc:  # refused, timed out, a bad address, or no Dask scheduler there
        raise InvalidValueError(
            "scheduler",
            scheduler,
            f"the address of a running Dask scheduler (tcp://HOST:PORT) that connects and "
            f"answers within {CONNECT_TIMEOUT} ({_why_not_connected(exc)})",
        ) from None
    with client:
        yield client


def _why_not_connected(exc: Exception) -> str:
    if isinstance(exc, TimeoutError | asyncio.TimeoutError):  # distinct types before 3.11
        return "none answered: the connection was refused, or what listens does not speak Dask"
    return " ".join(f"{type(exc).__name__}: {exc}".split())


@functools.cache
def _bounded_client(distributed) -> type:
    """A ``distributed.Client`` whose start (TCP connect, handshake, registration) ends within
    :data:`CONNECT_SECONDS` and which is closed (its event loop thread stopped) when the start
    fails, so that nothing is left to fail again at interpreter exit.

    The client's own ``timeout`` bounds the TCP connect only: a port that accepts and never
    answers would leave its handshake waiting for ever."""

    class _BoundedClient(distributed.Client):
        def start(self, **kwargs):
            try:
                # start() hands its keywords to distributed.utils.sync, whose callback_timeout
                # bounds the whole start coroutine (cancelled there) and the wait for it here
                super().start(callback_timeout=CONNECT_SECONDS, **kwargs)
            except BaseException:  # Ctrl-C too: no loop thread or half-open client left behind
                with contextlib.suppress(Exception):
                    self.close(timeout=CONNECT_SECONDS)
                raise

    return _BoundedClient


@register_backend
class DaskBackend(Backend):
    """A Dask cluster: a running scheduler's, or a ``LocalCluster`` of ``workers`` processes for
    the call (:func:`dask_client`)."""

    name: ClassVar[str] = "dask"
    takes_scheduler: ClassVar[bool] = True

    def map(self, function, arguments, workers, scheduler, new_bar) -> list[Outcome]:
        distributed = _distributed()
        # the bar after the connection: a scheduler that is not reached prints its one line only
        with dask_client(scheduler, workers) as client, new_bar() as bar:
            futures = client.map(outcome, [function] * len(arguments), list(arguments), pure=False)
            try:
                for _ in distributed.as_completed(futures, loop=client.loop):
                    bar.update()
                return client.gather(futures)
            except ImportError as exc:  # a worker without prru_pin (or one of its modules)
                raise InvalidValueError(
                    "scheduler",
                    scheduler or "a local cluster",
                    f"a cluster whose workers import prru_pin, the client's version "
                    f"({type(exc).__name__}: {exc})",
                ) from None


def parallel_map(
    function: Callable[..., Any],
    arguments: Sequence[tuple],
    *,
    backend: str = "local",
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = False,
    desc: str = "trials",
) -> list:
    """``[function(*args) for args in arguments]`` on a backend, in the order given.

    Args:
        function: a module-level function (workers import it by name).
        arguments: one argument tuple per call (picklable).
        backend: a name of :func:`backends`: ``"local"`` (processes), ``"inprocess"`` or
            ``"dask"`` (a Dask cluster); see the module doc.
        workers: local processes (1: this process), or the processes of the local Dask cluster
            started when ``scheduler`` is None.
        scheduler: a Dask scheduler's address (``"dask"`` only).
        progress: a progress bar on stderr.
        desc: the bar's label.

    Returns:
        The results, in the order of ``arguments``.

    Raises:
        InvalidValueError: an unknown backend, ``workers`` < 1, a scheduler with a backend that
            takes none, a missing ``distributed`` or an unreachable scheduler.
        PrruError: a call raised a package error (its message; the first in order).
    """
    if backend not in _REGISTRY:
        raise InvalidValueError("backend", backend, " or ".join(backends()))
    if int(workers) != workers or workers < 1:
        raise InvalidValueError("workers", workers, "an integer >= 1")
    runner = _REGISTRY[backend]()
    runner.check(int(workers), scheduler)
    if not arguments:
        return []
    new_bar = functools.partial(_progress, progress, len(arguments), desc)
    outcomes = runner.map(function, arguments, int(workers), scheduler, new_bar)
    for ok, value in outcomes:
        if not ok:
            raise PrruError(value)
    return [value for _, value in outcomes]


__all__ = [
    "BACKENDS",
    "CLUSTER_EXTRA",
    "CONNECT_SECONDS",
    "CONNECT_TIMEOUT",
    "Backend",
    "DaskBackend",
    "InProcessBackend",
    "LocalBackend",
    "NewBar",
    "Outcome",
    "backends",
    "dask_client",
    "outcome",
    "parallel_map",
    "register_backend",
]
