"""The scripts under validate/ as modules, for the tests that check them or share their
constants (``from validate_scripts import load``: tests/ is on sys.path through
tests/conftest.py)."""

import importlib.util
from pathlib import Path
import sys

VALIDATE = Path(__file__).resolve().parents[1] / 'validate'


def load(name: str):
    """validate/NAME.py executed as module NAME (registered in sys.modules unless a module of
    that name is there already: its dataclasses need it, and the scripts import each other)."""
    spec = importlib.util.spec_from_file_location(name, VALIDATE / f'{name}.py')
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault(name, mod)
    spec.loader.exec_module(mod)
    return mod
