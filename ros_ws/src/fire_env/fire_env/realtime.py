"""Real-time scheduling (SCHED_FIFO) for the nodes on a drone's control path.

On a computer shared by many processes, a command's latency is mostly its wait for a core:
a 10-drone mission is 31 processes on two cores here, and under Linux's fair scheduler a
controller woken by its pose queued behind planners, the world and the other drones' nodes
(p95 from pose to command 25–42 ms; 6–8 ms under SCHED_FIFO, docs/benchmarks.md). A thread
under SCHED_FIFO runs as soon as it is woken, ahead of every normal process, until it
blocks; the control path (vehicle or bridge, controller) takes under half a core in all, so
the normal processes still get the rest. ros2_control's controller manager does the same for
its control loop (SCHED_FIFO at 50).

``make_realtime(P)`` moves every thread of this process (the interpreter's and Fast DDS's
own, which deliver its messages) to SCHED_FIFO at priority P; threads started later inherit
it from the thread that starts them. It needs the CAP_SYS_NICE capability (root) or an
RLIMIT_RTPRIO of at least P (``ulimit -r``; ``rtprio`` in /etc/security/limits.conf, or
``ulimits: rtprio`` and ``cap_add: SYS_NICE`` for a container). Without them it changes
nothing and says why: the node runs at normal priority, as before.
"""

from __future__ import annotations

import dataclasses
import os

# SCHED_FIFO priorities run from 1 to 99 on Linux (sched_get_priority_max).
PRIORITY_MAX = 99
PRIORITY_NEED = f'an int from 0 (off) to {PRIORITY_MAX}'


@dataclasses.dataclass(frozen=True)
class Outcome:
    """What ``make_realtime`` did: the priority asked for, the threads moved, why not."""

    priority: int
    threads: int = 0
    error: str = ''

    @property
    def granted(self) -> bool:
        return self.priority > 0 and not self.error


def is_priority(value: object) -> bool:
    """Whether ``value`` is an int in 0..PRIORITY_MAX (0: off)."""
    return not isinstance(value, bool) and isinstance(value, int) and \
        0 <= value <= PRIORITY_MAX


def check_priority(priority: object, name: str = 'realtime_priority') -> int:
    """``priority`` if ``is_priority``, else ValueError naming ``name``."""
    if not is_priority(priority):
        raise ValueError(f'{name} must be {PRIORITY_NEED}, got {priority!r}')
    return priority


def thread_ids(pid: int | str = 'self') -> list[int]:
    """The thread ids of a process (Linux /proc)."""
    return sorted(int(t) for t in os.listdir(f'/proc/{pid}/task'))


def make_realtime(priority: int) -> Outcome:
    """Move every thread of this process to SCHED_FIFO at ``priority`` (0: leave them).

    All or nothing: should one thread be refused, the ones already moved go back to normal
    scheduling, so a process never runs half real-time.
    """
    check_priority(priority)
    if priority == 0:
        return Outcome(0)
    if not hasattr(os, 'sched_setscheduler'):
        return Outcome(priority, error='SCHED_FIFO is not available on this platform')
    moved: list[int] = []
    try:
        for tid in thread_ids():
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
            except ProcessLookupError:      # the thread ended meanwhile
                continue
            moved.append(tid)
    except OSError as exc:
        for tid in moved:
            try:
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
            except OSError:
                pass
        return Outcome(priority, error=f'{exc.strerror or exc} (needs CAP_SYS_NICE or '
                                       f'ulimit -r {priority} or more)')
    return Outcome(priority, threads=len(moved))


def fifo_priority(pid: int) -> int | None:
    """The SCHED_FIFO priority of a process's main thread, 0 under another policy, or None
    when it has gone."""
    try:
        if os.sched_getscheduler(pid) != os.SCHED_FIFO:
            return 0
        return os.sched_getparam(pid).sched_priority
    except (ProcessLookupError, PermissionError):
        return None
