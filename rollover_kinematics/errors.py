"""The errors of rollover_kinematics: one base class, one subclass per area.

`RolloverError` is a problem the user can act on (bad input data, a missing or unreadable
file, a parameter out of range, an output that exists): the commands print it as one line
naming the file, topic, parameter or field and exit with `exit_status` (2); the nodes log
it and exit 2 as well. Every other exception is a bug and stays a traceback, so nothing
here may be raised for an internal inconsistency.

This module is the bottom floor of the package: every other module may import it, it
imports nothing of the package.
"""
from __future__ import annotations

__all__ = [
    'BagError', 'BagWriteError', 'CdrError', 'CfcError', 'CommandError', 'DataError',
    'ExportError', 'ImportDataError', 'NodeError', 'OffsetError', 'OutputError', 'ParamError',
    'QualityError', 'ReportError', 'RolloverError', 'RunError', 'ScratchError', 'add_context',
]


class RolloverError(Exception):
    """A user-facing failure: one line, exit status `exit_status` (2: bad input)."""

    exit_status: int = 2


# --------------------------------------------------------------------------- core (data)
class DataError(RolloverError):
    """Input data the method cannot use (core numerics)."""


class CfcError(DataError):
    """A CFC class the sample rate cannot carry (SAE J211 needs rate >= 10 x CFC)."""


class OffsetError(DataError):
    """The bias window cannot give offsets (outside the record, motion in it, ...)."""


class QualityError(DataError):
    """The record breaks a data-quality rule (core/quality.py): out-of-order stamps, a gap
    too long to bridge, non-finite values that cannot be repaired, ..."""


class ParamError(RolloverError):
    """A parameter (file, node parameter or record field) is not acceptable."""


# --------------------------------------------------------------------------- io
class BagError(RolloverError):
    """A bag cannot be read, or lacks the requested data."""


class CdrError(BagError):
    """Bytes that are not the expected CDR message, or arrays that cannot be encoded."""


class BagWriteError(RolloverError):
    """A rosbag2 MCAP directory cannot be written or recovered."""


class ScratchError(RolloverError):
    """A command's scratch file cannot be written (its file system is full, or gone)."""


class OutputError(RolloverError):
    """An output path that may not be written: it exists (without --force), it appeared
    while the command ran, or it is an input, lies inside one or holds one (io/fsutil.py)."""


class ImportDataError(RolloverError):
    """A test record (ISO-MME, CSV) cannot be imported."""


class ExportError(RolloverError):
    """A bag cannot be exported (not a reconstruction bag, missing topic, bad option)."""


class ReportError(RolloverError):
    """A report cannot be written (output exists, truth bag without truth, ...)."""


# --------------------------------------------------------------------------- nodes, graph, CLI
class NodeError(RolloverError):
    """A node cannot start or go on (bad parameter, missing file, bad stream)."""


class CommandError(RolloverError):
    """A command's own argument checks."""


class RunError(RolloverError):
    """`run` failed: exit status 1 (a node or the machine failed) or 2 (bad input)."""

    def __init__(self, text: str, status: int = 1) -> None:
        super().__init__(text)
        self.exit_status = status

    @property
    def status(self) -> int:
        """The exit status (same as `exit_status`)."""
        return self.exit_status


def add_context(error: RolloverError, where: str) -> RolloverError:
    """`error` with 'where: ' in front of its message, unless the message starts with it
    already (so that a prefix is never doubled); returns the same error object."""
    text = str(error)
    if where and not text.startswith(where):
        error.args = (f'{where}: {text}', *error.args[1:])
    return error
