"""Import one of the repository's ``scripts/*.py`` as a module, for the tests of its functions (``tests/`` is
on ``sys.path``, see ``conftest.py``)."""
from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def load_script(stem: str) -> ModuleType:
    """``scripts/<stem>.py``, executed as a fresh module named ``stem``."""
    spec = importlib.util.spec_from_file_location(stem, SCRIPTS / f"{stem}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
