"""The ``study`` command: run experiments, analyse, replay and export them, inspect maps.

Every user mistake ends with one line on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import glob
import json
import math
import os
import re
import select
import signal
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

from study.errors import ConfigError, StudyError, os_error_text, study_hint, traceback_wanted

DEFAULT_PROTOCOL = "quickstart"


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors in one line like every other error of the command."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="study",
        description="ics-study: the Interactive Classifier System and the teacher's load.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = commands.add_parser("run", help="run an experiment protocol into a run folder",
                              description="Run every condition x experiment of a protocol.")
    run.add_argument("protocol", nargs="?", default=DEFAULT_PROTOCOL,
                     help=f"a protocol TOML file or a built-in protocol name "
                          f"(default: the embedded '{DEFAULT_PROTOCOL}')")
    run.add_argument("--out", type=Path, default=Path("runs"),
                     help="folder that receives the run folder (default: runs)")
    run.add_argument("--workers", type=_positive_int, default=None,
                     help="parallel worker processes (default: 1; with --cluster local: one "
                          "per CPU); results are identical")
    run.add_argument("--cluster", default=None, metavar="ADDRESS",
                     help="run the sessions on the Dask scheduler at ADDRESS (default: "
                          "$DASK_SCHEDULER_ADDRESS if set), or 'local' to start a Dask cluster "
                          "here; needs ics-study[cluster]")
    run.add_argument("--run-dir", type=Path, default=None, metavar="RUN_DIR",
                     help="run into this folder; if it holds an earlier run of the same "
                          "protocol, only the sessions still missing run (resume)")
    run.add_argument("--seed", type=_non_negative_int, default=None,
                     help="override the protocol's seed")
    run.add_argument("--experiments", type=_positive_int, default=None,
                     help="override the number of experiments (e.g. for a quick try)")
    run.add_argument("--problems", type=_positive_int, default=None,
                     help="override the number of problems per experiment")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument("--no-analyze", dest="analyze", action="store_false",
                     help="skip the figures and report (study analyze) after the run")
    run.add_argument("--viewer", nargs="?", const="spawn", default=None, metavar="URL",
                     help="also stream the fully recorded sessions to a Rerun viewer (spawned, "
                          "or at this gRPC URL); needs --workers 1")

    status = commands.add_parser("status", help="how far the sweep in a run folder is",
                                 description="Count the finished sessions of a run folder, by "
                                             "condition, and list the failed ones.")
    status.add_argument("run_dir", type=Path, nargs="+", metavar="RUN_DIR",
                        help="a run folder made by 'study run' (of several, the newest)")
    status.add_argument("--json", action="store_true", help="print one JSON object")

    analyze = commands.add_parser("analyze", help="figures, tables and a report of a run folder",
                                  description="Turn a run folder into figures (PNG), tables "
                                              "(CSV) and a Markdown report with the paper's "
                                              "claims beside what the run measured.")
    analyze.add_argument("run_dir", type=Path, nargs="+", metavar="RUN_DIR",
                         help="a run folder made by 'study run' (of several, the newest)")
    analyze.add_argument("--out", type=Path, default=None,
                         help="where to write (default: RUN_DIR/analysis)")
    analyze.add_argument("--target-steps", type=_positive_float, default=None,
                         help="early steps to food to find the cheapest timing and budget for "
                              "(default: 25%% fewer than no teaching)")

    replay = commands.add_parser("replay", help="open a recorded session in the Rerun viewer",
                                 description="Open a session's Rerun recording in the viewer "
                                             "(or render it once to a PNG).")
    replay.add_argument("session", type=Path, nargs="+", metavar="SESSION",
                        help="an .rrd or event table, a session folder, or a run folder (of "
                             "several run folders, the newest)")
    replay.add_argument("--session", dest="name", default=None,
                        help="which session of a run folder (default: its first recorded one)")
    replay.add_argument("--screenshot", type=Path, default=None,
                        help="render once in the viewer and save this PNG (headless: xvfb-run)")
    replay.add_argument("--check", action="store_true",
                        help="only check the recording and say how far it goes")

    export = commands.add_parser("export", help="write a session's event table as CSV or "
                                                "Parquet",
                                 description="Write a session's event table as CSV or Parquet, "
                                             "beside the session or to --out; never over a "
                                             "recorded file.")
    export.add_argument("session", type=Path, nargs="+", metavar="SESSION",
                        help="an event table or journal, a session folder, or a run folder (of "
                             "several run folders, the newest)")
    export.add_argument("--session", dest="name", default=None,
                        help="which session of a run folder (default: its first recorded one)")
    export.add_argument("--format", choices=["csv", "parquet"], default=None,
                        help="default: as the --out file's name ends (.parquet), else csv")
    export.add_argument("--out", type=Path, default=None,
                        help="the file to write, named .csv or .parquet (default: beside the "
                             "session, NAME.events.csv or NAME.export.parquet)")
    export.add_argument("--force", action="store_true",
                        help="write over an existing --out that is not an earlier export (never "
                             "over a recorded file)")

    live = commands.add_parser("live", help="a participant teaches the robot with a joystick",
                               description="Run the protocol's conditions with a person at a "
                                           "joystick (or the keyboard), in real time.")
    live.add_argument("protocol", help="a protocol TOML file")
    live.add_argument("--participant", required=True, help="participant ID, e.g. P07 (its "
                                                            "number sets the condition order)")
    live.add_argument("--out", type=Path, default=Path("live"),
                      help="folder that receives the session folders (default: live)")
    live.add_argument("--speed", type=float, default=1.0,
                      help="clock speed (1: real time; more for demos and tests)")
    live.add_argument("--from-part", type=_positive_int, default=1, metavar="N",
                      help="start at part N of the participant's order (to go on after a run "
                           "that was cut short; default: 1)")

    calibrate = commands.add_parser("calibrate", help="fit a simulated teacher to recorded "
                                                      "sessions",
                                    description="Fit reaction times, lapse rate and attention "
                                                "from recorded sessions; write a teacher "
                                                "configuration for simulated protocols.")
    calibrate.add_argument("sessions", nargs="+", type=Path,
                           help="session folders, event tables, or run folders")
    calibrate.add_argument("--out", type=Path, default=Path("calibrated-teacher.toml"),
                           help="the teacher configuration to write")
    calibrate.add_argument("--name", type=_teacher_name, default="calibrated",
                           help="the teacher's name (letters, digits, '_', '-')")
    calibrate.add_argument("--force", action="store_true",
                           help="write over an existing --out file (never over a recorded "
                                "one)")

    maps = commands.add_parser("map", help="inspect maps")
    map_commands = maps.add_subparsers(dest="map_command", required=True, metavar="SUBCOMMAND")
    info = map_commands.add_parser("info", help="size, wrap, blank cells and optimal steps")
    info.add_argument("map", help="a built-in map name (woods2) or a map file")
    info.add_argument("--json", action="store_true", help="print one JSON object")
    return parser


def _positive_int(text: str) -> int:
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, found {value}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, found '{text}'") from None
    if not 0 < value < math.inf:
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, found {text}")
    return value


def _teacher_name(text: str) -> str:
    # written as the bare key of [teachers.NAME]: a '.', a space or a quote would change or break it
    if not re.fullmatch(r"[A-Za-z0-9_-]+", text):
        raise argparse.ArgumentTypeError(f"expected letters, digits, '_' or '-', found '{text}'")
    return text


def _non_negative_int(text: str) -> int:
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, found {value}")
    return value


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, found '{text}'") from None


_RUN_STAMP = re.compile(r"__(\d{8}-\d{6})(?:-(\d+))?$")


def _newest(paths: list[Path]) -> Path:
    """The one folder a command works on, where a pattern such as ``runs/quickstart__seed1__*/``
    matched several: the newest run (by the time in its name, else by modification time).

    A pattern that reaches here unexpanded (quoted, or from a shell that does not expand) is
    expanded here, as the shell would have.
    """
    paths = [match for path in paths for match in _expanded(path)]
    if len(paths) == 1:
        return paths[0]
    if not all(path.is_dir() for path in paths):
        raise StudyError(f"expected one file or folder, found {len(paths)}: "
                         f"{' '.join(str(path) for path in paths)}")
    def age(path: Path) -> tuple[str, int, float]:
        # run folders by the time in their name (a folder without one ranks below them)
        stamp = _RUN_STAMP.search(path.resolve().name)
        if stamp is None:
            return "", 0, path.stat().st_mtime
        return stamp.group(1), int(stamp.group(2) or 1), path.stat().st_mtime

    newest = max(paths, key=age)
    print(f"study: {len(paths)} folders given; using the newest, {newest}", file=sys.stderr)
    return newest


def _check_folder_option(option: str, folder: Path | None, what: str) -> None:
    """A folder option (made if missing) that names a file is said so before any work."""
    if folder is not None and folder.exists() and not folder.is_dir():
        raise StudyError(f"{option} {folder}: expected a folder {what}, found a file")


def _expanded(path: Path) -> list[Path]:
    """``path``, or the paths its pattern matches when it is a pattern naming nothing."""
    text = str(path)
    if path.exists() or not any(char in text for char in "*?["):
        return [path]
    matches = sorted(glob.glob(text))
    if not matches:
        raise StudyError(f"{text}: expected a run folder or file, found nothing that matches "
                         f"this pattern")
    return [Path(match) for match in matches]


def _cmd_run(args: argparse.Namespace) -> int:
    from study.backends import interrupt_on
    from study.protocol import load_protocol
    from study.results import format_summary
    from study.sweep import run_protocol

    protocol = load_protocol(args.protocol)
    if args.run_dir is None:  # (with --run-dir, --out and its default are not used)
        _check_folder_option("--out", args.out, "to make the run folder in")
    overrides = {k: v for k, v in (("seed", args.seed), ("experiments", args.experiments),
                                   ("problems", args.problems)) if v is not None}
    if overrides:
        try:
            protocol = dataclasses.replace(protocol, **overrides)
        except ConfigError as exc:  # (the option, not the protocol's key, was out of range)
            raise StudyError(f"--{exc}") from None
    # SIGTERM stops a sweep as Ctrl-C does: a batch system cancels a job with it (scancel,
    # timeout), and run.json should then say "interrupted", not "running", and the command
    # say how to finish.
    with interrupt_on(signal.SIGTERM):
        result = run_protocol(protocol, out=args.out, run_dir=args.run_dir,
                              workers=args.workers, cluster=args.cluster,
                              progress=not args.quiet, viewer=args.viewer)
    resumed = f" ({result.skipped} finished earlier)" if result.skipped else ""
    print(f"\n{protocol.name}: {len(protocol.conditions)} condition(s) x "
          f"{protocol.experiments} experiment(s) x {protocol.problems} problems "
          f"in {result.seconds:.1f} s{resumed}\n")
    print(format_summary(result.summary))
    print(f"\nResults: {result.folder}")
    replay = _recorded_sessions(result.folder)
    if replay:
        shown = ", ".join(replay[:4]) + (f" and {len(replay) - 4} more" if len(replay) > 4 else "")
        print(f"Sessions to replay in the Rerun viewer ({shown}): "
              f"{study_hint('replay', result.folder, '--session', replay[-1])}")
    if args.analyze:
        from analysis.report import analyze

        analysis = analyze(result.folder)
        print(f"Report and figures: {analysis.report}")
    return 0


def _recorded_sessions(folder: Path) -> list[str]:
    """The sessions of a run folder that have a Rerun recording, in the protocol's order."""
    from study.recording.files import locate

    try:
        files = locate(folder)
    except StudyError:  # (nothing recorded in full)
        return []
    return [name for name in (files.name, *files.others)
            if (folder / "sessions" / f"{name}.rrd").is_file()]


def _cmd_status(args: argparse.Namespace) -> int:
    from study.sweep import sweep_status

    status = sweep_status(_newest(args.run_dir))
    if args.json:
        fields = dataclasses.asdict(status)
        fields["folder"] = str(status.folder)
        print(json.dumps(fields))
    else:
        print(status.report())
    return 0


def _cmd_analyze(args: argparse.Namespace) -> int:
    from analysis.report import analyze

    _check_folder_option("--out", args.out, "for the figures and report")
    result = analyze(_newest(args.run_dir), args.out, args.target_steps)
    if result.cut_short:
        print(result.cut_short)
    for claim in result.claims:
        print(f"{claim.verdict:>28s}  {claim.claim}")
    print(f"\nReport: {result.report}")
    print(f"Figures: {', '.join(p.name for p in result.figures)}")
    return 0


def _cmd_replay(args: argparse.Namespace) -> int:
    from study.recording.files import (
        locate,
        open_viewer,
        read_rrd,
        screenshot,
        session_status,
    )

    if args.screenshot is not None and args.screenshot.suffix.lower() != ".png":
        # (the viewer writes PNG only, and fails late, leaving an empty file, on other names)
        raise StudyError(f"--screenshot {args.screenshot}: expected a .png file name, found "
                         f"'{args.screenshot.name}'")
    files = locate(_newest(args.session), args.name)
    if files.rrd is None:
        raise StudyError(f"session {files.name}: expected a Rerun recording ({files.name}.rrd), "
                         f"found none (only the sessions [recording] full names record every "
                         f"step and a Rerun recording - by default experiment 0 of each "
                         f"condition - and none with [recording] rerun = false)")
    summary = read_rrd(files.rrd)
    # (what is opened is the .rrd: the status, of the table, says where the two differ)
    print(session_status(files, summary))
    if summary.truncated:
        after_end = " after the session's end" if summary.complete else ""
        print(f"its recording was cut mid-write{after_end}: "
              + ("its readable part was checked" if args.check
                 else f"opening the readable part, {summary.readable}"))
    elif summary.complete and not summary.footer:
        print("its recording was not closed (no footer: the process writing it was stopped "
              "after the session's end), so the viewer reads it whole")
    if files.others:
        print(f"other recorded sessions here: {', '.join(files.others)} (--session NAME)")
    if args.check:
        summary.discard_copy()  # (no viewer will read it)
        return 0
    if args.screenshot is not None:
        try:
            print(f"screenshot: {screenshot(summary.readable, args.screenshot)}")
        finally:
            summary.discard_copy()  # (the viewer has read it and is gone)
        return 0
    open_viewer(summary.readable)
    print(f"opened {summary.readable} in the Rerun viewer")
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from study.atomic import is_stream
    from study.recording.files import export_events, locate, session_status

    files = locate(_newest(args.session), args.name)
    # written to a stream (--out /dev/stdout, a pipe): what is said goes beside it, to stderr
    said = sys.stderr if args.out is not None and is_stream(args.out) else sys.stdout
    print(session_status(files), file=said)
    print(f"wrote {export_events(files, args.format, args.out, force=args.force)}", file=said)
    return 0


def _cmd_live(args: argparse.Namespace) -> int:
    from study.backends import interrupt_on
    from study.live.app import LiveInterrupted, run_live
    from study.protocol import load_protocol
    from study.teaching import TeacherConfig, TeacherKind, Timing

    protocol = load_protocol(args.protocol)
    if not 0 < args.speed < math.inf:  # (NaN fails both; an endless speed has no real time)
        raise StudyError(f"--speed: expected a finite number > 0, found {args.speed}")
    _check_live_out(args.out)
    from study.live.app import participant_order

    order = participant_order(protocol, args.participant, args.from_part)
    # (a teacher left at the default is no one's choice; one set to a simulated kind - a
    # protocol for `study run` - is easily the wrong file here)
    simulated = [f"'{c.name}' ({c.teaching.teacher.kind.value})" for c in protocol.conditions
                 if c.teaching.timing is not Timing.NONE
                 and c.teaching.teacher.kind is not TeacherKind.JOYSTICK
                 and c.teaching.teacher != TeacherConfig()]
    if simulated:
        print(f"study: note: the person teaches every condition; the simulated teachers of "
              f"{', '.join(simulated[:4])}{' ...' if len(simulated) > 4 else ''} are not used "
              f"(set kind = \"joystick\" to say so)", file=sys.stderr)
    if all(c.teaching.timing is Timing.NONE for c in protocol.conditions):
        # (a block of watching only can be meant - a baseline - but is easily a wrong file)
        print(f"study: note: no condition of '{protocol.name}' asks the person to teach: they "
              f"watch the robot learn alone, then answer the questionnaire", file=sys.stderr)
    earlier = sorted(p.name for p in args.out.glob(f"{glob.escape(args.participant)}__*")
                     if p.is_dir()) if args.out.is_dir() else []
    if earlier and args.from_part == 1:
        # (a participant ID given twice by mistake would mix two people's sessions; going on
        # with --from-part, the earlier parts are meant to be there)
        print(f"study: note: {args.out} already holds {len(earlier)} session(s) of participant "
              f"{args.participant} ({earlier[-1]}{', ...' if len(earlier) > 1 else ''}); this "
              f"run's go beside them", file=sys.stderr)
    names = ", ".join(protocol.conditions[i].name for i in order)
    print(f"participant {args.participant}: parts in order {names}"
          + (f" (from part {args.from_part})" if args.from_part != 1 else ""))
    interrupted = None
    # SIGTERM (a session ended from another terminal) stops it as Ctrl-C does
    with interrupt_on(signal.SIGTERM):
        try:
            folders = run_live(protocol, args.participant, args.out, speed=args.speed,
                               from_part=args.from_part)
        except LiveInterrupted as exc:
            folders, interrupted = exc.folders, exc
    for folder in folders:
        print(f"session: {folder}")
    # (the command that goes on repeats where the sessions go and at what speed: without them
    # a participant's parts would land in two folders)
    repeated = ([] if args.out == Path("live") else ["--out", str(args.out)]) + (
        [] if args.speed == 1.0 else ["--speed", repr(args.speed)])  # (not rounded)
    ended = live_ended_early(args.protocol, args.participant, args.from_part, len(order),
                             folders, repeated)
    if ended:
        print(ended)
    if interrupted is not None:
        raise interrupted  # (said as every interrupted command says it)
    return 0


def _check_live_out(out: Path) -> None:
    """Refuse an ``--out`` that cannot take session folders before the person starts (not
    after their first instruction screen), and one that is a recorded session or run itself
    (its sessions would be nested in another's record)."""
    from study.recording.files import is_run_folder

    if out.exists() and not out.is_dir():
        raise StudyError(f"--out {out}: expected a folder to hold the session folders, found a "
                         f"file")
    if out.is_dir() and ((out / "session.json").is_file() or is_run_folder(out)):
        raise StudyError(f"--out {out}: expected a folder to hold the session folders, found a "
                         f"recorded session's or run's own folder (give the folder it is in)")
    # written to now, in it or in the nearest folder there to make it in: one that cannot be
    # (no permission, a read-only or virtual file system) was found only as the first session
    # began; nothing is made yet (another option may still be refused)
    there = out
    while not there.exists() and there != there.parent:
        there = there.parent
    try:
        descriptor, probe = tempfile.mkstemp(dir=there, prefix=".write-test-")
        os.close(descriptor)
        os.unlink(probe)
    except OSError as exc:
        raise StudyError(f"--out {out}: expected a folder the session folders can be written "
                         f"in, found: {os_error_text(exc)}") from None


def live_ended_early(protocol: str, participant: str, from_part: int, parts: int,
                     folders: list[Path], repeated: Sequence[str] = ()) -> str | None:
    """Where a live run that ended early (the person quit) ended, and the command that goes
    on from there (with the options ``repeated``); None for a run that did all its parts."""
    from study.recording.files import live_session_status

    last = from_part + len(folders) - 1  # the last part a session was started for
    cut = bool(folders) and live_session_status(folders[-1]) != "complete"
    if not cut and last >= parts:
        return None

    def go_on(part: int) -> str:
        return study_hint("live", protocol, "--participant", participant, *repeated,
                          "--from-part", part)

    if not folders:
        return f"the run ended before part {from_part} began; to go on: {go_on(from_part)}"
    if cut:
        return (f"the run ended in part {last} of {parts}, cut short; to run it again and go on: "
                f"{go_on(last)}" + (f"; to go on after it: {go_on(last + 1)}"
                                    if last < parts else ""))
    return f"the run ended after part {last} of {parts}; to go on: {go_on(last + 1)}"


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from study.atomic import is_stream, out_file, write_out
    from study.calibrate import calibrate
    from study.recording.files import holds_a_record

    out = args.out
    # (all said before the fit, not after)
    try:
        target = out_file(out)
    except ValueError as exc:
        raise StudyError(f"--out {out}: {exc}") from None
    if holds_a_record(out):
        raise StudyError(f"--out {out}: that file holds what was recorded; expected a new "
                         f"file (nothing was written)")
    streamed = is_stream(target)
    if out.exists() and not streamed and not args.force:
        # (an earlier fit there, another participant's, say: kept unless asked)
        raise StudyError(f"--out {out}: expected a new file, found one there already (nothing "
                         f"was written; --force writes over it)")
    # (written to a stream - /dev/stdout, a pipe - the teacher file goes there alone, and what
    # the command says to stderr, as export does)
    said = sys.stderr if streamed else sys.stdout
    result = calibrate(args.sessions)
    print(result.report(), file=said)
    text = result.toml(args.name).encode()
    write_out(target, lambda file: file.write(text))
    if streamed:
        print(f"\nteacher configuration: written to {args.out}", file=said)
    else:
        print(f"\nteacher configuration: {args.out} (use it as [teachers.{args.name}] file = "
              f"\"{args.out}\")")
    return 0


def _cmd_map_info(args: argparse.Namespace) -> int:
    from study.world import MapInfo, load_map

    info = MapInfo.of(load_map(args.map))
    if args.json:
        print(json.dumps(dataclasses.asdict(info)))
    else:
        print(f"size           {info.rows} rows x {info.cols} columns")
        print(f"wrap           {'yes (toroidal)' if info.wrap else 'no'}")
        print(f"blank cells    {info.free_cells}")
        print(f"optimal steps  {info.optimal_steps:.4f} (mean shortest steps to food from a "
              f"blank cell)")
    return 0


def _stdout_is_gone() -> bool:
    """Whether stdout is a pipe whose reader has left (``study ... | head``)."""
    try:
        descriptor = sys.stdout.fileno()
        poller = select.poll()
    except (AttributeError, OSError, ValueError):  # (a captured stdout; no poll on Windows)
        return False
    poller.register(descriptor, select.POLLOUT)
    return any(event & select.POLLERR for _, event in poller.poll(0))


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``study`` command; returns the exit code."""
    args = _parser().parse_args(argv)
    handlers = {"run": _cmd_run, "status": _cmd_status, "analyze": _cmd_analyze,
                "replay": _cmd_replay, "export": _cmd_export, "live": _cmd_live,
                "calibrate": _cmd_calibrate, "map": _cmd_map_info}
    try:
        code = handlers[args.command](args)
        sys.stdout.flush()  # (a pipe closed late shows here, not in the interpreter's exit)
        return code
    except BrokenPipeError as exc:
        if not _stdout_is_gone():  # another pipe broke: an error like any other
            print(f"study: error: {exc}", file=sys.stderr)
            return 1
        # stdout went away (study ... | head): stop quietly, as command-line tools do; what
        # was written to the run folder stays
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except StudyError as exc:
        print(f"study: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except OSError as exc:
        # A file that cannot be written or read (a missing folder, a folder where a file was
        # meant, no space, no permission): the system's words, with the path, in one line.
        # A bug that raises one looks the same: STUDY_TRACEBACK=1 shows where it came from.
        if traceback_wanted():
            raise
        print(f"study: error: {os_error_text(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        from study.sweep import finish_hint

        folder = getattr(exc, "folder", None)
        if folder is not None:  # a sweep: say how to pick it up again
            print(f"study: interrupted: {exc}; the finished ones are kept in {folder}; to "
                  f"finish: {finish_hint(folder)}",
                  file=sys.stderr)
        else:
            print("study: interrupted; what was recorded so far is kept", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
