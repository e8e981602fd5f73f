"""Ctrl-C while the ``capjax`` command is still importing (JAX alone takes seconds): one
line on stderr and exit status 130, as a Ctrl-C later in the command gives, instead of a
traceback. Imported first by ``capjax/__init__.py``; does nothing unless this process is
the command (``capjax ...`` or ``python -m capjax ...``), so a library import is untouched.
Standard library only: it must be importable before anything slow."""

import os
import sys


def _is_command() -> bool:
    a0 = sys.argv[0] if sys.argv else ""
    # ``python -m capjax``: argv[0] is "-m" while the package is being imported
    return a0 == "-m" or os.path.basename(a0) in ("capjax", "capjax.exe", "capjax-script.py")


def _hook(typ, value, tb):
    if issubclass(typ, KeyboardInterrupt):
        try:
            sys.stderr.write("capjax: interrupted\n")
            sys.stderr.flush()
        finally:
            os._exit(130)
    _previous(typ, value, tb)


_previous = sys.excepthook
if _is_command() and sys.excepthook is sys.__excepthook__:
    sys.excepthook = _hook
