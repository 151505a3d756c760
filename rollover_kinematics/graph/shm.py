"""Fast DDS shared-memory segments left in /dev/shm by processes that died (SIGKILL, a
crash): found per process and removed once nobody uses them (graph/runner.py after a
run, the stream fault tests)."""
from __future__ import annotations

import os
from pathlib import Path

SHM_DIR = Path('/dev/shm')


def fastdds_shm_names(pid: int) -> set[str]:
    """Fast DDS shared-memory segments (/dev/shm/fastrtps_*) a process maps or has open."""
    names: set[str] = set()
    prefix = f'{SHM_DIR}/'
    try:
        with open(f'/proc/{pid}/maps') as maps:
            for line in maps:
                where = line.find(prefix + 'fastrtps_')
                if where >= 0:
                    names.add(line[where + len(prefix):].split()[0])
        for fd in os.listdir(f'/proc/{pid}/fd'):
            try:
                target = os.readlink(f'/proc/{pid}/fd/{fd}')
            except OSError:
                continue
            if target.startswith(prefix + 'fastrtps_'):
                names.add(target[len(prefix):].split()[0])
    except OSError:
        pass
    return {n[:-3] if n.endswith('_el') else n for n in names}


def _mapped_anywhere(names: set[str]) -> set[str]:
    """Those of the /dev/shm names some live process maps (from /proc/*/maps)."""
    found: set[str] = set()
    for entry in os.listdir('/proc'):
        if entry.isdigit():
            try:
                with open(f'/proc/{entry}/maps') as maps:
                    text = maps.read()
            except OSError:
                continue
            found |= {n for n in names if f'{SHM_DIR}/{n}\n' in text}
    return found


def remove_dead_shm(names) -> list[str]:
    """Remove Fast DDS segments (and their _el lock and sem mutex) nobody uses any more.

    A segment with an `_el` file is in use while a process holds its flock (Fast DDS'
    robust locks): it is removed only if that lock can be taken exclusively. A port
    segment whose `_el` is gone (its listeners exited while a killed process still
    counted as a user) is removed if no live process maps it. Returns the files removed.
    """
    import fcntl
    removed = []

    def unlink(base: str) -> None:
        for name in (base, f'{base}_el', f'sem.{base}_mutex'):
            try:
                (SHM_DIR / name).unlink()
                removed.append(name)
            except OSError:
                pass

    orphans = set()
    for base in sorted(set(names)):
        if '/' in base or not base.startswith('fastrtps_'):
            continue
        try:
            fd = os.open(SHM_DIR / f'{base}_el', os.O_RDWR)
        except OSError:
            if (SHM_DIR / base).exists() and base.startswith('fastrtps_port'):
                orphans.add(base)
            continue
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                continue                 # in use
            unlink(base)
        finally:
            os.close(fd)
    if orphans:
        for base in sorted(orphans - _mapped_anywhere(orphans)):
            unlink(base)
    return removed
