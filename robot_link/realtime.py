"""Real-time scheduling (SCHED_FIFO) for the threads on the sensor-to-command path.

Why: on a loaded robot computer (the ZED SDK, the lidar driver, perception, the console
on the same cores) an ordinary thread that an odometry sample wakes can wait milliseconds
for a core; a SCHED_FIFO thread preempts every ordinary one at once. The path is short
and event-driven (zenoh's network threads, the odometry callback, the control loop, the
link's heartbeat, the stall watch), so at a fixed priority it cannot starve the machine,
and the kernel's RT throttling (``/proc/sys/kernel/sched_rt_runtime_us``) keeps 5 % for
the rest even if one spun. The console stays ordinary, except the E-STOP's own listener
(app/web/estop_listener.py), at SCHED_FIFO's lowest priority 1 while the path is on: above
a CPU hog, below everything here, since anyone can send it requests. Perception's process and the
link's pipe threads to it run just below the path (robot.toml ``[perception] priority``,
``LinkConfig.perception_priority``), and only once the path itself was promoted: they are
CPU-heavier (the lidar fit), so they must never preempt it, and a CPU hog at ordinary
priority must not starve them into a stale-sensor stop.

robot.toml ``[realtime] priority`` (1–99, 0: off) sets the priority (``pedsafe serve
--realtime PRIO`` for either link: the simulated robot's world thread and the control loop
then run so as well, which is what the loop-under-web-load benchmark measures). Raising it needs
CAP_SYS_NICE or an rtprio limit (``@robot - rtprio 50`` in /etc/security/limits.conf);
without either every call here says why and changes nothing: the link runs, only
its latency tail is longer. Nothing a promoted thread starts inherits its policy
(SCHED_RESET_ON_FORK, which covers threads as well as processes): a perception process
or a recorder thread started from the control loop stays ordinary. Linux only; elsewhere
the calls say so.
"""

from __future__ import annotations

import errno
import os
import threading
from dataclasses import dataclass, field
from pathlib import Path

# zenoh's runtime pools name their threads so (tokio): rx-N receive, tx-N send, net-N and
# app-N run the protocol and the callbacks' hand-off.
ZENOH_THREADS = ("rx-", "tx-", "net-", "app-")


@dataclass
class RealtimeReport:
    """What was promoted: thread names at ``priority``, and why any could not be."""

    priority: int
    threads: list[str] = field(default_factory=list)
    refused: str | None = None  # the first refusal, e.g. "EPERM: ..."

    def add(self, name: str, reason: str | None) -> None:
        if reason is None:
            self.threads.append(name)
        elif self.refused is None:
            self.refused = reason

    def as_dict(self) -> dict:
        return {"priority": self.priority, "threads": sorted(self.threads), "refused": self.refused}


def promote(priority: int, tid: int = 0) -> str | None:
    """Put thread ``tid`` (0: the calling one) in SCHED_FIFO at ``priority``; None on
    success, else why not (priority 0 is a no-op: real-time is off)."""
    if priority <= 0:
        return None
    if not hasattr(os, "sched_setscheduler"):
        return "real-time scheduling needs Linux"
    try:
        os.sched_setscheduler(tid, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(priority))
    except PermissionError:
        return ("EPERM: SCHED_FIFO needs CAP_SYS_NICE or an rtprio limit "
                "(e.g. '@robot - rtprio 50' in /etc/security/limits.conf)")
    except OSError as exc:  # e.g. EINVAL for a priority the kernel does not offer
        lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
        return (f"{errno.errorcode.get(exc.errno, exc.errno)}: {exc.strerror} "
                f"(priority {priority}; SCHED_FIFO offers {lo}..{hi})")
    return None


def promote_current(priority: int, report: RealtimeReport | None = None, name: str | None = None) -> str | None:
    """``promote`` the calling thread, noted in ``report`` as ``name`` (its Python name)."""
    reason = promote(priority)
    if report is not None and priority > 0:
        report.add(name or threading.current_thread().name, reason)
    return reason


def promote_named(priority: int, prefixes=ZENOH_THREADS, report: RealtimeReport | None = None) -> int:
    """``promote`` this process's threads whose kernel name starts with one of ``prefixes``
    (zenoh's runtime threads, which Python cannot reach otherwise); how many were."""
    if priority <= 0:
        return 0
    done = 0
    for task in sorted(Path("/proc/self/task").glob("*")):
        try:
            name = (task / "comm").read_text().strip()
        except OSError:  # the thread ended meanwhile
            continue
        if not name.startswith(tuple(prefixes)):
            continue
        reason = promote(priority, int(task.name))
        if report is not None:
            report.add(name, reason)
        done += reason is None
    return done


def policy(tid: int = 0) -> tuple[str, int]:
    """(policy name, priority) of thread ``tid`` (0: the calling one), e.g. ("SCHED_FIFO", 40)."""
    names = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR"}
    kind = os.sched_getscheduler(tid) & ~os.SCHED_RESET_ON_FORK
    return names.get(kind, str(kind)), os.sched_getparam(tid).sched_priority
