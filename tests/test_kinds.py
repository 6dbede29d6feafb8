"""The registry of controller kinds (issue 19): one entry per kind, and an unknown kind is an
error, never tau = 0."""

from __future__ import annotations

import pytest

from fjm_cli import kinds
from fjm_cli.config import CONTROLLER_KINDS, validate


def test_every_kind_of_the_experiment_file_is_registered_once() -> None:
    assert sorted(kinds.KINDS) == sorted(CONTROLLER_KINDS)
    for name, kind in kinds.KINDS.items():
        assert kind.model is CONTROLLER_KINDS[name]
        assert kind.name == name


def test_an_unknown_kind_is_an_error_not_a_free_response() -> None:
    with pytest.raises(ValueError, match="unknown; choose from neural"):
        kinds.get("bogus")
    from fjm_cli.simulation import build_controller

    exp = validate({"controller": {"kind": "none"}})
    fake = exp.model_copy(update={"controller": exp.controller.model_copy()})
    object.__setattr__(fake.controller, "kind", "bogus")  # a kind no builder knows
    with pytest.raises(ValueError, match="bogus"):
        build_controller(fake, None)


def test_labels_and_flags_come_from_the_registry() -> None:
    assert kinds.label({"controller": {"kind": "neural", "approximator": {"kind": "rbf"}}}) == "rbf"
    assert kinds.label({}) == "chebyshev"
    assert kinds.label({"controller": {"kind": "plugin", "module": "/x/my_law.py"}}) == "my_law"
    assert [k for k, v in kinds.KINDS.items() if v.batched] == ["neural"]
    assert [k for k, v in kinds.KINDS.items() if v.build_chain is None] == ["exact", "plugin"]
