"""zenoh's runtime threads for our programs (issue 12), without importing zenoh.

zenoh runs its I/O and its API work on several runtimes of worker threads. With every runtime
handing its work over to one single "app" thread, a lockstep round trip between two of our
processes took 0.55x the time of zenoh's defaults (callback receive) and 0.38x with the FIFO
receive of protocol/link_zenoh.py (helper measurements, docs/processes.md, "Zenoh's fastest
configuration"). zenoh reads the setting from the environment when the process opens its first
session, so vamex-sim and vamex-fsw call use_single_runtime() first thing. A ZENOH_RUNTIME the
user set wins (ZENOH_RUNTIME='()' gives zenoh's own defaults).

The price: every zenoh callback and every I/O task of the process shares that thread, so a
callback that waits stalls the process's other zenoh links. Ours only append to a queue, but
each first takes Python's GIL, so it waits for the main thread's next send or wait.
"""
from __future__ import annotations

import os

SINGLE_RUNTIME = ("(rx: (handover: app), tx: (handover: app), acc: (handover: app), net: (handover: app), "
                  "app: (worker_threads: 1))")


def use_single_runtime() -> bool:
    """Set ZENOH_RUNTIME to SINGLE_RUNTIME unless the user set it (call before the process opens
    its first zenoh session). True if SINGLE_RUNTIME is in force now."""
    if "ZENOH_RUNTIME" in os.environ:
        return os.environ["ZENOH_RUNTIME"] == SINGLE_RUNTIME
    os.environ["ZENOH_RUNTIME"] = SINGLE_RUNTIME
    return True
