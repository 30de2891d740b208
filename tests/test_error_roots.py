"""Every error the package raises on purpose derives from ``SkinpsError`` (issue 12).

A static check over the source, so that a refusal added later cannot slip out as a bare built-in: it walks the
syntax tree of every module and fails on ``raise ValueError(...)`` and the like. The shared classes in
:mod:`napari_skinps.errors` (``OutputExistsError``, ``InputNotFoundError``, ...) and each stage's own error also
derive from the built-in, so callers' ``except FileExistsError`` keep working (checked below as well).
"""

import ast
from pathlib import Path

import pytest

import napari_skinps
from napari_skinps import errors

SRC = Path(napari_skinps.__file__).parent

#: Built-ins the package must not raise itself (a Python user's ``except`` still catches its subclasses).
BUILTINS = {"ValueError", "TypeError", "RuntimeError", "FileExistsError", "FileNotFoundError", "OSError",
            "KeyError", "IndexError"}

#: Modules exempt from the check (none: every deliberate raise uses the package's classes).
PENDING: set[str] = set()

#: (module, built-in) pairs that are genuine re-raises of an error the OS produced, with why. ``raise`` and
#: ``raise exc`` (a name, not a call) are not flagged at all: they pass on what something else raised.
RERAISES: dict[tuple[str, str], str] = {}


def _bare_raises(path: Path):
    """``(line, name)`` of every ``raise <built-in>(...)`` or ``raise <built-in>`` in a module."""
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Raise) and node.exc is not None:
            exc = node.exc.func if isinstance(node.exc, ast.Call) else node.exc
            if isinstance(exc, ast.Name) and exc.id in BUILTINS:
                yield node.lineno, exc.id


def test_no_module_raises_a_bare_builtin_on_purpose():
    found = []
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC).as_posix()
        if rel in PENDING:
            continue
        found += [f"{rel}:{line}: raise {name}" for line, name in _bare_raises(path) if (rel, name) not in RERAISES]
    assert not found, ("raise the stage's error or one of napari_skinps.errors' classes instead:\n"
                       + "\n".join(found))


def test_the_check_sees_a_bare_raise(tmp_path):
    # the walker itself: a call, a bare name and one inside a method are found; a re-raise and our classes not
    src = tmp_path / "m.py"
    src.write_text("class A:\n    def f(self):\n        raise KeyError('x')\n"
                   "def g():\n    try:\n        pass\n    except OSError as exc:\n        raise exc\n"
                   "    raise\n"
                   "def h():\n    raise OutputExistsError('y')\n"
                   "def k():\n    raise ValueError\n")
    assert sorted(_bare_raises(src)) == [(3, "KeyError"), (13, "ValueError")]


@pytest.mark.parametrize("name", [n for n in errors.__all__ if n != "SkinpsError"])
def test_shared_errors_keep_their_builtin_base(name):
    cls = getattr(errors, name)
    assert issubclass(cls, errors.SkinpsError)
    builtin = {"UsageError": ValueError, "OutputExistsError": FileExistsError,
               "InputNotFoundError": FileNotFoundError, "OutputWriteError": OSError,
               "NotSerialisableError": TypeError, "UnknownNameError": KeyError,
               "MissingDependencyError": ImportError}[name]
    assert issubclass(cls, builtin)


def test_unknown_name_error_reads_like_a_message():
    # KeyError's own str() would quote it like a key ("'no ROI ...'"), which the CLI prints as is
    assert str(errors.UnknownNameError("no ROI 'a'; ROIs: b")) == "no ROI 'a'; ROIs: b"
