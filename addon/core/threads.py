"""How many threads one bake process may use: the cores it may run on, or ``CAUSTIC_VOLUMES_THREADS``.

``bake --workers N`` gives each of its N processes ``cores // N`` (at least 1) through that variable,
so N processes with their own encoding and deposit threads do not oversubscribe the machine.
"""

import os

THREADS_VARIABLE = "CAUSTIC_VOLUMES_THREADS"


def machine_cores():
    """The cores this process may run on (its CPU affinity where the system says, else all)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def thread_budget(cap):
    """Threads for one parallel part, at most ``cap``: ``$CAUSTIC_VOLUMES_THREADS`` when it is a
    whole number ≥ 1, else the process's cores."""
    try:
        given = int(os.environ.get(THREADS_VARIABLE, ""))
    except ValueError:
        given = 0
    return max(1, min(int(cap), given if given >= 1 else machine_cores()))


def worker_threads(workers):
    """``CAUSTIC_VOLUMES_THREADS`` for each of ``workers`` processes sharing this machine."""
    return max(1, machine_cores() // max(1, int(workers)))
