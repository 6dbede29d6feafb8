"""The README stays true: its field reference is the one generated from the models."""

from pathlib import Path

from fjm_cli.fields import reference_markdown

README = Path(__file__).resolve().parents[1] / "README.md"


def test_field_reference_is_current():
    text = README.read_text()
    block = text.split("<!-- fields:start -->\n", 1)[1].split("<!-- fields:end -->", 1)[0]
    assert block.strip() == reference_markdown().strip()


def test_readme_gives_the_two_setup_commands():
    text = README.read_text()
    assert "make paper" in text and "make test" in text
