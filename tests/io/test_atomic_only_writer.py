"""Only :mod:`simulator.io.atomic` renames files into place.

Every module of ``simulator/``, ``estimator/``, ``benchmarks/`` and ``scripts/`` writes its files through
the atomic writers there (temporary file, fsync, rename, fsync of the folder).  This test reads the Python
sources (tracked and not ignored) and fails on any other module that renames a file itself:

- ``os.replace(...)``, ``os.rename(...)``, ``os.renames(...)``, ``shutil.move(...)``, or those functions
  imported by name (``from os import replace``);
- ``X.rename(...)`` on anything (``pathlib.Path.rename``; ``str`` has no ``rename``);
- ``X.replace(target)`` with exactly one positional argument and no keyword: ``pathlib.Path.replace``.
  ``str.replace(old, new)`` and ``bytes.replace`` take two or more, ``dataclasses.replace(obj, **changes)``
  and ``datetime.replace(...)`` take keywords, so none of them is taken for a rename.

The check works on the syntax tree, so a rename named in a comment or a string does not count.
"""
from __future__ import annotations

import ast
import subprocess
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
FOLDERS = ("simulator", "estimator", "benchmarks", "scripts")
WRITER = "simulator/io/atomic.py"


_MODULE_RENAMES = {("os", "replace"), ("os", "rename"), ("os", "renames"), ("shutil", "move")}


def _sources() -> list[str]:
    """Repository-relative paths of the Python files under :data:`FOLDERS` (tracked or new, not ignored)."""
    try:
        listed = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard", "--", *FOLDERS],
                                cwd=ROOT, capture_output=True, text=True, check=True).stdout.splitlines()
    except (OSError, subprocess.CalledProcessError):
        listed = [p.relative_to(ROOT).as_posix() for folder in FOLDERS for p in (ROOT / folder).rglob("*.py")]
    return sorted({p for p in listed if p.endswith(".py") and (ROOT / p).is_file()})


def renames(source: str) -> list[tuple[int, str]]:
    """``(line, call)`` for each file rename in the Python ``source`` (rules in the module notes)."""
    tree = ast.parse(source)
    imported = {}  # local name -> "os.replace" etc., from "from os import replace [as name]"
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module in {"os", "shutil"}:
            for alias in node.names:
                if (node.module, alias.name) in _MODULE_RENAMES:
                    imported[alias.asname or alias.name] = f"{node.module}.{alias.name}"
    found = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        func = node.func
        if isinstance(func, ast.Name) and func.id in imported:
            found.append((node.lineno, imported[func.id]))
        elif isinstance(func, ast.Attribute):
            owner = func.value.id if isinstance(func.value, ast.Name) else None
            if (owner, func.attr) in _MODULE_RENAMES:
                found.append((node.lineno, f"{owner}.{func.attr}"))
            elif func.attr == "rename":
                found.append((node.lineno, ".rename"))
            elif func.attr == "replace" and owner != "dataclasses" and len(node.args) == 1 and not node.keywords \
                    and not isinstance(node.args[0], ast.Starred):
                found.append((node.lineno, ".replace"))
    return sorted(found)


def test_the_check_finds_renames_and_ignores_string_replace():
    source = textwrap.dedent("""
        import dataclasses, os, shutil
        from os import rename as mv
        from pathlib import Path
        os.replace("a", "b")                  # 5
        os.rename("a", "b")                   # 6
        Path("a").rename("b")                 # 7
        Path("a").with_suffix(".t").replace(Path("b"))   # 8
        shutil.move("a", "b")                 # 9
        mv("a", "b")                          # 10
        "a-b".replace("-", "_")
        b"a".replace(b"a", b"b")
        "x".replace(*pair)
        dataclasses.replace(cfg, seed=1)
        when.replace(tzinfo=None)
        text = "os.replace(tmp, path)"  # a string, not a call
    """)
    assert [line for line, _ in renames(source)] == [5, 6, 7, 8, 9, 10]


def test_only_the_atomic_writer_renames_files():
    sources = _sources()
    assert WRITER in sources and len(sources) > 20, "the source listing found too few files"
    assert renames((ROOT / WRITER).read_text(encoding="utf-8")), "the atomic writer itself should rename"
    offenders = {}
    for rel in sources:
        if rel == WRITER:
            continue
        found = renames((ROOT / rel).read_text(encoding="utf-8"))
        if found:
            offenders[rel] = found
    assert not offenders, ("files that rename files themselves instead of writing through simulator.io.atomic "
                           f"(atomic_write_bytes / _text / _json / _with, save_figure): {offenders}")
