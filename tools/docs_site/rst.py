"""The reStructuredText of our docstrings, read as sections and written as Markdown.

The scenario docstrings follow Gymnasium's layout (a title line, then sections underlined with
``-``: Description, Action space, Observation space, Rewards, ...), and the parameter classes
document their fields in a Google-style ``Args:`` block. These helpers read both and convert the
reST the docstrings use (inline literals, Sphinx roles, simple tables, bullet lists, ``::``
literal blocks) into the Markdown of the site, so a scenario page is written from its docstring.
"""

from __future__ import annotations

import re

__all__ = ["args_section", "bullets", "cell", "paragraphs", "sections", "to_markdown"]

_UNDERLINE = re.compile(r"^-{3,}\s*$")
_ROLE = re.compile(r":(?:py:)?(?:class|func|meth|mod|attr|data|obj|exc):`([^`]+)`")
_LITERAL = re.compile(r"``(.+?)``")
_TABLE_BORDER = re.compile(r"^\s*=+(?:\s+=+)+\s*$")


def sections(doc: str) -> tuple[str, str, dict[str, str]]:
    """Split a docstring into (title line, text before the first section, {section: body}).

    A section is a line followed by a line of dashes of at least three characters.
    """
    lines = (doc or "").strip("\n").splitlines()
    title = lines[0].strip() if lines else ""
    body, out, name = [], {}, None
    i = 1
    while i < len(lines):
        if i + 1 < len(lines) and lines[i].strip() and _UNDERLINE.match(lines[i + 1]):
            if name is None:
                preamble = "\n".join(body).strip("\n")
            else:
                out[name] = "\n".join(body).strip("\n")
            name, body = lines[i].strip(), []
            i += 2
            continue
        body.append(lines[i])
        i += 1
    if name is None:
        return title, "\n".join(body).strip("\n"), out
    out[name] = "\n".join(body).strip("\n")
    return title, preamble, out


def paragraphs(text: str) -> list[str]:
    """Blocks of ``text`` separated by blank lines (a bullet list or a table is one block)."""
    return [b.strip("\n") for b in re.split(r"\n\s*\n", text or "") if b.strip()]


def bullets(block: str) -> list[str]:
    """The items of a ``*`` bullet list block, each joined into one line."""
    items: list[list[str]] = []
    for line in block.splitlines():
        if re.match(r"^\s*[*-] ", line):
            items.append([line.strip()[2:].strip()])
        elif items and line.strip():
            items[-1].append(line.strip())
    return [" ".join(parts) for parts in items]


def args_section(doc: str) -> dict[str, str]:
    """The entries of a Google-style ``Args:`` block: ``{name: description}`` (one line each)."""
    lines = (doc or "").expandtabs().splitlines()
    out: dict[str, str] = {}
    inside, indent, name = False, None, None
    for line in lines:
        if not inside:
            inside = line.strip() == "Args:"
            continue
        if not line.strip():
            continue
        width = len(line) - len(line.lstrip())
        if indent is None:
            indent = width
        if width < indent:
            break
        m = re.match(r"^([A-Za-z_]\w*(?:, [A-Za-z_]\w*)*)\s*(?:\([^)]*\))?:\s*(.*)$", line.strip())
        if width == indent and m:
            name = m.group(1)
            out[name] = m.group(2).strip()
        elif name is not None:
            out[name] = (out[name] + " " + line.strip()).strip()
    # "pos, vel: ..." documents both names
    for key in [k for k in out if ", " in k]:
        for part in key.split(", "):
            out.setdefault(part, out[key])
    return out


def inline(text: str) -> str:
    """Inline reST to Markdown: ````x```` and Sphinx roles become code spans."""

    def role(m: re.Match) -> str:
        target = m.group(1)
        shown = re.match(r"^(.*?)\s*<([^>]+)>$", target)
        if shown:
            return f"`{shown.group(1)}`"
        if target.startswith("~"):
            target = target[1:].rsplit(".", 1)[-1]
        return f"`{target}`"

    text = _ROLE.sub(role, text)
    return _LITERAL.sub(lambda m: "`" + m.group(1) + "`", text)


def cell(text: str) -> str:
    """Markdown text made safe for a table cell: one line, pipes escaped outside code spans
    (Python-Markdown's tables keep a pipe inside backticks as it is, backslash included)."""
    parts = str(text).replace("\n", " ").split("`")
    return "`".join(p if k % 2 else p.replace("|", "\\|") for k, p in enumerate(parts))


def _table(block: str) -> str:
    """A reST simple table as a Markdown table (continuation rows joined into their row)."""
    lines = block.splitlines()
    border = next(line for line in lines if _TABLE_BORDER.match(line))
    cols = [(m.start(), m.end()) for m in re.finditer(r"=+", border)]
    starts = [c[0] for c in cols] + [None]

    def cells(line: str) -> list[str]:
        return [line[starts[k]:starts[k + 1]].strip() if starts[k + 1] is not None
                else line[starts[k]:].strip() for k in range(len(cols))]

    rows: list[list[str]] = []
    borders = 0
    header: list[str] | None = None
    for line in lines:
        if _TABLE_BORDER.match(line):
            borders += 1
            continue
        if not line.strip():
            continue
        parts = cells(line)
        if borders == 1:
            header = parts if header is None else [f"{a} {b}".strip() for a, b in zip(header, parts)]
        elif rows and not parts[0]:
            rows[-1] = [f"{a} {b}".strip() for a, b in zip(rows[-1], parts)]
        else:
            rows.append(parts)
    header = header or [""] * len(cols)

    def row(parts: list[str]) -> str:
        return "| " + " | ".join(cell(inline(p)) for p in parts) + " |"

    return "\n".join([row(header), "|" + "---|" * len(cols)] + [row(r) for r in rows])


def to_markdown(text: str) -> str:
    """A reST docstring section as Markdown (tables, bullets, literal blocks, inline markup)."""
    out: list[str] = []
    for block in paragraphs(text):
        lines = block.splitlines()
        if any(_TABLE_BORDER.match(line) for line in lines):
            # text before the table's first border stays a paragraph
            first = next(k for k, line in enumerate(lines) if _TABLE_BORDER.match(line))
            if first:
                out.append(inline(" ".join(line.strip() for line in lines[:first])))
            out.append(_table("\n".join(lines[first:])))
            continue
        if all(line.startswith("    ") for line in lines):  # a literal block, "::" or not
            if out and out[-1].endswith("::"):
                out[-1] = out[-1][:-1]
            out.append("```text\n" + "\n".join(line[4:] for line in lines) + "\n```")
            continue
        if re.match(r"^\s*[*-] ", lines[0]):
            out.append("\n".join(f"* {inline(item)}" for item in bullets(block)))
            continue
        out.append(inline(" ".join(line.strip() for line in lines)))
    return "\n\n".join(out)
