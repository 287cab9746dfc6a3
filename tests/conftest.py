"""Shared pytest set-up: fixtures come from plugin modules, one line each."""

import os

pytest_plugins = ["pg.fixtures"]

# The apps the tests start (in-process or as `flexlab serve` children, which inherit this)
# share two cores with the test runner and Chromium: stalls there say nothing about the
# loop, so their stall watchdog waits long. The watchdog itself is tested on a fake clock.
os.environ.setdefault("FLEXLAB_WATCHDOG_MS", "1000")
# A spare worker process (its imports ~2 s of CPU, 30 s after each start) only where a test
# is about the restart path it speeds up: those ask for it.
os.environ.setdefault("FLEXLAB_WORKER_SPARE", "0")
