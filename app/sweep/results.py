"""Tidy results on disk, streamed chunk by chunk, resumable after a kill at any moment.

Layout of a sweep's ``DIR``::

    manifest.json            the spec's digest and text, tasks and trials expected
    parts/trials-00042.parquet   one part per finished task (written to a temporary
    parts/points-00042.parquet   name, then renamed: a part exists whole or not at all)
    trials.parquet, points.parquet   the parts joined in task order (``finish``)
    trials.csv, points.csv   with ``--csv``

A task is done when its trials part exists (its points part is renamed first), so a
sweep killed anywhere and started again with the same command reruns only the tasks
without a part and ends with exactly the design's rows.  Schemas come from the spec,
never from the data, so every part (and every executor's output) has the same types.
Memory stays flat: a task's rows are written and dropped; joining reads one part at a
time (``pyarrow.parquet.ParquetWriter``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from app.analysis.campaign import EXTRA, METRICS
from app.sweep.claims import CLAIMS
from app.sweep.spec import Dimension, SweepSpec
from app.sweep.tasks import SUMMARY_KEYS

PARTS = "parts"


class SweepDirError(ValueError):
    """``DIR`` holds another sweep (or something else) and cannot be resumed."""


def _dim_type(dim: Dimension) -> pa.DataType:
    if not dim.values:
        return pa.int64() if dim.integer else pa.float64()
    if all(isinstance(v, bool) for v in dim.values):
        return pa.bool_()
    if all(isinstance(v, int) and not isinstance(v, bool) for v in dim.values):
        return pa.int64()
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in dim.values):
        return pa.float64()
    return pa.string()


def _head(spec: SweepSpec) -> list[pa.Field]:
    dims = [pa.field(d.key, _dim_type(d)) for d in spec.dimensions
            if d.key not in ("scenario", "pedestrian")]
    return [pa.field("point", pa.int64()), pa.field("run", pa.int64()),
            pa.field("campaign_seed", pa.int64()), *dims, pa.field("scenario", pa.string()),
            pa.field("pedestrian", pa.string())]


def trial_schema(spec: SweepSpec) -> pa.Schema:
    """One row per trial: its run and design point, its place in the study, its metrics."""
    return pa.schema(_head(spec) + [
        pa.field("participant", pa.string()), pa.field("order", pa.int64()),
        pa.field("round", pa.int64()), pa.field("variant", pa.string()),
        pa.field("seed", pa.int64()), pa.field("collided", pa.bool_()),
        pa.field("reached_goal", pa.bool_())]
        + [pa.field(k, pa.float64()) for k in METRICS + EXTRA])


def point_schema(spec: SweepSpec) -> pa.Schema:
    """One row per run: medians per variant, each claim's margin and verdict."""
    fields = _head(spec) + [pa.field("block", pa.string()), pa.field("base", pa.int64()),
                            pa.field("trials", pa.int64()), pa.field("collisions", pa.int64()),
                            pa.field("reached_goal", pa.int64())]
    fields += [pa.field(f"{k}.{v}", pa.float64()) for v in spec.variants for k in SUMMARY_KEYS]
    for claim in CLAIMS:
        fields += [pa.field(f"claim{claim.number}_margin", pa.float64()),
                   pa.field(f"claim{claim.number}", pa.bool_())]
    return pa.schema(fields)


class ResultDir:
    """A sweep's output directory: manifest, atomic parts, the joined files."""

    def __init__(self, out: Path, spec: SweepSpec, n_tasks: int, n_trials: int) -> None:
        self.out, self.spec = Path(out), spec
        self.parts = self.out / PARTS
        self.trials_schema, self.points_schema = trial_schema(spec), point_schema(spec)
        self.manifest = {"spec_digest": spec.digest(), "tasks": n_tasks, "trials": n_trials,
                         "spec": json.loads(spec.canonical())}

    def open(self) -> set[int]:
        """Create or check ``DIR``; the indices of tasks already done."""
        if self.out.exists() and not self.out.is_dir():
            raise SweepDirError(f"--out: {self.out} exists and is not a directory")
        path = self.out / "manifest.json"
        if path.exists():
            old = json.loads(path.read_text())
            if old.get("spec_digest") != self.manifest["spec_digest"]:
                raise SweepDirError(f"--out: {self.out} holds a different sweep (its spec "
                                    "changed); give a new directory")
        elif self.out.exists() and any(self.out.iterdir()):
            raise SweepDirError(f"--out: {self.out} is not empty and holds no sweep manifest")
        self.parts.mkdir(parents=True, exist_ok=True)
        if not path.exists():
            _atomic_write(path, json.dumps(self.manifest, indent=2).encode())
        for stale in self.parts.glob("*.tmp"):  # a kill between write and rename
            stale.unlink()
        return {int(p.stem.split("-")[1]) for p in self.parts.glob("trials-*.parquet")}

    def _part(self, kind: str, index: int) -> Path:
        return self.parts / f"{kind}-{index:05d}.parquet"

    def write_task(self, index: int, trials: list[dict[str, Any]],
                   points: list[dict[str, Any]]) -> None:
        """Write one finished task: the points part, then the trials part (its mark)."""
        for kind, rows, schema in (("points", points, self.points_schema),
                                   ("trials", trials, self.trials_schema)):
            table = pa.Table.from_pylist(rows, schema=schema)
            tmp = self._part(kind, index).with_suffix(".parquet.tmp")
            pq.write_table(table, tmp)
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
            os.replace(tmp, self._part(kind, index))

    def finish(self, n_tasks: int, csv: bool = False) -> dict[str, int]:
        """Join the parts in task order into trials.parquet / points.parquet (and CSV)."""
        counts = {}
        for kind, schema in (("trials", self.trials_schema), ("points", self.points_schema)):
            parts = [self._part(kind, i) for i in range(n_tasks)]
            missing = [p.name for p in parts if not p.exists()]
            if missing:
                raise SweepDirError(f"{self.out}: part {missing[0]} is missing")
            counts[kind] = _join(parts, self.out / f"{kind}.parquet", schema,
                                 self.out / f"{kind}.csv" if csv else None)
        return counts


def _join(parts: Iterable[Path], dest: Path, schema: pa.Schema, csv: Path | None) -> int:
    tmp = dest.with_suffix(".parquet.tmp")
    rows = 0
    csv_tmp = csv.with_suffix(".csv.tmp") if csv else None
    with pq.ParquetWriter(tmp, schema) as writer:
        csv_writer = pacsv.CSVWriter(csv_tmp, schema) if csv_tmp else None
        try:
            for part in parts:
                table = pq.read_table(part, schema=schema)
                writer.write_table(table)
                if csv_writer is not None:
                    csv_writer.write_table(table)
                rows += table.num_rows
        finally:
            if csv_writer is not None:
                csv_writer.close()
    os.replace(tmp, dest)
    if csv and csv_tmp:
        os.replace(csv_tmp, csv)
    return rows


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)
