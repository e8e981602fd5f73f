"""Ctrl-C (SIGINT) that always stops capjax, with one line on stderr and exit status 130.

Python's own handler raises KeyboardInterrupt wherever the main thread happens to be. Inside
a garbage-collector callback (JAX registers ``_xla_gc_callback``) that exception is printed
("Exception ignored in ...") and dropped, and the command ran on to the end. So:

* :func:`handler` never raises inside a gc callback, and delivers the interrupt again a
  moment later unless the command has acted on it (:func:`handled`): raised where it is
  dropped, it is not lost;
* while chunks run (:class:`Deferred`, used by the sweep and bisection loops), a Ctrl-C is
  only noted; the loop raises KeyboardInterrupt itself (:func:`check`) after the chunk in
  flight, so finished chunks are on disk and nothing is half written. A second Ctrl-C
  raises at once;
* when this process is the ``capjax`` command (``capjax ...``, ``python -m capjax ...``),
  the handler is installed as soon as the package is imported (``capjax/__init__.py``
  imports this module first), and an uncaught KeyboardInterrupt, e.g. one during the
  imports, prints ``capjax: interrupted`` and exits 130 instead of a traceback.

A library import changes nothing until a sweep runs, and then only over Python's default
handler, in the main thread. Standard library only: importable before anything slow.
"""

import gc
import os
import signal
import sys
import threading

_requested = False
_pending = False
_depth = 0
_previous = None


def _in_gc_callback(frame) -> bool:
    codes = {getattr(cb, "__code__", None) for cb in gc.callbacks}
    codes.discard(None)
    while frame is not None and codes:
        if frame.f_code in codes:
            return True
        frame = frame.f_back
    return False


def _redeliver() -> None:
    if _pending:
        import _thread
        _thread.interrupt_main(signal.SIGINT)


def handled() -> None:
    """The KeyboardInterrupt reached the code that exits (no need to deliver it again)."""
    global _pending
    _pending = False


def handler(signum, frame):
    """SIGINT: noted while a :class:`Deferred` block runs (raised on the second), else
    KeyboardInterrupt; delivered again shortly unless :func:`handled` is called first, in
    case it was raised where it is dropped (a gc callback, where it is not raised at all,
    a ``__del__``, a bare ``except``)."""
    global _requested, _pending
    if _depth:
        if _requested:
            raise KeyboardInterrupt
        _requested = True
        try:
            os.write(2, b"\ncapjax: stopping after the chunk in flight (Ctrl-C again to stop "
                        b"at once)\n")
        except OSError:
            pass
        return
    _pending = True
    t = threading.Timer(0.2, _redeliver)
    t.daemon = True
    t.start()
    if _in_gc_callback(frame):
        return
    raise KeyboardInterrupt


def check() -> None:
    """Raise KeyboardInterrupt if a Ctrl-C came during the :class:`Deferred` block."""
    global _requested
    if _requested:
        _requested = False
        raise KeyboardInterrupt


class Deferred:
    """``with Deferred():`` Ctrl-C is noted, and acted on at :func:`check` (or on leaving
    the block). Re-entrant."""

    def __enter__(self):
        global _depth, _requested, _previous
        if _depth == 0:
            _requested = False
            if (threading.current_thread() is threading.main_thread()
                    and signal.getsignal(signal.SIGINT) is signal.default_int_handler):
                _previous = signal.signal(signal.SIGINT, handler)
        _depth += 1
        return self

    def __exit__(self, typ, exc, tb):
        global _depth, _previous
        _depth -= 1
        if _depth == 0:
            if _previous is not None:
                signal.signal(signal.SIGINT, _previous)
                _previous = None
            if typ is None:
                check()
        return False


def _is_command() -> bool:
    a0 = sys.argv[0] if sys.argv else ""
    # ``python -m capjax``: argv[0] is "-m" while the package is being imported
    return a0 == "-m" or os.path.basename(a0) in ("capjax", "capjax.exe", "capjax-script.py")


def _excepthook(typ, value, tb):
    if issubclass(typ, KeyboardInterrupt):
        try:
            sys.stderr.write("capjax: interrupted\n")
            sys.stderr.flush()
        finally:
            os._exit(130)
    _previous_hook(typ, value, tb)


_previous_hook = sys.excepthook


def install_for_command() -> None:
    """The command's SIGINT handling, from its first import on (see the module doc)."""
    global _previous_hook
    if threading.current_thread() is threading.main_thread() \
            and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, handler)
    if sys.excepthook is sys.__excepthook__:
        _previous_hook = sys.excepthook
        sys.excepthook = _excepthook


if _is_command():
    install_for_command()
