"""Every command, in-process with tiny budgets, and once through the installed script."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from study.cli import main
from study.errors import study_command, study_hint
from tests.conftest import PROTOCOLS


def test_run_with_the_embedded_default(tmp_path, capsys):
    code = main(["run", "--out", str(tmp_path), "--experiments", "2", "--problems", "30",
                 "--quiet"])
    out = capsys.readouterr().out
    assert code == 0
    assert "quickstart: 4 condition(s) x 2 experiment(s) x 30 problems" in out
    for condition in ("none", "pre-10", "passive-10", "anytime-10"):
        assert f"| {condition} | 2 |" in out
    # what the ± means (the README's baseline table gives sd: the two were easily mixed up)
    assert "(mean over experiments ± the half-width of its 95% confidence interval" in out
    folder = next(tmp_path.iterdir())
    assert f"Results: {folder}" in out
    # one recorded session per condition, in the protocol's order, and how to open one
    assert (f"Sessions to replay in the Rerun viewer (none__000, pre-10__000, passive-10__000, "
            f"anytime-10__000): study replay {folder} --session anytime-10__000") in out
    assert (folder / "problems.parquet").is_file()
    # the run leaves its figures and report, even when too short for moving averages
    assert f"Report and figures: {folder / 'analysis' / 'report.md'}" in out
    figures = {p.name for p in (folder / "analysis").glob("*.png")}
    assert {"fig6_steps_to_food.png", "fig8_taught_share.png", "clock_steps_to_food.png",
            "pareto.png"} <= figures


def test_run_a_protocol_file_in_parallel(tmp_path, capsys):
    code = main(["run", str(PROTOCOLS / "woods2-xcs.toml"), "--out", str(tmp_path),
                 "--workers", "2", "--experiments", "2", "--problems", "20", "--seed", "9",
                 "--quiet", "--no-analyze"])
    assert code == 0
    assert next(tmp_path.iterdir()).name.startswith("woods2-xcs__seed9__")


def test_map_info_text_and_json(capsys):
    assert main(["map", "info", "woods2"]) == 0
    text = capsys.readouterr().out
    assert "15 rows x 30 columns" in text and "288" in text and "1.6875" in text
    assert main(["map", "info", "woods2", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == {
        "rows": 15, "cols": 30, "wrap": True, "free_cells": 288, "optimal_steps": 1.6875}


def test_map_info_on_a_bad_map(tmp_path, capsys):
    bad = tmp_path / "bad.txt"
    bad.write_text("..F\n.Z.\n")
    assert main(["map", "info", str(bad)]) == 2
    assert capsys.readouterr().err == (
        f"study: error: {bad}, line 2, column 2: unknown cell 'Z', expected one of . O Q F G\n")


def test_bad_arguments_exit_2(capsys):
    with pytest.raises(SystemExit) as info:
        main(["run", "--workers", "zero"])
    assert info.value.code == 2
    # one line, as every other error (argparse printed its usage lines first)
    assert capsys.readouterr().err == ("study run: error: argument --workers: expected an "
                                       "integer, found 'zero' (see 'study run --help')\n")


def test_the_installed_command_reports_errors_without_a_traceback(tmp_path):
    # The script sits beside the interpreter running the tests (the project's venv).
    study = Path(sys.executable).parent / "study"
    assert study.is_file(), f"the console script 'study' is not installed at {study}"
    bad = tmp_path / "bad.toml"
    bad.write_text('[learner]\nmu = "high"\n[[conditions]]\nname = "a"\n')
    done = subprocess.run([study, "run", str(bad)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stderr == (f"study: error: {bad}, line 2: learner.mu: expected a number, found "
                           f"a string 'high'\n")


def test_hints_name_the_study_command_as_it_can_be_typed_again(tmp_path, monkeypatch):
    # The README's install puts the script in .venv/bin, not on PATH: a hint saying just
    # 'study replay ...' would not run where the user is.
    script = Path(sys.executable).parent / "study"
    monkeypatch.setattr(sys, "argv", [str(script), "run"])
    monkeypatch.setenv("PATH", str(tmp_path))  # (no study there)
    assert study_command() == str(script)
    monkeypatch.setenv("PATH", str(script.parent))
    assert study_command() == "study"
    monkeypatch.setattr(sys, "argv", [str(Path(main.__code__.co_filename).parent /
                                          "__main__.py"), "run"])
    assert study_command() == f"{sys.executable} -m study"
    monkeypatch.setattr(sys, "argv", ["/somewhere/my-analysis.py"])  # a script using the library
    assert study_command() == "study"
    # a folder with a space in its path is quoted, so that the hint can be pasted as it is
    assert study_hint("run", Path("/my runs/r1") / "protocol.toml", "--run-dir",
                      Path("/my runs/r1")) == \
        "study run '/my runs/r1/protocol.toml' --run-dir '/my runs/r1'"
    # the run's last line, as the installed command prints it
    monkeypatch.setenv("PATH", str(tmp_path))
    done = subprocess.run([script, "run", "--out", str(tmp_path), "--experiments", "1",
                           "--problems", "10", "--quiet", "--no-analyze"], capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f": {script} replay {tmp_path}" in done.stdout.splitlines()[-1], done.stdout


def test_status_of_a_run_folder_and_its_resume(tmp_path, capsys):
    folder = tmp_path / "run"
    arguments = ["run", str(PROTOCOLS / "woods2-xcs.toml"), "--run-dir", str(folder),
                 "--experiments", "2", "--problems", "20", "--quiet", "--no-analyze"]
    assert main(arguments) == 0
    (folder / "sessions" / "no-teaching__001.parquet").unlink()  # as if the run had been cut
    capsys.readouterr()
    assert main(["status", str(folder)]) == 0
    out = capsys.readouterr().out
    assert "sessions   1 of 2 finished (50%)" in out and "backend    in-process" in out
    assert "  no-teaching     1 / 2" in out
    assert out.startswith(f"{folder}: woods2-xcs, incomplete")
    assert f"to finish: study run {folder / 'protocol.toml'} --run-dir {folder}" in out
    assert main(["status", str(folder), "--json"]) == 0
    status = json.loads(capsys.readouterr().out)
    assert status["done"] == 1 and status["total"] == 2 and status["by_condition"] == {
        "no-teaching": [1, 2]}
    assert main(arguments) == 0
    assert "(1 finished earlier)" in capsys.readouterr().out
    assert main(["status", str(folder)]) == 0
    assert "sessions   2 of 2 finished (100%)" in capsys.readouterr().out


def test_backend_options_that_do_not_go_together_exit_2(tmp_path, capsys):
    assert main(["run", "--cluster", "tcp://127.0.0.1:9", "--workers", "2",
                 "--out", str(tmp_path)]) == 2
    assert "an existing Dask cluster (tcp://127.0.0.1:9) has its own workers" in \
        capsys.readouterr().err
    assert main(["run", "--cluster", "local", "--viewer", "--out", str(tmp_path)]) == 2
    assert "--viewer streams sessions to one viewer" in capsys.readouterr().err
    assert main(["status", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("study: error: ") and "expected a run folder with protocol.toml" in err
    assert not any(tmp_path.iterdir())


def test_a_pattern_that_matches_several_runs_takes_the_newest(tmp_path, capsys):
    # `study replay runs/quickstart__seed1__*/` once the quickstart has run twice
    for _ in range(2):
        assert main(["run", "--out", str(tmp_path), "--experiments", "1", "--problems", "4",
                     "--quiet", "--no-analyze"]) == 0
    older, newer = sorted(tmp_path.iterdir())  # the second of one second is named ...-2
    capsys.readouterr()
    assert main(["replay", str(newer), str(older), "--check"]) == 0
    captured = capsys.readouterr()
    assert f"study: 2 folders given; using the newest, {newer}" in captured.err
    # the protocol's first condition (it was the alphabetically first, anytime-10)
    assert "none__000: 4 problems" in captured.out
    assert "other recorded sessions here: pre-10__000, passive-10__000, anytime-10__000" \
        in captured.out
    assert main(["status", str(older), str(newer)]) == 0
    assert capsys.readouterr().out.startswith(f"{newer}: quickstart, complete")
    # the pattern quoted, so that no shell expanded it: expanded here as the shell would
    assert main(["status", str(tmp_path / "quickstart__seed1__*")]) == 0
    captured = capsys.readouterr()
    assert f"using the newest, {newer}" in captured.err
    assert captured.out.startswith(f"{newer}: quickstart, complete")
    assert main(["status", str(tmp_path / "table1__*")]) == 2
    assert (f"{tmp_path / 'table1__*'}: expected a run folder or file, found nothing that "
            f"matches this pattern") in capsys.readouterr().err
    # a folder that is no run ranks below the runs, however new; a run's sessions folder
    # keeps the protocol's order
    (tmp_path / "notes").mkdir()
    assert main(["replay", str(tmp_path / "notes"), str(older), "--check"]) == 0
    assert f"using the newest, {older}" in capsys.readouterr().err
    assert main(["replay", str(newer / "sessions"), "--check"]) == 0
    assert capsys.readouterr().out.startswith("none__000: 4 problems")
    # files are not guessed between
    table = newer / "sessions" / "none__000.events.parquet"
    assert main(["export", str(table), str(table)]) == 2
    assert "expected one file or folder, found 2" in capsys.readouterr().err


def test_replay_without_a_display_says_what_works_instead(tmp_path, capsys, monkeypatch):
    assert main(["run", "--out", str(tmp_path), "--experiments", "1", "--problems", "4",
                 "--quiet", "--no-analyze"]) == 0
    folder = next(tmp_path.iterdir())
    for name in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    capsys.readouterr()
    assert main(["replay", str(folder)]) == 2
    err = capsys.readouterr().err
    assert "no display here (DISPLAY and WAYLAND_DISPLAY are unset): the Rerun viewer cannot " \
           "open a window" in err and "--screenshot FILE.png" in err
    assert "opened" not in err


def test_a_live_session_without_a_display_is_refused(capsys, monkeypatch):
    for name in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET", "SDL_VIDEODRIVER"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    assert main(["live", str(PROTOCOLS / "live.toml"), "--participant", "P01"]) == 2
    assert "a live session needs a screen the participant can see" in capsys.readouterr().err


def test_a_display_that_cannot_be_reached_is_refused_not_waited_on(tmp_path):
    # DISPLAY names an X server that is not there: SDL falls back to a window nobody sees, and
    # the session would wait for ever at its first screen. (A process of its own: SDL is set up
    # once per process, and the tests' is the dummy driver.)
    env = {k: v for k, v in os.environ.items()
           if k not in ("SDL_VIDEODRIVER", "WAYLAND_DISPLAY", "WAYLAND_SOCKET")}
    env.update(DISPLAY=":987", SDL_AUDIODRIVER="dummy")
    done = subprocess.run([sys.executable, "-m", "study", "live", "protocols/live.toml",
                           "--participant", "P01", "--out", str(tmp_path)], env=env,
                          capture_output=True, text=True, timeout=120,
                          cwd=Path(__file__).parent.parent)
    assert done.returncode == 2, done.stderr
    assert "study: error: no display could be reached (DISPLAY=':987'" in done.stderr
    assert "Traceback" not in done.stderr and not any(tmp_path.iterdir())


def test_a_closed_stdout_ends_the_command_quietly(tmp_path):
    # `study ... | head`: the reader is gone before the command writes
    read, write = os.pipe()
    os.close(read)
    try:
        done = subprocess.run([sys.executable, "-m", "study", "map", "info", "woods2"],
                              stdout=write, stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(write)
    assert done.returncode == 141
    assert done.stderr == ""


def test_export_of_a_session_recorded_for_the_load_only_says_so(tmp_path, capsys):
    assert main(["run", "--out", str(tmp_path), "--experiments", "2", "--problems", "6",
                 "--quiet", "--no-analyze"]) == 0
    folder = next(tmp_path.iterdir())
    capsys.readouterr()
    assert main(["export", str(folder), "--session", "pre-10__001"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("pre-10__001: the teacher's events only (")
    assert "steps and problems are recorded in full sessions, see [recording]); the session " \
           "ended normally" in out


def test_a_viewer_to_spawn_needs_a_display(tmp_path, capsys, monkeypatch):
    for name in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    assert main(["run", "--viewer", "--out", str(tmp_path), "--problems", "4"]) == 2
    assert "--viewer cannot open a Rerun viewer window" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())  # refused before a run folder was made


def test_a_file_that_cannot_be_written_ends_in_one_line(tmp_path, capsys, monkeypatch):
    occupied = tmp_path / "a-file"
    occupied.write_text("not a folder")
    # a folder option naming a file: said before any work
    for command, what in ((["run", "--out", str(occupied), "--quiet"], "to make the run folder in"),
                          (["analyze", str(tmp_path), "--out", str(occupied)],
                           "for the figures and report")):
        assert main(command) == 2
        assert capsys.readouterr().err == (f"study: error: --out {occupied}: expected a folder "
                                           f"{what}, found a file\n")
    # ... but --out is not looked at where --run-dir says where the run goes
    (tmp_path / "here").mkdir()
    (tmp_path / "here" / "runs").write_text("a file called runs")
    monkeypatch.chdir(tmp_path / "here")
    assert main(["run", "--run-dir", str(tmp_path / "mine"), "--experiments", "1", "--problems",
                 "5", "--quiet", "--no-analyze"]) == 0
    capsys.readouterr()
    # a folder that cannot be made: the system's words, with the path, in one line
    code = main(["run", "--out", str(occupied / "runs"), "--experiments", "1", "--problems",
                 "5", "--quiet", "--no-analyze"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith(f"study: error: {occupied}") and "Not a directory" in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert occupied.read_text() == "not a folder"


def test_study_traceback_shows_where_a_file_error_came_from(tmp_path, monkeypatch):
    occupied = tmp_path / "a-file"
    occupied.write_text("not a folder")
    monkeypatch.setenv("STUDY_TRACEBACK", "1")
    with pytest.raises(NotADirectoryError) as raised:
        main(["run", "--out", str(occupied / "runs"), "--experiments", "1", "--problems", "5",
              "--quiet", "--no-analyze"])
    assert raised.value.filename is not None and str(occupied) in raised.value.filename
    assert occupied.read_text() == "not a folder"


@pytest.mark.parametrize("value", ["nan", "-5", "inf", "many"])
def test_analyze_takes_a_target_that_can_be_reached(tmp_path, capsys, value):
    with pytest.raises(SystemExit) as exit_:
        main(["analyze", str(tmp_path), f"--target-steps={value}"])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and "argument --target-steps: expected a" in err, err


def test_export_writes_over_nothing_in_a_run_folder(tmp_path, capsys):
    assert main(["run", "--out", str(tmp_path), "--experiments", "1", "--problems", "10",
                 "--quiet", "--no-analyze"]) == 0
    folder = next(tmp_path.iterdir())
    capsys.readouterr()
    for taken in (folder / "problems.parquet", folder / "protocol.toml", folder / "run.json",
                  folder / "sessions" / "pre-10__000.parquet"):
        before = taken.read_bytes()
        code = main(["export", str(folder), "--session", "none__000", "--out", str(taken)])
        assert code == 2 and "that file holds what was recorded" in capsys.readouterr().err
        assert taken.read_bytes() == before
    # a new file there, and an earlier export, are fine - again and again
    for _ in range(2):
        assert main(["export", str(folder), "--session", "none__000", "--out",
                     str(folder / "none.csv")]) == 0
        assert main(["export", str(folder), "--session", "none__000"]) == 0
    # nor another run folder's files (a glob that took the newest run, --out the older one's)
    other = tmp_path / "other-run"
    shutil.copytree(folder, other)
    for taken in (other / "problems.parquet", other / "sessions" / "none__000.parquet",
                  other / "sessions" / "none__000.events.parquet", other / "summary.csv"):
        before = taken.read_bytes()
        fmt = taken.suffix.removeprefix(".")
        code = main(["export", str(folder), "--session", "none__000", "--format", fmt, "--out",
                     str(taken)])
        assert code == 2 and "that file holds what was recorded" in capsys.readouterr().err
        assert taken.read_bytes() == before
    # nor through a link to a recorded file, whatever the link is called
    for link, taken in ((tmp_path / "x.parquet", other / "sessions" / "none__000.events.parquet"),
                        (tmp_path / "mine.events.csv", other / "run.json")):
        link.symlink_to(taken)
        before = taken.read_bytes()
        assert main(["export", str(folder), "--session", "none__000", "--out", str(link)]) == 2
        assert "that file holds what was recorded" in capsys.readouterr().err
        assert taken.read_bytes() == before
        link.unlink()
    # an --out named for another format than the one written: refused, nothing written
    victim = tmp_path / "mine.toml"
    victim.write_text("name = 'mine'\n")
    for out, fmt in ((victim, "csv"), (tmp_path / "x.parquet", "csv"), (tmp_path / "x.csv",
                                                                         "parquet")):
        code = main(["export", str(folder), "--session", "none__000", "--format", fmt, "--out",
                     str(out)])
        err = capsys.readouterr().err
        assert code == 2 and f"expected a name ending .{fmt} for --format {fmt}, found " \
            f"'{out.name}'" in err, err
    assert victim.read_text() == "name = 'mine'\n" and not (tmp_path / "x.parquet").exists()
    # without --format, the format follows the --out name (in either case)
    assert main(["export", str(folder), "--session", "none__000", "--out",
                 str(tmp_path / "x.parquet")]) == 0
    assert len(pd.read_parquet(tmp_path / "x.parquet")) > 0
    assert main(["export", str(folder), "--session", "none__000", "--out",
                 str(tmp_path / "X.CSV")]) == 0
    assert len(pd.read_csv(tmp_path / "X.CSV")) > 0
    capsys.readouterr()
    # a stream (a pipe, /dev/stdout) has no name to misread: the table alone goes down it
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    reader = subprocess.Popen(["cat", str(fifo)], stdout=subprocess.PIPE, text=True)
    assert main(["export", str(folder), "--session", "none__000", "--out", str(fifo)]) == 0
    assert reader.communicate(timeout=60)[0].startswith("session,seq,sim_time,")
    captured = capsys.readouterr()
    assert captured.out == "" and f"wrote {fifo}" in captured.err
    (folder / "analysis").mkdir(exist_ok=True)
    (folder / "analysis" / "mine.parquet").write_bytes(b"not recorded")
    for force, code in (([], 2), (["--force"], 0)):  # (not recorded, but not an export either)
        assert main(["export", str(folder), "--session", "none__000", "--format", "parquet",
                     "--out", str(folder / "analysis" / "mine.parquet"), *force]) == code
    # a hidden copy of a cut recording (replay leaves one) is no session to replay
    (folder / "sessions" / ".none__000.cut.rrd").write_bytes(b"")
    capsys.readouterr()
    assert main(["run", "--run-dir", str(folder), "--experiments", "1", "--problems", "10",
                 "--quiet", "--no-analyze"]) == 0
    out = capsys.readouterr().out
    assert "Sessions to replay in the Rerun viewer (none__000, pre-10__000" in out
    assert ".cut" not in out


def test_run_options_beyond_what_a_protocol_may_hold_are_named(tmp_path, capsys):
    for option, value, limit in (("--experiments", 100_001, 100_000),
                                 ("--problems", 100_000_001, 100_000_000)):
        assert main(["run", "--out", str(tmp_path), option, str(value), "--quiet"]) == 2
        assert capsys.readouterr().err.startswith(
            f"study: error: {option}: expected an integer in 1..{limit}, found {value}")
    assert not any(tmp_path.iterdir())


def test_a_run_too_short_for_the_summary_says_why_it_is_empty(tmp_path, capsys):
    assert main(["run", "--out", str(tmp_path), "--experiments", "1", "--problems", "1",
                 "--quiet"]) == 0  # (and its analysis, of a run with nothing to compare)
    out = capsys.readouterr().out
    assert "|---|---:|---:|---:|---:|---:|\n\n(no exploit problem yet: the summary is of the " \
           "exploit problems, every second one from problem 1)" in out, out
    assert "Report and figures: " in out
    claims = pd.read_csv(next(tmp_path.iterdir()) / "analysis" / "claims.csv").set_index("key")
    assert claims.loc["error", "verdict"] == "not testable with this run"
    # two problems, one experiment: an exploit problem to compare, but no test
    assert main(["run", "--out", str(tmp_path / "two"), "--experiments", "1", "--problems", "2",
                 "--quiet"]) == 0
    claims = pd.read_csv(next((tmp_path / "two").iterdir()) / "analysis" / "claims.csv")
    error = claims.set_index("key").loc["error"]
    assert error["verdict"] == "not testable with this run"
    assert "Not tested (fewer than two experiments): pre-10 over the first 1 exploit problems" \
        in error["why"]


def test_a_screenshot_is_named_png_before_anything_runs(tmp_path, capsys):
    # (the viewer writes PNG only: another name failed late, with an empty file left)
    for name in ("shot.jpg", "shot"):
        assert main(["replay", str(tmp_path), "--screenshot", str(tmp_path / name)]) == 2
        assert capsys.readouterr().err == (f"study: error: --screenshot {tmp_path / name}: "
                                           f"expected a .png file name, found '{name}'\n")
        assert not (tmp_path / name).exists()


def test_a_viewer_that_fails_at_once_is_an_error(tmp_path, capsys, monkeypatch):
    # DISPLAY names an X server that is not there: the real Rerun viewer ends at once with its
    # own error, and replay says so with exit 2 instead of 'opened'.
    assert main(["run", "--out", str(tmp_path), "--experiments", "1", "--problems", "10",
                 "--quiet", "--no-analyze"]) == 0
    folder = next(tmp_path.iterdir())
    capsys.readouterr()
    for name in ("WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("DISPLAY", ":987")
    monkeypatch.setattr(sys, "platform", "linux")
    assert main(["replay", str(folder)]) == 2
    captured = capsys.readouterr()
    assert "study: error: the Rerun viewer could not open " in captured.err, captured.err
    assert "opened" not in captured.out
