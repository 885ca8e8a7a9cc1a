"""Typed experiment results: a :class:`Row` per variant, a :class:`Table` per paper table, one JSON layout.

Every number is a percentage (library metrics are fractions; :func:`percent` is the one
place that multiplies by 100). A result file holds several tables and free-form ``meta``::

    {"schema": "sal_lite.table/1", "meta": {...},
     "tables": [{"name": "partial_labels", "paper": "Table 1", "unit": "percent", "metric": "...",
                 "rows": [{"variant": "naive", "values": {"full/pq_all": 0.4, ...}, "info": {...}}]}]}

Reading is strict: an unknown schema, a unit other than percent, a missing table, row or
metric raises :class:`ResultError` (a ``ValueError``) that names the file / table and what
it has. NaN is stored as JSON ``null`` and stands for "run, but nothing to measure" (a
24-step check model with no segments), never for a typo.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping

SCHEMA = "sal_lite.table/1"
UNIT = "percent"


class ResultError(ValueError):
    """A result file or table that is not what the reader expects."""


@dataclass(frozen=True)
class Row:
    """One variant of a table. values: metric -> percent (NaN allowed); info: anything else
    (command line, wall seconds, ...), JSON-serialisable."""

    variant: str
    values: Mapping[str, float]
    info: Mapping[str, object] = field(default_factory=dict)

    def __getitem__(self, metric: str) -> float:
        if metric not in self.values:
            raise ResultError(f"row {self.variant!r} has no metric {metric!r} (has: {', '.join(self.values)})")
        return self.values[metric]

    def nested(self, prefix: str) -> dict[str, float]:
        """The metrics under ``prefix/`` with the prefix removed, e.g. ``nested("full")``."""
        out = {k[len(prefix) + 1:]: v for k, v in self.values.items() if k.startswith(prefix + "/")}
        if not out:
            raise ResultError(f"row {self.variant!r} has no metric under {prefix!r}/ (has: {', '.join(self.values)})")
        return out


@dataclass(frozen=True)
class Table:
    """One table of results: ``name`` (e.g. ``"partial_labels"``), the paper table it
    reproduces (``"Table 1"``), what the numbers are (``metric``), its rows in order."""

    name: str
    paper: str
    metric: str
    rows: tuple[Row, ...]
    unit: str = UNIT

    def __post_init__(self) -> None:
        if self.unit != UNIT:
            raise ResultError(f"table {self.name!r}: unit {self.unit!r}; sal_lite tables hold percent only "
                              f"(convert fractions with sal_lite.experiments.results.percent)")
        names = [r.variant for r in self.rows]
        if len(set(names)) != len(names):
            raise ResultError(f"table {self.name!r}: duplicate variants in {names}")
        for r in self.rows:
            for k, v in r.values.items():
                if not isinstance(v, (int, float)) or isinstance(v, bool):
                    raise ResultError(f"table {self.name!r}, row {r.variant!r}, {k!r}: expected a number, got {v!r}")

    @property
    def variants(self) -> list[str]:
        return [r.variant for r in self.rows]

    def __contains__(self, variant: str) -> bool:
        return variant in self.variants

    def row(self, variant: str) -> Row:
        for r in self.rows:
            if r.variant == variant:
                return r
        raise ResultError(f"table {self.name!r} ({self.paper}) has no row {variant!r} "
                          f"(rows: {', '.join(self.variants) or 'none'})")

    def value(self, variant: str, metric: str) -> float:
        try:
            return float(self.row(variant)[metric])
        except ResultError as e:
            msg = str(e)
            raise ResultError(msg if msg.startswith("table ") else f"table {self.name!r}: {msg}") from None

    def to_json(self) -> dict:
        return {"name": self.name, "paper": self.paper, "unit": self.unit, "metric": self.metric,
                "rows": [{"variant": r.variant, "values": {k: _out(v) for k, v in r.values.items()},
                          "info": dict(r.info)} for r in self.rows]}

    @classmethod
    def from_json(cls, d: Mapping, where: str = "table") -> "Table":
        missing = [k for k in ("name", "paper", "unit", "metric", "rows") if k not in d]
        if missing:
            raise ResultError(f"{where}: missing key(s) {missing} of a {SCHEMA} table (has: {sorted(d)})")
        rows = tuple(Row(r["variant"], {k: _in(v) for k, v in r["values"].items()}, r.get("info", {}))
                     for r in d["rows"])
        return cls(d["name"], d["paper"], d["metric"], rows, d["unit"])


def _out(v: float) -> float | None:
    return None if v != v else float(v)


def _in(v) -> float:
    return math.nan if v is None else v


@dataclass(frozen=True)
class Results:
    """Several tables by name, plus ``meta`` (preset, seed, scans, commands, ...)."""

    tables: Mapping[str, Table]
    meta: Mapping[str, object] = field(default_factory=dict)

    def __contains__(self, name: str) -> bool:
        return name in self.tables

    def __getitem__(self, name: str) -> Table:
        if name not in self.tables:
            raise ResultError(f"no table {name!r} in these results (tables: {', '.join(self.tables) or 'none'})")
        return self.tables[name]

    def __or__(self, other: "Results") -> "Results":
        return Results({**self.tables, **other.tables}, {**self.meta, **other.meta})

    def to_json(self) -> dict:
        return {"schema": SCHEMA, "meta": dict(self.meta), "tables": [t.to_json() for t in self.tables.values()]}

    @classmethod
    def from_json(cls, d: object, where: str = "results") -> "Results":
        if not isinstance(d, Mapping) or d.get("schema") != SCHEMA:
            got = d.get("schema") if isinstance(d, Mapping) else type(d).__name__
            raise ResultError(f"{where}: expected a {SCHEMA!r} result layout, got schema {got!r}"
                              + (" (an older table1 file? convert it with "
                                 "sal_lite.experiments.partial_labels.convert_legacy)" if isinstance(d, Mapping) else ""))
        tables = [Table.from_json(t, f"{where}, table {i}") for i, t in enumerate(d["tables"])]
        return cls({t.name: t for t in tables}, d.get("meta", {}))


def results(*tables: Table, meta: Mapping | None = None) -> Results:
    """A :class:`Results` of ``tables`` (in order)."""
    return Results({t.name: t for t in tables}, dict(meta or {}))


def write_results(path: str | Path, res: Results) -> Path:
    """Write ``res`` as JSON (atomically); returns the path."""
    from ..utils import atomic_write
    atomic_write(Path(path), json.dumps(res.to_json(), indent=1).encode())
    return Path(path)


def read_results(path: str | Path) -> Results:
    """Read a result file; FileNotFoundError / :class:`ResultError` name the file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"result file {path}: not found (expected a {SCHEMA!r} JSON)")
    return Results.from_json(json.loads(path.read_text()), str(path))


def percent(result: object, metrics: Iterable[str]) -> dict[str, float]:
    """{metric: 100 * result.metric}: the one place a fraction becomes a percentage."""
    return {m: 100 * float(getattr(result, m)) for m in metrics}
