"""The one rule for outputs (issue 9): written beside their place, published at the end,
never over an output that is there without --force, never over an input.

Every command writes its output (a bag, a report directory, an export file) under a
temporary name next to it and publishes it when it is complete:

* `check_output` at the start: the output may not be an input, lie inside one or hold
  one (not even with --force: ``-o`` = the raw IMU bag must not replace it); an existing
  output is refused without --force (and, with it, when it is not the kind of output the
  command would replace, e.g. a directory that is not a bag).
* `publish_dir` / `publish_file` at the end check again, atomically: the final rename
  never replaces anything (Linux ``renameat2(RENAME_NOREPLACE)``; where that is missing,
  ``link`` + ``unlink`` for a file and an ``mkdir`` claim for a directory), so an output
  that appeared while the command ran (a second ``run`` to the same ``-o``) is kept and the
  command fails with `OutputError` (exit status 2). With --force a directory that is there
  is first moved aside and removed only once the new one is in place; a file is replaced
  in one atomic ``rename``.
"""

from __future__ import annotations

import ctypes
import errno
import os
import shutil
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TextIO

from rollover_kinematics.errors import OutputError

__all__ = ['OutputError', 'atomic_text_file', 'check_output', 'exists', 'publish_dir',
           'publish_file', 'rename_noreplace']

Replaceable = Callable[[Path], 'str | None']
"""Given an existing output, the reason it may not be replaced (None: it may be)."""

_AT_FDCWD = -100
_RENAME_NOREPLACE = 1


def _load_renameat2() -> Callable[..., int] | None:
    try:
        function = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):  # not Linux, or a C library without it
        return None
    function.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                         ctypes.c_uint]
    function.restype = ctypes.c_int
    return function


_renameat2 = _load_renameat2()


def exists(path: Path) -> bool:
    """Whether anything is at ``path`` (a dangling symbolic link too)."""
    return path.exists() or path.is_symlink()


def rename_noreplace(src: Path | str, dst: Path | str) -> None:
    """Rename ``src`` to ``dst`` in one step, never replacing what is at ``dst``.

    Raises:
        FileExistsError: Something is at ``dst`` (it is left as it is).
        OSError: Any other failure of the rename.

    """
    if _renameat2 is not None:
        if _renameat2(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dst),
                      _RENAME_NOREPLACE) == 0:
            return
        code = ctypes.get_errno()
        if code not in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
            raise OSError(code, os.strerror(code), os.fspath(src), None, os.fspath(dst))
    # No renameat2 (or not on this file system): claim the name, then move in.
    if os.path.isdir(src) and not os.path.islink(src):
        os.mkdir(dst)  # FileExistsError if taken; an empty directory is ours to replace
        try:
            os.rename(src, dst)
        except OSError:
            try:
                os.rmdir(dst)
            except OSError:
                pass  # something was put into our claim meanwhile: leave it
            raise
    else:
        os.link(src, dst, follow_symlinks=False)  # FileExistsError if taken
        os.unlink(src)


def appeared(out: Path) -> OutputError:
    """The error for an output that appeared while the command ran."""
    return OutputError(f'{out}: appeared while this command ran; not replacing it '
                       '(use --force)')


def _real(path: Path | str) -> Path:
    return Path(os.path.realpath(path))


def check_output(out: Path | str, inputs: Iterable[Path | str | None] = (),
                 force: bool = False, replaceable: Replaceable | None = None) -> Path:
    """Check an output path before a command writes anything; returns it as a Path.

    Raises:
        OutputError: ``out`` is one of ``inputs``, inside one or holds one (even with
            ``force``); or it exists and ``force`` is not given; or it exists and
            ``replaceable`` gives a reason not to replace it.

    """
    out = Path(out)
    real = _real(out)
    for given in inputs:
        if given is None:
            continue
        source = _real(given)
        if real == source:
            how = 'is'
        elif source in real.parents:
            how = 'is inside'
        elif real in source.parents:
            how = 'holds'
        else:
            continue
        raise OutputError(f'{out} {how} the input {given}: not writing there (not even '
                          'with --force); choose another output')
    _check_parent(out)
    if exists(out):
        if not force:
            raise OutputError(f'{out} exists already, not overwriting (use --force)')
        reason = replaceable(out) if replaceable is not None else None
        if reason:
            raise OutputError(reason)
    return out


def _check_parent(out: Path) -> None:
    """OutputError when `out` cannot be created: its nearest existing ancestor is not a
    directory, or not writable."""
    parent = out.absolute().parent
    while not exists(parent) and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise OutputError(f'{out}: cannot be created: {parent} is not a directory')
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f'{out}: cannot be created: {parent} is not writable')


def publish_file(tmp: Path | str, out: Path | str, replace: bool) -> Path:
    """Rename the finished file ``tmp`` to ``out``; returns ``out``.

    Without ``replace`` nothing at ``out`` is replaced (`OutputError`, ``tmp`` is
    removed); with it an existing file is replaced in one atomic rename.
    """
    tmp, out = Path(tmp), Path(out)
    try:
        if replace:
            os.replace(tmp, out)
        else:
            rename_noreplace(tmp, out)
    except FileExistsError:
        tmp.unlink(missing_ok=True)
        raise appeared(out) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return out


def _not_a_file(path: Path) -> str | None:
    """Why an existing `path` may not be replaced by a text file (None: it may)."""
    return f'{path} is a directory' if path.is_dir() and not path.is_symlink() else None


def atomic_text_file(path: Path | str, overwrite: bool, write: Callable[[TextIO], None],
                     inputs: Iterable[Path | str | None] = ()) -> Path:
    """Write a UTF-8 text file (newlines '\\n') through `write(file)` to a temporary file
    next to `path`, then publish it (mode 0644) with `publish_file`; returns `path`.

    The output rule of this module: refused (`OutputError`, nothing written) when `path` is
    a directory, its folder does not exist, it is one of `inputs`, or it exists without
    `overwrite`; a file that appears meanwhile is kept. What `write` raises removes the
    temporary file and propagates.
    """
    path = Path(path)
    reason = _not_a_file(path)
    if reason:
        raise OutputError(reason)
    check_output(path, inputs, overwrite, _not_a_file)
    parent = path.parent if str(path.parent) else Path('.')
    if not parent.is_dir():
        raise OutputError(f'{path}: directory {parent} does not exist')
    fd, tmp = tempfile.mkstemp(prefix=f'.{path.name}.', suffix='.partial', dir=parent)
    try:
        with os.fdopen(fd, 'w', encoding='utf-8', newline='\n') as file:
            write(file)
        os.chmod(tmp, 0o644)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return publish_file(tmp, path, overwrite)


def publish_dir(staging: Path | str, out: Path | str, replace: bool,
                replaceable: Replaceable | None = None) -> Path:
    """Rename the finished directory ``staging`` to ``out``; returns ``out``.

    Without ``replace`` nothing at ``out`` is replaced: `OutputError` if something is
    there (``staging`` is left for the caller to remove). With ``replace`` what is there
    (if ``replaceable`` does not object) is moved aside, ``staging`` renamed into place,
    and only then is the old output removed.

    Raises:
        OutputError: See above.
        OSError: The rename fails otherwise.

    """
    staging, out = Path(staging), Path(out)
    if not replace:
        try:
            rename_noreplace(staging, out)
        except FileExistsError:
            raise appeared(out) from None
        return out
    asides: list[Path] = []
    try:
        for _ in range(3):  # each round: what is at out goes aside, then ours goes in
            if exists(out):
                reason = replaceable(out) if replaceable is not None else None
                if reason:
                    raise OutputError(reason)
                aside = Path(tempfile.mkdtemp(prefix=f'.{out.name}.old-', dir=out.parent))
                aside.rmdir()
                try:
                    rename_noreplace(out, aside)
                    asides.append(aside)
                except FileNotFoundError:
                    pass  # gone meanwhile
            try:
                rename_noreplace(staging, out)
            except FileExistsError:
                continue  # something appeared again between the two renames
            for old in asides:
                _remove(old)
            return out
        raise appeared(out)
    except BaseException:
        if asides:  # ours is not in place: put the old output back where it was
            try:
                rename_noreplace(asides[0], out)
            except OSError:
                pass  # out is taken: the old output stays at asides[0]
        raise


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)
