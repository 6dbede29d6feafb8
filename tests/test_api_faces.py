"""The Python API as a notebook user meets it: figures come back as matplotlib Figures (shown
inline, nothing written), a result has an HTML view, and compare returns its runs with the
table."""

from __future__ import annotations

import matplotlib
import numpy as np
import pytest

import fjm_cli

SHORT = ["simulation.duration=1.0", "simulation.steady_state_from=0.0"]


@pytest.fixture(scope="module")
def result():
    return fjm_cli.simulate("paper/cnn", sets=SHORT)


def test_plot_returns_figures_and_writes_nothing(result, tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    monkeypatch.chdir(tmp_path)
    before = plt.get_fignums()
    figs = result.plot()
    assert {"fig4_tracking_error", "torque", "networks"} <= set(figs)
    assert all(isinstance(f, matplotlib.figure.Figure) for f in figs.values())
    assert list(tmp_path.iterdir()) == []  # nothing written
    assert plt.get_fignums() == before  # pyplot holds none of them: a notebook shows each once
    figs["torque"].savefig(tmp_path / "t.png")  # and they still draw
    (tmp_path / "t.png").unlink()
    one = result.plot("tracking_error")
    assert isinstance(one, matplotlib.figure.Figure)
    (line, *_) = one.axes[0].get_lines()
    np.testing.assert_array_equal(line.get_ydata(), result["e1"])  # it draws the run's e1
    with pytest.raises(ValueError, match="no figure named like"):
        result.plot("nothing")
    plt.close("all")


def test_html_view_shows_status_and_metrics(result):
    html = result._repr_html_()
    assert "paper-cnn" in html and "ok" in html and "<table>" in html
    assert f"{result.metrics['itae']:.6g}" in html


def test_compare_returns_its_results_with_the_table():
    import matplotlib.pyplot as plt

    c = fjm_cli.compare("paper/cnn", "robust/cnn", sets=SHORT)
    assert isinstance(c, fjm_cli.Comparison)
    assert list(c.table.index) == ["paper-cnn", "robust-cnn"] == [r.name for r in c.results]
    assert c["itae"]["paper-cnn"] == c.results[0].metrics["itae"]  # reads like its table
    assert c.loc["robust-cnn", "status"] == "ok" and len(c) == 2
    assert c.results[1]["e1"].size > 2  # the signals came back too: no second run to plot
    fig = c.plot("tracking_error")
    assert len(fig.axes[0].get_lines()) >= 2  # both runs in one figure
    plt.close("all")
    assert "Comparison" in dir(fjm_cli)
