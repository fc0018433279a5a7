"""Make ``detection_frames`` importable by name whatever pytest import mode is in use."""
import sys
from pathlib import Path

_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)
