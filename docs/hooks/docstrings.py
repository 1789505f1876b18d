"""A griffe extension for the API reference: the docstrings are written for ``help()`` and
doctest, and this turns them into Markdown. Their examples (``>>>`` lines and their output)
become fenced Python blocks without doctest directives, and Sphinx roles such as
``:class:`~neupro_gym.Frame``` become code spans."""

from __future__ import annotations

import re

from griffe import Extension, Object

PROMPT = re.compile(r"^(\s*)>>> ")
DIRECTIVE = re.compile(r"\s*# doctest: [+-][A-Z_, +-]+$")
ROLE = re.compile(r":(?:class|func|meth|mod|data|attr|exc):`(~?)([^`]+)`")


def fence(text: str) -> str:
    """Wrap each run of doctest lines (a ``>>>`` line, its ``...`` lines and its output up to
    a blank line) in a fenced ``pycon`` block, without its doctest directives."""
    out, inside = [], False
    for line in text.splitlines():
        if PROMPT.match(line) and not inside:
            indent = PROMPT.match(line).group(1)
            out.append(f"{indent}```pycon")
            inside = True
        elif inside and not line.strip():
            out.append(f"{indent}```")
            inside = False
        out.append(DIRECTIVE.sub("", line) if inside else line)
    if inside:
        out.append(f"{indent}```")
    return "\n".join(out)


def role(match: re.Match) -> str:
    """A Sphinx role as a code span: ``~`` keeps the last dotted name only, as in Sphinx."""
    short, target = match.groups()
    return f"`{target.rsplit('.', 1)[-1] if short else target}`"


class MarkdownDocstrings(Extension):
    def on_object(self, *, obj: Object, **kwargs) -> None:
        if obj.docstring is not None:
            obj.docstring.value = ROLE.sub(role, fence(obj.docstring.value))
