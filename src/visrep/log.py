"""Metrics: CSV always (one file per kind: ``train.csv``, ``eval.csv``), TensorBoard when enabled."""

from __future__ import annotations

import csv
import math
from pathlib import Path


class Logger:
    """``log(kind, frame, metrics)`` appends a row; new keys later widen the file (rewritten once)."""

    def __init__(self, run_dir: Path, tensorboard: bool = True):
        self.run_dir = Path(run_dir)
        self._columns: dict[str, list[str]] = {}
        self._writer = None
        self._tensorboard = tensorboard
        self._open_writer()
        for path in self.run_dir.glob("*.csv"):  # resume: keep the columns already on disk
            with path.open() as f:
                header = next(csv.reader(f), None)
            if header:
                self._columns[path.stem] = header

    def _open_writer(self, purge_step: int | None = None) -> None:
        if not self._tensorboard:
            return
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            return
        self._writer = SummaryWriter(str(self.run_dir / "tb"), purge_step=purge_step)

    def purge_tensorboard_after(self, frame: int) -> None:
        """On resume, hide TensorBoard events logged after ``frame`` (they will be logged again)."""
        if self._writer is not None:
            self._writer.close()
            self._open_writer(purge_step=int(frame) + 1)

    def log(self, kind: str, frame: int, metrics: dict[str, float]) -> None:
        row = {"frame": int(frame), **{k: _plain(v) for k, v in metrics.items()}}
        path = self.run_dir / f"{kind}.csv"
        columns = self._columns.get(kind)
        if columns is None or not set(row) <= set(columns):
            columns = (columns or ["frame"]) + [k for k in row if k not in (columns or ["frame"])]
            old = self.read(kind) if path.exists() else []
            self._columns[kind] = columns
            self._rewrite(path, old, old)  # atomic: a full disk never leaves the file without its rows
        with path.open("a", newline="") as f:
            csv.DictWriter(f, fieldnames=columns).writerow(row)
        if self._writer is not None:
            for key, value in row.items():
                if key != "frame" and isinstance(value, (int, float)) and math.isfinite(value):
                    self._writer.add_scalar(f"{kind}/{key}", value, int(frame))

    def read(self, kind: str) -> list[dict[str, str]]:
        path = self.run_dir / f"{kind}.csv"
        if not path.exists():
            return []
        with path.open() as f:
            return list(csv.DictReader(f))

    def row_counts(self) -> dict[str, int]:
        """Rows in each CSV file now: a checkpoint records them so a resume can cut back to them."""
        return {path.stem: len(self.read(path.stem)) for path in sorted(self.run_dir.glob("*.csv"))}

    def truncate_rows(self, counts: dict[str, int]) -> None:
        """On resume, keep the first ``counts[kind]`` rows of each CSV (a file the checkpoint had not
        seen is emptied): whatever was logged after the checkpoint will be logged again."""
        for path in self.run_dir.glob("*.csv"):
            rows = self.read(path.stem)
            keep = rows[: int(counts.get(path.stem, 0))]
            if len(keep) != len(rows):
                self._rewrite(path, rows, keep)

    def _rewrite(self, path: Path, rows: list[dict[str, str]], keep: list[dict[str, str]]) -> None:
        columns = self._columns.get(path.stem) or list(rows[0])
        tmp = path.with_suffix(".csv.tmp")
        try:
            with tmp.open("w", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=columns)
                writer.writeheader()
                writer.writerows(keep)
        except OSError:
            tmp.unlink(missing_ok=True)
            raise
        tmp.replace(path)

    def truncate_after(self, frame: int) -> None:
        """On resume, drop rows logged after the checkpoint's frame (they will be produced again)."""
        for path in self.run_dir.glob("*.csv"):
            rows = self.read(path.stem)
            keep = [r for r in rows if int(float(r["frame"])) <= frame]
            if len(keep) != len(rows):
                self._rewrite(path, rows, keep)

    def flush(self) -> None:
        if self._writer is not None:
            self._writer.flush()

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None


def _plain(value):
    if hasattr(value, "item"):
        value = value.item()
    return value


def read_csv(path: Path) -> list[dict[str, str]]:
    with Path(path).open() as f:
        return list(csv.DictReader(f))
