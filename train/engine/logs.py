"""Run logs: CSV files always, TensorBoard scalars when ``tensorboard`` is installed.

``train.csv`` gets one row per logged step (step, samples, lr, loss terms,
samples/s, elapsed), ``val.csv`` one row per validation.  Columns are fixed
by the first row written; later keys missing there are appended as new
columns by rewriting the header (files stay small).
"""
from __future__ import annotations

import csv
from pathlib import Path
from typing import Dict, Optional

__all__ = ["CsvLog", "RunLogger"]


class CsvLog:
    def __init__(self, path, resume_step: Optional[int] = None):
        self.path = Path(path)
        self.fields = None
        self.rows = []
        if self.path.exists():
            with open(self.path, newline="") as f:
                r = csv.DictReader(f)
                self.fields = r.fieldnames
                self.rows = [row for row in r]
            if resume_step is not None:  # drop rows logged after the checkpoint we resume from
                self.rows = [row for row in self.rows if int(float(row.get("step", 0))) <= resume_step]
                self._rewrite()

    def _rewrite(self):
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self.fields or [], extrasaction="ignore")
            w.writeheader()
            w.writerows(self.rows)

    def write(self, row: Dict):
        row = {k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()}
        new = [k for k in row if not self.fields or k not in self.fields]
        self.rows.append(row)
        if new or self.fields is None:
            self.fields = list(self.fields or []) + new
            self._rewrite()
            return
        with open(self.path, "a", newline="") as f:
            csv.DictWriter(f, fieldnames=self.fields, extrasaction="ignore").writerow(row)


class RunLogger:
    """CSV (+ TensorBoard if importable).  Only the main process writes."""

    def __init__(self, out_dir, enabled: bool = True, resume_step: Optional[int] = None):
        self.enabled = enabled
        self.tb = None
        self.tb_error = None
        if not enabled:
            return
        out = Path(out_dir)
        self.train = CsvLog(out / "train.csv", resume_step)
        self.val = CsvLog(out / "val.csv", resume_step)
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.tb = SummaryWriter(str(out / "tensorboard"))
        except Exception as e:  # tensorboard not installed: CSV only
            self.tb_error = str(e)

    def log_train(self, step: int, row: Dict):
        if self.enabled:
            self._log("train", self.train, step, row)

    def log_val(self, step: int, row: Dict):
        if self.enabled:
            self._log("val", self.val, step, row)

    def _log(self, tag: str, csv_log: CsvLog, step: int, row: Dict):
        csv_log.write(dict(step=step, **row))
        if self.tb:
            for k, v in row.items():
                if isinstance(v, (int, float)):
                    self.tb.add_scalar(f"{tag}/{k}", v, step)

    def close(self):
        if self.tb:
            self.tb.close()
