"""The output folder of an evaluation: a run marker, per-sample rows written as they come, the tables.

`run.json` says `running`, then `complete`, `interrupted` or `failed`, with the samples done so
far. Results of an earlier run in the folder are removed when a run starts, so a `results.json`
present is always the complete result of the run the marker describes; `per_sample.csv` holds
every sample finished so far, also after an interruption.
"""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path
from typing import Mapping, Sequence

MARKER = "run.json"
ROWS = "per_sample.csv"
RESULTS = ("results.json", "results.md")


class EvalError(ValueError):
    """A user error of an evaluation (output folder, data, split); the message names it."""


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


class RunFolder:
    """Checks `out` before any work, then records the run as it goes."""

    def __init__(self, out: str | Path, fields: Sequence[str]):
        self.path = Path(out)
        self.fields = list(fields)
        self.info: dict = {}
        if self.path.exists() and not self.path.is_dir():
            raise EvalError(f"--out {self.path}: is a file, not a folder")
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            self._marker({"status": "starting"})
        except OSError as exc:
            raise EvalError(f"--out {self.path}: cannot write there ({exc.strerror})") from None
        self._csv = None

    def _marker(self, update: Mapping) -> None:
        self.info = {**self.info, **update, "updated": time.strftime("%Y-%m-%dT%H:%M:%S")}
        _write_atomic(self.path / MARKER, json.dumps(self.info, indent=1))

    def start(self, **info) -> None:
        """Remove an earlier run's results, open the per-sample file, mark the run `running`."""
        for name in (*RESULTS, ROWS):
            (self.path / name).unlink(missing_ok=True)
        self._fh = open(self.path / ROWS, "w", newline="")
        self._csv = csv.DictWriter(self._fh, fieldnames=self.fields)
        self._csv.writeheader()
        self._fh.flush()
        self._marker({**info, "status": "running", "samples_done": 0,
                      "started": time.strftime("%Y-%m-%dT%H:%M:%S")})

    def add(self, rows: list[dict], samples: int) -> None:
        """Append the rows of `samples` finished samples."""
        self._csv.writerows(rows)
        self._fh.flush()
        self._marker({"samples_done": self.info["samples_done"] + samples})

    def finish(self, results: dict, markdown: str) -> None:
        self._close()
        _write_atomic(self.path / "results.json", json.dumps(results, indent=1))
        _write_atomic(self.path / "results.md", markdown + "\n")
        self._marker({"status": "complete"})

    def stop(self, status: str, reason: str) -> None:
        """Mark the run `interrupted` or `failed`; what was written so far stays."""
        self._close()
        self._marker({"status": status, "reason": reason})

    def _close(self) -> None:
        if self._csv is not None:
            self._fh.close()
            self._csv = None
