"""Results: one row per flight, in Parquet (pyarrow), written so that nothing is lost or doubled.

While a campaign runs, every finished batch is one part file in RESULTS.parquet.parts/, written
under a temporary name and renamed into place (a rename is atomic: a part is there whole or not
at all, whoever is killed when). A resume reads the ids of the parts and flies only the others;
the client alone writes parts and never writes an id twice (a batch that Dask ran twice after a
lost worker gives its rows once, and ids already stored are dropped). The final file is the union
of the parts, deduplicated by id, in the campaign's flight order, again written and renamed.
"""
from __future__ import annotations

import json
import os
import shutil
import uuid
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from .flight import FIGURES

META_FILE = "campaign.json"
_ARROW = {float: pa.float64(), int: pa.int64(), bool: pa.bool_(), str: pa.string()}
FILE_KEYS = ("vehicle", "mission", "controller", "autopilot", "scenario")


class StoreError(RuntimeError):
    """Parts that belong to another campaign, or results that cannot be read."""


def _input_type(values: list) -> type:
    if all(isinstance(v, bool) for v in values):
        return bool
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return int
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return float
    return str


def schema(input_types: dict[str, type]) -> pa.Schema:
    fields = [("id", pa.string()), ("index", pa.int64()), ("campaign", pa.string()), ("digest", pa.string()),
              ("mode", pa.string()), ("point", pa.int64()), ("sweep", pa.string()), ("sample", pa.int64()),
              ("seed", pa.int64())]
    fields += [(n, _ARROW[t]) for n, t in input_types.items()]
    fields += [("status", pa.string()), ("error", pa.string())]
    fields += [(n, _ARROW[t]) for n, t in FIGURES.items()]
    fields += [("gamma_t", pa.list_(pa.float32())), ("gamma_dt_s", pa.float64()), ("wall_s", pa.float64()),
               ("worker", pa.string()), ("flight_json", pa.string()), ("run_json", pa.string())]
    fields += [(f"file_{k}", pa.string()) for k in FILE_KEYS]
    meta = {b"vamex.inputs": json.dumps(list(input_types)).encode()}
    return pa.schema(fields, metadata=meta)


class Store:
    """The part files of one campaign beside its results file."""

    def __init__(self, out: str | Path, digest: str, n_flights: int, input_types: dict[str, type]):
        self.out = Path(out)
        self.parts = self.out.with_name(self.out.name + ".parts")
        self.digest = digest
        self.n_flights = n_flights
        self.schema = schema(input_types)
        self.input_names = list(input_types)

    @staticmethod
    def input_types(flights: list[dict]) -> dict[str, type]:
        names: dict[str, list] = {}
        for f in flights:
            for n, v in f["inputs"].items():
                names.setdefault(n, []).append(v)
        return {n: _input_type(vs) for n, vs in names.items()}

    # --- starting and resuming ---------------------------------------------------------------
    def open(self, resume: bool) -> set[str]:
        """Prepare the parts folder; the ids already stored (resume) or none (a new campaign)."""
        if not resume and (self.parts.exists() or self.out.exists()):
            raise StoreError(f"{self.out} or {self.parts} exists: --resume to finish that campaign, "
                             "or remove them to start anew")
        self.parts.mkdir(parents=True, exist_ok=True)
        meta = self.parts / META_FILE
        if meta.exists():
            old = json.loads(meta.read_text())
            if old.get("digest") != self.digest:
                raise StoreError(f"{self.parts} holds parts of another campaign (digest {old.get('digest')}, "
                                 f"this one {self.digest}): the campaign file or its files changed")
        else:
            _atomic_write_text(meta, json.dumps({"digest": self.digest, "flights": self.n_flights}) + "\n")
        for tmp in [*self.parts.glob(".tmp-*"), self.out.with_name(f".tmp-{self.out.name}")]:
            tmp.unlink(missing_ok=True)              # a write that a kill cut short
        done = set()
        if self.out.exists():                        # a finished campaign: its final file
            t = pq.read_table(self.out, columns=["id", "digest"])
            if t.num_rows and set(t.column("digest").to_pylist()) != {self.digest}:
                raise StoreError(f"{self.out} holds results of another campaign")
            done |= set(t.column("id").to_pylist())
        for part in self.part_files():
            done |= set(pq.read_table(part, columns=["id"]).column("id").to_pylist())
        return done

    def part_files(self) -> list[Path]:
        return sorted(self.parts.glob("part-*.parquet")) if self.parts.exists() else []

    # --- writing ----------------------------------------------------------------------------
    def write_part(self, rows: list[dict]) -> Path:
        """One part file of whole rows, atomically."""
        table = pa.Table.from_pylist(rows, schema=self.schema)
        name = f"part-{uuid.uuid4().hex[:12]}.parquet"
        tmp = self.parts / f".tmp-{name}"
        with open(tmp, "wb") as fh:
            pq.write_table(table, fh, compression="zstd")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, self.parts / name)
        return self.parts / name

    def consolidate(self) -> pa.Table:
        """The final file: the final file so far and all parts, one row per id, in flight order;
        then the parts folder goes."""
        tables = [pq.read_table(p) for p in self.part_files()]
        if self.out.exists():
            tables.insert(0, pq.read_table(self.out))
        table = dedup(pa.concat_tables([t.cast(self.schema) for t in tables]) if tables else
                      self.schema.empty_table())
        tmp = self.out.with_name(f".tmp-{self.out.name}")
        with open(tmp, "wb") as fh:
            pq.write_table(table, fh, compression="zstd")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, self.out)
        if table.num_rows == self.n_flights:
            shutil.rmtree(self.parts, ignore_errors=True)
        return table


def dedup(table: pa.Table) -> pa.Table:
    """One row per id (the first), sorted by the campaign's flight order."""
    ids = table.column("id").to_pylist()
    seen, keep = set(), []
    for i, fid in enumerate(ids):
        if fid not in seen:
            seen.add(fid)
            keep.append(i)
    t = table.take(pa.array(keep, type=pa.int64()))
    return t.sort_by([("index", "ascending")])


def read_results(path: str | Path) -> pa.Table:
    """A results file, or the parts of an unfinished one (RESULTS.parquet.parts/), deduplicated."""
    path = Path(path)
    parts = path.with_name(path.name + ".parts")
    tables = []
    if path.is_file():
        tables.append(pq.read_table(path))
    if parts.is_dir():
        tables += [pq.read_table(p) for p in sorted(parts.glob("part-*.parquet"))]
    if not tables:
        raise StoreError(f"{path}: no results file (and no {parts.name}/)")
    return dedup(pa.concat_tables(tables, promote_options="default"))


def _atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".tmp-{path.name}")
    tmp.write_text(text)
    os.replace(tmp, path)
