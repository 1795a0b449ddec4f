"""Where the sessions of a sweep run: in-process, a local process pool, or a Dask cluster.

Every backend is a :class:`concurrent.futures.Executor`, so the sweep has one code path: it
submits sessions, takes them back as they complete and writes them to the run folder. Dask
(``ics-study[cluster]``) is reached through ``client.get_executor()``; it re-runs elsewhere the
sessions of a worker that dies. The process pool cannot do that by itself, so a broken pool is
replaced and its sessions submitted again (:meth:`Backend.restart`).

Worker processes start with "spawn", which imports the main module again: code that starts a
process pool or a local Dask cluster must sit under ``if __name__ == "__main__":``.
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from importlib import metadata
from typing import Any

from study.errors import StudyError

#: ``--cluster local`` starts a Dask cluster on this machine instead of connecting to one.
LOCAL = "local"
#: The environment variable Dask itself reads for the scheduler's address.
SCHEDULER_ADDRESS_ENV = "DASK_SCHEDULER_ADDRESS"
#: How long to try to reach a Dask scheduler before giving up.
CONNECT_TIMEOUT_S = 15
#: How much longer than that to wait for the handshake of something that listens there.
HANDSHAKE_GRACE_S = 10


class InlineExecutor(cf.Executor):
    """Runs each call at once, in this process (one worker; the Rerun viewer needs it).

    An ``Exception`` lands in the future, as with a pool; ``KeyboardInterrupt`` and other
    ``BaseException`` s propagate, so Ctrl-C stops the sweep where it is.
    """

    def submit(self, fn: Callable, /, *args: Any, **kwargs: Any) -> cf.Future:
        """Call ``fn(*args, **kwargs)`` now, in this process; the future returned is done."""
        future: cf.Future = cf.Future()
        future.set_running_or_notify_cancel()
        try:
            future.set_result(fn(*args, **kwargs))
        except Exception as exc:  # noqa: BLE001 - handed to the caller through the future
            future.set_exception(exc)
        return future


@dataclass(frozen=True, slots=True)
class BackendSpec:
    """What the user asked for: ``workers`` and ``cluster`` (an address, ``"local"`` or None)."""

    workers: int | None = None
    cluster: str | None = None
    from_environment: bool = field(default=False, compare=False)
    """The cluster's address came from ``DASK_SCHEDULER_ADDRESS``, not ``--cluster``."""

    @property
    def cluster_option(self) -> str:
        """Where the cluster was asked for, as messages name it."""
        if self.from_environment:
            return f"{SCHEDULER_ADDRESS_ENV}={self.cluster}"
        return f"--cluster {self.cluster}"

    @classmethod
    def resolve(cls, workers: int | None = None, cluster: str | None = None,
                environ: Mapping[str, str] = os.environ) -> BackendSpec:
        """The spec from the options, with ``DASK_SCHEDULER_ADDRESS`` standing in for
        ``--cluster`` when neither ``--cluster`` nor ``--workers`` is given (``--workers``
        alone asks for local processes)."""
        from_environment = False
        if cluster is None and workers is None and environ.get(SCHEDULER_ADDRESS_ENV):
            cluster, from_environment = environ[SCHEDULER_ADDRESS_ENV], True
        if workers is not None and workers < 1:
            raise StudyError(f"--workers: expected an integer >= 1, found {workers}")
        if cluster is not None and cluster != LOCAL and workers is not None:
            raise StudyError(f"--workers: an existing Dask cluster ({cluster}) has its own "
                             f"workers; drop --workers, or use --cluster local")
        return cls(workers=workers, cluster=cluster, from_environment=from_environment)

    @property
    def in_process(self) -> bool:
        """Whether the sessions run in this process (no pool, no cluster)."""
        return self.cluster is None and (self.workers or 1) == 1


@dataclass
class Backend:
    """An open backend: its executor and what the sweep needs to know about it."""

    name: str
    executor: cf.Executor
    slots: Callable[[], int]
    """How many sessions can run at once right now (a Dask cluster may grow or shrink)."""
    ships_files: bool = False
    """Whether workers may not see this machine's disk, so recordings come back as bytes."""
    restart: Callable[[], None] | None = None
    """Replaces a broken executor (the process pool after a worker died); None: no need."""
    restarts: int = 0
    """How often :attr:`restart` replaced the executor."""
    lost: Callable[[], str | None] = lambda: None
    """Why the backend can run nothing more (a Dask client that lost its scheduler), if so."""
    eager: bool = False
    """Whether a submission runs at once (in-process): the sweep then submits one session at
    a time, so that each is written as it finishes, not held while others run."""


class BackendLost(StudyError):
    """The backend went away mid-sweep (the Dask scheduler stopped or could not be reached):
    the sweep stops, its finished sessions kept, to be finished with a resume."""


@contextmanager
def open_backend(spec: BackendSpec) -> Iterator[Backend]:
    """Open the backend ``spec`` asks for; close it (and any cluster it started) on exit."""
    if spec.cluster is None:
        workers = spec.workers or 1
        if workers == 1:
            yield Backend("in-process", InlineExecutor(), slots=lambda: 1, eager=True)
            return
        with _process_pool(workers) as backend:
            yield backend
        return
    with _dask(spec) as backend:
        yield backend


@contextmanager
def _process_pool(workers: int) -> Iterator[Backend]:
    _check_spawn_guard("a process pool")
    # "spawn": workers start clean (no forked numba or thread state) on every platform.
    context = multiprocessing.get_context("spawn")

    def pool() -> cf.ProcessPoolExecutor:
        return cf.ProcessPoolExecutor(max_workers=workers, mp_context=context,
                                      initializer=_start_worker, initargs=(os.getpid(),))

    backend = Backend(f"process pool ({workers} workers)", pool(), slots=lambda: workers)

    def restart() -> None:
        # The broken pool's workers still alive are ended first: one blocked writing a result
        # that nobody reads any more (a whole session's tables fill the pipe) held the pool's
        # manager thread, which Python joins at exit - the process hung there.
        _stop_workers(backend.executor)
        backend.executor.shutdown(wait=False, cancel_futures=True)
        backend.executor = pool()
        backend.restarts += 1

    backend.restart = restart
    try:
        yield backend
    except BaseException:
        # Stopped (Ctrl-C, SIGTERM, an error): the sessions under way are cut, as in-process,
        # and none a worker holds queued starts - shutdown alone waits for all of them.
        _stop_workers(backend.executor)
        raise
    finally:
        if getattr(backend.executor, "_broken", False):  # (as in restart: nothing to wait for)
            _stop_workers(backend.executor)
        backend.executor.shutdown(wait=True, cancel_futures=True)


def _stop_workers(executor: cf.ProcessPoolExecutor) -> None:
    """End a process pool's workers now (their sessions' journals keep what was flushed)."""
    terminate = getattr(executor, "terminate_workers", None)  # (Python 3.14)
    if terminate is not None:
        terminate()
        return
    for process in list((getattr(executor, "_processes", None) or {}).values()):
        if process.is_alive():
            process.terminate()


def _start_worker(parent: int) -> None:
    """A pool worker's start: Ctrl-C is the sweep's to act on, not the worker's.

    A terminal's Ctrl-C reaches every process of the group: a worker whose session it cut
    would take the next session queued for it and run that to its end. The sweep ends its
    workers itself instead (:func:`_stop_workers`).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _exit_with_parent(parent)


def _exit_with_parent(parent: int, every_s: float = 1.0) -> None:
    """In a pool worker: end the process once the sweep that started it is gone.

    A sweep killed outright (SIGKILL, the OOM killer) cannot stop its workers, and a worker
    whose result nobody reads blocks for ever on writing it. A daemon thread looks every
    ``every_s`` whether the worker's parent is still the sweep (an orphan is handed to another;
    on Windows, where a process keeps its parent's id, the watch never fires).
    """
    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(every_s)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


@contextmanager
def _dask(spec: BackendSpec) -> Iterator[Backend]:
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise StudyError(f"{spec.cluster_option}: Dask is not installed here; install the "
                         f"cluster extra: pip install 'ics-study[cluster]'") from None
    cluster = None
    # The sweep says itself what went wrong (a lost scheduler, a session's error): Dask's own
    # client-side notes below ERROR - some with tracebacks, from its event loop's thread, e.g.
    # "Batched Comm Closed" as the scheduler goes - would come before that one line. (A local
    # cluster's silence_logs does the same for its process.) Put back after a sweep that ends
    # normally; one that stops early is quieted further (_quiet_dask) until the process ends.
    levels = _dask_log_levels(logging.ERROR)
    ended = False
    try:
        if spec.cluster == LOCAL:
            _check_spawn_guard("a local Dask cluster")
            workers = spec.workers or os.cpu_count() or 1
            try:
                # One thread per worker: a session is pure-Python work that holds the GIL. No
                # dashboard; the scheduler's HTTP server (health checks) on a free port.
                cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=logging.ERROR,
                                       scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
            except RuntimeError as exc:
                raise StudyError(
                    f"--cluster local: the local Dask cluster could not start its workers "
                    f"({exc}); from a script of your own, start the sweep under "
                    f"'if __name__ == \"__main__\":' (workers import the main module)") from None
            client = Client(cluster)
            name = f"local Dask cluster ({workers} workers)"
        else:
            client = _connect(Client, spec)
            name = f"Dask cluster at {spec.cluster}"
        # Ctrl-C cancels the client's pending calls on its way out, and Dask's event loop
        # thread logs the streams closed by that at once - before the sweep's own handler could
        # quiet it: a SIGINT handler quiets first, then raises as Python would (it also covers
        # the close).
        with interrupt_on(signal.SIGINT, before=_quiet_dask), client:
            _check_workers(client, spec.cluster_option)

            def lost() -> str | None:
                # (a client whose scheduler went away tries to reconnect - "connecting" - and
                # cancels every future it held at once; closed after its timeout)
                if client.status == "running":
                    return None
                return (f"{spec.cluster_option}: lost the Dask scheduler (the client is "
                        f"{client.status}): it stopped, or the network to it failed")

            slots = _DaskSlots(client, lost)
            try:
                yield Backend(name, client.get_executor(pure=False), slots=slots,
                              ships_files=spec.cluster != LOCAL, lost=lost)
            except BaseException:
                _quiet_dask()
                raise
        ended = True
    finally:
        if cluster is not None:
            cluster.close()
        if ended:  # (after the local cluster's close, which it would log)
            for logger_name, level in levels.items():
                logging.getLogger(logger_name).setLevel(level)


def _dask_log_levels(level: int) -> dict[str, int]:
    """Set the level of Dask's loggers (and of tornado's and asyncio's, which its event loop
    logs through) to at least ``level``; return the levels they had."""
    # Every logger of theirs, not only the top ones: Dask's logging config gives some children
    # levels of their own (tornado.application: error), which a parent's level does not reach.
    families = ("distributed", "tornado", "asyncio")
    names = [name for name in list(logging.root.manager.loggerDict)
             if name.split(".")[0] in families]
    previous = {}
    for name in {*families, *names}:
        logger = logging.getLogger(name)
        previous[name] = logger.level
        logger.setLevel(max(logger.level, level))
    return previous


def _quiet_dask() -> None:
    """The sweep stops early (Ctrl-C, a failure) and says so itself: closing the client with
    results still on the way makes Dask's event loop log closed-stream tracebacks (through
    tornado's logger, from its own thread), which would bury that message."""
    _dask_log_levels(logging.CRITICAL)
    # A Future of the closed client may be collected at exit and fail in its __del__
    # ('Future' object has no attribute '_client'): printed by Python itself as an ignored
    # exception with its traceback (seen once under load), under the sweep's message. Only
    # that is dropped; the hook stays for the process (the exit is where it is needed).
    if not getattr(sys.unraisablehook, "quiets_dask", False):
        previous = sys.unraisablehook

        def hook(unraisable) -> None:
            source = getattr(unraisable.object, "__module__", None) or ""
            from_dask = source == "distributed" or source.startswith("distributed.")
            if not (from_dask and getattr(unraisable.object, "__name__", "") == "__del__"
                    and unraisable.exc_type is AttributeError):
                previous(unraisable)

        hook.quiets_dask = True
        sys.unraisablehook = hook


@contextmanager
def interrupt_on(signum: int, before: Callable[[], None] | None = None) -> Iterator[None]:
    """While inside, signal ``signum`` raises KeyboardInterrupt (after calling ``before``).

    Only a signal's default handler is replaced (Python's for SIGINT, the system's for the
    others: one the caller set, or a signal ignored, stays as it is), and only from the main
    thread; the default is put back after.
    """
    default = signal.default_int_handler if signum == signal.SIGINT else signal.SIG_DFL
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signum) is not default):
        yield
        return

    raised, active = [], [True]

    def interrupted(signum, frame):
        if before is not None:
            before()
        raised.append(signum)
        raise KeyboardInterrupt

    previous_hook = sys.unraisablehook

    def unraisable(report) -> None:
        # A finalizer swallowed the interrupt (Python reports it as ignored and goes on): it
        # is kept to be raised again (raise_pending_interrupt), not printed as a traceback
        # that would bury the sweep's own message.
        if active[0] and raised and report.exc_type is KeyboardInterrupt:
            _pending.add(signum)
            return
        previous_hook(report)

    signal.signal(signum, interrupted)
    sys.unraisablehook = unraisable
    try:
        yield
        # (one swallowed on its way and not raised since; after a sweep that completed, too:
        # the stop was asked for)
        raise_pending_interrupt()
    finally:
        _pending.discard(signum)
        signal.signal(signum, default)
        active[0] = False
        if sys.unraisablehook is unraisable:
            sys.unraisablehook = previous_hook
        # (else a hook set inside - _quiet_dask's, meant for the process's exit - stays, and
        # this one, under it, passes every report on)


#: Signals whose KeyboardInterrupt a finalizer swallowed, not raised again yet (see below).
_pending: set[int] = set()


def raise_pending_interrupt() -> None:
    """Raise the KeyboardInterrupt of a signal (under :func:`interrupt_on`) that was lost.

    A signal handler runs between any two bytecodes of the main thread, also inside a
    finalizer (``__del__``, a Rerun recording stream collected after its session), where
    Python prints the exception as ignored and goes on: the stop was lost, and the sweep ran
    to its end. The sweep calls this between sessions, so that it stops there instead.
    """
    if _pending:
        _pending.clear()
        raise KeyboardInterrupt


class _DaskSlots:
    """The cluster's thread count, asked of the scheduler at most every few seconds."""

    def __init__(self, client, lost: Callable[[], str | None],
                 refresh_s: float = 5.0) -> None:
        self._client = client
        self._lost = lost
        self._refresh_s = refresh_s
        self._asked = -float("inf")
        self._slots = 1

    def __call__(self) -> int:
        now = time.monotonic()
        if now - self._asked >= self._refresh_s:
            self._asked = now
            try:
                threads = self._client.nthreads()
            except Exception:
                if (why := self._lost()) is not None:
                    raise BackendLost(why) from None
                raise
            self._slots = max(1, sum(threads.values()))
        return self._slots


def worker_identity() -> dict[str, str]:
    """What a Dask worker runs: Python and ics-study versions (run on each worker)."""
    import platform

    return {"python": platform.python_version(), "ics-study": _study_version()}


def _study_version() -> str:
    try:
        return metadata.version("ics-study")
    except metadata.PackageNotFoundError:
        return "unknown"


def _connect(client_class, spec: BackendSpec):
    """A client of the Dask scheduler at ``spec.cluster``, or one line saying why not.

    Dask's own timeout covers an address where nothing listens; something that listens but
    does not speak Dask's protocol (the dashboard's port, a web server) holds the handshake for
    ever, so the connection is waited for here, in a thread of its own. Whatever else the
    attempt raises (a worker's address, a TLS address without certificates) is said too.
    """
    outcome: dict[str, object] = {}

    def connect() -> None:
        try:
            outcome["client"] = client_class(spec.cluster, timeout=CONNECT_TIMEOUT_S)
        except Exception as exc:  # noqa: BLE001 - every failure is said in one line below
            outcome["error"] = exc

    attempt = threading.Thread(target=connect, name="dask-connect", daemon=True)
    attempt.start()
    attempt.join(CONNECT_TIMEOUT_S + HANDSHAKE_GRACE_S)
    where = f"{spec.cluster_option}: could not reach a Dask scheduler there"
    if "client" in outcome:
        return outcome["client"]
    if "error" in outcome:
        exc = outcome["error"]
        said = str(exc) or type(exc).__name__
        if not isinstance(exc, (OSError, TimeoutError, ValueError)):
            said = f"{type(exc).__name__}: {said}"
        raise StudyError(f"{where} ({said}); start one with 'dask scheduler', or check the "
                         f"address")
    # (the thread is left to the process's end: a daemon, it holds nothing the run needs)
    raise StudyError(f"{where}: something answers at that address but gave no Dask handshake "
                     f"in {CONNECT_TIMEOUT_S + HANDSHAKE_GRACE_S} s (a dashboard or web "
                     f"server? a scheduler listens on port 8786 unless told otherwise)")


def _check_workers(client, asked: str) -> None:
    """Fail early, and clearly, where the workers cannot run this version of ``study``
    (``asked``: where the cluster was asked for, as :attr:`BackendSpec.cluster_option`)."""
    try:
        identities = client.run(worker_identity)
    except Exception as exc:  # noqa: BLE001 - what a worker raised, as Dask hands it on
        # A worker that cannot unpickle worker_identity (no study to import) fails the run,
        # and the scheduler passes its error on as a plain Exception with the error's repr
        # (an ImportError only where the client spoke to the worker itself).
        text = str(exc)
        if isinstance(exc, ImportError) or text.startswith(("ImportError(",
                                                            "ModuleNotFoundError(")):
            raise StudyError(f"{asked}: the Dask workers cannot import the study "
                             f"package ({text}); install ics-study where the workers run (see "
                             f"'Running on a cluster' in the README)") from None
        raise StudyError(f"{asked}: the Dask workers could not say what they run "
                         f"({type(exc).__name__}: {text})") from None
    if not identities:  # (the sessions would wait for one, without a word)
        print(f"{asked}: the scheduler has no workers yet; the sessions wait until one "
              f"joins (start workers with: dask worker {client.scheduler.address})",
              file=sys.stderr)
    mine = _study_version()
    for worker, identity in identities.items():
        if identity["ics-study"] != mine:
            raise StudyError(f"{asked}: worker {worker} runs ics-study "
                             f"{identity['ics-study']}, this machine {mine}; install the same "
                             f"version on both, so that results do not depend on the worker")


def _check_spawn_guard(what: str) -> None:
    """Stop a worker that re-ran an unguarded main module from starting workers of its own."""
    main = sys.modules.get("__main__")
    if getattr(main, "__name__", "") == "__mp_main__":
        raise StudyError(f"{what} was started while a worker process imported the main "
                         f"module: start sweeps under 'if __name__ == \"__main__\":'")
