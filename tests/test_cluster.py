"""Sweeps on a real Dask cluster: same tables as the process pool, worker deaths, failures, resume.

The cluster is started the way the README tells people to, with the ``dask scheduler`` and
``dask worker`` commands (two single-thread workers, no dashboards), and stopped after the
module. Every sweep is compared with a run in this process, byte for byte.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from distributed import Client

from study.backends import BackendSpec
from study.cli import main
from study.errors import StudyError
from study.protocol import Condition, Protocol, WorldConfig, dump_protocol
from study.recording.files import read_rrd
from study.sweep import SweepFailed, run_protocol, sweep_status
from study.teaching import TeachingConfig, Timing

DASK = Path(sys.executable).with_name("dask")
TABLES = ("problems", "events", "load")


@contextlib.contextmanager
def started_cluster(folder: Path, workers: int = 2, env: dict | None = None):
    """A scheduler and ``workers`` single-thread workers (run with ``env``), started by hand
    as the README says; yields the scheduler's address, and stops them after."""
    with scheduler_alone(folder) as (address, scheduler_file, _), \
            started_workers(scheduler_file, workers, env):
        with Client(address, timeout=30) as client:
            client.wait_for_workers(workers, timeout=60)
        yield address


@contextlib.contextmanager
def scheduler_alone(folder: Path):
    """A scheduler with no workers, stopped after; yields its address, scheduler file and
    process."""
    scheduler_file = folder / "scheduler.json"
    # no dashboard; its HTTP server (health checks) on a free port, not on 8787
    with _running([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                   "--dashboard-address", "127.0.0.1:0", "--scheduler-file", scheduler_file],
                  folder / "scheduler.log") as scheduler:
        yield (_address_from(scheduler_file, scheduler, deadline=time.monotonic() + 60),
               scheduler_file, scheduler)


@contextlib.contextmanager
def started_workers(scheduler_file: Path, workers: int, env: dict | None = None):
    """``workers`` single-thread workers of the scheduler in ``scheduler_file``, stopped
    after."""
    with _running([DASK, "worker", "--scheduler-file", scheduler_file, "--nworkers",
                   str(workers), "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1"],
                  scheduler_file.with_name(f"workers-{time.monotonic_ns()}.log"), env) as run:
        yield run


@contextlib.contextmanager
def _running(command: list, log: Path, env: dict | None = None):
    with open(log, "wb") as output:
        process = subprocess.Popen(command, stdout=output, stderr=subprocess.STDOUT, env=env)
        try:
            yield process
        finally:
            process.terminate()
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A scheduler and two workers started by hand; yields the scheduler's address."""
    with started_cluster(tmp_path_factory.mktemp("dask")) as address:
        yield address


def _address_from(scheduler_file: Path, scheduler: subprocess.Popen, *, deadline: float) -> str:
    """The address in the scheduler's file, once the file is whole.

    The scheduler opens the file and then writes its JSON (not atomically): a read between the
    two finds an empty or partial file, so it is read again until it parses.
    """
    while time.monotonic() < deadline and scheduler.poll() is None:
        try:
            return json.loads(scheduler_file.read_text())["address"]
        except (FileNotFoundError, json.JSONDecodeError, KeyError):
            time.sleep(0.1)
    raise RuntimeError(f"the Dask scheduler wrote no address to {scheduler_file} "
                       f"(exit code {scheduler.poll()}; see scheduler.log beside it)")


def small_protocol(**changes) -> Protocol:
    """Two conditions (one taught), 3 experiments; experiment 0 recorded in full."""
    base = Protocol(name="small", seed=11, experiments=3, problems=80, conditions=(
        Condition(name="alone"),
        Condition(name="anytime", teaching=TeachingConfig(timing=Timing.ANYTIME, budget=10))))
    return dataclasses.replace(base, **changes)


def assert_same_tables(folder: Path, reference: Path) -> None:
    for table in TABLES:
        assert (folder / f"{table}.parquet").read_bytes() == (
            reference / f"{table}.parquet").read_bytes(), table


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The small protocol run in this process."""
    return run_protocol(small_protocol(), out=tmp_path_factory.mktemp("ref"),
                        progress=False).folder


def test_a_dask_cluster_gives_the_tables_of_the_process_pool(cluster, reference, tmp_path):
    on_dask = run_protocol(small_protocol(), run_dir=tmp_path / "dask", cluster=cluster,
                           progress=False)
    pool = run_protocol(small_protocol(), run_dir=tmp_path / "pool", workers=2, progress=False)
    assert_same_tables(on_dask.folder, reference)
    assert_same_tables(pool.folder, reference)
    record = json.loads((on_dask.folder / "run.json").read_text())
    assert record["backend"] == f"Dask cluster at {cluster}" and record["workers"] == 2
    assert record["status"] == "complete" and record["sessions_done"] == 6
    # the workers' Rerun recordings came back over the wire: the same events as in-process
    for session in ("alone__000", "anytime__000"):
        shipped = read_rrd(on_dask.folder / "sessions" / f"{session}.rrd")
        local = read_rrd(reference / "sessions" / f"{session}.rrd")
        assert shipped.complete and shipped.events == local.events


def test_a_worker_killed_mid_sweep_still_gives_the_whole_result(cluster, tmp_path):
    protocol = small_protocol(experiments=6, problems=6000)
    expected = run_protocol(protocol, out=tmp_path / "ref", progress=False).folder
    folder = tmp_path / "killed"
    with Client(cluster) as client:
        address, victim = sorted(client.run(os.getpid).items())[0]
        killed_when: list[int] = []

        def kill_after_the_first_session() -> None:
            # (once a session has landed, and while the scheduler says the victim is running
            # sessions of the sweep: a kill of an idle worker would show nothing)
            sessions = folder / "sessions"
            deadline = time.monotonic() + 120  # (no kill then: the test fails, not hangs)
            while not killed_when and time.monotonic() < deadline:
                landed = len(list(sessions.glob("*__0??.parquet"))) if sessions.is_dir() else 0
                if landed >= 1 and client.processing([address]).get(address):
                    os.kill(victim, signal.SIGKILL)
                    killed_when.append(landed)
                time.sleep(0.005)

        killer = threading.Thread(target=kill_after_the_first_session, daemon=True)
        killer.start()
        result = run_protocol(protocol, run_dir=folder, cluster=cluster, progress=False)
        killer.join(timeout=5)
        # the kill came while the victim had sessions in hand ...
        assert killed_when and killed_when[0] < 12
        # ... and the nanny replaced the worker
        client.wait_for_workers(2, timeout=60)
        assert victim not in client.run(os.getpid).values()
    assert_same_tables(result.folder, expected)


def test_a_raising_session_on_dask_is_reported_and_the_others_land(cluster, tmp_path, woods2):
    doomed = tmp_path / "doomed.txt"
    doomed.write_text("\n".join(woods2.rows))
    protocol = small_protocol(conditions=(
        Condition(name="alone"), Condition(name="lost", world=WorldConfig(map=str(doomed)))))
    doomed.unlink()  # gone before the workers read it
    folder = tmp_path / "run"
    with pytest.raises(SweepFailed) as info:
        run_protocol(protocol, run_dir=folder, cluster=cluster, progress=False)
    assert [f.session for f in info.value.failures] == ["lost__000", "lost__001", "lost__002"]
    assert "lost__001 (condition 'lost', experiment 1, seed 11): MapError: " in str(info.value)
    status = sweep_status(folder)
    assert status.status == "failed" and status.done == 3
    assert status.by_condition == {"alone": (3, 3), "lost": (0, 3)}
    assert "failed     lost__002 (seed 11): MapError: " in status.report()


def sweep_to_stop(tmp_path: Path) -> tuple[Path, Path, list[str]]:
    """A sweep of 12 sessions of ~1 s to stop midway: the folder of its whole run in this
    process, the folder to run it into, and the `study run` command that does."""
    protocol_file = tmp_path / "small.toml"
    protocol = small_protocol(experiments=6, problems=8000)
    protocol_file.write_text(dump_protocol(protocol))
    expected = run_protocol(protocol, out=tmp_path / "ref", progress=False).folder
    folder = tmp_path / "run"
    return expected, folder, [sys.executable, "-m", "study", "run", str(protocol_file),
                              "--run-dir", str(folder), "--no-analyze", "--quiet"]


def wait_for_sessions(folder: Path, count: int, sweep: subprocess.Popen) -> None:
    """Until ``count`` sessions of the sweep have landed in ``folder`` (two minutes at most);
    the sweep must still be running then."""
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and sweep.poll() is None:
        if len(list((folder / "sessions").glob("*__0??.parquet"))) >= count:
            break
        time.sleep(0.01)
    assert sweep.poll() is None, "the sweep finished before it could be stopped"


def test_an_interrupted_sweep_resumes_to_the_uninterrupted_result(cluster, reference, tmp_path):
    # The client runs as the `study` command, finding the cluster through the environment; it
    # is stopped with Ctrl-C (SIGINT) once two sessions have landed, then run again.
    expected, folder, command = sweep_to_stop(tmp_path)
    env = {**os.environ, "DASK_SCHEDULER_ADDRESS": cluster}
    # (SIGINT as at a terminal, also in a test run started in the background: tests/conftest.py)
    first = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    wait_for_sessions(folder, 2, first)
    first.send_signal(signal.SIGINT)
    stdout, stderr = first.communicate(timeout=60)
    assert first.returncode == 130, (stdout, stderr)
    assert f"--run-dir {folder}" in stderr and "Traceback" not in stderr
    status = sweep_status(folder)
    assert status.status == "interrupted" and 2 <= status.done < 12
    assert f"Dask cluster at {cluster}" == status.backend

    second = subprocess.run(command, env=env, capture_output=True, text=True, timeout=300)
    assert second.returncode == 0, second.stderr
    assert f"({status.done} finished earlier)" in second.stdout
    assert_same_tables(folder, expected)
    assert sweep_status(folder).status == "complete"


def test_a_scheduler_lost_mid_sweep_stops_it_in_one_line_and_a_resume_finishes_it(
        cluster, tmp_path):
    # A scheduler without workers is said to wait for them; once one has joined and sessions
    # have landed, the scheduler is stopped: the sweep says so in one line, keeps what landed
    # (none of the cancelled sessions is called failed), and finishes on another cluster.
    expected, folder, command = sweep_to_stop(tmp_path)
    (tmp_path / "lost").mkdir()
    with scheduler_alone(tmp_path / "lost") as (address, scheduler_file, scheduler):
        sweep = subprocess.Popen([*command, "--cluster", address], stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True)
        note = sweep.stderr.readline()
        assert note == (f"--cluster {address}: the scheduler has no workers yet; the sessions "
                        f"wait until one joins (start workers with: dask worker {address})\n")
        with started_workers(scheduler_file, 1):
            wait_for_sessions(folder, 2, sweep)
            scheduler.kill()
            stdout, stderr = sweep.communicate(timeout=120)
    assert sweep.returncode == 2, (stdout, stderr)
    done = sweep_status(folder)
    assert stderr.startswith(f"study: error: --cluster {address}: lost the Dask scheduler (the "
                             f"client is "), stderr
    assert (f"it stopped, or the network to it failed; the {done.done} finished session(s) are "
            f"kept in {folder}; to finish, once it runs again: ") in stderr
    assert f"--run-dir {folder}" in stderr and "Traceback" not in stderr
    assert done.status == "interrupted" and 2 <= done.done < 12
    assert json.loads((folder / "run.json").read_text())["failures"] == []
    finished = subprocess.run([*command, "--cluster", cluster], capture_output=True, text=True,
                              timeout=300)
    assert finished.returncode == 0, finished.stderr
    assert_same_tables(folder, expected)


def test_dask_notes_below_error_stay_out_of_a_sweeps_output(cluster):
    # As the scheduler goes, Dask's client logs the closed stream ("Batched Comm Closed",
    # INFO, with its traceback, from its event loop's thread): once in a full test run it came
    # before the lost-scheduler test's one line. While a sweep's backend is open such notes
    # are not let through, errors are; after a sweep that ended, Dask's levels are as they
    # were.
    import logging

    from study.backends import open_backend

    names = ("distributed", "distributed.batched", "distributed.client", "tornado")
    kept = {name: logging.getLogger(name).level for name in names}
    printed: list[str] = []  # (what Dask's own stderr handler would print)
    catch = logging.Handler()
    catch.emit = lambda record: printed.append(record.getMessage())
    batched, client = logging.getLogger("distributed.batched"), logging.getLogger(
        "distributed.client")
    try:
        # (Dask's own levels: a local cluster or a quieted stop earlier in this process
        # raises them for good)
        levels = {"distributed": logging.INFO, "distributed.batched": logging.NOTSET,
                  "distributed.client": logging.WARNING, "tornado": logging.CRITICAL}
        for name, level in levels.items():
            logging.getLogger(name).setLevel(level)
        for logger in (batched, client):
            logger.addHandler(catch)
        with open_backend(BackendSpec(cluster=cluster)):
            batched.info("Batched Comm Closed during the sweep")
            client.warning("a Dask warning during the sweep")
            client.error("a Dask error during the sweep")
        assert printed == ["a Dask error during the sweep"]
        assert {name: logging.getLogger(name).level for name in names} == levels
        batched.info("Batched Comm Closed after the sweep")
        assert printed[-1] == "Batched Comm Closed after the sweep"
    finally:
        for logger in (batched, client):
            logger.removeHandler(catch)
        for name, level in kept.items():
            logging.getLogger(name).setLevel(level)


def test_a_local_dask_cluster_runs_the_same_sweep(reference, tmp_path):
    result = run_protocol(small_protocol(), run_dir=tmp_path / "local", cluster="local",
                          workers=2, progress=False)
    assert_same_tables(result.folder, reference)
    record = json.loads((result.folder / "run.json").read_text())
    assert record["backend"] == "local Dask cluster (2 workers)"


def test_an_unreachable_scheduler_is_a_clear_error(tmp_path, capsys, monkeypatch):
    # (an address from the environment: named as the environment's, not as --cluster)
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", "tcp://127.0.0.1:9")
    assert main(["run", "--run-dir", str(tmp_path / "env"), "--experiments", "1", "--problems",
                 "5", "--quiet", "--no-analyze"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("study: error: DASK_SCHEDULER_ADDRESS=tcp://127.0.0.1:9: could not "
                          "reach a Dask scheduler there ("), err
    # nothing ran: the folder it made is not left behind, nor one it named for itself
    assert not (tmp_path / "env").exists()
    monkeypatch.chdir(tmp_path)
    assert main(["run", "--experiments", "1", "--problems", "5", "--quiet", "--no-analyze"]) == 2
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())


def test_a_listener_that_is_no_scheduler_is_a_clear_error_not_a_hang(tmp_path):
    """Something that accepts the connection and says nothing (a dashboard port mistaken for
    the scheduler's) held Dask's handshake for ever; a TLS address without certificates raised
    a TypeError with its traceback. (Run as the command runs, in a process of its own: the
    attempt left waiting holds Dask's event loop until the process ends.)"""
    import socket

    from study.backends import CONNECT_TIMEOUT_S, HANDSHAKE_GRACE_S

    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen()
    address = f"tcp://127.0.0.1:{listener.getsockname()[1]}"
    args = ["--experiments", "1", "--problems", "5", "--quiet", "--no-analyze"]

    def study_run(*more: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "study", "run", *more, *args],
                              capture_output=True, text=True, timeout=120)

    try:
        begin = time.monotonic()
        silent = study_run("--run-dir", str(tmp_path / "silent"), "--cluster", address)
        took = time.monotonic() - begin
    finally:
        listener.close()
    waited = CONNECT_TIMEOUT_S + HANDSHAKE_GRACE_S
    assert silent.returncode == 2 and took < waited + 30, (took, silent.stderr)
    assert silent.stderr == (f"study: error: --cluster {address}: could not reach a Dask "
                             f"scheduler there: something answers at that address but gave "
                             f"no Dask handshake in {waited} s (a dashboard or web server? a "
                             f"scheduler listens on port 8786 unless told otherwise)\n")
    assert not (tmp_path / "silent").exists()
    tls = study_run("--run-dir", str(tmp_path / "tls"), "--cluster", "tls://127.0.0.1:9")
    assert tls.returncode == 2 and len(tls.stderr.splitlines()) == 1, tls.stderr
    assert tls.stderr.startswith("study: error: --cluster tls://127.0.0.1:9: could not reach a "
                                 "Dask scheduler there (TypeError: "), tls.stderr


@pytest.mark.parametrize("worker_has", ["another version", "a study that fails to import"])
def test_workers_that_cannot_run_this_study_are_refused_in_one_line(tmp_path, capsys,
                                                                   worker_has):
    # What the workers import, shadowed from their PYTHONPATH: another ics-study's metadata,
    # or a study package that fails to import (as where it is not installed)
    shadow = tmp_path / "shadow"
    if worker_has == "another version":
        info = shadow / "ics_study-0.0.1.dist-info"
        info.mkdir(parents=True)
        (info / "METADATA").write_text("Metadata-Version: 2.1\nName: ics-study\n"
                                       "Version: 0.0.1\n")
        expected = (r"worker tcp://127\.0\.0\.1:\d+ runs ics-study 0\.0\.1, this machine "
                    r"\S+; install the same version on both")
    else:
        (shadow / "study").mkdir(parents=True)
        (shadow / "study" / "__init__.py").write_text(
            "raise ImportError('no study here')\n")
        expected = (r"the Dask workers cannot import the study package \(.*no study here.*\); "
                    r"install ics-study where the workers run")
    env = {**os.environ, "PYTHONPATH": str(shadow)}
    with started_cluster(tmp_path, workers=1, env=env) as address:
        assert main(["run", "--cluster", address, "--run-dir", str(tmp_path / "run"),
                     "--experiments", "1", "--problems", "5", "--quiet", "--no-analyze"]) == 2
    err = capsys.readouterr().err
    assert re.fullmatch(rf"study: error: --cluster {address}: {expected}.*\n", err), err
    assert not (tmp_path / "run" / "sessions").exists()


def test_the_scheduler_address_comes_from_the_environment_unless_workers_are_asked_for():
    environ = {"DASK_SCHEDULER_ADDRESS": "tcp://10.0.0.1:8786"}
    assert BackendSpec.resolve(environ=environ) == BackendSpec(cluster="tcp://10.0.0.1:8786")
    assert BackendSpec.resolve(workers=3, environ=environ) == BackendSpec(workers=3)
    assert BackendSpec.resolve(cluster="local", environ=environ).cluster == "local"
    assert BackendSpec.resolve(environ={}).in_process
    # what messages call it
    assert BackendSpec.resolve(environ=environ).cluster_option == \
        "DASK_SCHEDULER_ADDRESS=tcp://10.0.0.1:8786"
    assert BackendSpec.resolve(cluster="tcp://10.0.0.2:8786", environ=environ).cluster_option \
        == "--cluster tcp://10.0.0.2:8786"
    with pytest.raises(StudyError, match="has its own workers; drop --workers"):
        BackendSpec.resolve(workers=2, cluster="tcp://10.0.0.1:8786", environ={})


def test_a_local_cluster_started_without_the_spawn_guard_says_so(tmp_path):
    script = tmp_path / "unguarded.py"
    script.write_text(
        "import dataclasses\n"
        "from study.protocol import load_protocol\n"
        "from study.sweep import run_protocol\n"
        "protocol = dataclasses.replace(load_protocol('quickstart'), experiments=1, "
        "problems=5)\n"
        f"run_protocol(protocol, run_dir={str(tmp_path / 'run')!r}, cluster='local', "
        "workers=1, progress=False)\n")
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode != 0
    assert "the local Dask cluster could not start its workers" in done.stderr
    assert "start the sweep under 'if __name__ == \"__main__\":'" in done.stderr


def test_quieting_dask_reaches_the_loggers_its_config_sets_apart():
    # Dask's logging config gives tornado.application a level of its own (error): quieting the
    # parent 'tornado' left it logging closed-stream tracebacks as an interrupted sweep closed.
    import logging

    import distributed  # noqa: F401  (its import applies that logging config)

    from study.backends import _quiet_dask

    _quiet_dask()
    for name in ("tornado.application", "distributed.client", "distributed.comm", "asyncio"):
        assert logging.getLogger(name).getEffectiveLevel() == logging.CRITICAL, name


def test_quieting_dask_drops_its_futures_failing_at_exit(monkeypatch, capsys):
    """An interrupted sweep's client Futures may fail in __del__ as they are collected at
    exit; Python printed that with a traceback under the sweep's own message (seen once in
    the interrupted-sweep test above). Other ignored exceptions are still printed."""
    from study.backends import _quiet_dask

    class Doomed:  # stands for distributed.client.Future
        def __del__(self):
            raise AttributeError("'Future' object has no attribute '_client'")

    class Other:
        def __del__(self):
            raise AttributeError("anyone else's")

    Doomed.__del__.__module__ = "distributed.client"
    monkeypatch.setattr(sys, "unraisablehook", sys.__unraisablehook__)
    _quiet_dask()
    _quiet_dask()  # (twice: one hook)
    Doomed()  # (collected at once: its __del__ fails)
    Other()
    err = capsys.readouterr().err
    assert "_client" not in err and err.count("Exception ignored in") == 1
    assert "Other.__del__" in err and "anyone else's" in err
