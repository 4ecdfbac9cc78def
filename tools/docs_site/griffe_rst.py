"""A griffe extension for the API reference: the reST inside our Google-style docstrings.

The docstrings use Google sections (``Args:``, ``Returns:``) around reST markup: Sphinx roles
(``:class:`~swarm_marl.core.Interaction```), ``::`` literal blocks and simple tables. mkdocstrings
reads the text as Markdown, so before it parses a docstring the roles become code spans, a
simple table a Markdown table, and a paragraph's closing ``::`` a colon (its indented block
stays a code block). Everything else, the Google sections included, is left as written.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import griffe

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from tools.docs_site import rst  # noqa: E402


def _listing_as_prose(text: str, title: str) -> str:
    """A ``Title:`` line that opens a bullet list in a function's docstring (``Methods:`` for
    the values of a ``method`` argument) is prose, not griffe's section of that name: the title
    becomes bold and its list a Markdown list."""
    lines = text.splitlines()
    out, k = [], 0
    while k < len(lines):
        line = lines[k]
        if line.strip() == f"{title}:" and k + 1 < len(lines) and lines[k + 1].lstrip().startswith("* "):
            indent = len(line) - len(line.lstrip())
            out += [" " * indent + f"**{title}:**", ""]
            k += 1
            while k < len(lines) and (not lines[k].strip()
                                      or len(lines[k]) - len(lines[k].lstrip()) > indent):
                if not lines[k].strip() and (k + 1 >= len(lines) or len(lines[k + 1]) - len(
                        lines[k + 1].lstrip()) <= indent):
                    break
                out.append(lines[k][indent + 4:] if lines[k].startswith(" " * (indent + 4))
                           else lines[k].lstrip())
                k += 1
            continue
        out.append(line)
        k += 1
    return "\n".join(out)


def convert(text: str, function: bool = False) -> str:
    """The docstring ``text`` with its reST constructs in Markdown."""
    if function:
        text = _listing_as_prose(text, "Methods")
    blocks = re.split(r"(\n\s*\n)", text)
    out = []
    for block in blocks:
        lines = block.splitlines()
        if any(rst._TABLE_BORDER.match(line) for line in lines):
            indent = min(len(x) - len(x.lstrip()) for x in lines if x.strip())
            table = rst._table("\n".join(x[indent:] for x in lines))
            out.append("\n".join(" " * indent + row for row in table.splitlines()))
            continue
        block = re.sub(r"(\S)::(\s*)$", r"\1:\2", block, flags=re.M)
        out.append(rst.inline(block))
    return "".join(out)


class ReSTInDocstrings(griffe.Extension):
    """Converts each docstring once, when griffe has read it."""

    def on_instance(self, *, node, obj, agent, **kwargs) -> None:  # noqa: ARG002
        if obj.docstring is not None:
            obj.docstring.value = convert(obj.docstring.value, function=obj.is_function)
