"""``study calibrate``: a simulated teacher fitted to recorded sessions.

From the event tables of live (or simulated) sessions it fits every setting of a
:class:`~study.teachers.human.HumanFactors` that the events can tell, by maximum likelihood,
under the model that :class:`~study.teachers.human.SimulatedHumanTeacher` simulates:

* **reaction times, lapses and vigilance, together.** A request raised while the teacher was
  watching (passive teaching) is noticed with probability
  ``n(t) = (1 - lapse) x (1 - drop x (1 - exp(-t / tau)))`` at time on task ``t``; a noticed
  request is answered after a lognormal reaction time - in time if it is shorter than the
  robot's patience. An answer gives the term ``n(t) f(latency)``; a miss gives
  ``1 - n(t) F(patience)`` for the patience in force for that request (the time from the
  request to its miss): a slow answer is a right-censored reaction, not a lapse. Reaction times
  seen whole (the ``responding`` spans of pre-teaching steps and of a simulated person's anytime
  interventions) give ``f(rt)``. The median is ``exp(mu)``, the log-sd the maximum-likelihood
  ``sigma`` (no ``n - 1`` correction). The vigilance drop is fitted when the requests span at
  least ``vigilance_tau_s`` of time on task (``tau`` itself keeps its default); otherwise the
  drop keeps its default and the lapse rate is fitted under it. In audible sessions, requests
  raised while the teacher looked away add ``audible_extra_s`` to the reaction (a shift).
* **attention** - exponential dwell times, watching and away, so a two-state Markov process.
  The state timeline shows attention only while the teacher is not busy (``responding`` and
  ``teaching`` hide it): the likelihood takes the time seen in each state and the changes seen
  out of it, and for each busy span the chance of going from the attention before it to the
  one after it. (Merging the busy spans into the spells, as before, lost the short away spells
  inside them and lengthened the watching ones.) An exponential-against-Weibull
  likelihood-ratio test on the spells seen from their start checks the shape.
* **move errors** - the share of taught moves off a shortest path (on cells that have one), with
  a 95% Wilson interval.

Paused spans (``control`` events ``pause (...)`` / ``resume (...)``) are left out: a request or a
reaction that overlaps one, and attention during one. Live sessions recorded at a clock speed
other than 1 (``study live --speed``) are refused.

The goodness of fit of the reaction model is checked two ways: a Kolmogorov-Smirnov test of the
reaction times against the fitted lognormal, each answer against it truncated at its patience
(its p-value is optimistic: the parameters were fitted to the same data), and the share of
missed requests by thirds of time on task against the fitted model's (a chi-square test). A
fit that fails either (p < :data:`POOR_FIT_P`) is reported with a warning, also written into
the teacher file.

It writes every setting of the teacher (``[teachers.NAME]``, kind ``human``), each marked as
fitted or as its default, so a simulated protocol can use it as it is or refer to it with
``[teachers.NAME] file = "..."``. It refuses, with the counts it found, when there are fewer
than :data:`MIN_REACTIONS` reaction times; lapses, attention and move errors need
:data:`MIN_REQUESTS` requests, :data:`MIN_SPELLS` attention changes and :data:`MIN_MOVES`
taught moves, or keep their defaults and say so.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import optimize, stats

from study.errors import ProtocolError, StudyError
from study.load_model import log_end
from study.protocol import Condition
from study.recording.files import event_tables, live_session_record, locate, speed_off_real_time
from study.recording.table import check_columns, read_events
from study.sweep import stored_protocol
from study.teachers.human import DwellModel, HumanFactors, ReactionModel
from study.teaching import CueKind, TeacherConfig, Timing
from study.world import grid_tables, load_map

MIN_REACTIONS = 20
"""Reaction times (whole ones and answers in time) below which calibration refuses."""
MIN_REQUESTS = 20
"""Requests needed to fit the lapse rate (and audible requests from away, the turn-back)."""
MIN_SPELLS = 5
"""Changes of attention seen each way needed to fit the dwell means."""
MIN_MOVES = 20
"""Taught moves needed to fit the move error rate."""
MIN_SHAPE_SPELLS = 20
"""Spells seen to their end needed to test the exponential shape (the likelihood-ratio test's
chi-square holds only with enough of them)."""
POOR_FIT_P = 0.01
"""Below this p-value a goodness-of-fit check says the model fits poorly."""

_DEFAULTS = HumanFactors()
_BUSY = ("responding", "teaching")  # states that hide the teacher's attention


@dataclass(frozen=True)
class Fit:
    """A fitted quantity, how much data it rests on, and how well the model fits."""

    name: str
    value: str
    samples: int
    goodness: str


@dataclass(frozen=True)
class Calibration:
    """The fitted teacher and its report."""

    factors: HumanFactors
    fits: list[Fit]
    sessions: int
    fitted: frozenset[str] = frozenset()
    """The settings of ``factors`` fitted to the data (the others are defaults)."""
    warnings: tuple[str, ...] = ()
    """Poor fits and fits that rest on little: said in the report and in the teacher file."""
    notes: tuple[str, ...] = ()
    """What the report's figures mean, and what was left out."""

    def toml(self, name: str) -> str:
        """The ``[teachers.NAME]`` tables of the fitted teacher, every setting written out."""
        lines = [f"# Fitted by `study calibrate` from {self.sessions} session(s)."]
        lines += [f"# warning: {w}" for w in self.warnings]
        lines += [f"[teachers.{name}]", 'kind = "human"', "", f"[teachers.{name}.human]"]
        for f in dataclasses.fields(HumanFactors):
            value = getattr(self.factors, f.name)
            entry = f"{f.name} = {_toml_value(value)}"
            lines.append(f"{entry:32s} # {_origin(f.name, self.fitted)}")
        return "\n".join(lines) + "\n"

    def report(self) -> str:
        """The fit, one line per quantity, then notes and warnings."""
        rows = [f"{fit.name:22s} {fit.value:34s} n = {fit.samples:<6d} {fit.goodness}"
                for fit in self.fits]
        rows += [f"note: {n}" for n in self.notes]
        rows += [f"warning: {w}" for w in self.warnings]
        return "\n".join(rows)


def _toml_value(value: object) -> str:
    if isinstance(value, (ReactionModel, DwellModel)):
        return f'"{value.value}"'
    if math.isinf(value):
        return "inf"
    return repr(round(float(value), 4))


_UNUSED = {"exg_mu_s": "reaction", "exg_sigma_s": "reaction", "exg_tau_s": "reaction",
           "dwell_log_sd": "dwell"}


def _origin(name: str, fitted: frozenset[str]) -> str:
    """Why a setting has the value written: fitted, the model chosen, or its default."""
    if name in fitted:
        return "fitted"
    if name in ("reaction", "dwell"):
        return "the model of the fit"
    if name in _UNUSED:
        return f"default (unused with this {_UNUSED[name]} model)"
    return "default, not fitted"


# ------------------------------------------------------------------------------------------
# what one session gives


@dataclass(frozen=True)
class Requests:
    """Passive-teaching requests that the teacher could answer: when they were raised, and
    whether and how fast they were answered."""

    time: np.ndarray
    """Time on task when raised (s): the session clock."""
    answered: np.ndarray
    """Answered in time (bool)."""
    latency: np.ndarray
    """Request to answer (s); NaN for a miss."""
    patience: np.ndarray
    """The robot's patience for the request (s): request to miss for a miss; for an answer,
    the session's patience (``inf`` when unknown)."""

    @staticmethod
    def empty() -> Requests:
        """No requests."""
        return Requests(np.empty(0), np.empty(0, bool), np.empty(0), np.empty(0))

    @staticmethod
    def concat(parts: list[Requests]) -> Requests:
        """The requests of several sessions."""
        if not parts:
            return Requests.empty()
        return Requests(*(np.concatenate([getattr(p, f.name) for p in parts])
                          for f in dataclasses.fields(Requests)))

    def __len__(self) -> int:
        return len(self.time)


@dataclass(frozen=True)
class Attention:
    """The teacher's attention as the state timeline shows it (hidden while busy or paused)."""

    watching_s: float = 0.0
    """Time seen attending (``watching``, or ``waiting`` while looking)."""
    away_s: float = 0.0
    """Time seen looking away."""
    to_away: int = 0
    """Changes from attending to away seen as they happened."""
    to_watching: int = 0
    """Changes from away to attending seen as they happened."""
    hidden: tuple[tuple[bool, bool, float], ...] = ()
    """Busy spans: (attending before, attending after, length) - what changed in them is not
    seen, only where it led."""
    spells: tuple[tuple[bool, float, bool], ...] = ()
    """Spells seen from their start: (attending, length seen, ended by a change seen)."""

    def __add__(self, other: Attention) -> Attention:
        return Attention(self.watching_s + other.watching_s, self.away_s + other.away_s,
                         self.to_away + other.to_away, self.to_watching + other.to_watching,
                         self.hidden + other.hidden, self.spells + other.spells)


@dataclass(frozen=True)
class SessionSamples:
    """The raw material of the fit from one session's events."""

    reactions: np.ndarray = field(default_factory=lambda: np.empty(0))
    """Reaction times seen whole (s): pre-teaching steps, a simulated person's interventions."""
    watched: Requests = field(default_factory=Requests.empty)
    """Requests raised while the teacher was watching."""
    heard: Requests = field(default_factory=Requests.empty)
    """Requests with an audible cue raised while the teacher looked away."""
    attention: Attention | None = None
    """None where the timing does not show attention (pre-teaching: always engaged)."""
    taught: int = 0
    """Taught moves on cells where a wrong move exists (when the map is known)."""
    wrong: int = 0
    """Of those, moves off a shortest path."""
    left_out: dict[str, int] = field(default_factory=dict)
    """Samples left out, and why."""


def _timeline(events: pd.DataFrame, end: float) -> pd.DataFrame:
    states = events[events["kind"] == "teacher_state"]
    starts = states["sim_time"].to_numpy(dtype=float)
    return pd.DataFrame({"state": states["state"].to_numpy(), "start": starts,
                         "stop": np.append(starts[1:], end), "seq": states["seq"].to_numpy()})


def _states_before(timeline: pd.DataFrame, seqs: np.ndarray) -> np.ndarray:
    """The teacher's state when each event happened (by sequence, not time: a reaction that
    starts at the same instant comes after the event that caused it)."""
    i = np.searchsorted(timeline["seq"].to_numpy(), seqs) - 1
    states = timeline["state"].to_numpy()
    return np.where(i >= 0, states[np.maximum(i, 0)], None)


def paused_spans(events: pd.DataFrame) -> list[tuple[float, float]]:
    """The spans during which the session was paused (``control`` events; a pause that was
    never resumed lasts to the end)."""
    controls = events[events["kind"] == "control"].sort_values("seq")
    spans, since = [], None
    for row in controls.itertuples():
        detail = str(row.detail or "")
        if detail.startswith("pause") and since is None:
            since = float(row.sim_time)
        elif detail.startswith("resume") and since is not None:
            spans.append((since, float(row.sim_time)))
            since = None
    if since is not None:
        spans.append((since, math.inf))
    return spans


def _overlaps(starts: np.ndarray, stops: np.ndarray,
              spans: list[tuple[float, float]]) -> np.ndarray:
    hit = np.zeros(len(starts), bool)
    for low, high in spans:  # a pause that begins as a reaction ends does not touch it
        hit |= (starts < high) & (stops > low)
    return hit


def _infer_timing(events: pd.DataFrame) -> Timing:
    kinds = set(events["kind"])
    if "request" in kinds:
        return Timing.PASSIVE
    if "intervention" in kinds:
        return Timing.ANYTIME
    if (events["problem"].dropna() < 0).any():
        return Timing.PRE  # pre-teaching trials are numbered below problem 0
    return Timing.NONE


def session_samples(events: pd.DataFrame, condition: Condition | None = None) -> SessionSamples:
    """The raw material of the fit from one session's events.

    ``condition`` (from the session's protocol) gives the timing, the cue, the patience and the
    map; without it the timing is read from the events, answers are checked against the
    patience the misses show, audible cues are not recognised and move errors not counted.
    """
    events = events.sort_values("seq")
    gone = events.loc[events["kind"] == "teacher_gone", "sim_time"]
    end = log_end(events)
    part_end = float(gone.iloc[0]) if len(gone) else end
    timeline = _timeline(events, end)
    paused = paused_spans(events)
    live = bool(events["wall_time"].notna().any())  # only live sessions read the wall clock
    timing = condition.teaching.timing if condition is not None else _infer_timing(events)
    left_out: dict[str, int] = {}

    def leave_out(why: str, count: int) -> None:
        if count:
            left_out[why] = left_out.get(why, 0) + int(count)

    reactions = np.empty(0)
    # A live person's intervention is their own move (no cue to react to): no reaction time.
    if timing is Timing.PRE or (timing is Timing.ANYTIME and not live):
        spans = timeline[timeline["state"] == "responding"]
        start, stop = spans["start"].to_numpy(), spans["stop"].to_numpy()
        cut = stop >= part_end  # the teacher's part ended during the reaction
        held = _overlaps(start, stop, paused) & ~cut
        keep = ~cut & ~held & (stop > start)
        leave_out("reactions overlapping a pause", held.sum())
        reactions = (stop - start)[keep]

    watched = heard = Requests.empty()
    if timing is Timing.PASSIVE:
        watched, heard = _requests(events, timeline, condition, paused, part_end, leave_out)

    attention = None
    if timing in (Timing.PASSIVE, Timing.ANYTIME):
        attention = _attention(timeline, paused, part_end)

    taught = wrong = 0
    if condition is not None:
        optimal = grid_tables(load_map(condition.world.map)).optimal  # (cached per map)
        moves = events[(events["kind"] == "taught") & events["cell"].notna()
                       & events["action"].notna()]
        masks = optimal[moves["cell"].to_numpy(dtype=np.int64)]
        right = (masks >> moves["action"].to_numpy(dtype=np.int64)) & 1 == 1
        judged = (masks != 0) & (masks != 0xFF)  # a wrong move exists, and a right one
        taught, wrong = int(judged.sum()), int((judged & ~right).sum())
    return SessionSamples(reactions, watched, heard, attention, taught, wrong, left_out)


def _requests(events, timeline, condition, paused, part_end, leave_out):
    """Requests raised while watching, and audible ones raised while away."""
    requests = events[events["kind"] == "request"]
    answers = events[events["kind"] == "answer"]
    misses = events[events["kind"] == "miss"]
    latency = dict(zip(answers["request"].astype(int), answers["latency_s"].astype(float)))
    missed = {int(r.request): (float(r.sim_time), str(r.detail)) for r in misses.itertuples()}
    raised_at = dict(zip(requests["request"].astype(int), requests["sim_time"].astype(float)))
    if condition is not None:
        session_patience = condition.teaching.patience_s
    else:  # the robot waits the same patience for every request of a session
        waits = [when - raised_at[number] for number, (when, why) in missed.items()
                 if why != "gone" and number in raised_at]
        session_patience = max(waits, default=math.inf)
    audible = condition is not None and condition.teaching.cue is CueKind.AUDIBLE
    before = _states_before(timeline, requests["seq"].to_numpy())
    groups: dict[str, list[tuple[float, bool, float, float]]] = {"watching": [], "away": []}
    for row, state in zip(requests.itertuples(), before):
        # Raised while busy with an earlier request, or (a visual cue) while looking away: the
        # reaction does not start at the request.
        if state != "watching" and not (state == "away" and audible):
            continue
        number, raised = int(row.request), float(row.sim_time)
        if raised >= part_end:
            continue
        if number in latency:
            answer = (raised, True, latency[number], session_patience)
            closed = raised + latency[number]
        elif number in missed:
            when, why = missed[number]
            if why in ("gone", "declined"):  # neither a lapse nor a slow reaction
                leave_out(f"requests missed as '{why}'", 1)
                continue
            answer = (raised, False, math.nan, when - raised)
            closed = when
        else:
            continue  # the session ended with the request open
        if _overlaps(np.array([raised]), np.array([closed]), paused)[0]:
            leave_out("requests overlapping a pause", 1)
            continue
        if answer[1] and not answer[2] > 0:
            leave_out("answers with no latency", 1)
            continue
        groups[state].append(answer)

    def table(rows):
        if not rows:
            return Requests.empty()
        time, answered, lat, pat = (np.array(c) for c in zip(*rows))
        return Requests(time.astype(float), answered.astype(bool), lat.astype(float),
                        pat.astype(float))

    return table(groups["watching"]), table(groups["away"])


def _attention(timeline: pd.DataFrame, paused, part_end: float) -> Attention:
    """Time seen in each attention state, the changes seen, and the busy spans between, up to
    the teacher's part end; a pause breaks the record (a break is not attention to the task)."""
    pieces = []  # (start, stop, attending: True / False, "busy" or "paused")
    for row in timeline.itertuples():
        start, stop = row.start, min(row.stop, part_end)
        # A state that lasts no time still shows the attention of its instant: the change from
        # away to watching right before a request is noticed is seen there.
        if start >= part_end or stop < start:
            continue
        seen = "busy" if row.state in _BUSY else row.state != "away"
        cuts = sorted((max(lo, start), min(hi, stop)) for lo, hi in paused
                      if lo < stop and hi > start)
        for lo, hi in cuts:
            if lo > start:
                pieces.append((start, lo, seen))
            pieces.append((lo, hi, "paused"))
            start = hi
        if stop > start or not cuts:
            pieces.append((start, stop, seen))
    watching_s = away_s = 0.0
    to_away = to_watching = 0
    hidden, spells = [], []
    current = None  # the spell seen from its start: [attending, length]
    previous = None  # the attention last seen, while the record is unbroken
    busy_since = None
    for start, stop, seen in pieces:
        if seen == "busy" or seen == "paused":
            if current is not None:
                spells.append((current[0], current[1], False))
                current = None
            if seen == "paused":
                previous = busy_since = None
            elif busy_since is None:
                busy_since = start
            continue
        if busy_since is not None:
            if previous is not None and start > busy_since:
                hidden.append((previous, seen, start - busy_since))
            busy_since, previous = None, None
        if previous is not None and seen != previous:
            if seen:
                to_watching += 1
            else:
                to_away += 1
            if current is not None:
                spells.append((current[0], current[1], True))
            current = [seen, 0.0]
        if current is not None:
            current[1] += stop - start
        if seen:
            watching_s += stop - start
        else:
            away_s += stop - start
        previous = seen
    if current is not None:
        spells.append((current[0], current[1], False))
    return Attention(watching_s, away_s, to_away, to_watching, tuple(hidden), tuple(spells))


# ------------------------------------------------------------------------------------------
# which sessions, and their context


def _session_context(events_path: Path, events: pd.DataFrame,
                     protocols: dict) -> tuple[Condition | None, str]:
    """The session's condition from the protocol beside it, or None and why not (``protocols``
    keeps the protocols read so far: a run folder's sessions share one)."""
    folder = events_path.parent
    run = folder.parent if folder.name == "sessions" else folder
    protocol_file = run / "protocol.toml"
    if not protocol_file.is_file():
        return None, f"no protocol.toml beside {events_path.name}"
    starts = events.loc[events["kind"] == "session_start", "detail"].dropna()
    name = str(starts.iloc[0]) if len(starts) else events_path.name.split("__")[0]
    if protocol_file not in protocols:
        try:
            protocols[protocol_file] = stored_protocol(run)  # (its maps as the run had them)
        except ProtocolError as exc:
            protocols[protocol_file] = exc
    protocol = protocols[protocol_file]
    if isinstance(protocol, ProtocolError):
        return None, f"{protocol_file} could not be read ({protocol})"
    try:
        return protocol.condition(name), ""
    except KeyError:
        return None, f"{protocol_file} has no condition '{name}'"


# ------------------------------------------------------------------------------------------
# the fit


#: The event columns the fit reads.
_COLUMNS = ("kind", "seq", "sim_time", "wall_time", "problem", "state", "request", "cell",
            "action", "latency_s", "detail")


def _check_events(path: Path, events: pd.DataFrame) -> None:
    """Refuse an event table the fit cannot read: a column missing, or a request's number
    or an answer's latency left blank (a table study did not write)."""
    check_columns(path, events.columns, _COLUMNS, "what calibrate fits from")
    for column, kinds in (("request", ("request", "answer", "miss")), ("latency_s", ("answer",))):
        blank = events.loc[events["kind"].isin(kinds) & events[column].isna(), "seq"]
        if len(blank):
            more = f" and {len(blank) - 1} more" if len(blank) > 1 else ""
            raise StudyError(f"{path}: expected a {column} on every {', '.join(kinds)} event, "
                             f"found none on the one of seq {int(blank.iloc[0])}{more}")


def calibrate(paths: list[Path]) -> Calibration:
    """Fit a simulated teacher to the recorded sessions at ``paths`` (a session's folder or
    event table; a folder of sessions, such as a run folder, stands for all of them; a
    session given twice counts once)."""
    paths = [session for path in map(Path, paths) for session in event_tables(path)]
    if not paths:
        raise StudyError("calibrate: expected at least one recorded session, found none")
    samples, notes, protocols = [], [], {}
    #: the teachers of the sessions, each with the conditions of its sessions: a person by
    #: their participant code, a simulated one by its name and settings (two unnamed ones
    #: with different settings are both called after their kind)
    teachers: dict[object, tuple[str, list[str]]] = {}
    read: dict[Path, Path] = {}  # event table -> the path given for it
    for path in paths:
        files = locate(path)
        if files.events is None:
            raise StudyError(f"{path}: expected a recorded event table, found none")
        if files.events.resolve() in read:
            notes.append(f"{path} is the session of {read[files.events.resolve()]} again: "
                         f"counted once")
            continue
        read[files.events.resolve()] = path
        events = read_events(files.events).table.to_pandas()
        _check_events(files.events, events)
        speed = speed_off_real_time(files.events, events)
        if speed is not None:
            raise StudyError(f"{path}: recorded at clock speed {speed:g} (study live --speed); "
                             f"a person's reactions and attention at another pace are not "
                             f"theirs in real time - calibrate from sessions recorded at speed 1")
        condition, why = _session_context(files.events, events, protocols)
        if condition is None:
            notes.append(f"{why}: timing read from the events, patience from the misses, "
                         f"audible cues not recognised, move errors not counted")
        # (every live participant is the protocol's one joystick teacher: the person is who
        # the session's record names, also where no protocol is beside it)
        participant = (live_session_record(files.events.parent) or {}).get("participant")
        where = condition.name if condition is not None else files.name
        if isinstance(participant, str):
            teachers.setdefault(("participant", participant),
                                (f"participant {participant}", []))[1].append(where)
        elif condition is not None and condition.teaching.timing is not Timing.NONE:
            teacher = condition.teaching.teacher
            teachers.setdefault(teacher, (teacher.name, []))[1].append(where)
        samples.append(session_samples(events, condition))
    pooled = []
    if len(teachers) > 1:  # (a run folder stands for all its sessions: all its teachers)
        names = _told_apart(teachers)
        pooled.append("the sessions were taught by " + ", ".join(
            f"{names[key]} ({', '.join(dict.fromkeys(conditions))})"
            for key, (_, conditions) in teachers.items()) + ": they are fitted as one person; "
            "give the sessions of one teacher to fit that one")
    return _fit(samples, len(read), list(dict.fromkeys(notes)), pooled)


def _told_apart(teachers: dict[object, tuple[str, list[str]]]) -> dict[object, str]:
    """Each teacher's name, with the settings that tell apart simulated ones of one name (two
    unnamed people are both called after their kind)."""
    names = {key: name for key, (name, _) in teachers.items()}
    for name in set(names.values()):
        same = [key for key in names if names[key] == name and isinstance(key, TeacherConfig)]
        if len(same) < 2:
            continue
        # (nested settings as "table.key")
        settings = [pd.json_normalize(dataclasses.asdict(key), sep=".").iloc[0].to_dict()
                    for key in same]
        differ = [k for k in settings[0] if len({str(s.get(k)) for s in settings}) > 1][:2]
        for key, values in zip(same, settings):
            names[key] = f"{name} [{', '.join(f'{k} = {values.get(k)}' for k in differ)}]"
    return names


def _fit(samples: list[SessionSamples], sessions: int, notes: list[str],
         warnings: list[str] | None = None) -> Calibration:
    reactions = np.concatenate([s.reactions for s in samples])
    watched = Requests.concat([s.watched for s in samples])
    heard = Requests.concat([s.heard for s in samples])
    left_out: dict[str, int] = {}
    for s in samples:
        for why, count in s.left_out.items():
            left_out[why] = left_out.get(why, 0) + count
    notes += [f"left out: {count} {why}" for why, count in sorted(left_out.items())]
    fits, warnings, fitted = [], list(warnings or []), set()
    model = _ReactionModel.choose(reactions, watched, heard)
    n_reactions = model.reaction_count
    if n_reactions < MIN_REACTIONS:
        seen = len(reactions) + int(watched.answered.sum()) + int(heard.answered.sum())
        why = (f"fewer than {MIN_REQUESTS} audible requests heard from away cannot fit the "
               f"turn-back time" if len(model.watched) else
               f"fewer than {MIN_REQUESTS} requests cannot fit the lapses they carry")
        unused = (f" ({seen - n_reactions} more in answers to requests, left out: {why})"
                  if seen > n_reactions else "")
        raise StudyError(f"calibrate: too little data - {n_reactions} usable reaction time(s) in "
                         f"{sessions} session(s){unused}, at least {MIN_REACTIONS} needed; "
                         f"record more teaching")
    result = model.fit()
    values = dict(result.values)
    fitted |= {_FIELD[name] for name in model.free}
    fits += result.report(model, warnings, notes)

    attention_fits, watch, away, seen = _fit_attention(
        [s.attention for s in samples if s.attention is not None], warnings)
    fits += attention_fits
    if seen:
        fitted |= {"watch_mean_s", "away_mean_s"}

    taught, wrong = sum(s.taught for s in samples), sum(s.wrong for s in samples)
    move_error = _DEFAULTS.move_error_rate
    if taught >= MIN_MOVES:
        move_error = wrong / taught
        low, high = _wilson(wrong, taught)
        fits.append(Fit("move error rate", f"{move_error:.3f}", taught,
                        f"95% CI {low:.3f}-{high:.3f} (taught moves off a shortest path)"))
        fitted.add("move_error_rate")
    else:
        fits.append(Fit("move error rate", f"kept {move_error} (default)", taught,
                        f"too few taught moves on a known map (need {MIN_MOVES})"))
    factors = HumanFactors(
        reaction=ReactionModel.LOGNORMAL, rt_median_s=math.exp(values["mu"]),
        rt_log_sd=values["sigma"], lapse_rate=values["lapse"],
        vigilance_drop=values["drop"], audible_extra_s=values["extra"],
        watch_mean_s=watch, away_mean_s=away, dwell=DwellModel.EXPONENTIAL,
        move_error_rate=move_error)
    kept = [f.name for f in dataclasses.fields(HumanFactors)
            if f.name not in fitted and f.name not in ("reaction", "dwell")]
    notes.append(f"not fitted, written with their defaults: {', '.join(kept)}")
    return Calibration(factors, fits, sessions, frozenset(fitted), tuple(warnings), tuple(notes))


#: the teacher setting each parameter of the reaction model gives
_FIELD = {"mu": "rt_median_s", "sigma": "rt_log_sd", "lapse": "lapse_rate",
          "drop": "vigilance_drop", "extra": "audible_extra_s"}
_BOUNDS = {"mu": (math.log(1e-3), math.log(1e3)), "sigma": (1e-3, 5.0), "lapse": (0.0, 0.999),
           "drop": (0.0, 1.0), "extra": (0.0, math.inf)}
#: how far above its estimate a likelihood-ratio interval looks for the end of a parameter
#: unbounded above (the audible extra), and where one that got there counts as spanning all
_UNBOUNDED_REACH_S = 60.0


@dataclass
class _ReactionModel:
    """The joint likelihood of reaction times, lapses, vigilance and the audible turn-back."""

    reactions: np.ndarray
    watched: Requests
    heard: Requests
    free: tuple[str, ...]
    fixed: dict[str, float]
    heard_found: int = 0
    """Audible requests raised while away that were found (left out when too few)."""
    tau: float = _DEFAULTS.vigilance_tau_s

    @property
    def fit_extra(self) -> bool:
        """Whether the audible turn-back time is fitted (from requests heard while away)."""
        return "extra" in self.free

    @property
    def reaction_count(self) -> int:
        """Reaction times seen: whole ones and answers in time."""
        return len(self.reactions) + int(self.watched.answered.sum()) + \
            int(self.heard.answered.sum())

    @staticmethod
    def choose(reactions: np.ndarray, watched: Requests, heard: Requests) -> _ReactionModel:
        """What the data can fit: lapses with enough requests, the vigilance drop when they
        span ``tau`` of time on task, the audible extra with enough audible requests from away."""
        free = ["mu", "sigma"]
        fixed = {"lapse": _DEFAULTS.lapse_rate, "drop": _DEFAULTS.vigilance_drop,
                 "extra": _DEFAULTS.audible_extra_s}
        heard_found = len(heard)
        if len(heard) < MIN_REQUESTS:  # too few to fit the shift they need: left out
            heard = Requests.empty()
        else:
            free.append("extra")
        if len(watched) + len(heard) >= MIN_REQUESTS:
            free.append("lapse")
            times = np.concatenate([watched.time, heard.time])
            if times.max() >= _DEFAULTS.vigilance_tau_s:
                free.append("drop")
        else:  # too few to fit lapses: leave the requests out rather than bias the rest
            watched, heard = Requests.empty(), Requests.empty()
        return _ReactionModel(reactions, watched, heard, tuple(free), fixed, heard_found)

    def unpack(self, theta: np.ndarray) -> dict[str, float]:
        values = dict(self.fixed)
        values.update(zip(self.free, (float(x) for x in theta)))
        return values

    def _notice(self, values: dict[str, float], times: np.ndarray) -> np.ndarray:
        decrement = values["drop"] * (1.0 - np.exp(-times / self.tau))
        return (1.0 - values["lapse"]) * (1.0 - decrement)

    def _log_density(self, x: np.ndarray, mu: float, sigma: float) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            logs = np.log(x)
            out = stats.norm.logpdf(logs, mu, sigma) - logs
        return np.where(x > 0, out, -np.inf)

    def _log_survival(self, x: np.ndarray, mu: float, sigma: float) -> np.ndarray:
        with np.errstate(divide="ignore"):
            return np.where(x > 0, stats.norm.logsf((np.log(np.maximum(x, 1e-300)) - mu) / sigma),
                            0.0)

    def cdf(self, x: np.ndarray, mu: float, sigma: float) -> np.ndarray:
        """The lognormal distribution function (0 at and below 0)."""
        with np.errstate(divide="ignore"):
            return np.where(x > 0, stats.norm.cdf((np.log(np.maximum(x, 1e-300)) - mu) / sigma),
                            0.0)

    def groups(self, values: dict[str, float]):
        """The request groups with the shift of their reactions."""
        yield self.watched, 0.0
        if self.fit_extra:
            yield self.heard, values["extra"]

    def log_likelihood(self, values: dict[str, float]) -> float:
        mu, sigma = values["mu"], values["sigma"]
        total = float(self._log_density(self.reactions, mu, sigma).sum())
        for requests, shift in self.groups(values):
            if not len(requests):
                continue
            notice = self._notice(values, requests.time)
            yes = requests.answered
            total += float(np.log(notice[yes]).sum())
            total += float(self._log_density(requests.latency[yes] - shift, mu, sigma).sum())
            # A miss: not noticed, or noticed and slower than the patience - summed in logs, as
            # both can be tiny.
            late = self._log_survival(requests.patience[~yes] - shift, mu, sigma)
            with np.errstate(divide="ignore"):
                total += float(np.logaddexp(np.log1p(-notice[~yes]),
                                            np.log(notice[~yes]) + late).sum())
        return total

    def _objective(self, theta: np.ndarray) -> float:
        value = self.log_likelihood(self.unpack(theta))
        return -value if math.isfinite(value) else 1e300

    def _bounds(self) -> list[tuple[float, float]]:
        bounds = []
        for name in self.free:
            low, high = _BOUNDS[name]
            if name == "extra":  # every answer heard from away comes after the turn-back
                high = float(np.min(self.heard.latency[self.heard.answered],
                                    initial=60.0)) - 1e-3
            bounds.append((low, high))
        return bounds

    def _start(self) -> np.ndarray:
        seen = np.concatenate([self.reactions, self.watched.latency[self.watched.answered]])
        logs = np.log(seen[seen > 0]) if seen.size else np.zeros(1)
        guess = {"mu": float(logs.mean()), "sigma": max(float(logs.std()), 0.05),
                 "lapse": 0.05, "drop": 0.05, "extra": 0.0}
        if self.fit_extra:
            heard = self.heard.latency[self.heard.answered]
            guess["extra"] = max(0.0, float(np.median(heard) - math.exp(guess["mu"]))) \
                if heard.size else 0.0
        bounds = self._bounds()
        return np.array([min(max(guess[n], lo), hi) for n, (lo, hi) in zip(self.free, bounds)])

    def fit(self) -> _ReactionFit:
        """The maximum-likelihood fit, with approximate 95% intervals (observed information)."""
        bounds = self._bounds()
        if self.free == ("mu", "sigma"):  # whole reactions only: the closed form
            logs = np.log(self.reactions)
            theta = np.array([logs.mean(), max(logs.std(ddof=0), _BOUNDS["sigma"][0])])
        else:
            theta = self._start()
            for _ in range(2):  # a restart from the first optimum polishes a flat valley
                found = optimize.minimize(self._objective, theta, method="L-BFGS-B",
                                          bounds=bounds)
                theta = found.x
        intervals = self._intervals(theta)
        # At a bound (no lapse seen, say) the likelihood's slope is not zero there and the Wald
        # interval does not hold (0 misses in 41 gave 0-0.306): a likelihood-ratio interval
        # instead, for each parameter whose Wald interval reaches a bound.
        profiled = set()
        for i, name in enumerate(self.free):
            low, high = intervals[name]
            if math.isnan(low) or not (low <= bounds[i][0] or high >= bounds[i][1]):
                continue
            intervals[name] = self._profile_interval(theta, i, bounds)
            profiled.add(name)
        return _ReactionFit(self.unpack(theta), intervals, frozenset(profiled))

    def _profile_interval(self, theta: np.ndarray, i: int,
                          bounds: list[tuple[float, float]]) -> tuple[float, float]:
        """The 95% likelihood-ratio interval of parameter ``i``: where the log-likelihood,
        maximised over the others, is within chi2(1, 0.95) / 2 of its maximum (clipped at the
        parameter's ``bounds``)."""
        best = self._objective(theta)
        others = [j for j in range(len(theta)) if j != i]
        threshold = stats.chi2.ppf(0.95, 1) / 2

        def excess(value: float) -> float:
            def with_value(rest: np.ndarray) -> float:
                full = theta.copy()
                full[i] = value
                full[others] = rest
                return self._objective(full)

            found = optimize.minimize(with_value, theta[others], method="L-BFGS-B",
                                      bounds=[bounds[j] for j in others])
            return min(found.fun, with_value(theta[others])) - best - threshold

        limits = []
        for end in bounds[i]:
            if not math.isfinite(end):  # (the audible extra: as far as the answers allow)
                end = theta[i] + _UNBOUNDED_REACH_S
            if end == theta[i] or excess(end) <= 0:
                limits.append(float(np.clip(end, *bounds[i])))
            else:
                limits.append(float(optimize.brentq(excess, theta[i], end, xtol=1e-5)))
        return limits[0], limits[1]

    def _intervals(self, theta: np.ndarray) -> dict[str, tuple[float, float]]:
        """Wald intervals from a finite-difference Hessian (one-sided steps at a bound, where
        :meth:`fit` replaces them with likelihood-ratio intervals)."""
        bounds = self._bounds()
        steps = np.array([1e-4 * max(1.0, abs(x)) for x in theta])
        for i, (_, high) in enumerate(bounds):  # (forward steps: only the upper bound turns them)
            if theta[i] + 2 * steps[i] > high:
                steps[i] = -steps[i]
        f0 = self._objective(theta)
        k = len(theta)
        shifted = [self._objective(theta + steps[i] * np.eye(k)[i]) for i in range(k)]
        hessian = np.empty((k, k))
        for i in range(k):
            for j in range(i, k):
                both = self._objective(theta + steps[i] * np.eye(k)[i] + steps[j] * np.eye(k)[j])
                hessian[i, j] = hessian[j, i] = \
                    (both - shifted[i] - shifted[j] + f0) / (steps[i] * steps[j])
        try:
            variances = np.diag(np.linalg.inv(hessian))
        except np.linalg.LinAlgError:
            variances = np.full(k, math.nan)
        # not a maximum in some direction (a flat likelihood): no interval
        errors = np.sqrt(np.where(variances > 0, variances, math.nan))
        out = {}
        for name, x, se, (low, high) in zip(self.free, theta, errors, bounds):
            out[name] = (max(low, x - 1.96 * se), min(high, x + 1.96 * se)) \
                if math.isfinite(se) else (math.nan, math.nan)
        return out

    def transforms(self, values: dict[str, float]) -> np.ndarray:
        """Each reaction's probability-integral transform: uniform if the model is right (an
        answer's against the lognormal truncated at its patience)."""
        mu, sigma = values["mu"], values["sigma"]
        parts = [self.cdf(self.reactions, mu, sigma)]
        for requests, shift in self.groups(values):
            yes = requests.answered
            reach = self.cdf(requests.patience[yes] - shift, mu, sigma)
            reach = np.where(np.isinf(requests.patience[yes]), 1.0, reach)
            parts.append(self.cdf(requests.latency[yes] - shift, mu, sigma) / reach)
        return np.concatenate(parts)

    def misses_by_time(self, values: dict[str, float]) -> list[tuple[int, int, float, float]]:
        """By thirds of time on task: (requests, misses observed, misses the fit expects, their
        variance)."""
        rows = []
        for requests, shift in self.groups(values):
            if not len(requests):
                continue
            notice = self._notice(values, requests.time)
            limit = requests.patience
            reach = np.where(np.isinf(limit), 1.0, self.cdf(limit - shift, values["mu"],
                                                            values["sigma"]))
            miss = 1.0 - notice * reach
            rows += list(zip(requests.time, ~requests.answered, miss))
        rows.sort()
        out = []
        for part in np.array_split(np.arange(len(rows)), 3):
            if not part.size:
                continue
            missed = sum(int(rows[i][1]) for i in part)
            expected = sum(rows[i][2] for i in part)
            variance = sum(rows[i][2] * (1 - rows[i][2]) for i in part)
            out.append((len(part), missed, expected, variance))
        return out


@dataclass
class _ReactionFit:
    values: dict[str, float]
    intervals: dict[str, tuple[float, float]]
    profiled: frozenset[str] = frozenset()
    """The parameters at (or near) a bound, whose interval is a likelihood-ratio one."""

    def interval(self, name: str, unit: str = "") -> str:
        """``95% CI low-high`` of ``name``, saying when it is a likelihood-ratio interval."""
        low, high = self.intervals[name]
        how = " (likelihood ratio: at a bound)" if name in self.profiled else ""
        return f"95% CI {low:.3f}-{high:.3f}{unit}{how}"

    def report(self, model: _ReactionModel, warnings: list[str], notes: list[str]) -> list[Fit]:
        """The report's lines for reactions, lapses, vigilance and the audible extra."""
        v, ci = self.values, self.intervals
        mu, sigma = v["mu"], v["sigma"]
        n = model.reaction_count
        total = len(model.watched) + len(model.heard)
        missed = total - (n - len(model.reactions))
        ks = stats.kstest(model.transforms(v), "uniform")
        goodness = f"KS D = {ks.statistic:.3f}, p = {ks.pvalue:.2f}"
        low, high = ci["mu"]
        rows = [Fit("reaction time", f"median {math.exp(mu):.3f} s, log-sd {sigma:.3f}", n,
                    f"{goodness}; 95% CI median {math.exp(low):.3f}-{math.exp(high):.3f} s, "
                    f"log-sd {ci['sigma'][0]:.3f}-{ci['sigma'][1]:.3f}")]
        flat = [_FIELD[name] for name, (low, _) in ci.items() if math.isnan(low)]
        if flat:
            warnings.append(f"the data hardly tell {', '.join(flat)} (the likelihood is flat "
                            f"there: no interval); record more, or longer, sessions")
        # (a likelihood-ratio interval over all the values allowed: nothing was learnt)
        everything = [_FIELD[name] for name, bound in zip(model.free, model._bounds())
                      if name in self.profiled and ci[name][0] <= bound[0]
                      and ci[name][1] >= min(bound[1], v[name] + _UNBOUNDED_REACH_S)]
        if everything:
            warnings.append(f"the data hardly tell {', '.join(everything)} (its 95% interval "
                            f"spans every value allowed); record more, or longer, sessions")
        notes.append("reaction time KS: answers against the fitted lognormal truncated at their "
                     "patience, whole reactions against the lognormal; its p-value is "
                     "optimistic, as the parameters were fitted to the same data")
        if ks.pvalue < POOR_FIT_P:
            warnings.append(f"the lognormal fits the reaction times poorly (KS D = "
                            f"{ks.statistic:.3f}, p = {ks.pvalue:.3f}, even though that p is "
                            f"optimistic): the simulated teacher's reactions will differ")
        if len(model.watched):
            patience = model.watched.patience[~model.watched.answered]
            patience = patience[np.isfinite(patience)]
            if patience.size:
                p = float(np.median(patience))
                slow = 1.0 - float(model.cdf(np.array([p]), mu, sigma)[0])
                rows[0] = dataclasses.replace(
                    rows[0], goodness=f"{rows[0].goodness}; {missed} misses, lapses or past "
                                      f"the patience (P(RT > {p:g} s) = {slow:.2f})")
                if slow > 0.5:
                    warnings.append(f"most reactions would be slower than the robot's patience "
                                    f"({p:g} s; fitted P(RT > patience) = {slow:.2f}): the "
                                    f"median is extrapolated from the fast ones")
        if "lapse" in model.free:
            thirds = model.misses_by_time(v)
            chi2 = sum((o - e) ** 2 / var for _, o, e, var in thirds if var > 0)
            df = max(1, len(thirds) - (2 if "drop" in model.free else 1))
            p_value = float(stats.chi2.sf(chi2, df))
            shares = "/".join(f"{o / n_:.0%}" for n_, o, _, _ in thirds)
            predicted = "/".join(f"{e / n_:.0%}" for n_, _, e, _ in thirds)
            under = "" if "drop" in model.free else " (under the default vigilance drop)"
            rows.append(Fit("lapse rate", f"{v['lapse']:.3f}", total,
                            f"{self.interval('lapse')}{under}; misses by time on task "
                            f"(thirds) {shares}, fitted {predicted} (chi2 p = {p_value:.2f})"))
            if p_value < POOR_FIT_P:
                warnings.append(f"the missed requests do not follow the fitted lapse and "
                                f"vigilance model over time on task (chi2 p = {p_value:.3f})")
        else:
            rows.append(Fit("lapse rate", f"kept {v['lapse']} (default)", total,
                            f"too few requests while watching (need {MIN_REQUESTS})"))
        if "drop" in model.free:
            rows.append(Fit("vigilance drop", f"{v['drop']:.3f}", total,
                            f"{self.interval('drop')} (tau {model.tau:g} s, its default)"))
        else:
            span = float(np.max(np.concatenate([model.watched.time, model.heard.time]),
                                initial=0.0))
            rows.append(Fit("vigilance drop", f"kept {v['drop']} (default)", total,
                            f"requests span {span:.0f} s of time on task, the fit needs "
                            f"{model.tau:g} s (tau)" if "lapse" in model.free else
                            "too few requests"))
        if model.fit_extra:
            rows.append(Fit("audible extra", f"{v['extra']:.3f} s", len(model.heard),
                            f"{self.interval('extra', ' s')} (audible requests from away)"))
        else:
            why = (f"too few audible requests raised while away (need {MIN_REQUESTS})"
                   if model.heard_found else "no audible request raised while away")
            rows.append(Fit("audible extra", f"kept {v['extra']} s (default)",
                            model.heard_found, why))
        return rows


def _fit_attention(parts: list[Attention], warnings: list[str]):
    """Exponential watching and away means; returns the report lines, the means and whether
    they were fitted."""
    if not parts:
        return ([Fit("attention", "kept always watching (default)", 0,
                     "no passive or anytime session (pre-teaching hides attention)")],
                math.inf, 0.0, False)
    seen = sum(parts, Attention())
    hidden = np.array(seen.hidden, dtype=float).reshape(-1, 3)
    went_away = seen.to_away + int(((hidden[:, 0] == 1) & (hidden[:, 1] == 0)).sum())
    came_back = seen.to_watching + int(((hidden[:, 0] == 0) & (hidden[:, 1] == 1)).sum())
    if went_away == 0 and seen.away_s == 0.0:
        # (what a fit would give too, but from no change of attention at all: as the rule for
        # too few changes says, the default is kept, and the teacher file says so)
        return ([Fit("attention", "kept always watching (default)", 0,
                     f"never looked away in {seen.watching_s:.0f} s seen (need {MIN_SPELLS} "
                     f"changes each way to fit)")], math.inf, 0.0, False)
    if went_away < MIN_SPELLS or came_back < MIN_SPELLS:
        return ([Fit("attention", "kept always watching (default)", went_away,
                     f"too few changes of attention (need {MIN_SPELLS} each way)")],
                math.inf, 0.0, False)
    watch, away = _dwell_means(seen, hidden)
    fits = []
    for label, attending, mean, changes, exposure in (
            ("watching spells", True, watch, went_away, seen.watching_s),
            ("away spells", False, away, came_back, seen.away_s)):
        lengths = np.array([s[1] for s in seen.spells if s[0] is attending])
        ended = np.array([s[2] for s in seen.spells if s[0] is attending], bool)
        shape, p_value = _weibull_check(lengths, ended)
        check = (f"exponential vs Weibull: shape {shape:.2f}, LR p = {p_value:.2f}"
                 if math.isfinite(p_value) else
                 f"too few spells seen to their end to check the shape (need {MIN_SHAPE_SPELLS})")
        fits.append(Fit(label, f"mean {mean:.1f} s", changes,
                        f"{exposure:.0f} s seen, {hidden[:, 2].sum():.0f} s hidden by busy "
                        f"spans; {check}"))
        if p_value < POOR_FIT_P:
            warnings.append(f"{label} are not exponential (Weibull shape {shape:.2f}, LR p = "
                            f"{p_value:.3f}): the simulated teacher's attention will differ")
    return fits, watch, away, True


def _dwell_means(seen: Attention, hidden: np.ndarray) -> tuple[float, float]:
    """The maximum-likelihood means of exponential watching and away dwell times: attention is
    a two-state Markov process, seen in the open (its exposure and changes) and across each busy
    span (where it was before and after: the transition probability over the span)."""
    start_w = seen.watching_s / max(seen.to_away, 1)
    start_a = seen.away_s / max(seen.to_watching, 1)
    before, after, length = hidden[:, 0] == 1, hidden[:, 1] == 1, hidden[:, 2]

    def negative_log_likelihood(log_means: np.ndarray) -> float:
        go, back = np.exp(-log_means)  # rates: watching to away, away to watching
        total = go + back
        decay = np.exp(-total * length)
        stay_w = (back + go * decay) / total
        stay_a = (go + back * decay) / total
        p = np.where(before, np.where(after, stay_w, 1 - stay_w),
                     np.where(after, 1 - stay_a, stay_a))
        value = (seen.to_away * math.log(go) - go * seen.watching_s
                 + seen.to_watching * math.log(back) - back * seen.away_s
                 + np.log(np.maximum(p, 1e-300)).sum())
        return -float(value)

    found = optimize.minimize(negative_log_likelihood,
                              np.log([max(start_w, 1e-3), max(start_a, 1e-3)]),
                              method="Nelder-Mead", options={"xatol": 1e-6, "fatol": 1e-9})
    watch, away = np.exp(found.x)
    return float(watch), float(away)


def _weibull_check(lengths: np.ndarray, ended: np.ndarray) -> tuple[float, float]:
    """Likelihood-ratio test of the exponential against the Weibull on right-censored spells:
    the Weibull shape and the p-value (NaN with fewer than :data:`MIN_SHAPE_SPELLS` ended
    spells)."""
    keep = lengths > 0
    lengths, ended = lengths[keep], ended[keep]
    if ended.sum() < MIN_SHAPE_SPELLS:
        return math.nan, math.nan

    def log_likelihood(shape: float, scale: float) -> float:
        z = lengths / scale
        dens = np.log(shape / scale) + (shape - 1) * np.log(z)
        return float((ended * dens).sum() - (z ** shape).sum())

    exp_scale = lengths.sum() / ended.sum()
    exp_ll = log_likelihood(1.0, exp_scale)
    found = optimize.minimize(lambda p: -log_likelihood(math.exp(p[0]), math.exp(p[1])),
                              np.array([0.0, math.log(exp_scale)]), method="Nelder-Mead")
    shape = math.exp(found.x[0])
    statistic = max(0.0, 2 * (-found.fun - exp_ll))
    return shape, float(stats.chi2.sf(statistic, 1))


def _wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)
