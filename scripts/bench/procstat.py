"""
The lab scripts' one reader of ``/proc``: CPU time, resident size and parents of processes.

Every function answers None (or an empty result) for a process that is gone, since the
scripts sample children that may exit between two reads.  Linux only.
"""

import os
from typing import Dict, Iterable, List, Optional

#: Clock ticks per second of the CPU times in ``/proc/PID/stat``.
CLOCK_TICKS = os.sysconf('SC_CLK_TCK')
#: kB per MB, for the kB sizes of ``/proc/PID/status`` and ``/proc/meminfo``.
KB_PER_MB = 1024.0
#: Fields of ``/proc/PID/stat`` after the command name: ppid, utime, stime (0-based).
STAT_PPID, STAT_UTIME, STAT_STIME = 1, 11, 12


def read_text(path: str) -> Optional[str]:
    """Return the text of a ``/proc`` file, None if it cannot be read (the process is gone)."""
    try:
        with open(path, encoding='utf-8', errors='replace') as stream:
            return stream.read()
    except OSError:
        return None


def _stat_fields(pid: int) -> Optional[List[str]]:
    """Fields of ``/proc/PID/stat`` after the command name (which may hold spaces)."""
    text = read_text(f'/proc/{pid}/stat')
    if not text or ')' not in text:
        return None
    return text.rsplit(')', 1)[1].split()


def cpu_seconds(pid: int) -> Optional[float]:
    """User + system CPU time of a process, [s]."""
    fields = _stat_fields(pid)
    if fields is None:
        return None
    return (int(fields[STAT_UTIME]) + int(fields[STAT_STIME])) / CLOCK_TICKS


def status_kb(pid: int, keys: Iterable[str]) -> Dict[str, int]:
    """``{key: kB}`` of the ``keys`` of ``/proc/PID/status`` it has (empty if it is gone)."""
    wanted = set(keys)
    out = {}
    for line in (read_text(f'/proc/{pid}/status') or '').splitlines():
        key, _, value = line.partition(':')
        if key in wanted:
            out[key] = int(value.split()[0])
    return out


def rss_mb(pid: int) -> Optional[float]:
    """Resident size (VmRSS) of a process, [MB]; None if it is gone or exiting (no VmRSS)."""
    kb = status_kb(pid, ('VmRSS',)).get('VmRSS')
    return None if kb is None else kb / KB_PER_MB


def cmdline(pid: int) -> Optional[List[str]]:
    """Return the NUL-separated fields of ``/proc/PID/cmdline`` as they are (last: empty)."""
    text = read_text(f'/proc/{pid}/cmdline')
    return None if text is None else text.split('\0')


def process_table() -> Dict[int, int]:
    """Return every process's parent, pid -> ppid."""
    parents = {}
    for entry in os.listdir('/proc'):
        if entry.isdigit():
            fields = _stat_fields(int(entry))
            if fields is not None:
                parents[int(entry)] = int(fields[STAT_PPID])
    return parents


def mem_available_mb() -> Optional[float]:
    """Return the machine's MemAvailable, [MB]."""
    for line in (read_text('/proc/meminfo') or '').splitlines():
        if line.startswith('MemAvailable:'):
            return int(line.split()[1]) / KB_PER_MB
    return None


def load_average() -> str:
    """Return the 1, 5 and 15 minute load averages as text."""
    return ' '.join((read_text('/proc/loadavg') or '').split()[:3])
