"""Protocols: loading, defaults, the resolved round trip, and every kind of bad input."""

from __future__ import annotations

import dataclasses

import pytest

from study.cli import main
from study.errors import ProtocolError
from study.ics import Selection, XCSConfig
from study.protocol import dump_protocol, load_protocol, parse_protocol
from study.world import load_map
from tests.conftest import PROTOCOLS

GOOD = """\
name = "demo"
seed = 7
experiments = 2
problems = 10

[world]
map = "woods2"

[learner]
mu = 0.01

[[conditions]]
name = "a"

[[conditions]]
name = "b"
[conditions.learner]
selection = "tournament"
"""


def test_a_protocol_loads_with_defaults_and_overrides(tmp_path):
    path = tmp_path / "demo.toml"
    path.write_text(GOOD)
    protocol = load_protocol(path)
    a, b = protocol.conditions
    assert (protocol.name, protocol.seed, protocol.experiments, protocol.problems) == (
        "demo", 7, 2, 10)
    assert a.learner == XCSConfig(mu=0.01)
    assert b.learner == XCSConfig(mu=0.01, selection=Selection.TOURNAMENT)
    assert a.world.map == "woods2" and a.world.max_steps == 50


def test_the_resolved_protocol_reads_back_to_the_same_protocol(tmp_path):
    path = tmp_path / "demo.toml"
    path.write_text(GOOD)
    protocol = load_protocol(path)
    again = parse_protocol(dump_protocol(protocol), source="resolved")
    assert dataclasses.replace(again, source="") == dataclasses.replace(protocol, source="")


def test_a_kind_laid_over_another_leaves_the_other_kinds_settings_at_their_defaults():
    """The protocol-wide teacher (no kind named: the oracle) sets the noisy conditions'
    error_rate and the human ones' lapses; each condition's teacher keeps what its kind reads,
    the rest at its defaults, so the resolved protocol (which names every kind) reads back."""
    text = ('[teaching.teacher]\nerror_rate = 0.3\n'
            '[teaching.teacher.human]\nlapse_rate = 0.2\n'
            '[[conditions]]\nname = "noisy"\n[conditions.teaching.teacher]\n'
            'kind = "noisy_oracle"\n'
            '[[conditions]]\nname = "person"\n[conditions.teaching.teacher]\nkind = "human"\n'
            '[[conditions]]\nname = "oracle"\n')
    protocol = parse_protocol(text, source="layers")
    noisy, person, oracle = (c.teaching.teacher for c in protocol.conditions)
    assert noisy.error_rate == 0.3 and person.error_rate == oracle.error_rate == 0.1
    assert person.human.lapse_rate == 0.2
    assert noisy.human.lapse_rate == oracle.human.lapse_rate == 0.05
    again = parse_protocol(dump_protocol(protocol), source="resolved")
    assert dataclasses.replace(again, source="") == dataclasses.replace(protocol, source="")


def test_free_text_with_control_characters_reads_back(tmp_path):
    path = tmp_path / "text.toml"
    path.write_text('description = "bell\\u0007 tab\\t quote\\" slash\\\\ del\\u007f"\n'
                    '[teachers.x]\nlabel = "a\\u0001b"\n'
                    '[[conditions]]\nname = "a"\n[conditions.teaching]\ntiming = "anytime"\n'
                    'budget = 2\nteacher = "x"\n')
    protocol = load_protocol(path)
    assert protocol.description == 'bell\x07 tab\t quote" slash\\ del\x7f'
    again = parse_protocol(dump_protocol(protocol), source="resolved")
    assert again.description == protocol.description
    assert again.conditions[0].teaching.teacher.label == "a\x01b"


def test_the_shipped_protocols_load():
    baseline = load_protocol(PROTOCOLS / "woods2-xcs.toml")
    assert (baseline.experiments, baseline.problems) == (10, 5000)
    assert baseline.conditions[0].learner == XCSConfig(N=800, chi=0.8, mu=0.04)
    quickstart = load_protocol("quickstart")
    assert [c.teaching.timing.value for c in quickstart.conditions] == [
        "none", "pre", "passive", "anytime"]
    timing = load_protocol(PROTOCOLS / "timing.toml")
    assert len(timing.conditions) == 25 and timing.experiments == 10
    assert {c.teaching.teacher.name for c in timing.conditions[1:]} == {"attentive",
                                                                       "distractible"}


def test_a_map_path_is_relative_to_the_protocol(tmp_path, woods2):
    (tmp_path / "maps").mkdir()
    (tmp_path / "maps" / "mine.txt").write_text("\n".join(woods2.rows))
    path = tmp_path / "p.toml"
    path.write_text('[world]\nmap = "maps/mine.txt"\n[[conditions]]\nname = "a"\n')
    protocol = load_protocol(path)
    assert protocol.conditions[0].world.map == str((tmp_path / "maps" / "mine.txt").resolve())


def test_a_map_found_from_the_current_folder_is_stored_absolute(tmp_path, woods2, monkeypatch):
    (tmp_path / "maps").mkdir()
    (tmp_path / "maps" / "mine.txt").write_text("\n".join(woods2.rows))
    (tmp_path / "protocols").mkdir()
    path = tmp_path / "protocols" / "p.toml"
    path.write_text('[world]\nmap = "maps/mine.txt"\n[[conditions]]\nname = "a"\n')
    monkeypatch.chdir(tmp_path)
    # (it was kept relative, so the run folder's protocol.toml loaded only from this folder)
    stored = load_protocol(path).conditions[0].world.map
    assert stored == str((tmp_path / "maps" / "mine.txt").resolve())


BAD = [
    ('[learner]\nmutaton = 0.1\n[[conditions]]\nname = "a"\n',
     "line 2: learner.mutaton: unknown key (did you mean 'mu'?)"),
    ('[learner]\nmutation = 0.1\n[[conditions]]\nname = "a"\n',
     "line 2: learner.mutation: unknown key (did you mean 'mu'?)"),
    ('[learner]\nzzz = 0.1\n[[conditions]]\nname = "a"\n',
     "line 2: learner.zzz: unknown key; expected one of: N, beta, gamma,"),
    ('experimnts = 3\n[[conditions]]\nname = "a"\n',
     "line 1: experimnts: unknown key (did you mean 'experiments'?)"),
    ('experiments = "ten"\n[[conditions]]\nname = "a"\n',
     "line 1: experiments: expected an integer, found a string 'ten'"),
    ('[learner]\nN = 80.5\n[[conditions]]\nname = "a"\n',
     "line 2: learner.N: expected an integer, found a number 80.5"),
    ('[learner]\ndo_ga_subsumption = "yes"\n[[conditions]]\nname = "a"\n',
     "line 2: learner.do_ga_subsumption: expected true or false, found a string 'yes'"),
    ('[learner]\n\nmu = 1.5\n[[conditions]]\nname = "a"\n',
     "line 3: learner.mu: expected a probability in [0, 1], found 1.5"),
    ('problems = 0\n[[conditions]]\nname = "a"\n',
     "line 1: problems: expected an integer in 1..100000000, found 0"),
    ('[world]\nmap = "no/such/map.txt"\n[[conditions]]\nname = "a"\n',
     "line 2: world.map: map 'no/such/map.txt': expected a built-in map name (woods2) or a map "
     "file, found neither"),
    ('name = "x"\n', "conditions: expected at least one [[conditions]] table, found none"),
    ('[live.input]\npause_button = 0\n[[conditions]]\nname = "a"\n',
     "line 2: live.input.pause_button: expected a button other than confirm_button's (0, its "
     "default), found the same"),
    # the button set is named, on its line, not the default it meets
    ('[live.input]\nconfirm_button = 6\n[[conditions]]\nname = "a"\n',
     "line 2: live.input.confirm_button: expected a button other than quit_button's (6, its "
     "default), found the same"),
    ('[live.input]\nconfirm_button = 3\npause_button = 3\n[[conditions]]\nname = "a"\n',
     "line 3: live.input.pause_button: expected a button other than confirm_button's (3), "
     "found the same"),
    # a teacher table naming its kind and setting what only another kind reads
    ('[[conditions]]\nname = "a"\n[conditions.teaching]\nteacher = {kind = "human", '
     'error_rate = 0.2}\n',
     "line 4: conditions[0].teaching.teacher.error_rate: a setting of the 'noisy_oracle' teacher "
     "only, found with kind = 'human', which does not read it (a human teacher's wrong moves are "
     "human.move_error_rate)"),
    ('[teachers.t]\nkind = "oracle"\nmoves = [1]\n[[conditions]]\nname = "a"\n',
     "line 3: teachers.t.moves: a setting of the 'scripted' teacher only, found with kind = "
     "'oracle', which does not read it"),
    ('[[conditions]]\nname = "a"\n[conditions.teaching.teacher]\nkind = "oracle"\n'
     '[conditions.teaching.teacher.human]\nlapse_rate = 0.1\n',
     "line 5: conditions[0].teaching.teacher.human: a setting of the 'human' teacher only, found "
     "with kind = 'oracle', which does not read it"),
    ('[live.input]\naxis_x = -1\n[[conditions]]\nname = "a"\n',
     "line 2: live.input.axis_x: expected a device index >= 0, found -1"),
    ('[[conditions]]\nname = "a"\n[[conditions]]\nname = "a"\n',
     "line 4: conditions[1].name: expected a unique name, found 'a' again"),
    ('[[conditions]]\nname = "a"\n[conditions.learner]\nselection = "tournamnet"\n',
     "line 4: conditions[0].learner.selection: expected one of 'roulette', 'tournament', found a "
     "string 'tournamnet' (did you mean 'tournament'?)"),
    ('[[conditions]]\nname = "has space"\n', "line 2: conditions[0].name: expected letters"),
    ('[[conditions]\nname = "a"\n', "not valid TOML: Expected ']]' at the end of an array"),
    # what became a file name too long, or an array too big, mid-run
    (f'name = "{"n" * 151}"\n[[conditions]]\nname = "a"\n',
     "line 1: name: expected at most 150 characters, found 151"),
    ('[[conditions]]\nname = "a\\n"\n', "line 2: conditions[0].name: expected letters"),
    (f'[[conditions]]\nname = "{"c" * 300}"\n',
     "line 2: conditions[0].name: expected at most 150 characters, found 300"),
    ('[world]\nmax_steps = 9223372036854775807\n[[conditions]]\nname = "a"\n',
     "line 2: world.max_steps: expected an integer in 1..1000000, found 9223372036854775807"),
    ('[learner]\nN = 99999999999999999999999\n[[conditions]]\nname = "a"\n',
     "line 2: learner.N: expected an integer in 1..1000000, found 99999999999999999999999"),
    ('[clock]\nstep_s = 1' + '0' * 400 + '\n[[conditions]]\nname = "a"\n',
     "line 2: clock.step_s: expected a number, found an integer of 401 digits"),
    ('[learner]\nN = 2000000\n[[conditions]]\nname = "a"\n',
     "line 2: learner.N: expected an integer in 1..1000000, found 2000000"),
    ('experiments = 9223372036854775807\n[[conditions]]\nname = "a"\n',
     "line 1: experiments: expected an integer in 1..100000"),
    ('seed = -1\n[[conditions]]\nname = "a"\n', "line 1: seed: expected an integer >= 0, found -1"),
    # one message for a budget too small, whatever its sign (-1 was told '>= 0', then 0 refused)
    ('[teaching]\ntiming = "anytime"\nbudget = -1\n[[conditions]]\nname = "a"\n',
     "teaching.budget: expected an integer >= 1 for timing 'anytime', found -1"),
    ('[teaching]\ntiming = "passive"\ntrigger = "both"\n[[conditions]]\nname = "a"\n',
     ("line 3: teaching.trigger: expected one of 'empty_match_set', 'low_confidence', 'either', "
      "'always', found a string 'both' (did you mean 'either'?)")),
    ('[teaching]\ntiming = "pre"\ntrials = 2147483649\n[[conditions]]\nname = "a"\n',
     "line 3: teaching.trials: expected an integer in 0..1000000, found 2147483649"),
    ('[clock]\nstep_s = 1e300\n[[conditions]]\nname = "a"\n',
     "line 2: clock.step_s: expected a number in (0, 3600], found 1e+300"),
    ('[learner]\np_i = inf\n[[conditions]]\nname = "a"\n',
     "line 2: learner.p_i: expected a finite number >= 0, found inf"),
    ('[ics]\nr_teach = inf\n[[conditions]]\nname = "a"\n',
     "line 2: ics.r_teach: expected a finite number >= 0, found inf"),
    # nan is no setting; inf only where it means something (these stalled or broke a run)
    ('[live.input]\ndwell_s = nan\n[[conditions]]\nname = "a"\n',
     "line 2: live.input.dwell_s: expected a number, found nan"),
    ('[teaching]\ntiming = "passive"\nbudget = 5\npatience_s = inf\n'
     '[[conditions]]\nname = "a"\n',
     "line 4: teaching.patience_s: expected a number in (0, 3600], found inf"),
    ('[clock]\nstep_s = inf\n[[conditions]]\nname = "a"\n',
     "line 2: clock.step_s: expected a number in (0, 3600], found inf"),
    ('[load]\nw_physical = inf\n[[conditions]]\nname = "a"\n',
     "line 2: load.w_physical: expected a finite number >= 0, found inf"),
    ('[teaching.teacher.human]\nrt_median_s = inf\n[[conditions]]\nname = "a"\n',
     "line 2: teaching.teacher.human.rt_median_s: expected a finite number > 0, found inf"),
    # a teacher is a table or a name: the message says both ways (it said "a table" only)
    ('[teachers.anna]\nkind = "human"\n[[conditions]]\nname = "a"\n[conditions.teaching]\n'
     'teacher = 5\n',
     "line 6: conditions[0].teaching.teacher: expected a table, or the name of a "
     "[teachers.NAME] table ('anna'), found an integer 5"),
    ('[teaching]\nteacher = 5\n[[conditions]]\nname = "a"\n',
     "line 2: teaching.teacher: expected a table, or the name of a [teachers.NAME] table (none "
     "are defined), found an integer 5"),
]


@pytest.mark.parametrize(("text", "fragment"), BAD)
def test_bad_protocols_fail_with_file_line_key_expected_and_found(tmp_path, capsys, text,
                                                                  fragment):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ProtocolError) as info:
        load_protocol(path)
    assert str(info.value).startswith(f"{path}")
    assert fragment in str(info.value)
    # the command says the same in one line, exits 2, and writes no run folder
    code = main(["run", str(path), "--out", str(tmp_path / "runs"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("study: error: ") and fragment in err
    assert "Traceback" not in err
    assert not (tmp_path / "runs").exists()


def test_infinity_is_taken_where_it_means_something(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text('[clock]\navailable_s = inf\n[learner]\ntheta_ga = inf\n'
                    '[teaching.teacher]\nkind = "human"\n'
                    '[teaching.teacher.human]\nwatch_mean_s = 30.0\naway_mean_s = inf\n'
                    'vigilance_tau_s = inf\n[[conditions]]\nname = "a"\n')
    condition = load_protocol(path).conditions[0]
    human = condition.teaching.teacher.human
    assert condition.learner.theta_ga == float("inf")  # no GA
    assert condition.clock.available_s == float("inf")  # the teacher stays the whole run
    assert human.vigilance_tau_s == float("inf") and human.away_mean_s == float("inf")


def test_a_teacher_preset_must_exist(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text('[teachers.calm]\nkind = "human"\n[[conditions]]\nname = "a"\n'
                    '[conditions.teaching]\ntiming = "anytime"\nbudget = 3\nteacher = "clam"\n')
    with pytest.raises(ProtocolError, match=r"line 8: conditions\[0\].teaching.teacher: unknown "
                       r"teacher 'clam' \(did you mean 'calm'\?\); defined in "
                       r"\[teachers.NAME\] tables: calm"):
        load_protocol(path)


USES_FILE = '[teachers.x]\nfile = {file}\n[[conditions]]\nname = "a"\n'


def test_a_protocol_with_one_teacher_serves_as_a_teacher_file(tmp_path):
    (tmp_path / "t.toml").write_text('name = "other"\n[teachers.p]\nkind = "noisy_oracle"\n'
                                     'error_rate = 0.3\n[[conditions]]\nname = "b"\n')
    path = tmp_path / "p.toml"
    path.write_text('[teachers.x]\nfile = "t.toml"\n[[conditions]]\nname = "a"\n'
                    '[conditions.teaching]\ntiming = "anytime"\nbudget = 2\nteacher = "x"\n')
    teacher = load_protocol(path).conditions[0].teaching.teacher
    assert (teacher.kind.value, teacher.error_rate, teacher.name) == ("noisy_oracle", 0.3, "x")


def test_a_teacher_file_may_name_another(tmp_path):
    """A protocol's one teacher that is itself `file = ...` (it was refused: 'unknown key')."""
    (tmp_path / "fits").mkdir()
    (tmp_path / "fits" / "fitted.toml").write_text('[teachers.f]\nkind = "noisy_oracle"\n'
                                                   'error_rate = 0.2\n')
    (tmp_path / "fits" / "team.toml").write_text('[teachers.p]\nfile = "fitted.toml"\n')
    path = tmp_path / "p.toml"
    path.write_text('[teachers.x]\nfile = "fits/team.toml"\n[[conditions]]\nname = "a"\n'
                    '[conditions.teaching]\ntiming = "anytime"\nbudget = 2\nteacher = "x"\n')
    teacher = load_protocol(path).conditions[0].teaching.teacher
    assert (teacher.kind.value, teacher.error_rate, teacher.name) == ("noisy_oracle", 0.2, "x")
    # a replay teacher's session, too, is found from its own file (through the chain)
    (tmp_path / "fits" / "sess.events.arrows").write_bytes(b"")
    (tmp_path / "fits" / "fitted.toml").write_text('[teachers.f]\nkind = "replay"\n'
                                                   'session = "sess.events.arrows"\n')
    teacher = load_protocol(path).conditions[0].teaching.teacher
    assert teacher.session == str((tmp_path / "fits" / "sess.events.arrows").resolve())


REPLAYED = """\
experiments = 1
teaching.budget = 2
[teachers.old]
kind = "replay"
session = "{preset}"
[teaching.teacher]
kind = "replay"
session = "{wide}"
[[conditions]]
name = "alone"
[[conditions]]
name = "by-name"
teaching = {{ timing = "anytime", teacher = "old" }}
[[conditions]]
name = "inline"
[conditions.teaching]
timing = "anytime"
teacher = {{ kind = "replay", session = "{inline}" }}
[[conditions]]
name = "wide"
teaching = {{ timing = "anytime" }}
"""


@pytest.mark.parametrize(("missing", "fragment"), [
    ("preset", "line 5: teachers.old.session: teacher 'old': {}: expected a session"),
    ("inline", "line 18: conditions[2].teaching.teacher.session: {}: expected a session"),
    ("wide", "line 8: teaching.teacher.session: {}: expected a session"),
])
def test_a_replayed_session_that_is_not_there_is_refused_at_its_line(tmp_path, missing,
                                                                     fragment):
    (tmp_path / "there.events.arrows").write_bytes(b"")
    sessions = dict.fromkeys(("preset", "inline", "wide"), "there.events.arrows")
    sessions[missing] = "gone/person__000"
    path = tmp_path / "p.toml"
    path.write_text(REPLAYED.format(**sessions))
    with pytest.raises(ProtocolError) as refused:
        load_protocol(path)
    assert str(refused.value).startswith(f"{path}, ") and fragment.format(
        "gone/person__000") in str(refused.value) and "found nothing there" in str(refused.value)
    # a condition without teaching reads no session, nor does a named teacher nobody teaches
    # with, and a run folder's protocol loads as it was recorded, its sessions moved or not
    if missing == "wide":
        path.write_text(REPLAYED.format(**sessions).rpartition("[[conditions]]")[0])
        assert [c.name for c in load_protocol(path).conditions] == ["alone", "by-name",
                                                                    "inline"]
    elif missing == "preset":
        unused = REPLAYED.format(**sessions).replace('timing = "anytime", teacher = "old"',
                                                     'timing = "none", teacher = "old"')
        path.write_text(unused)
        assert load_protocol(path).conditions[1].name == "by-name"
        path.write_text(unused.replace('teacher = "old"', 'teacher = { kind = "human" }'))
        assert load_protocol(path).conditions[1].teaching.teacher.kind.value == "human"
    else:
        assert load_protocol(path, recorded=True).conditions[2].name == "inline"


@pytest.mark.parametrize(("file", "content", "fragment"), [
    ("5", None, "p.toml, line 2: teachers.x.file: expected a file name (a string), found an "
                "integer 5"),
    ('"t.toml"', b"\xff\xfe[teachers.p]\n", "t.toml: expected a readable teacher file, found: "
                                             "'utf-8' codec can't decode"),
    ('"t.toml"', b'[teachers.p]\n[teachers.q]\n', "found 2 tables"),
    ('""', None, "teachers.x.file: expected a file name (a string), found a string ''"),
    ('"t.toml"', b"teachers = 5\n", "expected one [teachers.X] table in "),
    ('"t.toml"', b'[teachers]\np = "oracle"\n', "found teachers.p = a string 'oracle'"),
    ('"t.toml"', b"[teachers.p\n", "t.toml: not valid TOML: "),
    # a mistake inside the teacher file names that file, its line and its key
    ('"t.toml"', b'# fitted\n[teachers.p]\nkind = "bogus"\n',
     "t.toml, line 3: teachers.p.kind: expected one of"),
    # a teacher file may name another, relative to itself: a missing one is named there
    ('"t.toml"', b'[teachers.p]\nfile = "other.toml"\n', "other.toml: expected a readable "
                                                          "teacher file, found: No such file"),
    ('"t.toml"', b'[teachers.p]\nfile = "t.toml"\n', "expected teacher files that end, "
                                                     "found a loop: "),
])
def test_a_teacher_file_that_is_wrong_is_named(tmp_path, file, content, fragment):
    if content is not None:
        (tmp_path / "t.toml").write_bytes(content)
    path = tmp_path / "p.toml"
    path.write_text(USES_FILE.format(file=file))
    with pytest.raises(ProtocolError) as info:
        load_protocol(path)
    assert fragment in str(info.value)


def test_a_named_teacher_changed_to_another_kind_goes_by_its_kind(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text(
        '[teachers.calm]\nkind = "human"\n[teaching]\ntiming = "anytime"\nbudget = 3\n'
        'teacher = "calm"\n'
        '[[conditions]]\nname = "calm-person"\n'
        '[[conditions]]\nname = "slower"\n[conditions.teaching.teacher.human]\n'
        'rt_median_s = 1.2\n'
        '[[conditions]]\nname = "machine"\n[conditions.teaching.teacher]\nkind = "oracle"\n'
        '[[conditions]]\nname = "named"\n[conditions.teaching.teacher]\nkind = "oracle"\n'
        'label = "machine"\n')
    names = [c.teaching.teacher.name for c in load_protocol(path).conditions]
    # (the label was 'calm' for the oracle too, and so was the analysis tables' teacher column)
    assert names == ["calm", "calm", "oracle", "machine"]


def test_files_saved_with_a_byte_order_mark_load(tmp_path, woods2):
    bom = b"\xef\xbb\xbf"
    (tmp_path / "map.txt").write_bytes(bom + "\n".join(woods2.rows).encode())
    (tmp_path / "t.toml").write_bytes(bom + b'[teachers.p]\nkind = "oracle"\n')
    path = tmp_path / "bom.toml"
    path.write_bytes(bom + b'name = "bom"\n[world]\nmap = "map.txt"\n[teachers.x]\n'
                           b'file = "t.toml"\n[[conditions]]\nname = "a"\n')
    protocol = load_protocol(path)
    assert protocol.name == "bom" and protocol.conditions[0].world.map.endswith("map.txt")
    assert load_map(protocol.conditions[0].world.map).rows == woods2.rows


def test_a_name_taken_from_the_file_name_says_so(tmp_path):
    path = tmp_path / "my protocol.toml"
    path.write_text('[[conditions]]\nname = "a"\n')
    with pytest.raises(ProtocolError, match=r"name: expected letters, digits, '\.', '_' or '-', "
                                            r"starting with a letter or digit, found 'my "
                                            r"protocol' \(taken from the file's name; set "
                                            r"name = \"\.\.\.\"\)"):
        load_protocol(path)


def test_a_missing_protocol_file(tmp_path, capsys):
    assert main(["run", str(tmp_path / "nope.toml")]) == 2
    err = capsys.readouterr().err
    assert ("nope.toml': expected a TOML file or a built-in protocol (quickstart), found "
            "neither") in err
    assert main(["run", str(tmp_path)]) == 2  # a folder (of protocols, say)
    assert (f"protocol '{tmp_path}': expected a TOML file or a built-in protocol (quickstart), "
            f"found a folder") in capsys.readouterr().err


def test_a_run_folder_s_protocol_from_before_the_kind_check_still_loads(tmp_path):
    """Resolved protocols of earlier versions could carry another kind's settings beside a
    teacher's kind (a protocol-wide human table inherited by an oracle condition): a run folder's
    protocol.toml is taken as recorded; as a protocol to run, it is refused."""
    from study.sweep import stored_protocol

    text = dump_protocol(parse_protocol('[[conditions]]\nname = "a"\n', source="p")).replace(
        "lapse_rate = 0.05", "lapse_rate = 0.2")
    (tmp_path / "protocol.toml").write_text(text)
    teacher = stored_protocol(tmp_path).conditions[0].teaching.teacher
    assert teacher.kind.value == "oracle" and teacher.human.lapse_rate == 0.05  # (unread)
    with pytest.raises(ProtocolError, match=r"conditions\[0\].teaching.teacher.human: a setting "
                       r"of the 'human' teacher only, found with kind = 'oracle'"):
        load_protocol(tmp_path / "protocol.toml")
