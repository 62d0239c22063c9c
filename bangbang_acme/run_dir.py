"""The run directory: atomic writes and CSV logs (one file per source, flushed per row)."""
from __future__ import annotations

import csv
import os
import tempfile


def atomic_write(path: str, data, mode: str = "w"):
  """Writes to a temporary file beside `path`, fsyncs, then renames over it: a reader (or a
  crash) sees the old file or the new one, never half of one."""
  directory = os.path.dirname(os.path.abspath(path))
  os.makedirs(directory, exist_ok=True)
  fd, tmp = tempfile.mkstemp(dir=directory, prefix=".tmp-" + os.path.basename(path))
  try:
    with os.fdopen(fd, mode) as f:
      f.write(data)
      f.flush()
      os.fsync(f.fileno())
    os.replace(tmp, path)
  except BaseException:
    if os.path.exists(tmp):
      os.unlink(tmp)
    raise


class CsvLogger:
  """Appends rows of scalars to `path`. The columns are fixed by the first row (or by the
  header of an existing file, on resume); later keys not among them are left out, missing
  ones left empty, so sources must write the same keys every row."""

  def __init__(self, path: str):
    self._path = path
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    self._columns = None
    if os.path.exists(path) and os.path.getsize(path) > 0:
      with open(path, newline="") as f:
        self._columns = next(csv.reader(f), None)
    self._file = open(path, "a", newline="")
    self._writer = None if self._columns is None else csv.DictWriter(
        self._file, self._columns, extrasaction="ignore")

  def write(self, row: dict):
    if self._writer is None:
      self._columns = sorted(row)
      self._writer = csv.DictWriter(self._file, self._columns, extrasaction="ignore")
      self._writer.writeheader()
    self._writer.writerow(row)
    self._file.flush()

  def close(self):
    self._file.close()
