"""Append-only result rows on disk: checkpointed, resumable long runs that never lose or corrupt rows.

A :class:`RowLog` is a JSON-lines file. Its first line is a header
``{"jaxplan_rowlog": 1, "meta": {...}}`` holding the run's configuration; every further line is
one result row (a JSON object) carrying a unique key (``"id"`` by default). Sweeps, Monte-Carlo runs
and benchmarks append rows as they finish and, when restarted with the same ``meta``, skip the keys
in :attr:`RowLog.done`.

Every :meth:`RowLog.append` rewrites the whole file through :func:`jaxplan.scene.atomic_write_text`
(temporary file in the same folder, flush, fsync, ``os.replace``), so a process killed at any
instant (SIGKILL, power loss after the fsync) leaves either the old file or the new one, never a
torn line. The cost is O(file size) per append; append in chunks (tens to hundreds of rows), not
row by row, for runs of many thousand rows.

Example:
  >>> log = RowLog("out/sweep.jsonl", meta={"experiment": "sweep", "seed": 0})
  >>> todo = [i for i in range(100) if i not in log.done]
  >>> log.append([{"id": i, "success": True} for i in todo[:10]])
"""

from __future__ import annotations

import copy
import json
import os
from typing import Any

from .errors import ConfigError, InputError

_FORMAT = "jaxplan_rowlog"
_VERSION = 1


def _canonical(x: Any, where: str) -> Any:
    """``x`` as plain JSON values (numpy scalars/arrays converted, non-finite floats -> ``None``)."""
    from .cli import _jsonable

    x = _jsonable(x)
    try:
        return json.loads(json.dumps(x, allow_nan=False))
    except (TypeError, ValueError) as e:
        raise InputError(f"{where} must be JSON-serialisable (numbers, strings, bools, lists, dicts), got {e}") from None


def _hashable_key(v: Any, key: str, where: str) -> Any:
    if isinstance(v, (str, int, float, bool)) or v is None:
        return v
    if isinstance(v, list):
        return tuple(_hashable_key(u, key, where) for u in v)
    raise InputError(f"{where}: key {key!r} must be a string, number or list of them, got {type(v).__name__} {v!r}")


def _differences(a: dict, b: dict, prefix: str = "") -> list[str]:
    """Human-readable list of where two JSON dicts differ (``meta.seed: 0 on disk != 1 given``)."""
    out = []
    for k in sorted(set(a) | set(b), key=str):
        name = f"{prefix}{k}"
        if k not in a:
            out.append(f"{name} missing on disk (given {b[k]!r})")
        elif k not in b:
            out.append(f"{name} not given (on disk {a[k]!r})")
        elif isinstance(a[k], dict) and isinstance(b[k], dict):
            out.extend(_differences(a[k], b[k], name + "."))
        elif a[k] != b[k]:
            out.append(f"{name}: {a[k]!r} on disk != {b[k]!r} given")
    return out


class RowLog:
    """Append-only result rows as JSON lines, resumable, never corrupt.

    Args:
      path: the ``.jsonl`` file. Created (with its folder and the header line) if missing.
      meta: the run's configuration (JSON-serialisable dict). A file that exists must have been
        written with the same ``meta``; resuming a run under a different configuration would mix rows
        of two experiments.
      key: the row field that identifies a row (unique within the file).

    Attributes:
      done: set of the keys of the rows already on disk (lists are stored as tuples).

    Raises:
      InputError: ``path`` exists but is not a row log (bad JSON, missing header, a row without the
        key, a duplicated key); the message names the path and the 1-based line number.
      ConfigError: the header's ``meta`` differs from ``meta``; the message names each difference.
    """

    def __init__(self, path: str | os.PathLike, meta: dict, key: str = "id"):
        if not isinstance(meta, dict):
            raise InputError(f"meta must be a dict, got {type(meta).__name__}")
        if not isinstance(key, str) or not key:
            raise InputError(f"key must be a non-empty string, got {key!r}")
        self.path = os.fspath(path)
        self.key = key
        self.meta = _canonical(meta, "meta")
        self.done: set = set()
        self._rows: list[dict] = []
        self._lines: list[str] = [json.dumps({_FORMAT: _VERSION, "meta": self.meta}, sort_keys=True)]
        if os.path.exists(self.path):
            self._load()
        else:
            from .scene import atomic_write_text

            atomic_write_text(self.path, self._lines[0] + "\n")

    def _load(self) -> None:
        try:
            with open(self.path, encoding="utf-8") as f:
                lines = f.read().splitlines()
        except (OSError, UnicodeDecodeError) as e:
            raise InputError(f"{self.path}: cannot read row log: {e}") from None
        if not lines:
            raise InputError(f"{self.path}:1: empty file, expected a row-log header {{\"{_FORMAT}\": {_VERSION}, \"meta\": ...}}")
        for i, line in enumerate(lines, start=1):
            try:
                obj = json.loads(line)
            except json.JSONDecodeError as e:
                raise InputError(f"{self.path}:{i}: malformed JSON line ({e.msg} at column {e.colno})") from None
            if not isinstance(obj, dict):
                raise InputError(f"{self.path}:{i}: expected a JSON object, got {type(obj).__name__}")
            if i == 1:
                if obj.get(_FORMAT) != _VERSION or "meta" not in obj:
                    raise InputError(
                        f"{self.path}:1: not a row log: header must be {{\"{_FORMAT}\": {_VERSION}, \"meta\": ...}}, "
                        f"got keys {sorted(obj)} with version {obj.get(_FORMAT)!r}"
                    )
                if obj["meta"] != self.meta:
                    diff = _differences(obj["meta"], self.meta) if isinstance(obj["meta"], dict) else ["meta is not a dict on disk"]
                    raise ConfigError(
                        f"{self.path}: written with a different meta, refusing to mix runs: {'; '.join(diff)} "
                        f"(use another path or the same configuration)"
                    )
                continue
            if self.key not in obj:
                raise InputError(f"{self.path}:{i}: row has no key field {self.key!r} (fields {sorted(obj)})")
            k = _hashable_key(obj[self.key], self.key, f"{self.path}:{i}")
            if k in self.done:
                raise InputError(f"{self.path}:{i}: duplicated key {self.key}={obj[self.key]!r}")
            self.done.add(k)
            self._rows.append(obj)
        self._lines = lines

    def append(self, rows: list[dict]) -> None:
        """Adds ``rows`` to the file, atomically (all of them or none).

        Args:
          rows: result rows, each a dict with the key field. Numpy scalars and arrays are converted to
            JSON numbers and lists; NaN and infinities become ``null``.

        Raises:
          InputError: a row is not a dict, lacks the key, is not JSON-serialisable, or its key is
            already on disk or repeated within ``rows``. Nothing is written then.
        """
        from .scene import atomic_write_text

        if isinstance(rows, dict) or not hasattr(rows, "__iter__"):
            raise InputError(f"rows must be a list of dicts, got {type(rows).__name__}")
        new_rows, new_keys, new_lines = [], [], []
        for j, row in enumerate(rows):
            if not isinstance(row, dict):
                raise InputError(f"rows[{j}] must be a dict, got {type(row).__name__}")
            if self.key not in row:
                raise InputError(f"rows[{j}] has no key field {self.key!r} (fields {sorted(row)})")
            row = _canonical(row, f"rows[{j}]")
            k = _hashable_key(row[self.key], self.key, f"rows[{j}]")
            if k in self.done or k in new_keys:
                raise InputError(f"rows[{j}]: key {self.key}={row[self.key]!r} is already in {self.path}")
            new_rows.append(row)
            new_keys.append(k)
            new_lines.append(json.dumps(row, sort_keys=True, allow_nan=False))
        if not new_rows:
            return
        lines = self._lines + new_lines
        atomic_write_text(self.path, "\n".join(lines) + "\n")
        self._lines = lines
        self._rows.extend(new_rows)
        self.done.update(new_keys)

    def merge(self, path: str | os.PathLike) -> int:
        """Adds the rows of another row log of the same run (e.g. a part planned on another machine).

        Rows whose key is already here are left out when they are equal to the row here; the rest are
        appended atomically, in the other file's order.

        Args:
          path: an existing row log written with the same ``meta`` and key.

        Returns:
          The number of rows added.

        Raises:
          InputError: ``path`` does not exist or is not a row log, or one of its rows has a key that is
            here with different contents (the two runs disagree: nothing is written then).
          ConfigError: its ``meta`` differs from this log's.
        """
        if not os.path.exists(path):
            raise InputError(f"{os.fspath(path)}: no such row log to merge")
        other = RowLog(path, self.meta, key=self.key)
        mine = {_hashable_key(r[self.key], self.key, self.path): r for r in self._rows}
        new = []
        for row in other._rows:
            k = _hashable_key(row[self.key], self.key, other.path)
            if k not in mine:
                new.append(row)
            elif mine[k] != row:
                raise InputError(f"{other.path}: row {self.key}={row[self.key]!r} differs from the one in {self.path}; "
                                 "refusing to merge two runs that disagree")
        self.append(new)
        return len(new)

    def rows(self) -> list[dict]:
        """All rows on disk, in the order they were appended (copies; editing them changes nothing)."""
        return copy.deepcopy(self._rows)

    def __len__(self) -> int:
        return len(self._rows)

    def __repr__(self) -> str:
        return f"RowLog({self.path!r}, {len(self._rows)} rows, key={self.key!r})"
