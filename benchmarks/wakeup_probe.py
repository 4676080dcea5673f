"""The machine's own scheduling floor: how late a thread that does nothing wakes up.

A thread at SCHED_FIFO ``--priority`` (the nodes' default; normal scheduling if refused)
sleeps to absolute 1 ms deadlines for ``--seconds`` and records how late each wake-up is;
prints one JSON line: p50 / p99 / max lateness [µs] and the wake-ups later than 2 and 5 ms.
A gap the nodes cannot close shows up here too (a virtual CPU descheduled by its host).

    python benchmarks/wakeup_probe.py [--seconds 20] [--priority 80]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=20.0)
    parser.add_argument('--priority', type=int, default=80)
    args = parser.parse_args()
    fifo = False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.priority))
        fifo = True
    except (OSError, AttributeError):
        pass
    n = int(args.seconds * 1000)
    late = np.zeros(n, dtype=np.int64)
    deadline = time.monotonic_ns() + 1_000_000
    for i in range(n):
        time.sleep(max(deadline - time.monotonic_ns(), 0) * 1e-9)
        late[i] = time.monotonic_ns() - deadline
        deadline += 1_000_000
    us = late * 1e-3
    print(json.dumps({
        'fifo': fifo,
        'p50_us': float(np.median(us)),
        'p99_us': float(np.percentile(us, 99)),
        'max_us': float(us.max()),
        'over_2ms': int((us > 2000).sum()),
        'over_5ms': int((us > 5000).sum()),
    }), flush=True)  # fmt: skip
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
