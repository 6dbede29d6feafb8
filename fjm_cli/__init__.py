"""fjm: adaptive neural-network backstepping control of flexible-joint manipulators.

The numerical core (plant, reference, approximators, controller, integrator, metrics, closed
loop) knows nothing of YAML, typer, HDF5 or matplotlib. ``fjm_cli.simulate`` is the Python API.
"""

__version__ = "0.1.0"

__all__ = ["__version__", "simulate"]


def __getattr__(name: str):  # lazy, so that `import fjm_cli` does not compile numba code
    if name == "simulate":
        from fjm_cli.simulate import simulate

        return simulate
    raise AttributeError(name)
