"""A missing optional dependency is one line that names the extra, in the install form that
fits (a source checkout: pip install -e; a wheel: pip install 'fjm-cli[extra]')."""

from __future__ import annotations

import sys

import pytest
from typer.testing import CliRunner

from fjm_cli.cli.main import app
from fjm_cli.io import extras


def hide(monkeypatch, *modules: str) -> None:
    for m in modules:
        for name in [k for k in sys.modules if k == m or k.startswith(m + ".")]:
            monkeypatch.delitem(sys.modules, name)
        monkeypatch.setitem(sys.modules, m, None)  # import m now raises ImportError


def test_the_hint_fits_how_fjm_was_installed(monkeypatch, tmp_path):
    assert "pip install -e '.[data]'" in extras.install_hint("data")  # this checkout
    fake = tmp_path / "site-packages" / "fjm_cli" / "io" / "extras.py"
    monkeypatch.setattr(extras, "__file__", str(fake))
    assert extras.install_hint("data") == "pip install 'fjm-cli[data]'"


def test_the_api_names_the_extra(monkeypatch):
    from fjm_cli.io.result import SimResult

    r = SimResult("x", {"time": __import__("numpy").zeros(2)}, {"time": "s"}, "ok", 1.0, None, {})
    hide(monkeypatch, "xarray", "pandas")
    for call, what in ((r.to_xarray, "to_xarray"), (r.to_pandas, "to_pandas")):
        with pytest.raises(extras.MissingExtraError) as err:
            call()
        msg = str(err.value)
        assert what in msg and "[data]" in msg and "\n" not in msg


def test_fjm_tune_without_optuna_is_one_line_exit_4(monkeypatch, tmp_path):
    hide(monkeypatch, "optuna")
    res = CliRunner().invoke(
        app, ["tune", "paper/cnn", "--param", "controller.gains.k1=1..2", "--out", str(tmp_path)]
    )
    assert res.exit_code == 4, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and "optuna" in lines[0] and "[tune]" in lines[0], res.output


def test_collect_to_parquet_without_pyarrow_is_one_line_exit_4(monkeypatch, tmp_path):
    hide(monkeypatch, "pyarrow")
    res = CliRunner().invoke(app, ["collect", str(tmp_path), "--out", str(tmp_path / "t.parquet")])
    assert res.exit_code == 4, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and "pyarrow" in lines[0] and "[data]" in lines[0], res.output
    assert not (tmp_path / "t.parquet").exists()
