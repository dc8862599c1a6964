"""The README's scene reference is generated from the schema the loader validates with."""

from conftest import ROOT
from flexdyn.input.reference import reference_markdown


def test_readme_scene_reference_matches_schema():
    text = (ROOT / "README.md").read_text()
    start, end = "<!-- scene-reference:start -->", "<!-- scene-reference:end -->"
    block = text[text.index(start) + len(start):text.index(end)].strip()
    assert block == reference_markdown().strip()


def test_readme_quick_start_commands_are_the_make_targets():
    text = (ROOT / "README.md").read_text()
    makefile = (ROOT / "Makefile").read_text()
    assert "make demo" in text and "make test" in text
    assert "\ndemo:" in makefile and "\ntest:" in makefile
    assert "make test" in (ROOT / ".ci" / "run").read_text()
