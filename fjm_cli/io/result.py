"""The one result object of a run, read by the HDF5 writer, the tables and the plots."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

# the long_name attribute of the signals in trace.h5 and in xarray
LONG_NAMES = {
    "time": "time",
    "q_l": "link angle",
    "dq_l": "link angular velocity",
    "q_r": "motor angle",
    "dq_r": "motor angular velocity",
    "q_ld": "desired link angle",
    "e1": "tracking error q_l - q_ld",
    "tau": "applied torque",
    "tau_cmd": "commanded torque",
    "d_link": "disturbance torque on the link",
    "d_motor": "disturbance torque on the motor",
    "alpha_hat": "estimate of 1/J",
    "J_hat": "estimate of the motor inertia",
}


@dataclass(frozen=True)
class SimResult:
    """Recorded signals of one closed-loop run, its status and its metrics (docs/files.md)."""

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
        """The controller as tables name it: the network of the paper's controller
        (chebyshev, rbf), model-chebyshev or model-rbf, or the kind (exact, pd, none)."""
        return controller_label(self.experiment)

    def __repr__(self) -> str:
        keys = ("itae", "max_ss_error", "tau_variation")
        shown = ", ".join(
            f"{k}={self.metrics[k]:.4g}" for k in keys if self.metrics.get(k) is not None
        )
        return (
            f"SimResult({self.name!r}, {self.network}, status={self.status!r}, "
            f"t_end={self.t_end}, {len(self.time) if 'time' in self.signals else 0} samples"
            f"{', ' + shown if shown else ''})"
        )

    def plot(self, which: str | None = None):
        """The run's figures (those of ``fjm plot``) as matplotlib Figures, shown inline in a
        notebook: all of them as a dict by name, or with ``which`` (e.g. "tracking_error")
        the one whose name holds it."""
        from fjm_cli.viz.plotting import figures

        figs = figures([self], which)
        return next(iter(figs.values())) if which is not None and len(figs) == 1 else figs

    def _repr_html_(self) -> str:
        """A notebook's view: name, controller, status and the metrics as a table."""
        import html

        rows = "".join(
            f"<tr><td>{html.escape(k)}</td><td>{v:.6g}</td></tr>"
            if isinstance(v, float)
            else f"<tr><td>{html.escape(k)}</td><td>{html.escape(str(v))}</td></tr>"
            for k, v in self.metrics.items()
            if not isinstance(v, dict | list)
        )
        return (
            f"<p><b>{html.escape(self.name)}</b> ({html.escape(self.network)}): "
            f"{html.escape(self.status)} at t = {self.t_end:g} s</p>"
            f"<table><tr><th>metric</th><th>value</th></tr>{rows}</table>"
        )

    def to_pandas(self):
        """The signals as a pandas DataFrame indexed by time [s]; units in ``df.attrs``."""
        from fjm_cli.io.extras import need

        pd = need("pandas", "data", "SimResult.to_pandas()")

        cols: dict[str, np.ndarray] = {}
        units: dict[str, str] = {}
        for k, v in self.signals.items():
            if k == "time":
                continue
            if v.ndim == 1:
                cols[k], units[k] = v, self.units.get(k, "")
            for j in range(v.shape[1] if v.ndim == 2 else 0):  # a chain: name[j] per joint
                cols[f"{k}[{j}]"], units[f"{k}[{j}]"] = v[:, j], self.units.get(k, "")
        df = pd.DataFrame(cols, index=pd.Index(self.time, name="time"))
        df.attrs = {
            "units": units,
            "name": self.name,
            "status": self.status,
            "metrics": dict(self.metrics),
        }
        return df

    def to_xarray(self):
        """The signals as an xarray Dataset in the layout of trace.h5: every signal against
        (time, joint), a single link as joint 0 of one, units and long names as attributes,
        the scalar metrics in ``ds.attrs``; ``xarray.open_dataset(trace.h5)`` gives the same
        signals with the same dimensions."""
        from fjm_cli.io.extras import need

        xr = need("xarray", "data", "SimResult.to_xarray()")

        def attrs(k: str) -> dict[str, str]:
            return {"units": self.units.get(k, ""), "long_name": LONG_NAMES.get(k, k)}

        time = xr.Variable("time", self.time, {**attrs("time"), "axis": "T"})
        data = {
            k: xr.Variable(("time", "joint"), v if v.ndim == 2 else v[:, None], attrs(k))
            for k, v in self.signals.items()
            if k != "time"
        }
        joints = next((v.shape[1] for v in self.signals.values() if v.ndim == 2), 1)
        joint = xr.Variable(
            "joint", np.arange(joints), {"units": "1", "long_name": "joint (item of plant.links)"}
        )
        coords = {"time": time, "joint": joint}
        meta = {"name": self.name, "status": self.status, "Conventions": "CF-1.8"}
        meta.update(
            {f"metric_{k}": v for k, v in self.metrics.items() if isinstance(v, int | float | str)}
        )
        return xr.Dataset(data, coords=coords, attrs=meta)


def controller_label(experiment: dict[str, Any]) -> str:
    """The short name of the experiment's controller (``fjm_cli.io.kinds``)."""
    from fjm_cli.io.kinds import label

    return label(experiment)
