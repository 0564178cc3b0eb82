"""The notice of the compiled solver's compilation: what the first run with a cold cache waits for.

The closure solver (:mod:`prru_pin._kernel`) is compiled by numba on its first call and cached on
disk (``cache=True``: beside the module, or in ``NUMBA_CACHE_DIR``); every later run loads it in a
fraction of a second. The first run waits 20 s and more without a word, which reads as a hang.
numba announces each compilation it actually does (a cache miss, never a cache load) as a
``numba:compile`` event (:mod:`numba.core.event`); :func:`compile_notice` listens to them around a
command and says, on stderr, that the solver compiles and then how long it took.

The notice goes to a terminal only: a script's or a log's stderr keeps the lines it is read for
(errors, warnings, notes of the inputs), and a fresh checkout's cold cache changes none of them.
"""

from __future__ import annotations

import contextlib
import importlib.util
import sys
import time
from collections.abc import Iterator
from typing import Any, TextIO

#: The package whose compilations are announced (numba compiles other packages' functions too).
PACKAGE = "prru_pin"
STARTED = (
    "prru-pin: note: compiling the closure solver (its first use with this cache; numba keeps it "
    "for the next runs) ..."
)


def _finished(seconds: float) -> str:
    return f"prru-pin: note: the closure solver compiled in {seconds:.2g} s"


def _is_terminal(stream: TextIO) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):  # a replaced or closed stream
        return False


def _listener(event: Any, stream: TextIO) -> Any:
    """A ``numba:compile`` listener that times this package's outermost compilations [s]."""

    class CompileListener(event.Listener):
        def __init__(self) -> None:
            self.depth = 0  # nested compilations (a function's callees) are inside its time
            self.start: float | None = None
            self.seconds = 0.0
            self.announced = False

        def on_start(self, ev: Any) -> None:
            function = getattr(ev.data.get("dispatcher"), "py_func", None)
            module = getattr(function, "__module__", "") or ""
            if self.depth == 0 and module.partition(".")[0] == PACKAGE:
                if not self.announced:
                    print(STARTED, file=stream, flush=True)
                    self.announced = True
                self.start = time.perf_counter()
            self.depth += 1

        def on_end(self, ev: Any) -> None:
            self.depth -= 1
            if self.depth == 0 and self.start is not None:
                self.seconds += time.perf_counter() - self.start
                self.start = None

    return CompileListener()


@contextlib.contextmanager
def compile_notice(stream: TextIO | None = None) -> Iterator[None]:
    """Say on ``stream`` (a terminal) that the closure solver compiles, and how long it took.

    Nothing is said when ``stream`` is not a terminal, when numba is not installed (the Python
    solver runs), or when nothing of this package is compiled in the block (a warm cache: the
    usual run).

    Args:
        stream: where the two lines go (default ``sys.stderr``).

    Yields:
        Nothing; the second line (the compilation's seconds) is written when the block ends.
    """
    stream = sys.stderr if stream is None else stream
    if not _is_terminal(stream) or importlib.util.find_spec("numba") is None:
        yield
        return
    # numba is imported here, not by the solver's first use (kinematics imports the kernel
    # lazily): the listener must be in place before it; a run that never solves pays its
    # import, a terminal's run only
    from numba.core import event

    listener = _listener(event, stream)
    event.register("numba:compile", listener)
    try:
        yield
    finally:
        event.unregister("numba:compile", listener)
        if listener.announced:
            with contextlib.suppress(OSError, ValueError):  # stderr closed meanwhile
                print(_finished(listener.seconds), file=stream, flush=True)
