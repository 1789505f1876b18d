r"""Parse Prolog text into clauses and directives, reporting syntax errors by line and column.

The accepted syntax is the function-free Prolog of rule programs: facts, rules whose bodies are
``,``-separated literals (``\+`` for negation) and the directives ``:- classes([...])`` and
``:- perceived([name/arity, ...])``. After a syntax error the parser skips to the next ``.`` and
goes on, so one run reports every bad clause.

>>> items, errors = parse_text("sharp(knife).\nv :- \\+ q(X).")
>>> [type(item).__name__ for item in items], errors
(['RawClause', 'RawClause'], [])
"""

from __future__ import annotations

from dataclasses import dataclass

from neupro_gym.logic.lexer import Token, tokenize


@dataclass(frozen=True)
class RawTerm:
    """A variable (``is_var``) or a constant name as written."""

    name: str
    is_var: bool
    line: int
    column: int


@dataclass(frozen=True)
class RawAtom:
    predicate: str
    args: tuple[RawTerm, ...]
    line: int
    column: int


@dataclass(frozen=True)
class RawLiteral:
    atom: RawAtom
    negated: bool
    line: int
    column: int


@dataclass(frozen=True)
class RawClause:
    head: RawAtom
    body: tuple[RawLiteral, ...]
    line: int
    column: int


@dataclass(frozen=True)
class RawDirective:
    """``:- name([item, ...]).``; each item is ``(name, arity or None, line, column)``."""

    name: str
    items: tuple[tuple[str, int | None, int, int], ...]
    line: int
    column: int


class SyntaxProblem(Exception):
    def __init__(self, token: Token, message: str) -> None:
        super().__init__(message)
        self.token = token
        self.message = message


def _describe(token: Token) -> str:
    if token.kind == "eof":
        return "end of file"
    if token.kind == "end":
        return "end of clause '.'"
    return repr(token.text)


class _Parser:
    def __init__(self, text: str) -> None:
        self.tokens = list(tokenize(text))
        self.pos = 0

    @property
    def tok(self) -> Token:
        return self.tokens[self.pos]

    def advance(self) -> Token:
        token = self.tokens[self.pos]
        if token.kind == "error":
            raise SyntaxProblem(token, token.text)
        self.pos += 1
        return token

    def expect(self, text: str, what: str) -> Token:
        token = self.tok
        if token.kind == "error":
            raise SyntaxProblem(token, token.text)
        if token.text != text or token.kind not in ("punct", "symbol", "end"):
            raise SyntaxProblem(token, f"expected {what}, found {_describe(token)}")
        return self.advance()

    def skip_clause(self) -> None:
        """Move past the next end token (or to end of file)."""
        while self.tok.kind not in ("end", "eof"):
            self.pos += 1
        if self.tok.kind == "end":
            self.pos += 1

    # grammar ------------------------------------------------------------------------------

    def item(self) -> RawClause | RawDirective:
        token = self.tok
        if token.kind == "symbol" and token.text == ":-":
            self.advance()
            directive = self.directive(token)
            self.expect_end()
            return directive
        head = self.atom("clause head")
        body: tuple[RawLiteral, ...] = ()
        if self.tok.kind == "symbol" and self.tok.text == ":-":
            self.advance()
            body = self.body()
        self.expect_end()
        return RawClause(head, body, head.line, head.column)

    def expect_end(self) -> None:
        token = self.tok
        if token.kind == "end":
            self.advance()
            return
        if token.kind == "error":
            raise SyntaxProblem(token, token.text)
        if token.kind == "eof":
            raise SyntaxProblem(token, "end of file in clause: expected '.'")
        if token.kind == "symbol" and token.text.startswith("."):
            raise SyntaxProblem(token, "end of clause '.' must be followed by a space or newline")
        raise SyntaxProblem(token, f"operator expected before {_describe(token)}")

    def body(self) -> tuple[RawLiteral, ...]:
        literals = [self.literal()]
        while self.tok.kind == "punct" and self.tok.text == ",":
            self.advance()
            literals.append(self.literal())
        token = self.tok
        if token.kind == "punct" and token.text == ";":
            raise SyntaxProblem(
                token, "disjunction ';' is not supported: write one clause per case"
            )
        if token.kind == "symbol" and token.text in ("->", "*->"):
            raise SyntaxProblem(token, f"if-then-else '{token.text}' is not supported")
        return tuple(literals)

    def literal(self) -> RawLiteral:
        token = self.tok
        if token.kind == "symbol" and token.text == "\\+":
            self.advance()
            inner = self.tok
            if inner.kind == "symbol" and inner.text == "\\+":
                raise SyntaxProblem(inner, "double negation '\\+ \\+' is not supported")
            if inner.kind == "punct" and inner.text == "(":
                self.advance()
                if self.tok.kind == "symbol" and self.tok.text == "\\+":
                    raise SyntaxProblem(self.tok, "double negation '\\+ \\+' is not supported")
                atom = self.atom("goal after '\\+'")
                if self.tok.kind == "punct" and self.tok.text == ",":
                    raise SyntaxProblem(
                        self.tok,
                        "negation of a conjunction is not supported: define a "
                        "derived predicate for the conjunction and negate that",
                    )
                self.expect(")", "')'")
            else:
                atom = self.atom("goal after '\\+'")
            return RawLiteral(atom, True, token.line, token.column)
        if token.kind == "punct" and token.text == "(":
            raise SyntaxProblem(token, "parentheses around goals are not supported")
        if token.kind == "punct" and token.text == "!":
            raise SyntaxProblem(token, "the cut '!' is not supported")
        atom = self.atom("goal")
        return RawLiteral(atom, False, token.line, token.column)

    def atom(self, what: str) -> RawAtom:
        token = self.tok
        if token.kind == "error":
            raise SyntaxProblem(token, token.text)
        if token.kind == "var":
            raise SyntaxProblem(token, f"a variable ({token.text}) cannot be a {what}")
        if token.kind == "number":
            raise SyntaxProblem(token, f"a number ({token.text}) cannot be a {what}")
        if token.kind != "name":
            raise SyntaxProblem(token, f"expected a {what}, found {_describe(token)}")
        self.advance()
        nxt = self.tok
        if nxt.kind == "punct" and nxt.text == "(":
            if nxt.spaced:
                raise SyntaxProblem(nxt, f"no space allowed between {token.text!r} and '('")
            self.advance()
            args = [self.term()]
            while self.tok.kind == "punct" and self.tok.text == ",":
                self.advance()
                args.append(self.term())
            self.expect(")", "',' or ')'")
            return RawAtom(token.text, tuple(args), token.line, token.column)
        return RawAtom(token.text, (), token.line, token.column)

    def term(self) -> RawTerm:
        token = self.tok
        if token.kind in ("name", "var"):
            self.advance()
            nxt = self.tok
            if token.kind == "name" and nxt.kind == "punct" and nxt.text == "(" and not nxt.spaced:
                raise SyntaxProblem(
                    token, f"compound terms ({token.text}(...)) are not allowed as arguments"
                )
            return RawTerm(token.text, token.kind == "var", token.line, token.column)
        if token.kind == "number":
            raise SyntaxProblem(token, f"numbers ({token.text}) are not supported as arguments")
        if token.kind == "error":
            raise SyntaxProblem(token, token.text)
        if token.kind == "punct" and token.text == "[":
            raise SyntaxProblem(token, "lists are not supported as arguments")
        raise SyntaxProblem(token, f"expected an argument, found {_describe(token)}")

    def directive(self, neck: Token) -> RawDirective:
        token = self.tok
        if token.kind != "name":
            raise SyntaxProblem(token, f"expected a directive name, found {_describe(token)}")
        self.advance()
        paren = self.expect("(", f"'(' after {token.text!r}")
        if paren.spaced:
            raise SyntaxProblem(paren, f"no space allowed between {token.text!r} and '('")
        self.expect("[", "a list '[' ... ']'")
        items: list[tuple[str, int | None, int, int]] = []
        if not (self.tok.kind == "punct" and self.tok.text == "]"):
            items.append(self.directive_item())
            while self.tok.kind == "punct" and self.tok.text == ",":
                self.advance()
                items.append(self.directive_item())
        self.expect("]", "',' or ']'")
        self.expect(")", "')'")
        return RawDirective(token.text, tuple(items), neck.line, neck.column)

    def directive_item(self) -> tuple[str, int | None, int, int]:
        token = self.tok
        if token.kind != "name":
            raise SyntaxProblem(token, f"expected a name, found {_describe(token)}")
        self.advance()
        if self.tok.kind == "symbol" and self.tok.text == "/":
            self.advance()
            number = self.tok
            if number.kind != "number" or not number.text.isdigit():
                raise SyntaxProblem(
                    number, f"expected an arity after '/', found {_describe(number)}"
                )
            self.advance()
            return token.text, int(number.text), token.line, token.column
        return token.text, None, token.line, token.column


def parse_text(text: str) -> tuple[list[RawClause | RawDirective], list[tuple[Token, str]]]:
    """Parse ``text``; return the items that parsed and ``(token, message)`` per syntax error."""
    parser = _Parser(text)
    items: list[RawClause | RawDirective] = []
    errors: list[tuple[Token, str]] = []
    while parser.tok.kind != "eof":
        try:
            items.append(parser.item())
        except SyntaxProblem as problem:
            errors.append((problem.token, problem.message))
            if problem.token.kind == "eof" or (
                problem.token.kind == "error" and problem.token.text.startswith("unterminated")
            ):
                break
            parser.skip_clause()
    return items, errors
