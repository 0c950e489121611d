"""SIGTERM and SIGINT as a stop event, for the commands that run until stopped."""

from __future__ import annotations

import signal
import threading


def stop_on_signals() -> threading.Event:
    """An event SIGTERM and SIGINT set from now on. Installed first thing in a long-running
    command: its imports and start take a second or more, and a SIGTERM then (systemd stopping a
    service it has just started, a test that is quick) had ended the process by the signal's
    default action (exit -15) instead of the documented stop."""
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    return stop
