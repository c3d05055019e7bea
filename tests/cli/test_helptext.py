from __future__ import annotations

import pytest
import typer.rich_utils
from typer.testing import CliRunner

from vqbet_cli.cli.app import app
from vqbet_cli.cli.helptext import reflow


def test_reflow_joins_lines_and_keeps_paragraphs() -> None:
    text = """First line
    goes on.

    Second paragraph,
      indented   oddly.
    """
    assert reflow(text) == "First line goes on.\n\nSecond paragraph, indented oddly."


@pytest.mark.parametrize(
    ("command", "sentence"),
    [
        (["ablate"], "Every variant, and the base itself, is trained from --seeds seeds"),
        (["train"], "refuses one whose hash is not the one the run recorded"),
        (["data", "import"], "Both give the 30-number kitchen state as `obs`"),
    ],
)
def test_help_wraps_to_the_terminal_not_to_the_source(
    monkeypatch: pytest.MonkeyPatch, command: list[str], sentence: str
) -> None:
    # Wide enough that each sentence fits on one line unless the source's breaks survive.
    monkeypatch.setattr(typer.rich_utils, "MAX_WIDTH", 240)
    result = CliRunner().invoke(app, [*command, "--help"], prog_name="vqbet")
    assert result.exit_code == 0
    assert sentence in result.output
