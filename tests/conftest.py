"""Shared fixtures: short versions of the paper's experiments."""

from __future__ import annotations

import copy
from typing import Any

import pytest

PAPER_CNN: dict[str, Any] = {
    "name": "paper-cnn",
    "controller": {"approximator": {"kind": "chebyshev", "order": 3}},
}
LIU_RBF: dict[str, Any] = {
    "name": "liu-rbf",
    "controller": {
        "approximator": {"kind": "rbf", "nodes": 5, "centers": 0.0, "width": 1.5},
        "adaptation": {"leakage": 0.01},
    },
}


def short(exp: dict[str, Any], duration: float = 2.0, **sim: Any) -> dict[str, Any]:
    out = copy.deepcopy(exp)
    out["simulation"] = {"duration": duration, "steady_state_from": duration / 2, **sim}
    return out


@pytest.fixture(params=["cnn", "rbf"])
def experiment(request) -> dict[str, Any]:
    return copy.deepcopy(PAPER_CNN if request.param == "cnn" else LIU_RBF)
