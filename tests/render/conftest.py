"""Make ``render_helpers`` importable by name, here and in spawned pool workers (which inherit sys.path)."""
import sys
from pathlib import Path

_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)
