"""MkDocs hook: the command reference, generated from accelcal's own parsers at build time.

A page holding the marker ``<!-- accelcal-cli-reference -->`` gets, in its place, every
command's and sub-command's ``--help`` as the parsers print it, so the reference cannot
drift from the program. `reference_markdown` is also what the tests call.
"""

from __future__ import annotations

import argparse
import os

MARKER = "<!-- accelcal-cli-reference -->"


def _subparsers(parser: argparse.ArgumentParser) -> list[tuple[str, argparse.ArgumentParser]]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return list(action.choices.items())
    return []


def _sections(parser: argparse.ArgumentParser, prog: str, depth: int) -> list[str]:
    out = [f"{'#' * depth} `{prog}`", "", "```text", parser.format_help().rstrip(), "```", ""]
    for name, sub in _subparsers(parser):
        out += _sections(sub, f"{prog} {name}", min(depth + 1, 4))
    return out


def reference_markdown() -> str:
    """Every command's help, as Markdown sections (80 columns wide)."""
    from accelcal.cli._main import _parser  # the parser the program itself builds

    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "80"  # argparse wraps to the terminal: the same on every build
    try:
        return "\n".join(_sections(_parser(), "accelcal", 2))
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old


def on_page_markdown(markdown: str, **_: object) -> str:
    """Replace the marker with the generated reference."""
    if MARKER not in markdown:
        return markdown
    return markdown.replace(MARKER, reference_markdown())
