"""The run log: Parquet written by a writer thread, off the control loop, rotated by size.

The loop only puts a row into a bounded queue (it never blocks: when the disk falls behind and the
queue is full, rows are dropped and counted).  The writer thread gathers rows into batches and
appends them to the current file; after ``rows_per_file`` rows it starts the next part.  Part 0 is
the path given (``run.parquet``), part ``i`` is ``run.i.parquet``; each part is written under a
temporary name and renamed when it is complete, so no half-written part is ever left.
"""

from __future__ import annotations

import queue
import threading
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from flexmpc._io import AtomicFile, ensure_dir
from flexmpc.errors import InputError

__all__ = ["RUN_LOG_COLUMNS", "RunLogWriter", "read_run_log", "run_log_parts"]

#: Columns of a run log, in order (the trace columns first), with their Arrow types.
RUN_LOG_COLUMNS: tuple[tuple[str, pa.DataType], ...] = (
    ("time_s", pa.float64()),
    ("u_inner_V", pa.float64()),
    ("u_outer_V", pa.float64()),
    ("force_inner_N", pa.float64()),
    ("force_outer_N", pa.float64()),
    ("ref_inner_N", pa.float64()),
    ("ref_outer_N", pa.float64()),
    ("state", pa.string()),
    ("source", pa.string()),
    ("fault", pa.string()),
    ("transition", pa.string()),
    ("period_ms", pa.float64()),
    ("lateness_ms", pa.float64()),
    ("compute_ms", pa.float64()),
    ("solve_time_us", pa.float64()),
    ("output_bias_inner", pa.float64()),
    ("output_bias_outer", pa.float64()),
    ("missed_deadline", pa.bool_()),
)
_SCHEMA = pa.schema(list(RUN_LOG_COLUMNS))
_N_COLS = len(RUN_LOG_COLUMNS)


def run_log_parts(path: str | Path) -> list[Path]:
    """The parts of the run log ``path`` that exist, in order."""
    path = Path(path)
    parts = [path] if path.exists() else []
    i = 1
    while True:
        p = path.with_name(f"{path.stem}.{i}{path.suffix}")
        if not p.exists():
            return parts
        parts.append(p)
        i += 1


def read_run_log(path: str | Path):
    """All parts of the run log ``path`` as one pandas DataFrame."""
    import pandas as pd

    parts = run_log_parts(path)
    if not parts:
        raise InputError(f"run log {str(path)!r} does not exist")
    return pd.concat([pq.read_table(p).to_pandas() for p in parts], ignore_index=True)


class RunLogWriter:
    """Write log rows to Parquet from a background thread.

    Parameters
    ----------
    path : str or Path
        ``.parquet`` file of part 0.
    rows_per_file : int
        Rotation size, rows (default 360,000: an hour at 10 ms).
    batch_rows : int
        Rows per written row group.
    queue_rows : int
        Capacity of the queue between loop and writer, rows.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        rows_per_file: int = 360_000,
        batch_rows: int = 2000,
        queue_rows: int = 100_000,
    ) -> None:
        path = Path(path)
        if path.suffix.lower() != ".parquet":
            raise InputError(f"run log {str(path)!r} must end in .parquet")
        if rows_per_file < 1 or batch_rows < 1 or queue_rows < 1:
            raise InputError("rows_per_file, batch_rows and queue_rows must be positive")
        ensure_dir(path.parent)
        self.path = path
        self.rows_per_file = int(rows_per_file)
        self.batch_rows = int(batch_rows)
        self.dropped_rows = 0
        self.written_rows = 0
        self.error: BaseException | None = None
        self.parts: list[Path] = []
        self._q: queue.Queue = queue.Queue(maxsize=int(queue_rows))
        self._thread = threading.Thread(target=self._run, name="flexmpc-runlog", daemon=True)
        self._thread.start()

    def append(self, row: tuple) -> None:
        """Queue one row (a tuple in :data:`RUN_LOG_COLUMNS` order); never blocks."""
        try:
            self._q.put_nowait(row)
        except queue.Full:
            self.dropped_rows += 1

    def close(self, timeout_s: float = 30.0) -> None:
        """Write what is queued, finish the current part and stop the thread."""
        while True:
            try:
                self._q.put(None, timeout=0.1)
                break
            except queue.Full:
                if not self._thread.is_alive():
                    break
        self._thread.join(timeout_s)
        if self.error is not None:
            raise OSError(f"run log {str(self.path)!r}: {self.error}") from self.error

    # ------------------------------------------------------------------------------ thread
    def _part_path(self, index: int) -> Path:
        if index == 0:
            return self.path
        return self.path.with_name(f"{self.path.stem}.{index}{self.path.suffix}")

    def _run(self) -> None:
        writer = None
        tmp: AtomicFile | None = None
        index = 0
        rows_in_file = 0
        batch: list[tuple] = []
        stop = False

        def flush() -> None:
            nonlocal writer, tmp, rows_in_file, index
            while batch:
                if writer is None:
                    tmp = AtomicFile(self._part_path(index))
                    writer = pq.ParquetWriter(tmp.tmp, _SCHEMA)
                take = min(len(batch), self.rows_per_file - rows_in_file)
                chunk = batch[:take]
                del batch[:take]
                cols = list(zip(*chunk, strict=True))
                arrays = [pa.array(cols[i], type=RUN_LOG_COLUMNS[i][1]) for i in range(_N_COLS)]
                writer.write_table(pa.Table.from_arrays(arrays, schema=_SCHEMA))
                rows_in_file += take
                self.written_rows += take
                if rows_in_file >= self.rows_per_file:
                    finish()

        def finish() -> None:
            nonlocal writer, tmp, rows_in_file, index
            if writer is None:
                return
            writer.close()
            self.parts.append(tmp.commit())
            writer, tmp = None, None
            rows_in_file = 0
            index += 1

        try:
            while not stop:
                try:
                    item = self._q.get(timeout=0.5)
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
                if len(batch) >= self.batch_rows or (stop and batch) or (item == () and batch):
                    flush()
            finish()
        except BaseException as exc:  # noqa: BLE001 - reported by close()
            self.error = exc
            if writer is not None:
                try:
                    writer.close()
                except Exception:  # noqa: BLE001
                    pass
            if tmp is not None:
                tmp.discard()
            # keep draining so the loop's puts never fill up
            while True:
                try:
                    if self._q.get(timeout=0.5) is None:
                        return
                except queue.Empty:
                    continue
