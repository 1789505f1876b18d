"""The symbolic side of neupro-gym, in pure Python: the rule language, its checks, grounding.

>>> from neupro_gym.logic import parse_program
>>> program = parse_program(":- classes([knife, person]).\\n:- perceived([near/2]).\\n"
...                         "violation(knife_near_person) :- near(knife, person).")
>>> program.classes, program.perceived, program.violations
(('knife', 'person'), {'near': 2}, ('knife_near_person',))
"""

from neupro_gym.logic.checks import check_text, load_program, parse_program
from neupro_gym.logic.errors import Diagnostic, ProgramError
from neupro_gym.logic.program import Program
from neupro_gym.logic.syntax import Clause, Literal, format_atom, parse_atom

__all__ = [
    "Clause",
    "Diagnostic",
    "Literal",
    "Program",
    "ProgramError",
    "check_text",
    "format_atom",
    "load_program",
    "parse_atom",
    "parse_program",
]
