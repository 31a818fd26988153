"""The run log: written by a thread off the control loop, at most a second behind, never stale.

The loop only puts a row into a bounded queue (it never blocks: when the disk falls behind and the
queue is full, rows are dropped and counted).  The writer thread appends the rows to an Arrow IPC
stream (``run.0.arrows`` for part 0) at least once a second, so that a run killed at any moment
(SIGKILL, power to the process cut) leaves its log up to its last second; a stream is read back
by :func:`read_run_log` as it is.  A part that is complete (``rows_per_file`` rows, or the run's
end) is compacted into Parquet (part 0 is the path given, ``run.parquet``; part ``i`` is
``run.i.parquet``), written under a temporary name and renamed, and its stream removed.

Every part carries the run's id in its schema metadata; a part of another run is never read as part
of this one, and a new log refuses to start where parts of an older one lie
(:func:`check_new_run_log`).

Every stream part is created by :func:`flexmpc._io.open_exclusive` (``O_EXCL | O_NOFOLLOW``, the
mode of every output: 0666 less the umask, never world-writable) and read back for its compaction
through the same descriptor; a file or symbolic link planted at a later part's name makes the log
fail, never written through.  What can be found before the run is checked when the writer is made
(the name, a writable directory; part 0's stream is created then); a log that fails during the
run (a full disk, a directory planted at a part's name) fails alone: the rows that follow are
dropped and counted, the loop goes on, and :meth:`RunLogWriter.close` reports the failure.
"""

from __future__ import annotations

import queue
import threading
import time
import uuid
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from flexmpc._io import atomic_path, check_path, check_writable, ensure_dir, open_exclusive
from flexmpc.errors import InputError

__all__ = [
    "RUN_LOG_COLUMNS",
    "RunLogWriter",
    "check_new_run_log",
    "read_run_log",
    "run_log_parts",
]

#: Columns of a run log, in order (the trace columns first), with their Arrow types.
RUN_LOG_COLUMNS: tuple[tuple[str, pa.DataType], ...] = (
    ("time_s", pa.float64()),
    ("u_inner_V", pa.float64()),
    ("u_outer_V", pa.float64()),
    ("force_inner_N", pa.float64()),
    ("force_outer_N", pa.float64()),
    ("ref_inner_N", pa.float64()),
    ("ref_outer_N", pa.float64()),
    ("setpoint_inner_N", pa.float64()),
    ("setpoint_outer_N", pa.float64()),
    ("state", pa.string()),
    ("source", pa.string()),
    ("fault", pa.string()),
    ("status", pa.string()),
    ("transition", pa.string()),
    ("period_ms", pa.float64()),
    ("lateness_ms", pa.float64()),
    ("compute_ms", pa.float64()),
    ("solve_time_us", pa.float64()),
    ("output_bias_inner", pa.float64()),
    ("output_bias_outer", pa.float64()),
    ("web_speed_mm_per_s", pa.float64()),
    ("web_tension_N", pa.float64()),
    ("missed_deadline", pa.bool_()),
    # version 2: the measured loop delay of the period's reading, periods (-1: not measured)
    ("loop_delay_periods", pa.int16()),
)
#: Version of the columns above (2: ``loop_delay_periods`` added at the end).
RUN_LOG_VERSION = 2
_N_COLS = len(RUN_LOG_COLUMNS)
_RUN_ID_KEY = b"flexmpc.run_id"
_VERSION_KEY = b"flexmpc.run_log_version"


def _warm_up_conversion() -> None:
    """Convert one row of every column type to Arrow arrays, before the run: pyarrow's first
    conversion of Python values initialises itself for about 0.4 s while holding the GIL, which
    in the writer thread's first flush stalled the loop for tens of periods."""
    sample = {pa.float64(): 0.0, pa.string(): "", pa.bool_(): False, pa.int16(): 0}
    for _, typ in RUN_LOG_COLUMNS:
        pa.array([sample[typ]], type=typ)


def _schema(run_id: str) -> pa.Schema:
    return pa.schema(list(RUN_LOG_COLUMNS), metadata={
        _RUN_ID_KEY: run_id.encode(), _VERSION_KEY: str(RUN_LOG_VERSION).encode()})


def _parquet_part(path: Path, index: int) -> Path:
    return path if index == 0 else path.with_name(f"{path.stem}.{index}{path.suffix}")


def _stream_part(path: Path, index: int) -> Path:
    return path.with_name(f"{path.stem}.{index}.arrows")


def _run_id_of(part: Path) -> str | None:
    try:
        if part.suffix == ".arrows":
            with pa.OSFile(str(part), "rb") as f:
                meta = pa.ipc.open_stream(f).schema.metadata or {}
        else:
            meta = pq.read_schema(part).metadata or {}
    except (OSError, pa.ArrowInvalid):
        return None
    v = meta.get(_RUN_ID_KEY)
    return v.decode() if v is not None else None


def run_log_parts(path: str | Path) -> list[Path]:
    """The parts of the run log ``path`` of one run, in order: Parquet where compacted, the
    Arrow stream where the run did not finish the part; parts of another run are left out."""
    path = Path(path)
    parts: list[Path] = []
    run_id = None
    i = 0
    while True:
        pq_part, st_part = _parquet_part(path, i), _stream_part(path, i)
        part = pq_part if pq_part.is_file() else st_part if st_part.is_file() else None
        if part is None:
            return parts
        rid = _run_id_of(part)
        if i == 0:
            run_id = rid
        elif rid != run_id:
            return parts
        parts.append(part)
        i += 1


def _read_stream(part: Path) -> pa.Table:
    """The complete record batches of a stream (a torn last batch of a killed run is dropped)."""
    with pa.OSFile(str(part), "rb") as f:
        return _read_batches(f)


def _read_batches(f) -> pa.Table:
    """The complete record batches of the stream open as ``f``, from where ``f`` stands."""
    batches = []
    try:
        reader = pa.ipc.open_stream(f)
    except pa.ArrowInvalid:
        return pa.Table.from_batches([], schema=pa.schema(list(RUN_LOG_COLUMNS)))
    schema = reader.schema
    while True:
        try:
            batches.append(reader.read_next_batch())
        except (StopIteration, pa.ArrowInvalid, OSError):
            break
    return pa.Table.from_batches(batches, schema=schema)


def read_run_log(path: str | Path):
    """All parts of the run log ``path`` (one run) as one pandas DataFrame.

    Parameters
    ----------
    path : path of part 0 (``run.parquet``; ``run.1.parquet``, ... follow it)

    Returns
    -------
    pandas.DataFrame
        The columns of :data:`RUN_LOG_COLUMNS`, units in their names, one row per period.
    """
    # lazy: pandas is slow to import; only tables and files need it
    import pandas as pd

    parts = run_log_parts(path)
    if not parts:
        raise InputError(f"run log {str(path)!r} does not exist")
    frames = [(_read_stream(p) if p.suffix == ".arrows" else pq.read_table(p)).to_pandas()
              for p in parts]
    return pd.concat(frames, ignore_index=True)


def check_new_run_log(path: str | Path, option: str = "--log") -> Path:
    """Refuse a log path that cannot be a new run log: not ``.parquet``, a name the file system
    or Arrow cannot take (too long, not UTF-8: the parts are named after it), or where a file of an
    older run log of that name lies."""
    path = check_path(path, option)
    try:
        str(path).encode("utf-8")
    except UnicodeEncodeError:
        raise InputError(f"{option} {str(path)!r}: the name is not UTF-8; a run log's parts are "
                         "named after it and read by name, which needs UTF-8") from None
    if path.suffix.lower() != ".parquet":
        raise InputError(f"{option} {str(path)!r} must end in .parquet")
    old = sorted(str(p) for p in path.parent.glob(f"{path.stem}*")
                 if p.name == path.name or p.name.startswith(f"{path.stem}.")
                 and p.suffix in (".parquet", ".arrows"))
    if old:
        raise InputError(
            f"{option} {str(path)!r}: an older run log lies there ({', '.join(old[:3])}); "
            "choose a new name or move the old one away"
        )
    return path


class RunLogWriter:
    """Write log rows from a background thread: an Arrow stream flushed every ``flush_s``,
    compacted into Parquet per part.

    Parameters
    ----------
    path : str or Path
        ``.parquet`` file of part 0 (no file of an older log of that name may exist).
    rows_per_file : int
        Rows per part (default 360,000: an hour at 10 ms).
    batch_rows : int
        Most rows per written batch.
    queue_rows : int
        Capacity of the queue between loop and writer, rows.
    flush_s : float
        Longest time a queued row waits before it is in the file, s.
    """
    def __init__(
        self,
        path: str | Path,
        *,
        rows_per_file: int = 360_000,
        batch_rows: int = 2000,
        queue_rows: int = 100_000,
        flush_s: float = 1.0,
    ) -> None:
        path = Path(path)
        if path.suffix.lower() != ".parquet":
            raise InputError(f"run log {str(path)!r} must end in .parquet")
        if rows_per_file < 1 or batch_rows < 1 or queue_rows < 1 or not flush_s > 0:
            raise InputError("rows_per_file, batch_rows, queue_rows and flush_s must be positive")
        check_new_run_log(path, "run log")
        check_writable(path, "run log")
        ensure_dir(path.parent)
        self.path = path
        self.run_id = uuid.uuid4().hex
        self.rows_per_file = int(rows_per_file)
        self.batch_rows = int(batch_rows)
        self.flush_s = float(flush_s)
        self.dropped_rows = 0
        self.written_rows = 0
        self.error: BaseException | None = None
        #: ``time_s`` of the first row the log could not write (``None`` while it writes).
        self.failed_at_s: float | None = None
        self.parts: list[Path] = []
        self._schema = _schema(self.run_id)
        # part 0's stream now: a log that cannot be created fails before the run, not in it
        try:
            self._first = open_exclusive(_stream_part(path, 0), what="run log", readable=True)
        except OSError as exc:
            raise InputError(f"run log {str(path)!r}: its stream "
                             f"{str(_stream_part(path, 0))!r} cannot be created: "
                             f"{exc.strerror or exc}") from None
        self._q: queue.Queue = queue.Queue(maxsize=int(queue_rows))
        _warm_up_conversion()
        self._thread = threading.Thread(target=self._run, name="flexmpc-runlog", daemon=True)
        self._thread.start()

    def append(self, row: tuple) -> None:
        """Queue one row (a tuple in :data:`RUN_LOG_COLUMNS` order); never blocks."""
        try:
            self._q.put_nowait(row)
        except queue.Full:
            self.dropped_rows += 1

    def close(self, timeout_s: float = 30.0) -> None:
        """Write what is queued, compact the current part and stop the thread."""
        while True:
            try:
                self._q.put(None, timeout=0.1)
                break
            except queue.Full:
                if not self._thread.is_alive():
                    break
        self._thread.join(timeout_s)
        if self.error is not None:
            raise OSError(f"run log {str(self.path)!r}: {self.failure}") from self.error

    @property
    def failure(self) -> str:
        """Why the log failed (``""`` while it writes): the error, the part and the rows lost."""
        if self.error is None:
            return ""
        exc = self.error
        why = (exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)) or \
            type(exc).__name__
        name = getattr(exc, "filename", None)
        where = f" ({name})" if isinstance(name, str) and name not in why else ""
        if self.dropped_rows:
            return (f"{why}{where}; {self.written_rows} rows written, the {self.dropped_rows} "
                    "after them dropped")
        return (f"{why}{where}; all {self.written_rows} rows written, the last part left as "
                "its Arrow stream (read_run_log reads it)")

    # ------------------------------------------------------------------------------ thread
    @staticmethod
    def _write(writer, sink, batch) -> None:
        """Append one batch to the stream and hand it to the OS (it then survives a SIGKILL)."""
        writer.write_batch(batch)
        sink.flush()

    def _run(self) -> None:
        sink = writer = None
        first, self._first = self._first, None
        index = 0
        rows_in_part = 0
        batch: list[tuple] = []
        stop = False
        next_flush = time.monotonic() + self.flush_s

        def flush() -> None:
            nonlocal sink, writer, rows_in_part, first
            while batch:
                if writer is None:
                    if first is not None:  # part 0's, created with the writer
                        sink, first = first, None
                    else:  # a new file, never one planted at the name (O_EXCL | O_NOFOLLOW)
                        sink = open_exclusive(_stream_part(self.path, index), what="run log",
                                              readable=True)
                    writer = pa.ipc.new_stream(sink, self._schema)
                take = min(len(batch), self.rows_per_file - rows_in_part)
                chunk = batch[:take]
                cols = list(zip(*chunk, strict=True))
                arrays = [pa.array(cols[i], type=RUN_LOG_COLUMNS[i][1]) for i in range(_N_COLS)]
                self._write(writer, sink, pa.RecordBatch.from_arrays(arrays, schema=self._schema))
                del batch[:take]  # written (a failed write leaves them counted as dropped)
                rows_in_part += take
                self.written_rows += take
                if rows_in_part >= self.rows_per_file:
                    compact()

        def compact() -> None:
            nonlocal sink, writer, rows_in_part, index
            if writer is None:
                return
            writer.close()
            sink.flush()
            sink.seek(0)  # read back through our descriptor, not by the name
            table = _read_batches(sink)
            sink.close()
            writer = sink = None
            stream = _stream_part(self.path, index)
            final = _parquet_part(self.path, index)
            with atomic_path(final) as tmp:
                pq.write_table(table, tmp)
            del table
            stream.unlink()
            self.parts.append(final)
            rows_in_part = 0
            index += 1

        try:
            while not stop:
                wait = max(0.0, next_flush - time.monotonic())
                try:
                    item = self._q.get(timeout=wait) if wait > 0 else self._q.get_nowait()
                except queue.Empty:
                    item = ()
                if item is None:
                    stop = True
                elif item:
                    batch.append(item)
                    while len(batch) < self.batch_rows:
                        try:
                            item = self._q.get_nowait()
                        except queue.Empty:
                            break
                        if item is None:
                            stop = True
                            break
                        batch.append(item)
                now = time.monotonic()
                if batch and (len(batch) >= self.batch_rows or stop or now >= next_flush):
                    flush()
                if now >= next_flush:
                    next_flush = now + self.flush_s
            compact()
            if first is not None:  # no row came: no part, and no empty stream left behind
                first.close()
                _stream_part(self.path, 0).unlink(missing_ok=True)
        except BaseException as exc:  # noqa: BLE001 - reported by close()
            self.error = exc
            lost = len(batch)
            self.failed_at_s = float(batch[0][0]) if batch else None
            self.dropped_rows += lost
            for obj in (writer, sink, first):
                if obj is not None:
                    try:
                        obj.close()
                    except Exception:  # noqa: BLE001
                        pass
            # keep draining (and counting) so the loop's puts never fill up, until close()
            while not stop:
                try:
                    item = self._q.get(timeout=0.5)
                except queue.Empty:
                    continue
                if item is None:
                    return
                if not item:
                    continue
                if self.failed_at_s is None:
                    self.failed_at_s = float(item[0])
                self.dropped_rows += 1
