"""Experiment protocols: TOML files loaded into frozen, validated configs.

A protocol names the map, the learner parameters, the conditions, the number of experiments
(seeds) and of problems::

    name = "woods2-xcs"
    seed = 1
    experiments = 10
    problems = 5000

    [world]
    map = "woods2"
    max_steps = 50

    [learner]            # XCSConfig fields; anything left out takes its default
    N = 800

    [[conditions]]
    name = "no-teaching"

    [[conditions]]
    name = "low-mutation"
    [conditions.learner]  # overrides for this condition only
    mu = 0.01

Every mistake ends in one :class:`~study.errors.ProtocolError` that names the file, the line
(where it can be found) and the key, what was expected and what was found.
"""

from __future__ import annotations

import dataclasses
import enum
import re
import tomllib
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from study.errors import ConfigError, MapError, ProtocolError, RunFolderError, did_you_mean
from study.ics.config import SYNONYMS, ICSConfig, XCSConfig
from study.live.input import LiveConfig
from study.load_model import ClockConfig, LoadConfig
from study.recording.config import RecordingConfig
from study.teaching import TeacherConfig, TeacherKind, TeachingConfig, Timing
from study.world import builtin_maps, load_map

_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")  # (whole names: fullmatch, not match)


@dataclass(frozen=True, kw_only=True, slots=True)
class WorldConfig:
    """Which map the animat lives in and how long a problem may last."""

    map: str = "woods2"
    """A built-in map name (``woods2``) or a map file path (relative to the protocol file)."""
    max_steps: int = 50
    """A problem is cut after this many steps without food."""

    def __post_init__(self) -> None:
        if not 1 <= self.max_steps <= 1_000_000:  # (a problem's trace is allocated at this size)
            raise ConfigError(f"max_steps: expected an integer in 1..1000000, found "
                              f"{self.max_steps}")


@dataclass(frozen=True, kw_only=True, slots=True)
class Condition:
    """One arm of an experiment: a name, the world, the learner, and its teaching."""

    name: str
    """Label of the condition in tables and figures (letters, digits, '.', '_', '-')."""
    world: WorldConfig = dataclasses.field(default_factory=WorldConfig)
    learner: XCSConfig = dataclasses.field(default_factory=XCSConfig)
    ics: ICSConfig = dataclasses.field(default_factory=ICSConfig)
    teaching: TeachingConfig = dataclasses.field(default_factory=TeachingConfig)
    clock: ClockConfig = dataclasses.field(default_factory=ClockConfig)
    load: LoadConfig = dataclasses.field(default_factory=LoadConfig)


@dataclass(frozen=True, kw_only=True, slots=True)
class Protocol:
    """A whole experiment: every condition is run for every experiment (seed)."""

    name: str
    """Name of the experiment; run folders are named after it."""
    seed: int = 1
    """The run's one seed; every session's and component's generator is spawned from it."""
    experiments: int = 10
    """Independent repetitions (seeds) per condition."""
    problems: int = 5000
    """Problems per experiment; even-numbered problems explore, odd-numbered ones exploit."""
    description: str = ""
    """Free text, carried into the run folder."""
    conditions: tuple[Condition, ...] = ()
    recording: RecordingConfig = dataclasses.field(default_factory=RecordingConfig)
    """What the run records (``[recording]``): which sessions in full, Rerun files, flushing."""
    live: LiveConfig = dataclasses.field(default_factory=LiveConfig)
    """What ``study live`` does with a participant (``[live]``): input mapping, questionnaire."""
    source: str = ""
    """Where the protocol came from (a path, or ``built-in protocol 'x'``)."""

    def __post_init__(self) -> None:
        # (problem numbers are 32-bit in the tables; every session of a sweep is listed at once)
        for key, limit in (("experiments", 100_000), ("problems", 100_000_000)):
            if not 1 <= getattr(self, key) <= limit:
                raise ConfigError(f"{key}: expected an integer in 1..{limit}, found "
                                  f"{getattr(self, key)}")
        if self.seed < 0:
            raise ConfigError(f"seed: expected an integer >= 0, found {self.seed}")
        if not self.conditions:
            raise ConfigError("conditions: expected at least one [[conditions]] table, found none")

    def condition(self, name: str) -> Condition:
        """The condition of that name."""
        for condition in self.conditions:
            if condition.name == name:
                return condition
        raise KeyError(name)


# ------------------------------------------------------------------------------------------
# loading


class _Lines:
    """Finds the line of a key in TOML text, for error messages (tomllib gives none)."""

    _HEADER = re.compile(r"^\s*(\[\[?)\s*([A-Za-z0-9_.\-\"' ]+?)\s*\]\]?\s*(#.*)?$")
    _KEY = re.compile(r"^\s*([A-Za-z0-9_\-]+)\s*=")

    def __init__(self, text: str) -> None:
        self._index: dict[str, int] = {}
        table = ""
        array_counts: dict[str, int] = {}
        for line_no, line in enumerate(text.splitlines(), start=1):
            header = self._HEADER.match(line)
            if header:
                name = header.group(2).replace('"', "").replace("'", "").replace(" ", "")
                if header.group(1) == "[[":
                    array_counts[name] = array_counts.get(name, -1) + 1
                    table = f"{name}[{array_counts[name]}]"
                else:
                    head, _, rest = name.partition(".")
                    if head in array_counts and rest:  # [conditions.teaching.teacher]
                        table = f"{head}[{array_counts[head]}].{rest}"
                    else:
                        table = name
                self._index.setdefault(table, line_no)
                continue
            key = self._KEY.match(line)
            if key:
                path = f"{table}.{key.group(1)}" if table else key.group(1)
                self._index.setdefault(path, line_no)

    def of(self, key_path: str) -> int | None:
        """Line of ``key_path`` (``learner.mu``, ``conditions[1].learner.mu``), if found."""
        while key_path:
            if key_path in self._index:
                return self._index[key_path]
            key_path = key_path.rpartition(".")[0]
        return None


class _Reader:
    """Builds configs from parsed TOML, turning every mistake into one located message."""

    def __init__(self, source: str, text: str, base_dir: Path | None) -> None:
        self.source = source
        self.lines = _Lines(text)
        self.base_dir = base_dir
        #: named configs (``[teachers.NAME]``) that a string value may refer to, by type
        self.presets: dict[type, dict[str, Any]] = {}
        #: what a preset of each type is called in messages
        self.preset_words: dict[type, str] = {}
        #: map files replaced by copies (see parse_protocol)
        self.map_copies: dict[str, Path] = {}
        #: a run folder's resolved protocol (see parse_protocol)
        self.recorded = False
        #: each replay session found: the reader of the file and the key that first named it
        self.session_sources: dict[str, tuple[_Reader, str]] = {}

    def fail(self, key_path: str, message: str) -> typing.NoReturn:
        line = self.lines.of(key_path)
        where = f"{self.source}, line {line}" if line else self.source
        raise ProtocolError(f"{where}: {key_path}: {message}")

    def table_or_name(self, cls: type) -> str:
        """What a value of config ``cls`` may be written as, in words: a table, or for a kind
        with named presets (teachers) also one of their names."""
        if cls in self.presets:
            word = self.preset_words.get(cls, cls.__name__)
            names = ", ".join(f"'{name}'" for name in self.presets[cls]) or "none are defined"
            return f"a table, or the name of a [{word}s.NAME] table ({names})"
        return "a table"

    def build(self, cls: type, table: Any, key_path: str, base: Any = None) -> Any:
        """An instance of dataclass ``cls`` from a TOML table, over ``base`` if given."""
        if not isinstance(table, dict):
            self.fail(key_path, f"expected {self.table_or_name(cls)}, found {_describe(table)}")
        hints = typing.get_type_hints(cls)
        names = [f.name for f in dataclasses.fields(cls) if f.name != "source"]
        values: dict[str, Any] = {}
        for key, value in table.items():
            path = f"{key_path}.{key}" if key_path else key
            if key not in names:
                self.fail(path, _unknown_key(key, names, SYNONYMS))
            values[key] = self.convert(hints[key], value, path)
        if cls is TeacherConfig and "kind" in values:
            self.check_kind_keys(values, key_path)
        try:
            if base is not None:
                return dataclasses.replace(base, **values)
            return cls(**values)
        except ConfigError as exc:
            key, _, detail = str(exc).partition(": ")
            self.fail(f"{key_path}.{key}" if key_path else key, detail)
        except TypeError as exc:  # a required field left out
            missing = re.findall(r"'(\w+)'", str(exc))
            self.fail(key_path or "(top level)",
                      f"missing required key '{missing[0] if missing else exc}'")

    def check_kind_keys(self, values: dict[str, Any], key_path: str) -> None:
        """Refuse a teacher table that names its kind and sets what another kind alone reads
        (``kind = "human"`` with ``error_rate = 0.2``): the setting would go unused, unsaid.

        Such a key at its default passes: a resolved protocol (a run folder's) writes every
        key of every kind. A table without ``kind`` may set them for the conditions whose kind
        it is.
        """
        if self.recorded:
            return
        kind = values["kind"]
        defaults = TeacherConfig()
        for key in values:
            owner = TeacherConfig.KIND_OF_KEY.get(key)
            if owner is not None and owner is not kind and values[key] != getattr(defaults, key):
                instead = (" (a human teacher's wrong moves are human.move_error_rate)"
                           if key == "error_rate" and kind is TeacherKind.HUMAN else "")
                self.fail(f"{key_path}.{key}", f"a setting of the '{owner.value}' teacher "
                          f"only, found with kind = '{kind.value}', which does not read it"
                          f"{instead}")

    def preset(self, hint: type, name: str, path: str) -> Any:
        """The named config ``name`` of type ``hint``."""
        named = self.presets[hint]
        if name not in named:
            choices = ", ".join(named) or "none are defined"
            word = self.preset_words.get(hint, hint.__name__)
            self.fail(path, f"unknown {word} '{name}'{did_you_mean(name, named)}; defined in "
                      f"[{word}s.NAME] tables: {choices}")
        return named[name]

    def convert(self, hint: Any, value: Any, path: str) -> Any:
        """Check one TOML value against a field's type and convert it."""
        if isinstance(hint, type) and issubclass(hint, enum.Enum):
            names = [_enum_text(member) for member in hint]
            text = value.lower().replace("-", "_") if isinstance(value, str) else None
            if text not in names:
                self.fail(path, f"expected one of {', '.join(repr(n) for n in names)}, found "
                          f"{_describe(value)}"
                          f"{did_you_mean(str(value), names, _VALUE_ALIASES)}")
            return list(hint)[names.index(text)]
        if hint is bool:
            if not isinstance(value, bool):
                self.fail(path, f"expected true or false, found {_describe(value)}")
            return value
        if hint is int:
            if isinstance(value, bool) or not isinstance(value, int):
                self.fail(path, f"expected an integer, found {_describe(value)}")
            return value
        if hint is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                self.fail(path, f"expected a number, found {_describe(value)}")
            if value != value:  # (TOML has nan, but no setting means anything by it)
                self.fail(path, "expected a number, found nan")
            if isinstance(value, int) and not -1e308 < value < 1e308:  # (beyond any float)
                self.fail(path, f"expected a number, found an integer of {len(str(abs(value)))} "
                          f"digits")
            return float(value)
        if hint is str:
            if not isinstance(value, str):
                self.fail(path, f"expected a string, found {_describe(value)}")
            return value
        if dataclasses.is_dataclass(hint):
            if isinstance(value, str) and hint in self.presets:
                return self.preset(hint, value, path)
            return self.build(hint, value, path)
        origin = typing.get_origin(hint)
        if origin is tuple:
            if not isinstance(value, list):
                self.fail(path, f"expected an array, found {_describe(value)}")
            item = typing.get_args(hint)[0]
            return tuple(self.convert(item, v, f"{path}[{i}]") for i, v in enumerate(value))
        if origin in (types.UnionType, typing.Union):
            options = [h for h in typing.get_args(hint) if h is not type(None)]
            return self.convert(options[0], value, path)
        raise TypeError(f"no TOML conversion for {hint!r} at {path}")  # a bug, not user input


#: Other words people use for a setting's value (a trigger 'both' is 'either').
_VALUE_ALIASES = {"both": "either", "any": "either", "empty": "empty_match_set",
                  "confidence": "low_confidence"}


def _unknown_key(key: str, known: Sequence[str], aliases: dict[str, str] | None = None) -> str:
    """An unknown key's message: the likely key when there is one, else every key there is
    (a table such as [learner] has some thirty: listed beside a suggestion they buried it)."""
    suggestion = did_you_mean(key, known, aliases)
    if suggestion:
        return f"unknown key{suggestion}"
    return f"unknown key; expected one of: {', '.join(known)}"


def _describe(value: Any) -> str:
    kind = {bool: "a boolean", int: "an integer", float: "a number", str: "a string",
            dict: "a table", list: "an array"}.get(type(value), type(value).__name__)
    shown = repr(value) if not isinstance(value, (dict, list)) else ""
    return f"{kind} {shown}".strip()


#: Tables that set defaults for every condition, and that a condition may override.
_CONDITION_TABLES = ("world", "learner", "ics", "teaching", "clock", "load")
_TOP_KEYS = ("name", "description", "seed", "experiments", "problems", *_CONDITION_TABLES,
             "teachers", "recording", "live", "conditions")


def parse_protocol(text: str, *, source: str, base_dir: Path | None = None,
                   default_name: str = "protocol",
                   map_copies: Mapping[str, Path] | None = None,
                   recorded: bool = False) -> Protocol:
    """Parse and validate protocol text; ``base_dir`` resolves relative map paths.

    ``map_copies`` maps a map file's path to a copy to use instead (a run folder keeps the
    maps its sessions ran on, see :func:`study.sweep.stored_protocol`). ``recorded``: a run
    folder's resolved protocol, as an earlier version may have written it - a teacher that
    names its kind beside another kind's settings (unread) is taken, not refused.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProtocolError(f"{source}: not valid TOML: {exc}") from None
    reader = _Reader(source, text, base_dir)
    reader.map_copies = dict(map_copies or {})
    reader.recorded = recorded
    for key in data:
        if key not in _TOP_KEYS:
            reader.fail(key, _unknown_key(key, _TOP_KEYS))
    teachers = data.get("teachers", {})
    if not isinstance(teachers, dict) or not all(isinstance(t, dict) for t in teachers.values()):
        reader.fail("teachers", "expected named tables [teachers.NAME], found "
                    f"{_describe(teachers)}")
    reader.preset_words[TeacherConfig] = "teacher"
    reader.presets[TeacherConfig] = {
        name: _teacher_preset(reader, name, table) for name, table in teachers.items()}
    defaults = {key: reader.build(_table_type(key), data.get(key, {}), key)
                for key in _CONDITION_TABLES}
    raw_conditions = data.get("conditions")
    if raw_conditions is None:
        reader.fail("conditions", "expected at least one [[conditions]] table, found none")
    if not isinstance(raw_conditions, list) or not all(isinstance(c, dict)
                                                       for c in raw_conditions):
        reader.fail("conditions", f"expected [[conditions]] tables, found "
                    f"{_describe(raw_conditions)}")
    conditions = []
    for index, raw in enumerate(raw_conditions):
        conditions.append(_condition(reader, raw, f"conditions[{index}]", defaults))
    names = [c.name for c in conditions]
    for index, name in enumerate(names):
        if names.index(name) != index:
            reader.fail(f"conditions[{index}].name", f"expected a unique name, found '{name}' "
                        f"again (first at conditions[{names.index(name)}])")
    top = {k: data[k] for k in ("name", "description", "seed", "experiments", "problems")
           if k in data}
    top.setdefault("name", default_name)
    hints = typing.get_type_hints(Protocol)
    values = {key: reader.convert(hints[key], value, key) for key, value in top.items()}
    values["recording"] = reader.build(RecordingConfig, data.get("recording", {}), "recording")
    values["live"] = reader.build(LiveConfig, data.get("live", {}), "live")
    _check_name(reader, "name", values["name"],
                "" if "name" in data else " (taken from the file's name; set name = \"...\")")
    try:
        protocol = Protocol(**values, conditions=tuple(conditions), source=source)
    except ConfigError as exc:
        key, _, detail = str(exc).partition(": ")
        reader.fail(key, detail)
    return protocol


#: Names become file and folder names (with a suffix or a time stamp added): kept well inside
#: the 255 bytes a file name may have.
_NAME_LIMIT = 150


def _check_name(reader: _Reader, path: str, name: str, origin: str = "") -> None:
    if not _NAME.fullmatch(name):
        reader.fail(path, f"expected letters, digits, '.', '_' or '-', starting with a letter or "
                    f"digit, found '{name}'{origin}")
    if len(name) > _NAME_LIMIT:
        reader.fail(path, f"expected at most {_NAME_LIMIT} characters, found {len(name)}"
                    f"{origin}")


def _teacher_file_problem(data: dict) -> str | None:
    """What keeps a teacher file from being one ``[teachers.X]`` table, if anything."""
    found = data.get("teachers")
    if not isinstance(found, dict):
        return "none" if found is None else _describe(found)
    if len(found) != 1:
        return f"{len(found)} tables"
    (inner, table), = found.items()
    if not isinstance(table, dict):
        return f"teachers.{inner} = {_describe(table)}"
    return None  # (the rest of the file is not read: a protocol with one teacher may serve)


def _teacher_preset(reader: _Reader, name: str, table: dict,
                    read: tuple[Path, ...] = ()) -> TeacherConfig:
    """``[teachers.NAME]``, or ``file = "..."``: the ``[teachers.X]`` of a TOML file (such as
    the one ``study calibrate`` writes), relative to the protocol. That teacher may name a file
    in turn, and a replay teacher its session, relative to its own file (``read``: the files
    read so far, for a loop). A mistake inside a file is reported against that file, its line
    and key."""
    path = f"teachers.{name}"
    if "file" not in table:
        return _with_session_found(reader, reader.build(TeacherConfig, {"label": name, **table},
                                                        path), path)
    extra = sorted(set(table) - {"file"})
    if extra:
        reader.fail(f"{path}.{extra[0]}", "expected only 'file' beside a teacher file")
    if not isinstance(table["file"], str) or not table["file"]:
        reader.fail(f"{path}.file", f"expected a file name (a string), found "
                    f"{_describe(table['file'])}")
    spec = Path(table["file"])
    if reader.base_dir is not None and not spec.is_absolute():
        spec = reader.base_dir / spec
    try:
        text = spec.read_text(encoding="utf-8-sig")
        data = tomllib.loads(text)
    except (OSError, UnicodeDecodeError) as exc:
        reason = getattr(exc, "strerror", None) or exc  # (the path is said once, first)
        reader.fail(f"{path}.file", f"{spec}: expected a readable teacher file, found: {reason}")
    except tomllib.TOMLDecodeError as exc:
        reader.fail(f"{path}.file", f"{spec}: not valid TOML: {exc}")
    wrong = _teacher_file_problem(data)
    if wrong:
        reader.fail(f"{path}.file", f"expected one [teachers.X] table in {spec}, found "
                    f"{wrong}")
    (inner, teacher), = data["teachers"].items()
    # the file's own reader: its messages name the file, its line and its key
    own = _Reader(str(spec), text, base_dir=spec.parent)
    own.recorded = reader.recorded
    own.session_sources = reader.session_sources  # (one protocol's: shared by its files)
    if "file" in teacher:  # a teacher file naming another (a protocol's teacher, say)
        if spec.resolve() in read:
            chain = " -> ".join(str(f) for f in (*read, spec.resolve()))
            reader.fail(f"{path}.file", f"expected teacher files that end, found a loop: "
                        f"{chain}")
        chained = _teacher_preset(own, inner, teacher, (*read, spec.resolve()))
        return dataclasses.replace(chained, label=name)
    # (a replay teacher's session is found from its own file)
    return _with_session_found(own, own.build(TeacherConfig, {"label": name, **teacher},
                                              f"teachers.{inner}"), f"teachers.{inner}")


def _table_type(key: str) -> type:
    return typing.get_type_hints(Condition)[key]


def _enum_text(member: enum.Enum) -> str:
    """How an enum member is written in TOML: its string value, or its lower-case name."""
    return member.value if isinstance(member.value, str) else member.name.lower()


def _condition(reader: _Reader, raw: dict, path: str, defaults: dict[str, Any]) -> Condition:
    keys = [f.name for f in dataclasses.fields(Condition)]
    for key in raw:
        if key not in keys:
            reader.fail(f"{path}.{key}", _unknown_key(key, keys))
    if "name" not in raw:
        reader.fail(path, "missing required key 'name'")
    name = reader.convert(str, raw["name"], f"{path}.name")
    _check_name(reader, f"{path}.name", name)
    tables = {}
    for key in _CONDITION_TABLES:
        tables[key] = _build_over(reader, _table_type(key), raw.get(key, {}), f"{path}.{key}",
                                  defaults[key])
    world = _resolve_map(reader, tables["world"], f"{path}.world.map"
                         if "map" in raw.get("world", {}) else "world.map")
    tables["world"] = world
    teaching = tables["teaching"]
    # what only other kinds of teacher read (set protocol-wide, for the conditions of those
    # kinds) is left at its default: unread either way, and kept, the resolved protocol would
    # set it beside this kind, which is refused
    # (a named teacher's session was found with its [teachers.NAME]: absolute, found again)
    written = raw.get("teaching", {})
    where = (f"{path}.teaching.teacher" if isinstance(written, dict) and "teacher" in written
             else "teaching.teacher")
    teacher = _with_session_found(reader, teaching.teacher.own_settings(), where)
    if teaching.timing is not Timing.NONE:
        _check_session(reader, teacher)
    tables["teaching"] = dataclasses.replace(teaching, teacher=teacher)
    return Condition(name=name, **tables)


def _build_over(reader: _Reader, cls: type, table: Any, path: str, base: Any) -> Any:
    """A config from a condition's table laid over the protocol-wide config ``base``.

    Nested tables are laid over the base's nested config too, so a condition that sets only
    ``teaching.teacher.kind`` keeps the protocol's other teacher settings.
    """
    if not isinstance(table, dict):
        reader.fail(path, f"expected {reader.table_or_name(cls)}, found {_describe(table)}")
    names = {f.name for f in dataclasses.fields(cls)}
    nested = {}
    flat = {}
    for key, value in table.items():
        current = getattr(base, key) if key in names else None
        if isinstance(value, str) and dataclasses.is_dataclass(current) and \
                type(current) in reader.presets:
            nested[key] = reader.preset(type(current), value, f"{path}.{key}")
        elif isinstance(value, dict) and dataclasses.is_dataclass(current):
            nested[key] = _build_over(reader, type(current), value, f"{path}.{key}", current)
        else:
            flat[key] = value
    built = reader.build(cls, flat, path, base)
    if cls is TeacherConfig and built.kind is not base.kind and "label" not in flat:
        # another kind of teacher is not the named one it was laid over: it goes by its kind
        built = dataclasses.replace(built, label="")
    if nested:
        if cls is TeacherConfig and "kind" in flat:  # (the flat keys were checked by build)
            reader.check_kind_keys({"kind": built.kind, **nested}, path)
        try:
            built = dataclasses.replace(built, **nested)
        except ConfigError as exc:
            key, _, detail = str(exc).partition(": ")
            reader.fail(f"{path}.{key}", detail)
    return built


def _with_session_found(reader: _Reader, teacher: TeacherConfig,
                        key_path: str) -> TeacherConfig:
    """A replay teacher with its recorded session found as a map is: a relative path from the
    protocol's folder, else from the current directory; stored absolute once found, so that a
    run folder's protocol.toml does not depend on where it was run. Where it was first named
    (``key_path``'s ``session``, in ``reader``'s file) is kept for :func:`_check_session`."""
    if teacher.kind is not TeacherKind.REPLAY or not teacher.session:
        return teacher
    session = _located(reader, teacher.session, Path.exists)
    reader.session_sources.setdefault(session, (reader, f"{key_path}.session"))
    return dataclasses.replace(teacher, session=session)


def _check_session(reader: _Reader, teacher: TeacherConfig) -> None:
    """Refuse a replay teacher's session that is not there, at the line that names it: its
    ``[teachers.NAME]`` or teacher file, the condition's teacher table or ``[teaching.teacher]``
    (a condition that names a teacher defined elsewhere in a way this cannot find: the nearest
    line above the key). Called for the conditions with teaching alone: a teacher nobody
    teaches with reads no session. Not checked: a run folder's own protocol
    (``reader.recorded``), which loads for its analysis after the session has moved. What the
    session holds (taught steps, its map) is checked before a run (``study.sweep``)."""
    if teacher.kind is not TeacherKind.REPLAY or not teacher.session or reader.recorded:
        return
    from study.recording.files import locate  # (pyarrow: only for a replay teacher)

    try:
        locate(Path(teacher.session))
    except RunFolderError as exc:
        named, key_path = reader.session_sources[teacher.session]
        label = f"teacher '{teacher.label}': " if teacher.label else ""
        named.fail(key_path, f"{label}{exc}")


def _located(reader: _Reader, spec: str, found: typing.Callable[[Path], bool]) -> str:
    """A relative path as ``found`` finds it from the protocol's folder, else from the current
    directory, made absolute; the spec as given when neither has it (or it is absolute)."""
    path = Path(spec)
    if path.is_absolute():
        return spec
    if reader.base_dir is not None and found(reader.base_dir / path):
        return str((reader.base_dir / path).resolve())
    return str(path.resolve()) if found(path) else spec


def _resolve_map(reader: _Reader, world: WorldConfig, key_path: str) -> WorldConfig:
    """Check the map loads; store a map file's path absolute: found from the protocol's
    folder, else from the current directory (a run folder's protocol.toml must not depend on
    where it was run)."""
    spec = world.map
    if spec in reader.map_copies:
        spec = str(reader.map_copies[spec])
    if spec not in builtin_maps():
        spec = _located(reader, spec, Path.is_file)
    try:
        load_map(spec)
    except MapError as exc:
        reader.fail(key_path, str(exc))
    return dataclasses.replace(world, map=spec)


def builtin_protocols() -> list[str]:
    """Names of the protocols shipped inside the package."""
    folder = resources.files("study") / "builtin"
    return sorted(p.name.removesuffix(".toml") for p in folder.iterdir()
                  if p.name.endswith(".toml"))


def load_protocol(spec: str | Path, *, map_copies: Mapping[str, Path] | None = None,
                  recorded: bool = False) -> Protocol:
    """Load a protocol file, or a built-in protocol by name (``quickstart``); ``map_copies``
    and ``recorded`` as for :func:`parse_protocol`."""
    spec_str = str(spec)
    path = Path(spec_str)
    if not path.is_file() and spec_str in builtin_protocols():
        text = (resources.files("study") / "builtin" / f"{spec_str}.toml").read_text()
        return parse_protocol(text, source=f"built-in protocol '{spec_str}'",
                              default_name=spec_str)
    if not path.is_file():
        raise ProtocolError(
            f"protocol '{spec_str}': expected a TOML file or a built-in protocol "
            f"({', '.join(builtin_protocols())}), found "
            f"{'a folder' if path.is_dir() else 'neither'}"
        )
    try:
        # utf-8-sig: a byte-order mark (some Windows editors write one) is no TOML error
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise ProtocolError(f"{path}: cannot read the protocol file: {exc}") from None
    return parse_protocol(text, source=str(path), base_dir=path.parent, default_name=path.stem,
                          map_copies=map_copies, recorded=recorded)


# ------------------------------------------------------------------------------------------
# writing the resolved protocol back as TOML


_TOML_ESCAPES = {"\\": "\\\\", '"': '\\"', "\n": "\\n", "\t": "\\t", "\r": "\\r"}


def _toml_char(char: str) -> str:
    """One character of a TOML basic string: control characters must be escaped (a raw one
    made the run folder's protocol.toml unreadable)."""
    if char in _TOML_ESCAPES:
        return _TOML_ESCAPES[char]
    return f"\\u{ord(char):04x}" if char < " " or char == "\x7f" else char


def _toml_value(value: Any) -> str:
    if isinstance(value, enum.Enum):
        return f'"{_enum_text(value)}"'
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return '"' + "".join(_toml_char(c) for c in value) + '"'
    if isinstance(value, tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")


def _toml_table(obj: Any, header: str) -> list[str]:
    """``[header]`` with the object's plain fields, then its nested configs as sub-tables."""
    lines = ["", f"[{header}]"]
    nested = []
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            nested.append((f.name, value))
        elif f.name != "source":
            lines.append(f"{f.name} = {_toml_value(value)}")
    for name, value in nested:
        lines += _toml_table(value, f"{header}.{name}")
    return lines


def dump_protocol(protocol: Protocol) -> str:
    """The fully resolved protocol (every default filled in) as TOML text."""
    source = "".join(char if char >= " " else "?" for char in protocol.source)  # (one line)
    out = [f"# Resolved from {source}" if source else "# Resolved protocol"]
    out += [f"{k} = {_toml_value(getattr(protocol, k))}"
            for k in ("name", "description", "seed", "experiments", "problems")]
    out += _toml_table(protocol.recording, "recording")
    out += _toml_table(protocol.live, "live")
    for condition in protocol.conditions:
        out += ["", "[[conditions]]", f"name = {_toml_value(condition.name)}"]
        for f in dataclasses.fields(condition):
            value = getattr(condition, f.name)
            if dataclasses.is_dataclass(value):
                out += _toml_table(value, f"conditions.{f.name}")
    return "\n".join(out) + "\n"
