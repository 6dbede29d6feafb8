"""The registry of controller kinds (issue 19): one entry per kind, and an unknown kind is an
error, never tau = 0."""

from __future__ import annotations

import typing

import pytest

from fjm_cli.io import kinds
from fjm_cli.io.config import Experiment, validate


def test_every_kind_of_the_experiment_file_is_registered_once() -> None:
    """The experiment file's controller union is the registry's models, each under its own
    kind literal (so a new entry is a new kind of the file, and nothing else lists kinds)."""
    union = Experiment.model_fields["controller"].annotation
    members = typing.get_args(union)
    assert sorted(m.__name__ for m in members) == sorted(
        k.model.__name__ for k in kinds.KINDS.values()
    )
    for name, kind in kinds.KINDS.items():
        assert kind.name == name
        assert typing.get_args(kind.model.model_fields["kind"].annotation) == (name,)
        if kind.warm is not None:  # (a plugin needs a file)
            section = {"kind": name, **kind.warm}
            assert validate({"controller": section}).controller.kind == name


def test_an_unknown_kind_is_an_error_not_a_free_response() -> None:
    with pytest.raises(ValueError, match="unknown; choose from neural"):
        kinds.get("bogus")
    from fjm_cli.sim.simulation import build_controller

    exp = validate({"controller": {"kind": "none"}})
    fake = exp.model_copy(update={"controller": exp.controller.model_copy()})
    object.__setattr__(fake.controller, "kind", "bogus")  # a kind no builder knows
    with pytest.raises(ValueError, match="bogus"):
        build_controller(fake, None)


def test_labels_and_flags_come_from_the_registry() -> None:
    assert kinds.label({"controller": {"kind": "neural", "approximator": {"kind": "rbf"}}}) == "rbf"
    assert kinds.label({}) == "chebyshev"
    assert kinds.label({"controller": {"kind": "plugin", "module": "/x/my_law.py"}}) == "my_law"
    batched = [k for k, v in kinds.KINDS.items() if v.batched]
    assert batched == ["neural", "model-neural", "exact", "pd", "none"]  # all but plugins
    assert [k for k, v in kinds.KINDS.items() if v.build_chain is None] == ["exact", "plugin"]
