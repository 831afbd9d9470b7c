"""Progress for long steps: a one-line bar on a terminal only, never with ``--quiet`` or when output is redirected.

A few lines of our own rather than a dependency: the bar is redrawn in place with a carriage return and erased
when the step ends, so nothing is left in logs.
"""

from __future__ import annotations

import sys
import time
from contextlib import contextmanager


def enabled(quiet=False, stream=None):
    stream = sys.stderr if stream is None else stream
    return not quiet and hasattr(stream, "isatty") and stream.isatty()


@contextmanager
def bar(total, desc, on=True, stream=None, width=24):
    """Yield ``advance(label=None)``, which moves the bar one step; a no-op when ``on`` is false."""
    if not on:
        yield lambda label=None: None
        return
    out = sys.stderr if stream is None else stream
    state = {"n": 0, "t0": time.perf_counter(), "len": 0}

    def draw(label=""):
        n = min(state["n"], total)
        filled = int(width * n / total) if total else width
        line = (f"{desc} [{'#' * filled}{'.' * (width - filled)}] {n}/{total} "
                f"{time.perf_counter() - state['t0']:.1f}s {label}")
        out.write("\r" + line + " " * max(0, state["len"] - len(line)))
        out.flush()
        state["len"] = len(line)

    def advance(label=None):
        state["n"] += 1
        draw(label or "")

    draw()
    try:
        yield advance
    finally:
        out.write("\r" + " " * state["len"] + "\r")
        out.flush()
