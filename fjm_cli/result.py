"""The one result object of a run, read by the HDF5 writer, the tables and the plots."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class SimResult:
    """Recorded signals of one closed-loop run, its status and its metrics (DESIGN.md keys)."""

    name: str
    signals: dict[str, np.ndarray]  # every recorded signal, including "time"
    units: dict[str, str]
    status: str  # "ok" or "diverged"
    t_end: float  # [s] time reached
    diverged_at: float | None  # [s]
    metrics: dict[str, Any]  # the metrics.json content
    experiment: dict[str, Any] = field(default_factory=dict)  # the resolved experiment

    @property
    def time(self) -> np.ndarray:
        return self.signals["time"]

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    @property
    def network(self) -> str:
        return str(self.experiment.get("controller", {}).get("approximator", {}).get("kind", "?"))
