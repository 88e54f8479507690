"""``mobipulator campaign`` with every run made 0.3 s longer, for the kill and Ctrl-C tests.

A small campaign finishes in about a second on an idle machine, before a test could kill it
half-way; a fixed extra time per run keeps a partial table on disk for long enough, whatever the
machine's speed. Started as ``python slow_campaign_cli.py SPEC -o OUT [flags]``; the process
pool's workers are forked, so they run the slowed function too.
"""

from __future__ import annotations

import sys
import time
from typing import Any

from mobipulator.campaign import backends
from mobipulator.campaign.run import RunTask, run_task
from mobipulator.cli import main

EXTRA_S = 0.3


def slow_run(task: RunTask) -> list[dict[str, Any]]:
    time.sleep(EXTRA_S)
    return run_task(task)


def _slowed(cls: Any) -> None:
    init = cls.__init__

    def __init__(self: Any, *args: Any, **kwargs: Any) -> None:
        init(self, *args, **kwargs)
        if self.function is run_task:
            self.function = slow_run

    cls.__init__ = __init__


for _cls in (backends.SerialBackend, backends.PoolBackend):
    _slowed(_cls)

if __name__ == "__main__":
    sys.exit(main(["campaign", *sys.argv[1:]]))
