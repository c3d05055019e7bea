"""Help text that wraps to the terminal, not to the source file's line length.

Typer keeps the single line breaks of a command's docstring in its rich help, so text
written at the source's width came out ragged on an 80-column terminal. Paragraphs are
therefore joined into one line each (blank lines still separate them) and rich wraps them.
"""

from __future__ import annotations

import inspect

import typer


def reflow(text: str) -> str:
    """`text` with each paragraph's lines joined by single spaces."""
    paragraphs = inspect.cleandoc(text).split("\n\n")
    return "\n\n".join(" ".join(paragraph.split()) for paragraph in paragraphs)


def reflow_app(app: typer.Typer) -> None:
    """Reflow the help of every command and group below `app`, in place."""
    for command in app.registered_commands:
        text = command.help or inspect.getdoc(command.callback) or ""
        if text:
            command.help = reflow(text)
    for group in app.registered_groups:
        if group.help:
            group.help = reflow(group.help)
        sub = group.typer_instance
        if sub is not None:
            if isinstance(sub.info.help, str):
                sub.info.help = reflow(sub.info.help)
            reflow_app(sub)
