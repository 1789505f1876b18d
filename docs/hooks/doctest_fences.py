"""A griffe extension for the API reference: the docstrings' examples (``>>>`` lines and their
output) become fenced Python blocks, so Markdown shows them as code instead of reading their
brackets as links."""

from __future__ import annotations

import re

from griffe import Extension, Object

PROMPT = re.compile(r"^(\s*)>>> ")


def fence(text: str) -> str:
    """Wrap each run of doctest lines (a ``>>>`` line, its ``...`` lines and its output up to
    a blank line) in a fenced ``pycon`` block."""
    out, inside = [], False
    for line in text.splitlines():
        if PROMPT.match(line) and not inside:
            indent = PROMPT.match(line).group(1)
            out.append(f"{indent}```pycon")
            inside = True
        elif inside and not line.strip():
            out.append(f"{indent}```")
            inside = False
        out.append(line)
    if inside:
        out.append(f"{indent}```")
    return "\n".join(out)


class DoctestFences(Extension):
    def on_object(self, *, obj: Object, **kwargs) -> None:
        if obj.docstring is not None:
            obj.docstring.value = fence(obj.docstring.value)
