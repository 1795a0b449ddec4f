"""The event table: in memory, as a crash-safe journal on disk, and read back from either.

During a session the events stream into a journal, an Arrow IPC stream
(``*.events.arrows``): every flush appends one record batch and hands it to the operating
system, so a session killed at any moment leaves every flushed batch readable. When the session
ends, the table is written as Parquet (the record of truth) and the journal removed. Reading
accepts either, and says when a journal was cut short.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.ipc
import pyarrow.parquet as pq

from study.errors import RunFolderError
from study.recording.events import EVENT_SCHEMA

JOURNAL_SUFFIX = ".events.arrows"
TABLE_SUFFIX = ".events.parquet"


class TableSink:
    """Keeps every flushed batch in memory and hands them out as one table."""

    def __init__(self) -> None:
        self.batches: list[pa.RecordBatch] = []

    def write(self, batch: pa.RecordBatch) -> None:
        """Keep the batch (in memory, as it is)."""
        self.batches.append(batch)

    def close(self) -> None:
        """Nothing to release."""

    def table(self) -> pa.Table:
        """All events so far, with the documented schema, in flush order (each flushed batch
        holds its events one by one, then its compiled steps; :func:`in_order` sorts)."""
        return pa.Table.from_batches(self.batches, schema=EVENT_SCHEMA)

    def __len__(self) -> int:
        return sum(b.num_rows for b in self.batches)


class JournalSink:
    """Appends every flushed batch to an Arrow IPC stream file and flushes it to the OS."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._file = open(path, "wb")  # noqa: SIM115 - held open for the session
        self._writer = pa.ipc.new_stream(self._file, EVENT_SCHEMA)
        self._file.flush()  # the schema is on disk from the start: an empty journal still reads

    def write(self, batch: pa.RecordBatch) -> None:
        """Append the batch to the journal and hand it to the OS (it survives a killed process)."""
        self._writer.write_batch(batch)
        self._file.flush()

    def close(self) -> None:
        """End the stream (its end-of-stream marker) and close the file."""
        if not self._file.closed:
            self._writer.close()
            self._file.close()


@dataclass(frozen=True)
class EventLog:
    """An event table read from disk, and whether its session ended properly."""

    table: pa.Table
    path: Path
    truncated: bool
    """The journal stopped mid-stream (the process died while writing)."""

    def count(self, kind: str) -> int:
        """How many events of ``kind`` the table holds."""
        return pc.sum(pc.equal(self.table.column("kind"), kind)).as_py() or 0

    @property
    def complete(self) -> bool:
        """The session wrote its ``session_end`` event."""
        return self.count("session_end") > 0


def read_events(path: Path) -> EventLog:
    """Read an event table (Parquet) or journal (Arrow IPC stream), even one cut short.

    Raises :class:`RunFolderError` for a missing file, or one that is not an event table.
    """
    path = Path(path)
    if not path.is_file():
        raise RunFolderError(f"{path}: expected an event table, found no such file")
    if path.stat().st_size == 0:
        if path.suffix == ".parquet":  # (written whole at a session's end, or not at all)
            raise RunFolderError(f"{path}: an empty file, where an event table was expected "
                                 f"(one is written whole: this one was emptied, or copied in "
                                 f"part)")
        raise RunFolderError(f"{path}: an empty file: the session recorded nothing before it "
                             f"stopped")
    with open(path, "rb") as file:
        magic = file.read(6)
    if magic[:4] == b"PAR1":
        try:
            table = pq.read_table(path)
        except Exception as exc:  # pyarrow raises several types for a damaged file
            raise RunFolderError(f"{path}: a damaged Parquet file ({exc})") from None
        _check_schema(path, table.schema)
        return EventLog(in_order(table), path, truncated=False)
    batches: list[pa.RecordBatch] = []
    truncated = False
    try:
        reader = pa.ipc.open_stream(path)
    except pa.ArrowInvalid:
        raise RunFolderError(f"{path}: expected an event table (Parquet) or journal (Arrow IPC "
                             f"stream), found neither") from None
    _check_schema(path, reader.schema)
    try:
        for batch in reader:
            batches.append(batch)
    except (pa.ArrowInvalid, OSError):
        truncated = True  # the writer died mid-batch: everything before it is intact
    table = in_order(pa.Table.from_batches(batches, schema=EVENT_SCHEMA))
    return EventLog(table, path, truncated=truncated)


#: What every reader of an event table needs, and of which kind.
_REQUIRED = {"session": pa.types.is_string, "seq": pa.types.is_integer,
             "sim_time": lambda kind: pa.types.is_floating(kind) or pa.types.is_integer(kind),
             "kind": pa.types.is_string}


def _check_schema(path: Path, schema: pa.Schema) -> None:
    missing = [name for name in _REQUIRED if name not in schema.names]
    if missing:
        raise RunFolderError(f"{path}: expected an event table of ics-study, found a table "
                             f"without {', '.join(missing)}")
    for name, fits in _REQUIRED.items():
        kind = schema.field(name).type
        if not fits(kind):
            raise RunFolderError(f"{path}: expected an event table of ics-study, found its "
                                 f"column {name} of type {kind}")


def check_columns(path: Path, columns, needed: tuple[str, ...], purpose: str) -> None:
    """Refuse an event table without a column ``purpose`` reads (``read_events`` asks only
    for the few every reader needs: a table of another program or version may lack others)."""
    missing = [name for name in needed if name not in columns]
    if missing:
        raise RunFolderError(f"{path}: expected an event table with the column(s) "
                             f"{', '.join(missing)} ({purpose}), found one without them")


def in_order(table: pa.Table) -> pa.Table:
    """The events in the order they happened (by ``seq``): the table itself when it is in
    that order already, as a recording without compiled steps is (a sort copies every
    column)."""
    seq = table.column("seq").to_numpy()
    if seq.size < 2 or bool((seq[1:] > seq[:-1]).all()):
        return table
    return table.sort_by("seq")


def finish_journal(journal: Path, table: pa.Table, destination: Path) -> None:
    """Write the final Parquet table atomically, then drop the journal it replaces."""
    temporary = destination.with_name(f".{destination.name}.tmp")
    pq.write_table(table, temporary, compression="zstd")
    temporary.replace(destination)
    journal.unlink(missing_ok=True)
