"""The README's Python section as a notebook, executed by nbclient in a real IPython kernel:
every cell runs, and each cell that draws shows an image (fjm never switches the notebook's
inline backend off)."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

ROOT = Path(__file__).resolve().parents[1]
SHORT = '["simulation.duration=2.0", "simulation.steady_state_from=1.0"]'


def python_blocks() -> list[str]:
    text = (ROOT / "README.md").read_text()
    api = text.split("## Python API", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"^```python\n(.*?)^```", api, re.S | re.M)


def test_the_readme_python_section_runs_in_a_kernel_and_its_figures_show(tmp_path, monkeypatch):
    blocks = python_blocks()
    assert blocks
    cells = [nbformat.v4.new_code_cell(b) for b in blocks]
    draws = [  # the figures a notebook user asks for, after the README's own cells
        f"import fjm_cli\nr = fjm_cli.simulate('paper/cnn', sets={SHORT})\n"
        "r.plot('tracking_error')",
        f"c = fjm_cli.compare('paper/cnn', 'robust/cnn', sets={SHORT})\nc.plot('torque')",
        "import matplotlib.pyplot as plt\nplt.plot([0, 1], [1, 0])\nplt.show()",  # after fjm
        "r",  # the HTML view
    ]
    cells += [nbformat.v4.new_code_cell(d) for d in draws]
    nb = nbformat.v4.new_notebook(cells=cells)
    monkeypatch.delenv("MPLBACKEND", raising=False)  # the kernel's own (inline) backend
    for d in ("configs", "examples"):
        (tmp_path / d).symlink_to(ROOT / d)
    client = nbclient.NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute(env={k: v for k, v in os.environ.items() if k != "MPLBACKEND"})
    for cell in nb.cells:
        errors = [o for o in cell.outputs if o.output_type == "error"]
        assert not errors, (cell.source, errors)
    for cell in nb.cells[len(blocks) : len(blocks) + 3]:  # each figure shows, and once
        images = [o for o in cell.outputs if "image/png" in o.get("data", {})]
        assert len(images) == 1, (cell.source, [o.output_type for o in cell.outputs])
    html = [o for o in nb.cells[-1].outputs if "text/html" in o.get("data", {})]
    assert html and "paper-cnn" in html[0]["data"]["text/html"]
