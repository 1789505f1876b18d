"""Rule programs shipped with neupro-gym (installed as ``neupro_gym.rules``).

>>> from neupro_gym.rules import rule_path
>>> rule_path("example.pl").name
'example.pl'
"""

from importlib.resources import files
from pathlib import Path


def rule_path(name: str) -> Path:
    """Path of a shipped rule program, e.g. ``rule_path("example.pl")``."""
    path = Path(str(files(__name__).joinpath(name)))
    if not path.is_file():
        shipped = sorted(p.name for p in Path(str(files(__name__))).glob("*.pl"))
        raise FileNotFoundError(f"no shipped rule program {name!r}; shipped: {', '.join(shipped)}")
    return path
