"""Two Python-Markdown adjustments so our Markdown reads on the site as it does on GitHub.

* **Lists indented by two spaces.** Our pages (``docs/theory.md`` above all) continue a list
  item with lines indented by two spaces, as CommonMark allows; Python-Markdown wants four and
  otherwise ends the list at the item's second paragraph (and its display formula). Inside a
  list, a line indented by exactly two or three spaces gets two more, outside fenced code.
* **No emphasis from underscores.** Subscripts are written ``x_i``, ``L_{g_a,G}``, ``V̇_a``; an
  underscore pair in one line turned the text between them italic. The underscore forms of
  emphasis are removed (``*x*`` and ``**x**`` stay); the pages never use ``_x_``.
"""

from __future__ import annotations

import re

from markdown import Extension
from markdown.preprocessors import Preprocessor

__all__ = ["GitHubLike", "reindent_lists"]

_ITEM = re.compile(r"^(?:[*+-]|\d+[.)]) ")
_FENCE = re.compile(r"^\s*(```|~~~)")


def reindent_lists(lines: list[str]) -> list[str]:
    """Lines with two-space list continuations widened to Python-Markdown's four."""
    out, in_list, fence, shift = [], False, None, 0
    for line in lines:
        m = _FENCE.match(line)
        if fence is not None:  # inside fenced code: move it with its opening line, or not at all
            if m and m.group(1) == fence:
                fence = None
            out.append(" " * shift + line if shift and line.strip() else line)
            continue
        if m:
            fence = m.group(1)
            shift = 2 if in_list and re.match(r"^ {2,3}\S", line) else 0
            out.append(" " * shift + line)
            continue
        if _ITEM.match(line):
            in_list = True
        elif line and not line[0].isspace():
            in_list = False
        elif in_list and re.match(r"^ {2,3}\S", line):
            line = "  " + line
        out.append(line)
    return out


class _ListIndent(Preprocessor):
    def run(self, lines: list[str]) -> list[str]:
        return reindent_lists(lines)


class GitHubLike(Extension):
    """Registers both adjustments on a Markdown instance."""

    def extendMarkdown(self, md) -> None:  # noqa: N802 - Python-Markdown's hook name
        md.preprocessors.register(_ListIndent(md), "two_space_lists", 35)
        for name in ("em_strong2",):  # the underscore emphasis of Python-Markdown 3
            if name in md.inlinePatterns:
                md.inlinePatterns.deregister(name)
