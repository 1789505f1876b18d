"""Tokens of Prolog text, with 1-based line and column.

Symbol characters group the way Prolog groups them (``:-\\+`` is one token, as in SWI-Prolog);
an end token is a ``.`` followed by layout, ``%`` or the end of the text.

>>> [t.text for t in tokenize("p(X) :- \\\\+ q(X).")]
['p', '(', 'X', ')', ':-', '\\\\+', 'q', '(', 'X', ')', '.', '']
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal

Kind = Literal["name", "var", "number", "punct", "symbol", "end", "error", "eof"]

SYMBOL_CHARS = frozenset("+-*/\\^<>=~:.?@#&$")
PUNCT_CHARS = frozenset("()[]{},|!;")


@dataclass(frozen=True)
class Token:
    """One token; ``spaced`` says whether layout or a comment came right before it."""

    kind: Kind
    text: str
    line: int
    column: int
    spaced: bool = False


def tokenize(text: str) -> Iterator[Token]:
    """Yield the tokens of ``text``, ending with one ``eof`` token.

    Lexical mistakes come back as ``error`` tokens (their ``text`` says what is wrong) so the
    parser can report them at the right place and go on with the next clause.
    """
    i, line, line_start, n = 0, 1, 0, len(text)
    spaced = True

    def position(at: int) -> tuple[int, int]:
        return line, at - line_start + 1

    while True:
        # layout and comments
        while i < n:
            ch = text[i]
            if ch == "\n":
                i, line, line_start, spaced = i + 1, line + 1, i + 1, True
            elif ch.isspace():
                i, spaced = i + 1, True
            elif ch == "%":
                while i < n and text[i] != "\n":
                    i += 1
                spaced = True
            elif text.startswith("/*", i):
                start_line, start_col = position(i)
                end = text.find("*/", i + 2)
                if end < 0:
                    yield Token("error", "unterminated block comment", start_line, start_col)
                    i = n
                    break
                for j in range(i, end + 2):
                    if text[j] == "\n":
                        line, line_start = line + 1, j + 1
                i, spaced = end + 2, True
            else:
                break
        if i >= n:
            ln, col = position(n)
            yield Token("eof", "", ln, col, spaced)
            return
        ln, col = position(i)
        ch = text[i]
        start = i
        if ch.isascii() and (ch.isalpha() or ch == "_"):
            while i < n and text[i].isascii() and (text[i].isalnum() or text[i] == "_"):
                i += 1
            word = text[start:i]
            kind: Kind = "name" if ch.islower() else "var"
            yield Token(kind, word, ln, col, spaced)
        elif ch.isascii() and ch.isdigit():
            while i < n and text[i].isascii() and (text[i].isalnum() or text[i] in "_'"):
                i += 1
            if i + 1 < n and text[i] == "." and text[i + 1].isdigit():
                i += 1
                while i < n and text[i].isascii() and text[i].isalnum():
                    i += 1
            yield Token("number", text[start:i], ln, col, spaced)
        elif ch in PUNCT_CHARS:
            i += 1
            yield Token("punct", ch, ln, col, spaced)
        elif ch in SYMBOL_CHARS:
            while i < n and text[i] in SYMBOL_CHARS:
                i += 1
            run = text[start:i]
            if run == "." and (i >= n or text[i].isspace() or text[i] == "%"):
                yield Token("end", ".", ln, col, spaced)
            else:
                yield Token("symbol", run, ln, col, spaced)
        elif ch in "'\"`":
            i += 1
            while i < n:
                if text[i] == ch and i + 1 < n and text[i + 1] == ch:
                    i += 2
                elif text[i] == ch:
                    break
                else:
                    if text[i] == "\n":
                        line, line_start = line + 1, i + 1
                    i += 1
            if i >= n:
                yield Token("error", f"unterminated quoted text starting with {ch}", ln, col)
                continue
            i += 1
            what = {"'": "quoted atoms", '"': "strings", "`": "back-quoted text"}[ch]
            yield Token("error", f"{what} are not supported; use plain lowercase names", ln, col)
        else:
            i += 1
            yield Token("error", f"illegal character {ch!r}", ln, col, spaced)
        spaced = False
