"""Columnar view of a flight log: one ``Table`` of numpy arrays per channel.

Nested objects are flattened with dots (``integrators.roll``). Column types follow the channel's
JSON schema (number -> float64 with NaN for null/missing, integer -> int64, boolean -> bool,
string -> object array of str); fields not in the schema are typed from their values; arrays and
objects inside arrays become JSON strings. Messages are decoded a chunk-batch at a time (one
``json.loads`` per batch) and converted to numpy per batch, so a 10-minute 250 Hz flight is read
in seconds with ~8 bytes per value in memory.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from operator import itemgetter
from typing import Any

import numpy as np
import orjson

from .reader import FlightLogReader
from .schemas import SCHEMAS, channel_name

__all__ = ["Table", "Tables", "read_tables"]


@dataclass
class Table:
    """One channel: message times [ns], sequence numbers and flattened columns (same length)."""

    topic: str
    name: str
    log_time_ns: np.ndarray
    publish_time_ns: np.ndarray
    sequence: np.ndarray
    columns: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.log_time_ns.shape[0])

    def time_s(self, t0_ns: int) -> np.ndarray:
        """Log time in seconds from ``t0_ns``."""
        return (self.log_time_ns - np.int64(t0_ns)).astype(np.float64) / 1e9

    def get(self, name: str) -> np.ndarray | None:
        return self.columns.get(name)

    def float(self, name: str) -> np.ndarray | None:
        """Column as float64 (NaN for missing), or None if absent / not numeric."""
        c = self.columns.get(name)
        if c is None:
            return None
        if c.dtype == object:
            try:
                return np.array([np.nan if v is None else v for v in c], dtype=np.float64)
            except (TypeError, ValueError):
                return None
        return c.astype(np.float64, copy=False)


@dataclass
class Tables:
    """All channels read from one log; ``t0_ns`` = first log time in the file (flight start)."""

    t0_ns: int
    tables: dict[str, Table]

    def __getitem__(self, topic: str) -> Table:
        return self.tables[topic]

    def get(self, topic: str) -> Table | None:
        return self.tables.get(topic)

    def __contains__(self, topic: object) -> bool:
        return topic in self.tables

    def __iter__(self):
        return iter(self.tables.values())


# --------------------------------------------------------------------------- schema types


def _schema_types(schema: Mapping[str, Any] | None) -> tuple[dict[str, str], dict[str, str]]:
    """Flattened ``field -> json type`` and ``object prefix -> additionalProperties type``."""
    types: dict[str, str] = {}
    extras: dict[str, str] = {}

    def walk(node: Mapping[str, Any], prefix: str) -> None:
        for k, sub in (node.get("properties") or {}).items():
            name = f"{prefix}{k}"
            t = sub.get("type")
            if t == "object":
                walk(sub, name + ".")
                ap = sub.get("additionalProperties")
                if isinstance(ap, Mapping) and isinstance(ap.get("type"), str):
                    extras[name + "."] = ap["type"]
            elif isinstance(t, str):
                types[name] = t

    if schema:
        walk(schema, "")
    return types, extras


def _flatten(row: Mapping[str, Any], prefix: str = "", out: dict[str, Any] | None = None
             ) -> dict[str, Any]:
    if out is None:
        out = {}
    for k, v in row.items():
        if type(v) is dict:
            _flatten(v, f"{prefix}{k}.", out)
        else:
            out[f"{prefix}{k}"] = v
    return out


def _columns(rows: Sequence[Any], prefix: str) -> dict[str, Sequence[Any]]:
    """Transpose dict rows into flattened columns (``a.b`` for nested objects).

    Fast path, when every row has the same keys: ``itemgetter`` + ``zip`` do the work in C,
    column by column and recursively for nested objects. Otherwise the union of keys, with
    None where a row lacks one (and nested objects flattened row by row).
    """
    cols: list[Sequence[Any]] | None = None
    keys: list[str] = []
    if set(map(type, rows)) == {dict}:
        keys = list(rows[0])
        # every row has every key (no KeyError) and no more (same total): one shape
        if len(keys) > 1 and sum(map(len, rows)) == len(keys) * len(rows):
            try:
                cols = list(zip(*map(itemgetter(*keys), rows), strict=True))
            except KeyError:
                cols = None
    if cols is not None:
        out: dict[str, Sequence[Any]] = {}
        for k, col in zip(keys, cols, strict=True):
            if type(col[0]) is dict and set(map(type, col)) == {dict}:
                out.update(_columns(col, f"{prefix}{k}."))
            else:
                out[f"{prefix}{k}"] = col
        return out
    flat = [_flatten(r, prefix) if isinstance(r, dict) else {} for r in rows]
    union: dict[str, None] = {}
    for r in flat:
        union.update(dict.fromkeys(r))
    return {k: [r.get(k) for r in flat] for k in union}


def _infer(values: Sequence[Any]) -> str:
    t = "null"
    for v in values:
        if v is None:
            continue
        if isinstance(v, bool):
            vt = "boolean"
        elif isinstance(v, int):
            vt = "integer"
        elif isinstance(v, float):
            vt = "number"
        elif isinstance(v, str):
            vt = "string"
        else:
            return "json"
        if t == "null":
            t = vt
        elif t != vt:
            if {t, vt} <= {"integer", "number"}:
                t = "number"
            else:
                return "json"
    return t


def _convert(values: Sequence[Any], jtype: str | None) -> np.ndarray:
    t = jtype if jtype in ("number", "integer", "boolean", "string") else _infer(values)
    if t == "number" or t == "null":
        try:
            return np.array(values, dtype=np.float64)  # None -> nan
        except (TypeError, ValueError):
            t = "json"
    if t == "integer":
        try:
            if None in values:
                return np.array(values, dtype=np.float64)
            return np.array(values, dtype=np.int64)
        except (TypeError, ValueError, OverflowError):
            t = "json"
    if t == "boolean":
        if all(type(v) is bool for v in values):
            return np.array(values, dtype=bool)
        if all(v is None or type(v) is bool for v in values):
            return np.array([np.nan if v is None else float(v) for v in values])
        t = "json"
    arr = np.empty(len(values), dtype=object)
    if t == "string" and all(v is None or type(v) is str for v in values):
        arr[:] = ["" if v is None else v for v in values]
    else:
        arr[:] = [v if (v is None or type(v) is str) else json.dumps(v) for v in values]
    return arr


def _missing(dtype: np.dtype, n: int) -> np.ndarray:
    if dtype == object:
        a = np.empty(n, dtype=object)
        a[:] = [None] * n
        return a
    return np.full(n, np.nan)


class _Accumulator:
    def __init__(self, topic: str, schema: Mapping[str, Any] | None) -> None:
        self.topic = topic
        self.types, self.extras = _schema_types(schema)
        self.order: list[str] = list(self.types)
        self.known = set(self.order)
        self.nested = any("." in k for k in self.types) or bool(self.extras)
        self.pieces: dict[str, list[tuple[int, np.ndarray]]] = {}
        self.lt: list[np.ndarray] = []
        self.pt: list[np.ndarray] = []
        self.seq: list[np.ndarray] = []
        self.n = 0

    def _type(self, key: str) -> str | None:
        t = self.types.get(key)
        if t is None and "." in key:
            for prefix, et in self.extras.items():
                if key.startswith(prefix):
                    return et
        return t

    def add(self, rows: list[Any], lt: list[int], pt: list[int], seq: list[int]) -> None:
        if set(map(type, rows)) != {dict}:  # undecodable messages (None) or non-objects
            keep = [i for i, r in enumerate(rows) if isinstance(r, dict)]
            rows = [rows[i] for i in keep]
            lt, pt, seq = [lt[i] for i in keep], [pt[i] for i in keep], [seq[i] for i in keep]
        if not rows:
            return
        for k, values in _columns(rows, "").items():
            if k not in self.known:
                self.known.add(k)
                self.order.append(k)
            arr = _convert(values, self._type(k))
            self.pieces.setdefault(k, []).append((self.n, arr))
        self.lt.append(np.array(lt, dtype=np.int64))
        self.pt.append(np.array(pt, dtype=np.int64))
        self.seq.append(np.array(seq, dtype=np.int64))
        self.n += len(rows)

    def table(self) -> Table:
        n = self.n
        lt = np.concatenate(self.lt) if self.lt else np.zeros(0, np.int64)
        pt = np.concatenate(self.pt) if self.pt else np.zeros(0, np.int64)
        seq = np.concatenate(self.seq) if self.seq else np.zeros(0, np.int64)
        cols: dict[str, np.ndarray] = {}
        for k in self.order:
            pieces = self.pieces.get(k)
            if not pieces:
                continue
            covered = sum(len(a) for _, a in pieces)
            dtypes = [a.dtype for _, a in pieces]
            if any(d == object for d in dtypes):
                dt = np.dtype(object)
            else:
                dt = np.result_type(*dtypes)
                if covered < n and dt.kind in "biu":
                    dt = np.dtype(np.float64)
            if covered == n and len(pieces) == 1:
                col = pieces[0][1].astype(dt, copy=False)
            else:
                col = _missing(dt, n) if covered < n else np.empty(n, dtype=dt)
                for start, a in pieces:
                    col[start:start + len(a)] = a
            cols[k] = col
        order = None
        if lt.size > 1 and np.any(np.diff(lt) < 0):
            order = np.argsort(lt, kind="stable")
            lt, pt, seq = lt[order], pt[order], seq[order]
            cols = {k: v[order] for k, v in cols.items()}
        return Table(self.topic, channel_name(self.topic), lt, pt, seq, cols)


def _decode_batch(payloads: list[bytes]) -> list[Any]:
    # orjson first (~3x the stdlib's; strict RFC 8259, which is what the writer writes: NaN
    # and Infinity as null): where it refuses, the stdlib's reading as before
    joined = b"[" + b",".join(payloads) + b"]"
    try:
        return orjson.loads(joined)
    except ValueError:
        pass
    try:
        return json.loads(joined)
    except ValueError:
        out: list[Any] = []
        for p in payloads:
            try:
                out.append(json.loads(p))
            except ValueError:
                out.append(None)  # dropped by the accumulator
        return out


def read_tables(log: FlightLogReader, topics: Iterable[str] | None = None) -> Tables:
    """Read ``topics`` (default: every JSON channel with messages) into ``Tables``.

    The schema comes from the file (falls back to ``flightlog.schemas`` for known topics).
    """
    want = None if topics is None else set(topics)
    acc: dict[str, _Accumulator] = {}
    for b in log.iter_batches(want):
        a = acc.get(b.topic)
        if a is None:
            schema = log.schema_for(b.topic)
            if schema is None and b.topic in SCHEMAS:
                schema = dict(SCHEMAS[b.topic].schema)
            a = acc[b.topic] = _Accumulator(b.topic, schema)
        a.add(_decode_batch(b.payloads), b.log_time_ns, b.publish_time_ns, b.sequence)
    t0 = log.start_time_ns or 0
    order = [t for t in SCHEMAS if t in acc] + [t for t in acc if t not in SCHEMAS]
    return Tables(int(t0), {t: acc[t].table() for t in order})

