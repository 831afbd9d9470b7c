"""Typed exceptions.

Library code raises these; only :mod:`dresser.cli` turns them into a one-line message and an exit code.
Every message names the file or argument it is about and says what was expected and what was found.
"""

from __future__ import annotations

__all__ = [
    "DresserError",
    "FormatError",
    "ValidationError",
    "TopologyError",
    "UnsupportedError",
    "MissingDependencyError",
    "OutputError",
    "ExternalToolError",
]


class DresserError(Exception):
    """Base class of every error dresser raises on purpose."""


class FormatError(DresserError):
    """A file is malformed: truncated, bad counts, bad indices, non-finite numbers, wrong magic.

    Parameters
    ----------
    path : str
        The file.
    message : str
        What is wrong, with expected vs actual where it helps.
    line : int, optional
        1-based line of a text file.
    offset : int, optional
        Byte offset in a binary file.
    """

    def __init__(self, path, message, *, line=None, offset=None):
        self.path = str(path)
        self.line = line
        self.offset = offset
        self.reason = message
        where = self.path
        if line is not None:
            where += f", line {line}"
        elif offset is not None:
            where += f", byte {offset}"
        super().__init__(f"{where}: {message}")


class ValidationError(DresserError, ValueError):
    """Geometry or an argument is not acceptable (empty, non-finite, out of range, inconsistent)."""


class TopologyError(ValidationError):
    """Two meshes that must share a topology do not."""


class UnsupportedError(DresserError):
    """The data is valid but the requested format or operation cannot hold or do it."""


class MissingDependencyError(DresserError, ImportError):
    """An optional dependency is not installed; the message names the extra to install."""


class OutputError(DresserError):
    """An output cannot be written where asked (it would overwrite an input, or its folder is missing)."""


class ExternalToolError(DresserError):
    """A program dresser drives (headless Chromium for pictures) is missing, failed or did not answer."""
