"""From recorded sessions back to simulation: the replay teacher and the calibration.

The calibration tests generate sessions of a simulated person with known parameters through the
real sweep and session code (fixed seeds) and check that every setting of the fitted teacher
comes back. Their tolerances are about three standard deviations of the estimates over several
seeds of the same design (the spread is in each docstring), so they do not hang on the draws of
one seed.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import threading
import time
import tomllib

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
import simpy

from study.calibrate import calibrate, session_samples
from study.cli import main
from study.errors import RunFolderError, StudyError
from study.load_model import ClockConfig
from study.protocol import Condition, Protocol, load_protocol
from study.recording.config import FullSessions, RecordingConfig
from study.recording.table import read_events
from study.session import RecordingPlan, build_session, run_session
from study.sweep import run_protocol
from study.teachers import HumanFactors
from study.teachers.human import ReactionModel
from study.teaching import CueKind, TeacherConfig, TeacherKind, TeachingConfig, Timing, Trigger
from tests.conftest import study_appending_to

TRUE = HumanFactors(rt_median_s=0.8, rt_log_sd=0.25, lapse_rate=0.1, vigilance_drop=0.0,
                    watch_mean_s=40.0, away_mean_s=15.0, move_error_rate=0.0)
#: reactions often slower than the robot's patience (1.5 s: P(RT > patience) = 0.21), a
#: vigilance decrement, move errors and a distractible person: every fitted setting at work
SLOW = HumanFactors(rt_median_s=1.0, rt_log_sd=0.5, lapse_rate=0.1, vigilance_drop=0.15,
                    watch_mean_s=40.0, away_mean_s=15.0, move_error_rate=0.1)


def _generate(out, human: HumanFactors, *, seed: int, experiments: int, available_s: float,
              problems: int, patience_s: float, timing: Timing = Timing.PASSIVE,
              cue: CueKind = CueKind.VISUAL, trials: int = 0, label: str = ""):
    teaching = dict(timing=timing, teacher=TeacherConfig(kind=TeacherKind.HUMAN, human=human,
                                                         label=label))
    if timing is Timing.PASSIVE:
        teaching.update(budget=100_000, trigger=Trigger.ALWAYS, patience_s=patience_s, cue=cue)
    elif timing is Timing.ANYTIME:
        teaching.update(budget=100_000)
    else:
        teaching.update(trials=trials)
    condition = Condition(name=f"gen-{timing.value}", clock=ClockConfig(available_s=available_s),
                          teaching=TeachingConfig(**teaching))
    protocol = Protocol(name="gen", seed=seed, experiments=experiments, problems=problems,
                        conditions=(condition,), recording=RecordingConfig(full=FullSessions.NONE))
    return run_protocol(protocol, out=out, progress=False).folder


def _sessions(folder):
    return sorted((folder / "sessions").glob("*.events.parquet"))


def _events(path):
    return read_events(path).table.to_pandas()


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    """Sessions of a simulated person with known parameters (passive, asked every step, patience
    far above the reactions).

    Spread over twelve seeds: median 0.005 s, log-sd 0.007, lapse 0.011, drop 0.017, watching
    3.3 s, away 1.5 s."""
    return _generate(tmp_path_factory.mktemp("gen"), TRUE, seed=3, experiments=4,
                     available_s=1500.0, problems=400, patience_s=5.0)


@pytest.fixture(scope="module")
def slow(tmp_path_factory):
    """Sessions of a person slower than the robot's patience, who errs and looks away, over an
    hour on task (8 sessions of 3600 s).

    Spread over twelve seeds: median 0.017 s, log-sd 0.010, lapse 0.024, drop 0.024, chance to
    notice at 30 / 60 min 0.013 / 0.014, watching 2.1 s, away 0.5 s, move errors 0.004."""
    return _generate(tmp_path_factory.mktemp("slow"), SLOW, seed=3, experiments=8,
                     available_s=3600.0, problems=1000, patience_s=1.5)


def test_calibration_recovers_the_simulated_persons_parameters(generated):
    result = calibrate(_sessions(generated))
    fitted = result.factors
    assert fitted.rt_median_s == pytest.approx(0.8, rel=0.03)
    assert fitted.rt_log_sd == pytest.approx(0.25, abs=0.02)
    assert fitted.lapse_rate == pytest.approx(0.1, abs=0.04)
    assert fitted.vigilance_drop == pytest.approx(0.0, abs=0.07)
    assert fitted.watch_mean_s == pytest.approx(40.0, rel=0.25)
    assert fitted.away_mean_s == pytest.approx(15.0, rel=0.3)
    assert fitted.move_error_rate == 0.0
    report = result.report()
    assert "KS D =" in report and "95% CI" in report
    assert result.warnings == ()


def test_answers_slower_than_the_patience_are_censored_reactions_not_lapses(slow):
    """A request unanswered within the patience is a lapse or a slow reaction: fitted together,
    neither the median nor the lapse rate is biased (answered-only reactions gave median 0.84
    s, log-sd 0.38 and lapses 0.29 for these settings)."""
    result = calibrate(_sessions(slow))
    fitted = result.factors
    assert fitted.rt_median_s == pytest.approx(1.0, rel=0.05)
    assert fitted.rt_log_sd == pytest.approx(0.5, abs=0.03)
    assert fitted.lapse_rate == pytest.approx(0.1, abs=0.07)
    assert fitted.vigilance_drop == pytest.approx(0.15, abs=0.07)
    for minutes in (30, 60):  # what lapses and vigilance give together is tighter
        t = 60.0 * minutes
        assert fitted.notice_probability(t) == pytest.approx(SLOW.notice_probability(t),
                                                             abs=0.04)
    assert fitted.move_error_rate == pytest.approx(0.1, abs=0.015)
    assert fitted.watch_mean_s == pytest.approx(40.0, rel=0.16)
    assert fitted.away_mean_s == pytest.approx(15.0, rel=0.1)
    assert result.warnings == ()
    report = result.report()
    assert "P(RT > 1.5 s) = 0.2" in report and "misses by time on task" in report


def test_the_written_teacher_file_has_every_setting_and_loads_as_fitted(slow, tmp_path):
    result = calibrate(_sessions(slow))
    written = result.toml("person")
    table = tomllib.loads(written)["teachers"]["person"]["human"]
    assert set(table) == {f.name for f in dataclasses.fields(HumanFactors)}
    for name in ("rt_median_s", "rt_log_sd", "lapse_rate", "vigilance_drop", "watch_mean_s",
                 "away_mean_s", "move_error_rate"):
        assert f"{name} = " in written and "# fitted" in written.split(f"{name} = ")[1]
    assert "# default, not fitted" in written.split("vigilance_tau_s = ")[1]
    (tmp_path / "person.toml").write_text(written)
    (tmp_path / "uses.toml").write_text('[teachers.person]\nfile = "person.toml"\n'
                                        '[[conditions]]\nname = "a"\n[conditions.teaching]\n'
                                        'timing = "passive"\nbudget = 5\nteacher = "person"\n')
    loaded = load_protocol(tmp_path / "uses.toml").conditions[0].teaching.teacher.human
    for f in dataclasses.fields(HumanFactors):
        expected, got = getattr(result.factors, f.name), getattr(loaded, f.name)
        if isinstance(expected, float):
            assert got == pytest.approx(expected, abs=1e-4), f.name
        else:
            assert got == expected, f.name


def test_the_audible_turn_back_is_fitted_from_requests_heard_while_away(tmp_path):
    """Spread over six seeds: 0.022 s."""
    person = dataclasses.replace(SLOW, audible_extra_s=0.4)
    folder = _generate(tmp_path, person, seed=1, experiments=4, available_s=1500.0,
                       problems=400, patience_s=3.0, cue=CueKind.AUDIBLE)
    result = calibrate(_sessions(folder))
    assert "audible_extra_s" in result.fitted
    assert result.factors.audible_extra_s == pytest.approx(0.4, abs=0.07)
    assert result.factors.rt_median_s == pytest.approx(1.0, rel=0.05)


def test_a_short_session_keeps_the_default_vigilance_drop_and_fits_lapses_under_it(tmp_path):
    """Ten minutes on task cannot tell a vigilance decrement (tau 900 s) from lapses.

    Spread of the lapse rate over twelve seeds: 0.013."""
    person = dataclasses.replace(SLOW, vigilance_drop=HumanFactors().vigilance_drop,
                                 watch_mean_s=math.inf, away_mean_s=0.0)
    folder = _generate(tmp_path, person, seed=5, experiments=4, available_s=600.0,
                       problems=300, patience_s=3.0)
    result = calibrate(_sessions(folder))
    assert "vigilance_drop" not in result.fitted and "lapse_rate" in result.fitted
    assert result.factors.vigilance_drop == HumanFactors().vigilance_drop
    assert result.factors.lapse_rate == pytest.approx(0.1, abs=0.04)
    assert "kept 0.15 (default)" in result.report()
    assert "under the default vigilance drop" in result.report()
    # the person never looked away: no change of attention to fit, so the default is kept
    # (the same values) and the teacher file says so, not "fitted"
    assert not {"watch_mean_s", "away_mean_s"} & result.fitted
    assert "kept always watching (default)" in result.report()
    assert "# default, not fitted" in result.toml("p").split("watch_mean_s = ")[1].split("\n")[0]


def test_sessions_of_several_teachers_are_fitted_as_one_with_a_warning(tmp_path):
    folders = [_generate(tmp_path / label, SLOW, seed=seed, experiments=2, available_s=600.0,
                         problems=300, patience_s=3.0, label=label)
               for seed, label in ((5, "anna"), (6, "ben"))]
    result = calibrate(_sessions(folders[0]) + _sessions(folders[1]))
    assert ("the sessions were taught by anna (gen-passive), ben (gen-passive): they are "
            "fitted as one person; give the sessions of one teacher to fit that one") in \
        result.warnings
    assert "# warning: the sessions were taught by anna" in result.toml("both")
    assert not any("taught by" in w for w in calibrate(_sessions(folders[0])).warnings)


def test_sessions_of_several_participants_are_fitted_as_one_with_a_warning(generated, tmp_path):
    # Every live participant is the protocol's one joystick teacher: who taught a session is
    # the participant its record names (they were pooled silently before).
    folders = []
    for participant, events in zip(("P11", "P12"), _sessions(generated)[:2]):
        folder = tmp_path / f"{participant}__gen"
        folder.mkdir()
        shutil.copy(events, folder / "session.events.parquet")
        shutil.copy(generated / "protocol.toml", folder / "protocol.toml")
        (folder / "session.json").write_text(json.dumps({"participant": participant}))
        folders.append(folder)
    warned = [w for w in calibrate(folders).warnings if "taught by" in w]
    assert warned == ["the sessions were taught by participant P11 (gen-passive), participant "
                      "P12 (gen-passive): they are fitted as one person; give the sessions of "
                      "one teacher to fit that one"]
    assert not any("taught by" in w for w in calibrate(folders[:1]).warnings)


def test_participants_are_told_apart_without_a_protocol_and_people_by_their_settings(
        generated, tmp_path):
    # The participant comes from the session's record also where no protocol is beside it;
    # two simulated people called after their kind ("human") differ by their settings.
    folders = []
    for participant, events in zip(("P21", "P22"), _sessions(generated)[:2]):
        folder = tmp_path / f"{participant}__gen"
        folder.mkdir()
        shutil.copy(events, folder / "session.events.parquet")
        (folder / "session.json").write_text(json.dumps({"participant": participant}))
        folders.append(folder)
    assert [w for w in calibrate(folders).warnings if "taught by" in w] == [
        "the sessions were taught by participant P21 (session), participant P22 (session): "
        "they are fitted as one person; give the sessions of one teacher to fit that one"]
    fast = dataclasses.replace(TRUE, rt_median_s=0.5)
    runs = [_generate(tmp_path / name, human, seed=5, experiments=1, available_s=300.0,
                      problems=100, patience_s=3.0) for name, human in (("a", TRUE), ("b", fast))]
    assert [w for w in calibrate(runs).warnings if "taught by" in w] == [
        "the sessions were taught by human [human.rt_median_s = 0.8] (gen-passive), human "
        "[human.rt_median_s = 0.5] (gen-passive): they are fitted as one person; give the "
        "sessions of one teacher to fit that one"]
    # the same person's sessions in two runs are one teacher
    again = _generate(tmp_path / "c", TRUE, seed=6, experiments=1, available_s=300.0,
                      problems=100, patience_s=3.0)
    assert not any("taught by" in w for w in calibrate([runs[0], again]).warnings)


def test_every_session_in_a_folder_counts_and_a_session_given_twice_counts_once(generated,
                                                                                tmp_path):
    whole = calibrate([generated])
    sessions = _sessions(generated)
    assert whole.sessions == len(sessions) == 4
    # the run's sessions/ folder, and a folder of tables copied together, are all of them
    (tmp_path / "many").mkdir()
    for table in sessions:
        shutil.copy(table, tmp_path / "many" / table.name)
    assert calibrate([generated / "sessions"]).factors == whole.factors
    copied = calibrate([tmp_path / "many"])  # (no protocol beside them: move errors unknown)
    assert copied.sessions == 4
    assert dataclasses.replace(copied.factors, move_error_rate=0.0) == whole.factors
    other_way = generated / "sessions" / ".." / "sessions" / sessions[0].name
    twice = calibrate([generated, other_way])
    assert (twice.sessions, twice.factors) == (4, whole.factors)
    assert f"{other_way} is the session of {sessions[0]} again: counted once" in twice.notes


@pytest.mark.parametrize(("change", "fragment"), [
    (lambda t: t.drop_columns(["latency_s"]), "expected an event table with the column(s) "
                                              "latency_s (what calibrate fits from), found one "
                                              "without them"),
    (lambda t: t.select(["session", "seq", "sim_time", "kind"]),
     "expected an event table with the column(s) wall_time, problem, state, request, cell, "
     "action, latency_s, detail (what calibrate fits from)"),
    (lambda t: t.set_column(t.schema.get_field_index("request"), "request",
                            pc.if_else(pc.equal(t["kind"], "answer"),
                                       pa.scalar(None, pa.int64()), t["request"])),
     "expected a request on every request, answer, miss event, found none on the one of seq "),
])
def test_an_event_table_the_fit_cannot_read_is_one_clear_line(generated, tmp_path, capsys,
                                                              change, fragment):
    damaged = tmp_path / "x__000.events.parquet"
    pq.write_table(change(pq.read_table(_sessions(generated)[0])), damaged)
    assert main(["calibrate", str(damaged), "--out", str(tmp_path / "t.toml")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"study: error: {damaged}: {fragment}") and "Traceback" not in err, err


def test_a_replay_teacher_refuses_a_session_recorded_at_another_clock_speed(live_paused):
    from study.teachers.replay import ReplayTeacher

    with pytest.raises(RunFolderError, match=r"recorded at clock speed 4 .*speed 1"):
        ReplayTeacher.read_session(live_paused)


def test_whole_reaction_times_give_the_maximum_likelihood_log_sd(tmp_path):
    """Pre-teaching steps and a simulated person's interventions show whole reactions (their
    ``responding`` spans): the log-sd is the maximum-likelihood one (no n - 1)."""
    person = dataclasses.replace(TRUE, rt_median_s=1.0, rt_log_sd=0.5)
    pre = _generate(tmp_path / "pre", person, seed=2, experiments=2, available_s=1800.0,
                    problems=2, patience_s=0.0, timing=Timing.PRE, trials=60)
    anytime = _generate(tmp_path / "any", person, seed=2, experiments=2, available_s=600.0,
                        problems=300, patience_s=0.0, timing=Timing.ANYTIME)
    paths = _sessions(pre) + _sessions(anytime)
    spans = np.concatenate([session_samples(_events(p)).reactions for p in paths])
    assert len(spans) > 300
    fitted = calibrate(paths).factors
    assert fitted.rt_log_sd == pytest.approx(float(np.log(spans).std(ddof=0)), rel=1e-9)
    assert fitted.rt_median_s == pytest.approx(float(np.exp(np.log(spans).mean())), rel=1e-9)
    assert fitted.rt_median_s == pytest.approx(1.0, rel=0.08)
    assert fitted.rt_log_sd == pytest.approx(0.5, abs=0.05)


def test_a_poor_fit_is_warned_in_the_report_and_the_teacher_file(tmp_path):
    """Ex-Gaussian reactions with a long tail are not lognormal."""
    person = HumanFactors(reaction=ReactionModel.EX_GAUSSIAN, exg_mu_s=0.4, exg_sigma_s=0.03,
                          exg_tau_s=0.6, vigilance_drop=0.0)
    folder = _generate(tmp_path, person, seed=1, experiments=2, available_s=1500.0,
                       problems=400, patience_s=5.0)
    result = calibrate(_sessions(folder))
    assert any("lognormal fits the reaction times poorly" in w for w in result.warnings)
    assert "warning: the lognormal fits the reaction times poorly" in result.report()
    assert "# warning: the lognormal fits the reaction times poorly" in result.toml("p")


def test_requests_and_attention_during_a_pause_are_left_out():
    """The robot is held, the patience and the clock go on: the open request is no lapse."""
    condition = Condition(name="paused", clock=ClockConfig(available_s=600.0),
                          teaching=TeachingConfig(
                              timing=Timing.PASSIVE, budget=100_000, trigger=Trigger.ALWAYS,
                              patience_s=1.5, teacher=TeacherConfig(
                                  kind=TeacherKind.HUMAN, human=dataclasses.replace(
                                      SLOW, watch_mean_s=math.inf, away_mean_s=0.0))))
    env = simpy.Environment()
    built = build_session(condition, 0, run_seed=4, problems=200, env=env)

    def pauser():  # pauses 0.1 s into the first request after 100 s, for 30 s
        yield env.timeout(100.0)
        while built.scheduler.open_request is None:
            yield env.timeout(0.05)
        yield env.timeout(0.1)
        paused.append(env.now)
        built.scheduler.pause("test")
        yield env.timeout(30.0)
        built.scheduler.resume("test")

    paused = []

    env.process(pauser())
    events = built.run().events.to_pandas()
    samples = session_samples(events, condition)
    assert samples.left_out["requests overlapping a pause"] == 1
    raised = samples.watched.time
    closed = raised + np.where(samples.watched.answered, samples.watched.latency,
                               samples.watched.patience)
    assert not ((raised < paused[0] + 30.0) & (closed > paused[0])).any()
    unpaused = session_samples(events[events["kind"] != "control"], condition)
    hidden = (unpaused.attention.watching_s + unpaused.attention.away_s
              - samples.attention.watching_s - samples.attention.away_s)
    assert 25.0 < hidden <= 30.0  # the pause, less any reaction that hid attention in it


@pytest.fixture(scope="module")
def live_paused(tmp_path_factory):
    """A live pre-teaching session at clock speed 4: the person pauses as the robot waits for
    their first move, resumes a second later, then teaches every step."""
    import pygame

    from study.live.app import LiveSession, run_live
    from study.protocol import parse_protocol
    from study.world import grid_tables, load_map

    protocol = parse_protocol('name = "pr"\nseed = 1\nexperiments = 1\nproblems = 1\n'
                              '[clock]\nstep_s = 0.5\nreset_s = 0.2\navailable_s = 300\n'
                              '[[conditions]]\nname = "pre"\n[conditions.teaching]\n'
                              'timing = "pre"\ntrials = 2\n', source="test")
    tables = grid_tables(load_map("woods2"))
    keys = [pygame.K_w, pygame.K_e, pygame.K_d, pygame.K_c, pygame.K_x, pygame.K_z, pygame.K_a,
            pygame.K_q]
    state = {"stage": 0, "t": 0.0}

    def press(k):
        pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=k, mod=0, unicode="",
                                             scancode=0))

    def driver(s):
        if not isinstance(s, LiveSession):
            press(pygame.K_RETURN)
            return
        if not s.scheduler.robot.is_alive:
            press(pygame.K_ESCAPE)  # skip the questionnaire (asked, then quit)
            press(pygame.K_ESCAPE)
            return
        now = time.monotonic()
        if state["stage"] == 0 and s.teacher.waiting:
            press(pygame.K_SPACE)
            state.update(stage=1, t=now)
        elif state["stage"] == 1 and now > state["t"] + 1.0:
            press(pygame.K_SPACE)
            state.update(stage=2, t=now)
        elif state["stage"] == 2 and s.teacher.waiting and not s.scheduler.paused \
                and now > state["t"] + 0.05:
            mask = int(tables.optimal[s.scheduler.world.cell])
            press(keys[next(a for a in range(8) if mask >> a & 1)])
            state["t"] = now

    out = tmp_path_factory.mktemp("live")
    return run_live(protocol, "P1", out, speed=4.0, driver=driver)[0]


def test_a_live_pause_is_not_counted_in_a_reaction_time(live_paused):
    events = _events(live_paused / "session.events.parquet")
    samples = session_samples(events)
    taught = int((events["kind"] == "taught").sum())
    assert samples.left_out == {"reactions overlapping a pause": 1}
    assert len(samples.reactions) == taught - 1
    assert samples.reactions.max() < 4.0  # the pause lasted 4 s of session clock


def test_sessions_at_another_clock_speed_are_refused(live_paused, tmp_path):
    with pytest.raises(StudyError, match=r"recorded at clock speed 4 .*speed 1"):
        calibrate([live_paused])
    alone = tmp_path / "session.events.parquet"  # no session.json: the wall clock tells
    shutil.copy(live_paused / "session.events.parquet", alone)
    with pytest.raises(StudyError, match=r"recorded at clock speed (3\.\d+|4) "):
        calibrate([alone])


def test_the_calibrated_teacher_is_used_by_a_simulated_protocol(generated, tmp_path, capsys):
    out = tmp_path / "fitted.toml"
    assert main(["calibrate", str(generated), "--out", str(out), "--name", "fitted"]) == 0
    assert "reaction time" in capsys.readouterr().out
    protocol = tmp_path / "uses.toml"
    protocol.write_text(f'[teachers.person]\nfile = "{out.name}"\n[[conditions]]\n'
                        f'name = "a"\n[conditions.teaching]\ntiming = "anytime"\nbudget = 5\n'
                        f'teacher = "person"\n')
    loaded = load_protocol(protocol).conditions[0].teaching.teacher
    assert loaded.kind is TeacherKind.HUMAN and loaded.name == "person"
    assert loaded.human.rt_median_s == pytest.approx(0.8, rel=0.05)
    assert loaded.human.vigilance_drop == pytest.approx(0.0, abs=0.07)
    assert math.isfinite(loaded.human.watch_mean_s)


@pytest.mark.parametrize(("extra", "fragment"), [
    (["--name", "bad name"], "argument --name: expected letters, digits, '_' or '-', found 'bad "
                             "name'"),
    (["--name", "a.b"], "argument --name: expected letters, digits"),  # would nest the table
    (["--out", "{tmp}/no-such/t.toml"], "expected an existing folder to write into, found no "
                                         "{tmp}/no-such"),
    (["--out", "{tmp}/dangling.toml"], "expected an existing folder to write into, found no "
                                       "{tmp}/made/by/calibrate (where the link {tmp}/dangling.toml "
                                       "points)"),
    (["--out", "{tmp}/loop.toml"], "expected a file to write, found a loop of links"),
    (["--out", "{tmp}"], "expected a file to write, found a folder"),
])
def test_calibrate_refuses_a_name_or_out_it_cannot_write(tmp_path, capsys, extra, fragment):
    # refused before any fitting (the sessions need not even be there)
    (tmp_path / "dangling.toml").symlink_to(tmp_path / "made" / "by" / "calibrate" / "t.toml")
    (tmp_path / "loop.toml").symlink_to(tmp_path / "loop.toml")
    argv = ["calibrate", str(tmp_path / "sessions"), *[a.format(tmp=tmp_path) for a in extra]]
    try:
        code = main(argv)
    except SystemExit as exit_:  # argparse's refusals
        code = exit_.code
    assert code == 2
    assert fragment.format(tmp=tmp_path) in capsys.readouterr().err
    assert not (tmp_path / "made").exists()


def test_calibrate_keeps_an_earlier_file_and_never_writes_over_a_record(generated, tmp_path,
                                                                        capsys):
    earlier = tmp_path / "p01.toml"  # another participant's fit, say
    earlier.write_text("# P01\n")
    assert main(["calibrate", str(generated), "--out", str(earlier)]) == 2
    assert (f"--out {earlier}: expected a new file, found one there already (nothing was "
            f"written; --force writes over it)") in capsys.readouterr().err
    assert earlier.read_text() == "# P01\n"
    # A run folder's files and its recordings: refused, --force or not (one name of such a
    # file being as good as another: a link to it too).
    recorded = _sessions(generated)[0]
    link = tmp_path / "link.toml"
    link.symlink_to(recorded)
    before = recorded.read_bytes()
    stopped = tmp_path / "stopped"  # (a run stopped before it wrote more than its protocol)
    stopped.mkdir()
    shutil.copy(generated / "protocol.toml", stopped / "protocol.toml")
    for out in (generated / "protocol.toml", recorded, link, stopped / "protocol.toml"):
        assert main(["calibrate", str(generated), "--out", str(out), "--force"]) == 2
        assert (f"--out {out}: that file holds what was recorded; expected a new file (nothing "
                f"was written)") in capsys.readouterr().err
    assert recorded.read_bytes() == before
    # A folder of one's own protocol files is no run folder: its files are the user's to
    # replace
    own = tmp_path / "mine"
    own.mkdir()
    (own / "protocol.toml").write_text('name = "mine"\n')
    (own / "summary.md").write_text("notes\n")
    assert main(["calibrate", str(generated), "--out", str(own / "summary.md"), "--force"]) == 0
    assert "[teachers.calibrated]" in (own / "summary.md").read_text()
    shutil.rmtree(own)
    shutil.rmtree(stopped)
    # Written over when asked, as a new file renamed into place: a hard link to the earlier
    # file keeps what it held.
    kept = tmp_path / "kept.toml"
    kept.hardlink_to(earlier)
    earlier.chmod(0o600)  # (and it keeps its permissions)
    assert main(["calibrate", str(generated), "--out", str(earlier), "--force"]) == 0
    assert "[teachers.calibrated]" in earlier.read_text()
    assert kept.read_text() == "# P01\n"
    assert earlier.stat().st_mode & 0o777 == 0o600
    # A stream (a pipe, /dev/stdout) is written through, not replaced by a file (it was)
    pipe = tmp_path / "pipe"
    os.mkfifo(pipe)
    read: list[str] = []
    reader = threading.Thread(target=lambda: read.append(pipe.read_text()), daemon=True)
    reader.start()
    assert main(["calibrate", str(generated), "--out", str(pipe)]) == 0
    reader.join(timeout=10)
    assert read and "[teachers.calibrated]" in read[0] and pipe.is_fifo()
    assert sorted(path.name for path in tmp_path.iterdir()) == ["kept.toml", "link.toml",
                                                                "p01.toml", "pipe"]


def test_calibrate_to_stdout_sent_to_a_file_adds_the_teacher_file_to_it(generated, tmp_path):
    # (/dev/stdout is then that file: it was replaced by a new one with --force, and without
    # refused as one already there; the report goes to stderr, the teacher file alone to stdout)
    done, added = study_appending_to(tmp_path / "notes.txt", "calibrate", str(generated),
                                     "--out", "/dev/stdout")
    assert done.returncode == 0, done.stderr
    assert tomllib.loads(added)["teachers"]["calibrated"]["kind"] == "human"
    assert "reaction time" in done.stderr
    assert done.stderr.endswith("teacher configuration: written to /dev/stdout\n")


def test_calibration_refuses_too_little_data(tmp_path, capsys):
    condition = Condition(name="few", clock=ClockConfig(available_s=20.0), teaching=TeachingConfig(
        timing=Timing.PASSIVE, budget=3, trigger=Trigger.ALWAYS,
        teacher=TeacherConfig(kind=TeacherKind.HUMAN, human=TRUE)))
    protocol = Protocol(name="few", seed=1, experiments=1, problems=20, conditions=(condition,))
    folder = run_protocol(protocol, out=tmp_path, progress=False).folder
    # the answers it has are counted, and why they cannot be used is said
    with pytest.raises(StudyError, match=r"too little data - 0 usable reaction time\(s\) in 1 "
                                         r"session\(s\) \(3 more in answers to requests, left "
                                         r"out: fewer than 20 requests .*\), at least 20 needed"):
        calibrate([folder / "sessions" / "few__000.events.parquet"])
    assert main(["calibrate", str(folder), "--out", str(tmp_path / "t.toml")]) == 2
    assert "too little data" in capsys.readouterr().err


def test_the_replay_teacher_re_applies_a_recorded_persons_teaching(tmp_path):
    person = Condition(name="person", clock=ClockConfig(available_s=600.0), teaching=TeachingConfig(
        timing=Timing.ANYTIME, budget=30, teacher=TeacherConfig(kind=TeacherKind.HUMAN,
                                                                human=TRUE)))
    plan = RecordingPlan.full(tmp_path, "person__000", rerun=False)
    recorded = build_session(person, 0, run_seed=2, problems=120, plan=plan).run()
    events = recorded.events.to_pandas()
    taught = events[(events["kind"] == "step") & (events["who"] == "teacher")]
    assert len(taught) == 30
    replay = Condition(name="replay", clock=ClockConfig(available_s=600.0), teaching=TeachingConfig(
        timing=Timing.PRE, trials=5, teacher=TeacherConfig(
            kind=TeacherKind.REPLAY, session=str(tmp_path / "person__000.events.arrows"))))
    again = run_session(replay, 1, run_seed=9, problems=20,
                        plan=RecordingPlan(detail="full", flush_interval_s=0.0))
    replayed = again.events.to_pandas()
    steps = replayed[(replayed["kind"] == "step") & (replayed["who"] == "teacher")]
    lookup = {int(r.observation): int(r.action) for r in taught.itertuples()}
    assert len(steps) > 0
    for row in steps.itertuples():  # every replayed instruction is one the person gave there
        assert lookup.get(int(row.observation)) is not None
        assert int(row.action) in set(taught.loc[taught["observation"] == row.observation,
                                                 "action"])


def test_a_replayed_session_is_found_from_the_protocol_and_checked_before_a_run(tmp_path,
                                                                             capsys):
    person = Condition(name="person", clock=ClockConfig(available_s=300.0), teaching=TeachingConfig(
        timing=Timing.ANYTIME, budget=10, teacher=TeacherConfig(kind=TeacherKind.HUMAN,
                                                                human=TRUE)))
    (tmp_path / "study").mkdir()
    build_session(person, 0, run_seed=2, problems=40,
                  plan=RecordingPlan.full(tmp_path / "study", "person__000", rerun=False)).run()
    build_session(Condition(name="alone"), 0, run_seed=2, problems=5,
                  plan=RecordingPlan.full(tmp_path / "study", "alone__000", rerun=False)).run()
    protocol = tmp_path / "study" / "replay.toml"
    text = ('experiments = 1\nproblems = 4\n[[conditions]]\nname = "again"\n'
            '[conditions.teaching]\ntiming = "pre"\ntrials = 2\n'
            '[conditions.teaching.teacher]\nkind = "replay"\nsession = "{}"\n')
    # relative to the protocol's folder, as a map is (the tests run from the repository root),
    # and stored absolute
    protocol.write_text(text.format("person__000.events.arrows"))
    teacher = load_protocol(protocol).conditions[0].teaching.teacher
    assert teacher.session == str((tmp_path / "study" / "person__000.events.arrows").resolve())
    out = ["--out", str(tmp_path / "runs"), "--quiet", "--no-analyze"]
    assert main(["run", str(protocol), *out]) == 0
    run = next((tmp_path / "runs").iterdir())
    # a missing session is refused as the protocol loads, at its line; one with nothing
    # taught before anything runs
    for name, start, found in (
            ("nobody__000.events.arrows", f"{protocol}, line 10: conditions[0].teaching.teacher."
                                          f"session: ", "found nothing there"),
            ("alone__000.events.arrows", f"{protocol}: conditions[0] ('again'): teaching.teacher."
                                         f"session: ", "expected a session with taught steps to "
                                                       "replay (recorded in full), found none")):
        protocol.write_text(text.format(name))
        capsys.readouterr()
        assert main(["run", str(protocol), *out]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"study: error: {start}") and found in err, err
    # a session recorded on another map would teach nothing there (every state a stranger)
    (tmp_path / "study" / "corridor.txt").write_text("# wrap: no\nOOOOOO\nO...FO\nOOOOOO\n")
    protocol.write_text(text.format("person__000.events.arrows")
                        + '[conditions.world]\nmap = "corridor.txt"\n')
    capsys.readouterr()
    assert main(["run", str(protocol), *out]) == 2
    err = capsys.readouterr().err
    assert f"teaching.teacher.session: expected a session recorded on map " \
        f"{tmp_path / 'study' / 'corridor.txt'}, found one " \
        "whose taught cells sense otherwise there (" in err and "recorded on another map?" in err
    # a named teacher's session names the teacher (its [teachers.NAME], here from a file)
    (tmp_path / "study" / "teacher.toml").write_text(
        '[teachers.recorded]\nkind = "replay"\nsession = "nobody__000.events.arrows"\n')
    named = ('experiments = 1\nproblems = 4\n[teachers.mine]\nfile = "teacher.toml"\n'
             '[[conditions]]\nname = "again"\n[conditions.teaching]\ntiming = "pre"\n'
             'trials = 2\nteacher = "mine"\n')
    protocol.write_text(named)
    capsys.readouterr()
    assert main(["run", str(protocol), *out]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"study: error: {tmp_path / 'study' / 'teacher.toml'}, line 3: "
                          f"teachers.recorded.session: teacher 'mine': ") and \
        "found nothing there" in err, err
    # the finished run still analyses after the replayed session has gone
    (tmp_path / "study" / "person__000.events.arrows").unlink()
    assert main(["analyze", str(run)]) == 0


def test_a_replay_teacher_refuses_an_event_table_without_what_it_re_applies(generated,
                                                                             tmp_path):
    from study.teachers.replay import ReplayTeacher

    damaged = tmp_path / "x__000.events.parquet"
    pq.write_table(pq.read_table(_sessions(generated)[0]).drop_columns(["who"]), damaged)
    with pytest.raises(RunFolderError) as refused:
        ReplayTeacher.read_session(damaged)
    assert str(refused.value) == (f"{damaged}: expected an event table with the column(s) who "
                                  f"(what a replay teacher re-applies), found one without them")


def test_a_lapse_rate_at_its_bound_gets_a_likelihood_ratio_interval(tmp_path):
    """No request missed in 32: the lapse rate's maximum is at 0, where the Wald interval does
    not hold (it gave 0-0.346 here); the likelihood-ratio one is about 1 - exp(-1.92 / 32)."""
    never = dataclasses.replace(TRUE, lapse_rate=0.0, vigilance_drop=0.0)
    run = _generate(tmp_path, never, seed=3, experiments=1, available_s=120.0, problems=200,
                    patience_s=5.0)
    result = calibrate([run])
    [lapse] = [line for line in result.report().splitlines() if line.startswith("lapse rate")]
    assert result.factors.lapse_rate == 0.0 and "n = 32" in lapse
    assert "95% CI 0.000-0.058 (likelihood ratio: at a bound)" in lapse, lapse
    # a reaction time well inside its bounds keeps its Wald interval
    assert "likelihood ratio" not in result.report().splitlines()[0]
