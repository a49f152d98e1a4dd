"""Sphinx directive ``.. drumctl-cli::``: the ``--help`` of every drumctl command, one section
each, rendered from the argparse parser itself so the reference cannot drift from the code."""

from __future__ import annotations

import argparse
import os

from docutils import nodes
from docutils.statemachine import StringList
from sphinx.util.docutils import SphinxDirective
from sphinx.util.nodes import nested_parse_with_titles

HELP_WIDTH = 90


def commands(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    """``(command words, parser)`` of ``parser`` and of every sub-command below it, depth
    first in the order ``--help`` lists them."""
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from commands(sub, path + (name,))


def help_text(parser: argparse.ArgumentParser) -> str:
    """``parser.format_help()`` at a fixed width (argparse reads it from $COLUMNS)."""
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(HELP_WIDTH)
    try:
        return parser.format_help()
    finally:
        if old is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = old


class DrumctlCLI(SphinxDirective):
    """One section per command: its description and its ``--help`` as a literal block."""

    has_content = False

    def run(self):
        from drumctl.cli import build_parser

        underline = "=-~^\"'"
        lines = []
        for path, parser in commands(build_parser()):
            if not path:
                lines += [".. code-block:: text", ""]
                lines += ["   " + ln if ln else "" for ln in help_text(parser).splitlines()]
                lines.append("")
                continue
            title = "drumctl " + " ".join(path)
            lines += [f".. _cli-{'-'.join(path)}:", "", title,
                      underline[len(path)] * len(title), "", ".. code-block:: text", ""]
            lines += ["   " + line if line else "" for line in help_text(parser).splitlines()]
            lines.append("")
        node = nodes.section()
        node.document = self.state.document
        nested_parse_with_titles(self.state, StringList(lines, source="drumctl --help"), node)
        return node.children


def setup(app):
    app.add_directive("drumctl-cli", DrumctlCLI)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
