"""Run folders: contents, byte-identical tables, parallel = serial, and nothing lost."""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import json
import multiprocessing
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from importlib import resources
from pathlib import Path

import pandas as pd
import pytest

from study.cli import main
from study.errors import RunFolderError
from study.protocol import Condition, Protocol, WorldConfig, dump_protocol, load_protocol
from study.results import PROBLEM_SCHEMA, read_table
from study.sweep import SweepFailed, run_protocol, sweep_status


def small_protocol(**changes) -> Protocol:
    base = Protocol(name="small", seed=3, experiments=3, problems=60,
                    conditions=(Condition(name="a"), Condition(name="b")))
    return dataclasses.replace(base, **changes)


def test_a_run_folder_holds_protocol_table_summary_and_record(tmp_path):
    result = run_protocol(small_protocol(), out=tmp_path, progress=False)
    folder = result.folder
    assert folder.parent == tmp_path and folder.name.startswith("small__seed3__")
    names = {p.name for p in folder.iterdir()}
    assert {"protocol.toml", "problems.parquet", "events.parquet", "load.parquet", "summary.md",
            "summary.csv", "run.json", "sessions"} <= names
    table = read_table(folder / "problems.parquet")
    assert list(table.columns) == PROBLEM_SCHEMA.names
    assert len(table) == 2 * 3 * 60
    assert table.groupby(["condition", "experiment"]).size().eq(60).all()
    assert (table["phase"] == table["problem"].map(lambda p: "explore" if p % 2 == 0
                                                   else "exploit")).all()
    assert (table.loc[~table["food"], "steps"] == 50).all()
    record = json.loads((folder / "run.json").read_text())
    assert record["status"] == "complete" and record["sessions_done"] == 6
    resolved = load_protocol(folder / "protocol.toml")
    assert resolved.conditions == small_protocol().conditions
    summary = pd.read_csv(folder / "summary.csv")
    assert summary["condition"].tolist() == ["a", "b"]


def test_same_protocol_and_seed_give_a_byte_identical_table(tmp_path):
    first = run_protocol(small_protocol(), out=tmp_path, progress=False).folder
    second = run_protocol(small_protocol(), out=tmp_path, progress=False).folder
    assert first != second
    for table in ("problems", "events", "load"):
        assert (first / f"{table}.parquet").read_bytes() == (
            second / f"{table}.parquet").read_bytes()
    other = run_protocol(small_protocol(seed=4), out=tmp_path, progress=False).folder
    assert not read_table(other / "problems.parquet").equals(
        read_table(first / "problems.parquet"))


def test_parallel_workers_give_the_serial_table(tmp_path):
    serial = run_protocol(small_protocol(), out=tmp_path / "s", progress=False).folder
    parallel = run_protocol(small_protocol(), out=tmp_path / "p", workers=2,
                            progress=False).folder
    for table in ("problems", "events", "load"):
        assert (serial / f"{table}.parquet").read_bytes() == (
            parallel / f"{table}.parquet").read_bytes()


def test_conditions_of_an_experiment_share_their_start_cells(tmp_path):
    # Common random numbers: the world stream depends on the experiment only, so identical
    # conditions give identical rows.
    folder = run_protocol(small_protocol(), out=tmp_path, progress=False).folder
    table = read_table(folder / "problems.parquet")
    a = table[table["condition"] == "a"].drop(columns="condition").reset_index(drop=True)
    b = table[table["condition"] == "b"].drop(columns="condition").reset_index(drop=True)
    pd.testing.assert_frame_equal(a, b)


def test_a_raising_session_is_reported_and_the_others_land(tmp_path, woods2, monkeypatch):
    doomed = tmp_path / "doomed.txt"
    doomed.write_text("\n".join(woods2.rows))
    protocol = small_protocol(conditions=(
        Condition(name="a"), Condition(name="b", world=WorldConfig(map=str(doomed)))))
    doomed.unlink()  # the map disappears after the protocol was checked
    folder = tmp_path / "run"
    with pytest.raises(SweepFailed) as info:
        run_protocol(protocol, run_dir=folder, progress=False)
    message = str(info.value)
    assert message.startswith("3 of 6 sessions failed:")
    for experiment in range(3):
        assert f"b__00{experiment} (condition 'b', experiment {experiment}, seed 3): MapError: " \
               in message
    assert message.endswith(f"to retry the failed ones: study run {folder / 'protocol.toml'} "
                            f"--run-dir {folder}")
    assert info.value.exit_code == 1
    kept = sorted(p.name for p in (folder / "sessions").iterdir())
    # experiment 0 records in full: its Rerun file too (its journal became its Parquet table)
    assert kept == sorted([f"a__00{e}{suffix}.parquet" for e in range(3)
                           for suffix in (".events", ".load", "")] + ["a__000.rrd"])
    assert len(read_table(folder / "sessions" / "a__002.parquet")) == 60
    record = json.loads((folder / "run.json").read_text())
    assert record["status"] == "failed" and record["sessions_done"] == 3
    assert [f["session"] for f in record["failures"]] == ["b__000", "b__001", "b__002"]
    assert "Traceback" in record["failures"][0]["traceback"]
    assert not (folder / "problems.parquet").exists()

    # the map comes back; a resume stopped in the first session it runs keeps the failures
    # of the others, with their tracebacks, until they run again (they were erased)
    doomed.write_text("\n".join(woods2.rows))
    from study import sweep

    def stopped(*args, **kwargs):
        raise KeyboardInterrupt

    with monkeypatch.context() as patched:
        patched.setattr(sweep, "run_job", stopped)
        with pytest.raises(sweep.SweepInterrupted):
            run_protocol(protocol, run_dir=folder, progress=False)
    record = json.loads((folder / "run.json").read_text())
    assert [f["session"] for f in record["failures"]] == ["b__000", "b__001", "b__002"]
    assert "Traceback" in record["failures"][2]["traceback"]
    result = run_protocol(protocol, run_dir=folder, progress=False)
    assert result.skipped == 3
    fresh = run_protocol(protocol, out=tmp_path / "fresh", progress=False).folder
    for table in ("problems", "events", "load"):
        assert (folder / f"{table}.parquet").read_bytes() == (
            fresh / f"{table}.parquet").read_bytes()
    record = json.loads((folder / "run.json").read_text())
    assert record["status"] == "complete" and record["failures"] == []


def test_a_killed_pool_worker_is_replaced_and_its_session_run_again(tmp_path):
    protocol = small_protocol(experiments=5, problems=6000)
    expected = run_protocol(protocol, out=tmp_path / "ref", progress=False).folder
    folder = tmp_path / "killed"
    killed: list[int] = []

    def kill_a_worker_after_the_first_session() -> None:
        while not killed:
            if len(list((folder / "sessions").glob("*__0??.parquet"))) >= 1:
                workers = [p for p in multiprocessing.active_children() if p.pid]
                if workers:
                    os.kill(workers[0].pid, signal.SIGKILL)
                    killed.append(workers[0].pid)
            time.sleep(0.005)

    killer = threading.Thread(target=kill_a_worker_after_the_first_session, daemon=True)
    killer.start()
    result = run_protocol(protocol, run_dir=folder, workers=2, progress=False)
    killer.join(timeout=5)
    assert killed
    assert json.loads((folder / "run.json").read_text())["pool_restarts"] == 1
    for table in ("problems", "events", "load"):
        assert (result.folder / f"{table}.parquet").read_bytes() == (
            expected / f"{table}.parquet").read_bytes()


def test_a_session_whose_worker_dies_every_time_is_reported_as_failed(tmp_path):
    """A session that takes its worker down (a crash, the machine's OOM killer) is run again on
    a fresh pool - and after the third death reported as failed, not run again for ever."""
    protocol = small_protocol(experiments=1, problems=100_000, conditions=(Condition(name="a"),))
    folder = tmp_path / "run"
    done, killed = threading.Event(), []
    # (children that are not the sweep's, left by an earlier test, are left alone)
    earlier = set(multiprocessing.active_children())
    deadline = time.monotonic() + 120  # (then the session is let run, and the test fails)

    def kill_every_worker() -> None:
        # (each within some 10 ms of its start: long before it could finish the session)
        while not done.is_set() and time.monotonic() < deadline:
            for child in multiprocessing.active_children():
                if child not in earlier and child not in killed and child.pid:
                    os.kill(child.pid, signal.SIGKILL)
                    killed.append(child)
            time.sleep(0.01)

    killer = threading.Thread(target=kill_every_worker, daemon=True)
    killer.start()
    try:
        with pytest.raises(SweepFailed) as info:
            run_protocol(protocol, run_dir=folder, workers=2, progress=False)
    finally:
        done.set()
        killer.join(timeout=5)
    assert str(info.value).startswith("1 of 1 sessions failed:\n  a__000 (condition 'a', "
                                      "experiment 0, seed 3): RuntimeError: its worker "
                                      "process died 3 times")
    record = json.loads((folder / "run.json").read_text())
    assert record["status"] == "failed" and record["pool_restarts"] == 3
    assert [f["session"] for f in record["failures"]] == ["a__000"]
    assert not list((folder / "sessions").glob("*.parquet"))


def kill_pool_workers(killed: list, after_s: float | None, count: int = 3) -> None:
    """Kill ``count`` of the sweep's pool workers (children started after this call), one at a
    time, into ``killed``: each ``after_s`` after it appears, one a pool (the next waits for the
    pool that replaces it); with ``after_s`` None, each as it starts, whatever its pool."""
    seen = set(multiprocessing.active_children())
    deadline = time.monotonic() + 120
    while len(killed) < count and time.monotonic() < deadline:
        for child in multiprocessing.active_children():
            if child not in seen and child.pid:
                if after_s is not None:
                    time.sleep(after_s)  # (a worker of the new pool, at work by then)
                with contextlib.suppress(ProcessLookupError):  # (gone with its pool)
                    os.kill(child.pid, signal.SIGKILL)
                    killed.append(child)
                seen |= set(multiprocessing.active_children()) if after_s is not None \
                    else {child}
                break
        time.sleep(0.002)


def test_a_worker_death_counts_against_the_sessions_running_not_those_queued(tmp_path):
    """Six sessions in flight on two workers, a worker killed three times: the death counted
    against all six, and the four that never ran were reported failed beside the two that
    did. Now the two running fail, the four queued run and land."""
    protocol = small_protocol(experiments=6, problems=20000, conditions=(Condition(name="a"),))
    folder = tmp_path / "run"
    killed: list = []
    killer = threading.Thread(target=kill_pool_workers, args=(killed, 0.1), daemon=True)
    killer.start()
    with pytest.raises(SweepFailed):
        run_protocol(protocol, run_dir=folder, workers=2, progress=False)
    killer.join(timeout=5)
    record = json.loads((folder / "run.json").read_text())
    assert record["pool_restarts"] == 3
    assert [f["session"] for f in record["failures"]] == ["a__000", "a__001"]
    assert sorted(p.name for p in (folder / "sessions").glob("*.parquet")
                  if p.name.count(".") == 1) == [f"a__00{e}.parquet" for e in range(2, 6)]


def test_a_pool_that_breaks_while_sessions_are_handed_out_is_restarted(tmp_path):
    """Workers killed as they start (a pool that breaks between two submissions): the
    submission raised BrokenProcessPool out of the sweep, with its traceback. Every session
    is accounted for: landed, or failed after three deaths."""
    protocol = small_protocol(experiments=6, problems=3000, conditions=(Condition(name="a"),))
    folder = tmp_path / "run"
    killed: list = []
    killer = threading.Thread(target=kill_pool_workers, args=(killed, None), daemon=True)
    killer.start()
    failed: list[str] = []
    try:
        run_protocol(protocol, run_dir=folder, workers=2, progress=False)
    except SweepFailed:
        failed = [f["session"] for f in json.loads((folder / "run.json").read_text())
                  ["failures"]]
    killer.join(timeout=5)
    assert len(killed) == 3
    landed = [p.stem for p in (folder / "sessions").glob("*.parquet") if p.name.count(".") == 1]
    assert sorted(landed + failed) == [f"a__00{e}" for e in range(6)]


def test_a_folder_of_protocol_files_is_no_run_folder(tmp_path):
    """A protocol.toml of one's own (not a resolved one) was taken for another sweep's, its
    differences listed setting by setting."""
    (tmp_path / "protocol.toml").write_text('name = "small"\n[[conditions]]\nname = "a"\n')
    with pytest.raises(RunFolderError) as info:
        run_protocol(small_protocol(), run_dir=tmp_path, progress=False)
    assert str(info.value) == (f"{tmp_path / 'protocol.toml'}: expected a run folder's resolved "
                               "protocol, found a protocol file of one's own; run into a new "
                               "folder")
    # a run folder whose first run stopped before its run.json is still one
    folder = tmp_path / "first"
    run_protocol(small_protocol(), run_dir=folder, progress=False)
    (folder / "run.json").unlink()
    with pytest.raises(RunFolderError, match="this run folder holds another sweep .*seed: 3 "
                                             "there, 4 here"):
        run_protocol(small_protocol(seed=4), run_dir=folder, progress=False)
    # what status finds where a run folder was expected is said as what it is
    for path, found in ((tmp_path / "protocol.toml", "a file"),
                        (tmp_path / "first" / "sessions", "no protocol.toml in it"),
                        (tmp_path / "gone", "no such folder")):
        with pytest.raises(RunFolderError, match=f"expected a run folder with protocol.toml, "
                                                 f"found {found}$"):
            sweep_status(path)


def test_a_run_folder_of_another_sweep_is_refused(tmp_path):
    folder = tmp_path / "run"
    run_protocol(small_protocol(), run_dir=folder, progress=False)
    with pytest.raises(RunFolderError) as info:
        run_protocol(small_protocol(seed=4, problems=70), run_dir=folder, progress=False)
    message = str(info.value)
    assert message.startswith(f"{folder / 'protocol.toml'}: this run folder holds another sweep")
    assert "seed: 3 there, 4 here" in message and "problems: 60 there, 70 here" in message
    # another protocol altogether: a short line, its name first (it printed every condition)
    with pytest.raises(RunFolderError) as info:
        run_protocol(load_protocol("quickstart"), run_dir=folder, progress=False)
    message = str(info.value)
    assert len(message) < 600, message
    assert "(conditions: 2 (a, b) there, 4 (none, pre-10, passive-10, anytime-10) here; " \
        "description: '' there, 'Woods2: no teaching" in message
    assert "name: 'small' there, 'quickstart' here" in message
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(RunFolderError, match="expected an empty folder or a run folder"):
        run_protocol(small_protocol(), run_dir=tmp_path / "other", progress=False)


def test_a_resumed_folder_reruns_only_what_is_missing_and_drops_half_written_files(tmp_path):
    folder = tmp_path / "run"
    run_protocol(small_protocol(), run_dir=folder, progress=False)
    complete = {t: (folder / f"{t}.parquet").read_bytes() for t in ("problems", "events", "load")}
    (folder / "sessions" / "b__001.parquet").unlink()  # as if killed before its last write
    half = folder / "sessions" / ".b__001.parquet.tmp-999"
    half.write_bytes(b"half a file")
    result = run_protocol(small_protocol(), run_dir=folder, progress=False)
    assert result.skipped == 5 and not half.exists()
    for table, content in complete.items():
        assert (folder / f"{table}.parquet").read_bytes() == content
    record = json.loads((folder / "run.json").read_text())
    assert record["resumed"] == 1 and record["status"] == "complete"
    assert run_protocol(small_protocol(), run_dir=folder, progress=False).skipped == 6


def test_a_resume_keeps_what_a_cut_session_recorded_until_it_is_whole(tmp_path, monkeypatch,
                                                                      capsys):
    # A resume runs a cut session again from its start: its journal and .rrd were written over
    # from the first step, so a resume cut in turn had lost what the first run recorded.
    from study import sweep

    folder = tmp_path / "run"
    run_protocol(small_protocol(), run_dir=folder, progress=False)  # a__000 recorded in full
    sessions, cut = folder / "sessions", folder / "sessions" / "cut"
    for table in ("", ".events", ".load"):  # a__000 as if cut: no tables, a journal and .rrd
        (sessions / f"a__000{table}.parquet").unlink()
    recorded = {"a__000.events.arrows": b"journal of the first run " * 400,
                "a__000.rrd": (sessions / "a__000.rrd").read_bytes()}
    for name, content in recorded.items():
        (sessions / name).write_bytes(content)
    landing = sweep._write_session

    def cut_again(folder, protocol, job, tables):  # the resume stopped as a__000 lands
        if sweep.job_name(protocol, job) == "a__000":
            raise KeyboardInterrupt
        landing(folder, protocol, job, tables)

    monkeypatch.setattr(sweep, "_write_session", cut_again)
    with pytest.raises(sweep.SweepInterrupted):
        run_protocol(small_protocol(), run_dir=folder, progress=True)
    assert "1 session(s) cut short run again from their start; what they recorded is kept in " \
           f"{cut} until they are whole" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in cut.iterdir()} == recorded
    # cut again with less recorded than the first time: the longer recording stays
    (sessions / "a__000.events.arrows").write_bytes(b"short")
    with pytest.raises(sweep.SweepInterrupted):
        run_protocol(small_protocol(), run_dir=folder, progress=False)
    assert {p.name: p.read_bytes() for p in cut.iterdir()} == recorded
    monkeypatch.setattr(sweep, "_write_session", landing)
    run_protocol(small_protocol(), run_dir=folder, progress=False)
    assert list(cut.iterdir()) == []  # whole again: its own recording stands for them
    assert (sessions / "a__000.events.parquet").is_file() and (sessions / "a__000.rrd").is_file()


def test_in_process_each_session_is_written_as_it_finishes(tmp_path, monkeypatch):
    # Run at submission, sessions submitted ahead of the one running were finished and held
    # unwritten: Ctrl-C in the fourth session lost the three before it.
    from study import sweep

    run, calls = sweep.run_job, []

    def stopped_in_the_fourth(*args, **kwargs):
        calls.append(args[1])
        if len(calls) == 4:
            raise KeyboardInterrupt
        return run(*args, **kwargs)

    monkeypatch.setattr(sweep, "run_job", stopped_in_the_fourth)
    folder = tmp_path / "run"
    with pytest.raises(sweep.SweepInterrupted) as stopped:
        run_protocol(small_protocol(), run_dir=folder, progress=False)
    assert stopped.value.done == 3 and sweep_status(folder).done == 3
    written = sorted(p.name for p in (folder / "sessions").glob("*__00?.parquet"))
    assert written == [f"{sweep.job_name(small_protocol(), job)}.parquet" for job in calls[:3]]


def test_a_cut_sessions_journal_kept_aside_by_a_resume_is_still_analysed(tmp_path):
    # A resume moves a cut session's journal to sessions/cut/; stopped before the session ran
    # again, the analysis must still find the problems it had finished.
    from analysis.runs import load_run
    from study.session import RecordingPlan, build_session

    folder = tmp_path / "run"
    protocol = small_protocol()
    run_protocol(protocol, run_dir=folder, progress=False)
    (folder / "problems.parquet").unlink()  # the run as if cut: a__000 unfinished
    for table in ("", ".events", ".load"):
        (folder / "sessions" / f"a__000{table}.parquet").unlink()
    journal_home = tmp_path / "journal"  # a real journal of a__000 (the sweep removes its own)
    build_session(protocol.conditions[0], 0, run_seed=protocol.seed, problems=protocol.problems,
                  plan=RecordingPlan.full(journal_home, "a__000", rerun=False)).run()
    (folder / "sessions" / "cut").mkdir()
    shutil.copy(journal_home / "a__000.events.arrows", folder / "sessions" / "cut")
    rows = load_run(folder).problems
    assert len(rows[(rows["condition"] == "a") & (rows["experiment"] == 0)]) == 60


def test_a_resume_from_the_folders_protocol_keeps_the_source_the_run_began_with(tmp_path):
    protocol_file = tmp_path / "mine.toml"
    protocol_file.write_text(dump_protocol(small_protocol()))
    folder = tmp_path / "run"
    run_protocol(load_protocol(protocol_file), run_dir=folder, progress=False)
    (folder / "sessions" / "b__001.parquet").unlink()
    run_protocol(load_protocol(folder / "protocol.toml"), run_dir=folder, progress=False)
    assert json.loads((folder / "run.json").read_text())["source"] == str(protocol_file)


def test_a_resume_runs_again_a_session_whose_table_was_damaged(tmp_path, capsys):
    folder = tmp_path / "run"
    run_protocol(small_protocol(), run_dir=folder, progress=False)
    complete = {t: (folder / f"{t}.parquet").read_bytes() for t in ("problems", "events", "load")}
    damaged = folder / "sessions" / "a__001.parquet"
    damaged.write_bytes(damaged.read_bytes()[:100])  # cut short after it was written
    status = sweep_status(folder)
    assert (status.done, status.damaged) == (5, ["a__001"])
    assert "damaged    a__001: a table can no longer be read; a resume runs them again" in \
        status.report()
    result = run_protocol(small_protocol(), run_dir=folder, progress=False)
    assert "1 finished session(s) with an unreadable table, run again: a__001" in \
        capsys.readouterr().err
    assert result.skipped == 5
    for table, content in complete.items():
        assert (folder / f"{table}.parquet").read_bytes() == content
    # a damaged protocol.toml is named, not a traceback
    (folder / "protocol.toml").write_text((folder / "protocol.toml").read_text()[:40])
    with pytest.raises(RunFolderError, match="protocol.toml: expected the run's resolved "
                                             "protocol \\(TOML\\), found a damaged file"):
        run_protocol(small_protocol(), run_dir=folder, progress=False)
    with pytest.raises(RunFolderError, match=r"protocol.toml: expected the resolved protocol of "
                                             r"a run \(name, experiments, conditions\), found a "
                                             r"damaged file \(Expected"):
        sweep_status(folder)


@pytest.mark.parametrize("damage", ["content", "columns"])
def test_a_table_damaged_inside_its_readable_footer_is_named_with_how_to_run_it_again(
        tmp_path, capsys, damage):
    # Its footer reads, so a resume takes it as whole; combining it failed with pyarrow's
    # message (or a traceback: another table's columns) and left run.json "running".
    # (a condition's name may hold a dot: the tables to delete are named by the session)
    dotted = small_protocol(conditions=(Condition(name="a.1"), Condition(name="b")))
    folder = tmp_path / "run"
    run_protocol(dotted, run_dir=folder, progress=False)
    complete = (folder / "problems.parquet").read_bytes()
    table = folder / "sessions" / "a.1__001.parquet"
    if damage == "content":
        data = bytearray(table.read_bytes())
        # (the first column's pages, after the magic; the footer, at the end, stays whole)
        data[4:64] = bytes(b ^ 0xFF for b in data[4:64])
        table.write_bytes(bytes(data))
    else:
        table.write_bytes((folder / "sessions" / "a.1__001.load.parquet").read_bytes())
    protocol_file = folder / "protocol.toml"
    assert main(["run", str(protocol_file), "--run-dir", str(folder), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"study: error: {table}: a damaged session table: ") and \
        f"; delete {folder / 'sessions' / 'a.1__001'}.*parquet to run that session again: " \
        in err and "Traceback" not in err, err
    assert sweep_status(folder).status == "interrupted"
    for path in (folder / "sessions").glob("a.1__001.*parquet"):
        path.unlink()
    assert main(["run", str(protocol_file), "--run-dir", str(folder), "--quiet"]) == 0
    assert (folder / "problems.parquet").read_bytes() == complete


def test_a_session_that_cannot_be_written_stops_the_sweep_with_how_to_finish(tmp_path,
                                                                              monkeypatch):
    folder = tmp_path / "run"
    run_protocol(small_protocol(), run_dir=folder, progress=False)
    for path in (folder / "sessions").glob("b__001.*"):
        path.unlink()
    (folder / "sessions" / "b__001.parquet").mkdir()  # in the way of the problems table
    with pytest.raises(RunFolderError) as info:
        run_protocol(small_protocol(), run_dir=folder, progress=False)
    message = str(info.value)
    assert "b__001.parquet" in message and "the 5 finished session(s) are kept in" in message
    assert f"to finish: study run {folder / 'protocol.toml'} --run-dir {folder}" in message
    assert json.loads((folder / "run.json").read_text())["status"] == "interrupted"
    assert (folder / "sessions" / "a__000.parquet").is_file()
    # STUDY_TRACEBACK=1: the error itself, with its traceback, the record written all the same
    monkeypatch.setenv("STUDY_TRACEBACK", "1")
    with pytest.raises(IsADirectoryError):
        run_protocol(small_protocol(), run_dir=folder, progress=False)
    assert json.loads((folder / "run.json").read_text())["status"] == "interrupted"


def _run_on_a_map_file(tmp_path: Path) -> tuple[Path, Protocol, Path]:
    """(the map file, the protocol, its finished run folder): two sessions on a copy of
    Woods2."""
    woods = tmp_path / "woods.txt"
    woods.write_text((resources.files("study.world") / "maps" / "woods2.txt").read_text())
    protocol = small_protocol(experiments=2, problems=5, conditions=(
        Condition(name="a", world=WorldConfig(map=str(woods))),))
    folder = tmp_path / "run"
    run_protocol(protocol, run_dir=folder, progress=False)
    return woods, protocol, folder


def test_a_resume_refuses_a_map_file_that_changed(tmp_path):
    woods, protocol, folder = _run_on_a_map_file(tmp_path)
    original = woods.read_text()
    woods.write_text(original.replace("QQF", "OOF", 1))  # another map, same path
    # a finished sweep is left as it is: nothing more would run into it
    assert run_protocol(protocol, run_dir=folder, progress=False).skipped == 2
    (folder / "sessions" / "a__001.parquet").unlink()
    with pytest.raises(RunFolderError, match=f"the cells of map file {woods} changed since "
                                             f"this run started"):
        run_protocol(protocol, run_dir=folder, progress=False)
    assert not (folder / "sessions" / "a__001.parquet").exists()  # nothing ran
    # a resume while the map is missing does not forget what it was
    woods.unlink()
    with pytest.raises(SweepFailed):
        run_protocol(protocol, run_dir=folder, progress=False)
    woods.write_text(original.replace("QQF", "OOF", 1))
    with pytest.raises(RunFolderError, match="changed since this run started"):
        run_protocol(protocol, run_dir=folder, progress=False)
    # the same cells with a comment added are the same map
    woods.write_text("# a note\n" + original)
    assert run_protocol(protocol, run_dir=folder, progress=False).skipped == 1


@pytest.mark.parametrize(("content", "found"), [
    ('{"status": ', r"found a damaged file \(Expecting value: line 1 column 12"),
    ("[]", "found a JSON list"),
    ('{"status": 5, "failures": "none"}', "found 'status' = 5, 'failures' = \"none\""),
    ('{"failures": [{"session": "x"}]}', "found 'failures' = \\[\\{\"session\": \"x\"\\}\\]"),
    ('{"maps": {"woods.txt": 5}}', "found 'maps' = \\{\"woods.txt\": 5\\}"),
])
def test_a_damaged_run_record_is_named_and_kept(tmp_path, capsys, content, found):
    # A resume that took a damaged run.json for none would forget what the maps were when the
    # run started (and run the rest on a changed one: it did) and the failures it recorded.
    woods, protocol, folder = _run_on_a_map_file(tmp_path)
    (folder / "sessions" / "a__001.parquet").unlink()
    woods.write_text(woods.read_text().replace("QQF", "OOF", 1))
    record = folder / "run.json"
    record.write_text(content)
    expected = f"{record}: expected the record study run keeps (a JSON object: status, " \
               "failures, the maps' digests, ...), "
    with pytest.raises(RunFolderError, match=re.escape(expected) + found):
        run_protocol(protocol, run_dir=folder, progress=False)
    assert not (folder / "sessions" / "a__001.parquet").exists()  # nothing ran
    assert record.read_text() == content
    for command in (["status"], ["analyze"], ["run", str(folder / "protocol.toml"),
                                               "--run-dir"]):
        assert main([*command, str(folder)]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"study: error: {expected}") and "Traceback" not in err, err
    assert record.read_text() == content


def test_a_table_that_may_not_be_read_is_named_not_run_again(tmp_path):
    # (root reads any file: the command runs without that power, where the system has setpriv)
    folder = tmp_path / "run"
    run_protocol(small_protocol(), run_dir=folder, progress=False)
    table = folder / "sessions" / "a__001.parquet"
    before = table.read_bytes()
    table.chmod(0)
    prefix = []
    if os.geteuid() == 0:
        setpriv = shutil.which("setpriv")
        prefix = [setpriv or "setpriv", "--bounding-set=-dac_override,-dac_read_search"]
        # (where setpriv is missing or may not drop root's powers, root reads the file)
        if setpriv is None or subprocess.run([*prefix, "cat", str(table)],
                                             capture_output=True).returncode == 0:
            pytest.skip("running as root, with no setpriv that takes root's reading of any "
                        "file away")
    study = [*prefix, sys.executable, "-m", "study"]
    for command in (["status", str(folder)],
                    ["run", str(folder / "protocol.toml"), "--run-dir", str(folder)]):
        done = subprocess.run([*study, *command], capture_output=True, text=True, timeout=120)
        assert done.returncode == 2, done.stderr
        assert done.stderr == f"study: error: {table}: Permission denied\n"
    table.chmod(0o644)
    assert table.read_bytes() == before
    assert json.loads((folder / "run.json").read_text())["status"] == "complete"


def test_a_changed_map_that_no_session_left_to_run_uses_is_no_reason_to_refuse(tmp_path):
    woods = tmp_path / "woods.txt"
    original = (resources.files("study.world") / "maps" / "woods2.txt").read_text()
    woods.write_text(original)
    protocol = small_protocol(experiments=2, problems=5, conditions=(
        Condition(name="on-file", world=WorldConfig(map=str(woods))), Condition(name="built-in")))
    folder = tmp_path / "run"
    run_protocol(protocol, run_dir=folder, progress=False)
    woods.write_text(original.replace("QQF", "OOF", 1))
    (folder / "sessions" / "built-in__001.parquet").unlink()
    assert run_protocol(protocol, run_dir=folder, progress=False).skipped == 3
    (folder / "sessions" / "on-file__001.parquet").unlink()
    with pytest.raises(RunFolderError, match="the cells of map file"):
        run_protocol(protocol, run_dir=folder, progress=False)


def test_a_resume_refuses_a_replayed_session_that_changed(tmp_path):
    from study.session import RecordingPlan, build_session
    from study.teaching import TeacherConfig, TeacherKind, TeachingConfig, Timing

    def record_a_teacher(seed: int) -> None:
        taught = Condition(name="person", teaching=TeachingConfig(
            timing=Timing.ANYTIME, budget=5, teacher=TeacherConfig(kind=TeacherKind.ORACLE)))
        build_session(taught, 0, run_seed=seed, problems=30,
                      plan=RecordingPlan.full(tmp_path, "person__000", rerun=False)).run()

    record_a_teacher(seed=1)
    session = tmp_path / "person__000.events.arrows"
    protocol = small_protocol(experiments=2, problems=5, conditions=(Condition(
        name="again", teaching=TeachingConfig(timing=Timing.PRE, trials=2, teacher=TeacherConfig(
            kind=TeacherKind.REPLAY, session=str(session)))),))
    folder = tmp_path / "run"
    run_protocol(protocol, run_dir=folder, progress=False)
    assert str(session) in json.loads((folder / "run.json").read_text())["replayed"]
    (folder / "sessions" / "again__001.parquet").unlink()
    record_a_teacher(seed=2)  # another person's session, same path
    with pytest.raises(RunFolderError, match=f"what recorded session {session} replays \\(its "
                                             f"taught steps, reaction times or share of requests "
                                             f"answered\\) changed since this run started "
                                             f"\\(its sessions would replay two teachers\\)"):
        run_protocol(protocol, run_dir=folder, progress=False)
    assert not (folder / "sessions" / "again__001.parquet").exists()  # nothing ran
    record_a_teacher(seed=1)  # the same taught steps again: the resume goes on
    assert run_protocol(protocol, run_dir=folder, progress=False).skipped == 1


def test_only_a_few_sessions_are_in_flight_at_once(tmp_path):
    # The sweep never holds the whole sweep: it keeps about two sessions per worker submitted
    # and takes each result off the executor as it completes.
    import concurrent.futures as cf

    from study.backends import Backend
    from study.sweep import jobs, stream_sessions

    class Counting(cf.ThreadPoolExecutor):
        def __init__(self) -> None:
            super().__init__(max_workers=2)
            self.submitted = 0

        def submit(self, fn, /, *args, **kwargs):
            self.submitted += 1
            return super().submit(fn, *args, **kwargs)

    protocol = small_protocol(experiments=15, problems=5)
    executor = Counting()
    backend = Backend("threads", executor, slots=lambda: 2)
    in_flight = []
    with executor:
        for taken, outcome in enumerate(stream_sessions(protocol, jobs(protocol), tmp_path,
                                                        backend), start=1):
            assert outcome.error is None
            in_flight.append(executor.submitted - taken + 1)
    assert len(in_flight) == 30 and executor.submitted == 30
    assert max(in_flight) == 2 * 2 + 2


def test_a_run_in_progress_holds_its_folder_and_sigterm_stops_it_as_ctrl_c(tmp_path, capsys):
    # A batch system cancels with SIGTERM; a second `study run` into the same folder, or a
    # `study status` while the first runs, must tell a live run from a killed one.
    protocol_file = tmp_path / "small.toml"
    protocol_file.write_text(dump_protocol(small_protocol(experiments=6, problems=8000)))
    folder = tmp_path / "run"
    command = [sys.executable, "-m", "study", "run", str(protocol_file), "--run-dir",
               str(folder), "--no-analyze", "--quiet"]

    def start_and_wait_for(sessions: int) -> subprocess.Popen:
        process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                   text=True)
        deadline = time.monotonic() + 120
        while len(list((folder / "sessions").glob("*__0??.parquet"))) < sessions:
            assert time.monotonic() < deadline and process.poll() is None, "no session landed"
            time.sleep(0.01)
        return process

    first = start_and_wait_for(1)
    try:
        assert main(command[3:]) == 2  # (the same command, in this process)
        err = capsys.readouterr().err
        assert f"{folder}: another study run is writing into this run folder (pid " \
               f"{first.pid} on " in err, err
        status = sweep_status(folder)
        assert status.status == "running" and status.in_progress is True
        assert "to finish" not in status.report()  # (it is being finished)
    finally:
        first.send_signal(signal.SIGTERM)
        stdout, stderr = first.communicate(timeout=60)
    assert first.returncode == 130, (stdout, stderr)
    assert "study: interrupted: stopped after" in stderr and f"--run-dir {folder}" in stderr
    status = sweep_status(folder)
    assert status.status == "interrupted" and status.in_progress is False and status.done < 12

    second = start_and_wait_for(status.done + 1)
    second.send_signal(signal.SIGKILL)
    second.communicate(timeout=60)
    status = sweep_status(folder)  # its run.json still says running: nobody holds the folder
    assert status.status == "stopped (its process is gone: killed?)", status.status
    assert f"to finish: study run {folder / 'protocol.toml'} --run-dir {folder}" in \
        status.report()
    assert run_protocol(load_protocol(protocol_file), run_dir=folder, progress=False).skipped
    assert sweep_status(folder).status == "complete"


LONG_SESSIONS = """\
name = "long"
seed = 3
experiments = 3
problems = 3000000

[recording]
full = "all"
rerun = false

[[conditions]]
name = "a"

[[conditions]]
name = "b"
"""


@pytest.mark.parametrize("how", ["ctrl-c to the group", "sigterm to the sweep"])
def test_a_pool_sweep_stops_at_once_and_starts_no_session_after(tmp_path, how):
    # Sessions of a minute each on two workers: stopped, the sweep waited for the sessions
    # under way, and after a Ctrl-C (which reaches the workers too) a worker went on to the
    # session queued for it.
    protocol_file = tmp_path / "long.toml"
    protocol_file.write_text(LONG_SESSIONS)
    folder = tmp_path / "run"
    sweep = subprocess.Popen([sys.executable, "-m", "study", "run", str(protocol_file),
                              "--run-dir", str(folder), "--workers", "2", "--no-analyze",
                              "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, start_new_session=True)

    def started() -> list[str]:  # (a full session's journal is made as it starts)
        return sorted(p.name for p in (folder / "sessions").glob("*.events.arrows"))

    try:
        deadline = time.monotonic() + 120
        while len(started()) < 2:
            assert time.monotonic() < deadline and sweep.poll() is None, sweep.communicate()
            time.sleep(0.05)
        before = started()
        if how == "ctrl-c to the group":
            os.killpg(sweep.pid, signal.SIGINT)
        else:
            sweep.send_signal(signal.SIGTERM)
        out, err = sweep.communicate(timeout=30)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(sweep.pid, signal.SIGKILL)
    assert sweep.returncode == 130, (out, err)
    assert "study: interrupted: stopped after 0 of 6 sessions" in err, err
    assert started() == before  # (no session started after)
    assert sweep_status(folder).status == "interrupted"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads children from /proc")
def test_pool_workers_end_with_a_sweep_killed_outright(tmp_path):
    # SIGKILL (or the OOM killer) gives the sweep no chance to stop its workers; they must not
    # live on, blocked on writing results nobody reads.
    protocol_file = tmp_path / "small.toml"
    protocol_file.write_text(dump_protocol(small_protocol(experiments=6, problems=8000)))
    folder = tmp_path / "run"
    sweep = subprocess.Popen([sys.executable, "-m", "study", "run", str(protocol_file),
                              "--run-dir", str(folder), "--workers", "2", "--no-analyze",
                              "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def children() -> list[int]:
        found = []
        for stat in Path("/proc").glob("[0-9]*/stat"):
            try:  # (the command's name in parentheses may hold spaces: split after it)
                fields = stat.read_text().rsplit(")", 1)[1].split()
            except (OSError, IndexError):
                continue  # a process that ended meanwhile
            if int(fields[1]) == sweep.pid:
                found.append(int(stat.parent.name))
        return found

    deadline = time.monotonic() + 120
    while not list((folder / "sessions").glob("*__0??.parquet")):
        assert time.monotonic() < deadline and sweep.poll() is None, "no session landed"
        time.sleep(0.01)
    workers = children()
    assert len(workers) >= 2  # (the pool's workers, and multiprocessing's resource tracker)
    sweep.kill()
    sweep.wait()
    deadline = time.monotonic() + 20
    alive = workers
    while alive and time.monotonic() < deadline:
        time.sleep(0.2)
        alive = [pid for pid in alive if _running(pid)]
    assert not alive, f"processes of the killed sweep still running: {alive}"


def _running(pid: int) -> bool:
    """Whether ``pid`` is a live process (a zombie, ended but not reaped, is not)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


def test_an_interrupt_while_the_tables_are_combined_is_recorded(tmp_path, monkeypatch):
    # Ctrl-C or a batch system's SIGTERM can land after the last session, while the run's
    # tables are written: the run is then interrupted, not left 'running'.
    import study.sweep as sweep

    def interrupted(folder, protocol):
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep, "_combine", interrupted)
    folder = tmp_path / "run"
    with pytest.raises(sweep.SweepInterrupted, match="stopped after 6 of 6 sessions"):
        run_protocol(small_protocol(), run_dir=folder, progress=False)
    status = sweep_status(folder)
    assert status.status == "interrupted" and status.done == 6
    assert f"to finish: study run {folder / 'protocol.toml'} --run-dir {folder}" in \
        status.report()
    monkeypatch.undo()
    result = run_protocol(small_protocol(), run_dir=folder, progress=False)
    assert result.skipped == 6 and sweep_status(folder).status == "complete"
    assert "to finish" not in sweep_status(folder).report()


def test_a_glance_at_the_lock_does_not_refuse_a_run_and_no_lock_is_no_failure(
        tmp_path, monkeypatch, capsys):
    import fcntl

    import study.sweep as sweep

    folder = tmp_path / "run"
    run_protocol(small_protocol(), run_dir=folder, progress=False)
    (folder / "sessions" / "b__001.parquet").unlink()
    # a `study status` holding the lock for an instant as the resume starts: the run waits
    with open(folder / sweep.LOCK_FILE) as glance:
        fcntl.flock(glance, fcntl.LOCK_SH | fcntl.LOCK_NB)
        release = threading.Timer(0.2, fcntl.flock, (glance, fcntl.LOCK_UN))
        release.start()
        assert run_protocol(small_protocol(), run_dir=folder, progress=False).skipped == 5
        release.join()
    # a file system without locks (NFS without its lock daemon): warned, and the run goes on
    def no_locks(handle, operation):
        raise OSError(errno.ENOLCK, os.strerror(errno.ENOLCK))

    monkeypatch.setattr(sweep.fcntl, "flock", no_locks)
    other = tmp_path / "nolock"
    assert run_protocol(small_protocol(), run_dir=other, progress=False).summary is not None
    err = capsys.readouterr().err
    assert f"study: {other / sweep.LOCK_FILE}: cannot lock it here (No locks available); " \
           "running without the lock" in err, err
    assert sweep_status(other).status == "complete" and sweep_status(other).in_progress is None


def test_a_shipped_recording_lands_in_a_folder_no_session_has_written_to(tmp_path):
    """A worker that ships its session's files (a Dask worker) writes nothing into the run
    folder: the first session to land may be the recorded one, with no sessions/ folder yet
    (it failed so, now and then, depending on which worker finished first)."""
    from study.sweep import Job, _write_session, recording_plan, run_job

    protocol = small_protocol(problems=20)
    job = Job(0, 0)  # (experiment 0 is recorded in full)
    plan = recording_plan(protocol, job, tmp_path / "worker")
    tables = run_job(protocol, job, plan, ship_files=True)
    assert not (tmp_path / "worker").exists()  # nothing written where the run folder would be
    folder = tmp_path / "run"
    folder.mkdir()
    _write_session(folder, protocol, job, tables)
    [rrd] = tables["files"]
    assert (folder / "sessions" / rrd).read_bytes() == tables["files"][rrd]
    assert (folder / "sessions" / "a__000.parquet").is_file()


def test_an_interrupt_a_finalizer_swallowed_is_delivered_again(capsys):
    # A signal handler runs inside a finalizer too (a Rerun stream collected after its
    # session), where Python prints the KeyboardInterrupt as ignored and goes on: a SIGTERM
    # was lost there, and the sweep ran to its end (seen as a flaky test of SIGTERM).
    from study.backends import interrupt_on, raise_pending_interrupt

    class Finalized:
        def __del__(self):
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(10_000):  # (the handler runs between these bytecodes)
                pass

    went_on = []
    with pytest.raises(KeyboardInterrupt):
        with interrupt_on(signal.SIGTERM):
            Finalized()  # collected at once
            went_on.append("past the finalizer")  # as Python goes on
            raise_pending_interrupt()  # where the sweep looks, between sessions
            went_on.append("past the sweep's check")
    assert went_on == ["past the finalizer"]
    assert "Exception ignored" not in capsys.readouterr().err
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def _a_run_to_finish(tmp_path: Path, edit) -> Path:
    """A run of :func:`small_protocol` with session b__002 taken out (a resume runs it), its
    run.json changed by ``edit`` (given the record as a dict); returns the run folder."""
    folder = tmp_path / "run"
    run_protocol(small_protocol(), run_dir=folder, progress=False)
    for path in (folder / "sessions").glob("b__002*"):
        path.unlink()
    record = json.loads((folder / "run.json").read_text())
    edit(record)
    (folder / "run.json").write_text(json.dumps(record))
    return folder


def test_a_resume_with_other_package_versions_says_so_and_keeps_those_it_started_with(
        tmp_path, capsys):
    import numpy

    folder = _a_run_to_finish(tmp_path, lambda record: record["versions"].update(numpy="1.0.0"))
    run_protocol(small_protocol(), run_dir=folder, progress=True)
    assert (f"small: this run started with other versions (numpy 1.0.0 -> {numpy.__version__}); "
            f"its sessions may not all give what one version would") in capsys.readouterr().err
    record = json.loads((folder / "run.json").read_text())
    assert record["versions_before"]["numpy"] == "1.0.0"
    assert record["versions"]["numpy"] == numpy.__version__


def test_an_interrupt_that_arrived_leaves_nothing_behind_for_the_next(tmp_path):
    # Delivered and handled inside (as the sweep turns it into SweepInterrupted, study live
    # into LiveInterrupted), it must not stop the next sweep of the process, nor leave its
    # hook in place of one set inside (Dask's quieting, kept for the process's exit).
    from study.backends import interrupt_on

    with interrupt_on(signal.SIGTERM):
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(10_000):
                pass
        except KeyboardInterrupt:
            pass
    assert run_protocol(small_protocol(), out=tmp_path, progress=False).skipped == 0
    before = sys.unraisablehook

    def kept(report):
        before(report)

    with interrupt_on(signal.SIGTERM):
        sys.unraisablehook = kept
    assert sys.unraisablehook is kept
    sys.unraisablehook = before


def test_pool_restarts_count_over_every_attempt(tmp_path):
    # Each attempt starts a pool of its own: a resume wrote its own count over the earlier.
    # (as if workers had died twice in the first attempt)
    folder = _a_run_to_finish(tmp_path, lambda record: record.update(pool_restarts=2))
    assert run_protocol(small_protocol(), run_dir=folder, workers=2, progress=False).skipped == 5
    assert json.loads((folder / "run.json").read_text())["pool_restarts"] == 2
