"""Each thread's CPU in the services of a running pipeline, over a window, by role.

Reads ``/proc/PID/task/TID/{stat,status}`` of every ``crowdtrack tracker``, ``merger`` and
``ingest`` process twice, ``--window`` s apart, and prints, per role and thread name
(``MAIN``: the process's first thread, a service's serving thread; ``python3``: the
Python threads, zenoh's callback threads among them; ``rx-*``, ``tx-*``, ``app-*``:
zenoh's own), the CPU and the voluntary and involuntary switches in the window, summed
over the processes (docs/PIPELINE.md, "Session 26").

Usage (while a ``crowdtrack bench scale`` or ``crowdtrack run`` is tracking):

    python scripts/cpu-split/threads.py [--wait 10] [--window 10]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from collections import defaultdict

_ROLES = ("tracker", "merger", "ingest")


def _services() -> dict[int, str]:
    """pid -> role of every service process running now."""
    out = {}
    for p in os.listdir("/proc"):
        if not p.isdigit():
            continue
        try:
            with open(f"/proc/{p}/cmdline", "rb") as f:
                argv = f.read().split(b"\0")
        except OSError:
            continue
        words = [a.decode(errors="replace") for a in argv]
        for i, w in enumerate(words[:-1]):
            if w.endswith("crowdtrack") and words[i + 1] in _ROLES:
                out[int(p)] = words[i + 1]
                break
    return out


def thread_stat(task: str) -> tuple[str, int] | None:
    """``(name, user + system CPU ticks)`` of the thread at ``/proc/PID/task/TID`` (or of a
    process at ``/proc/PID``), None once it has ended."""
    try:
        with open(f"{task}/stat") as f:
            stat = f.read()
    except OSError:
        return None
    fields = stat[stat.rindex(")") + 2:].split()
    return stat[stat.index("(") + 1:stat.rindex(")")], int(fields[11]) + int(fields[12])


def _sample(pids) -> dict[tuple[int, int], tuple[str, int, int, int]]:
    """(pid, tid) -> (name, CPU ticks, voluntary, involuntary switches)."""
    got = {}
    for p in pids:
        try:
            tids = os.listdir(f"/proc/{p}/task")
        except OSError:
            continue
        for t in tids:
            task = f"/proc/{p}/task/{t}"
            try:
                with open(f"{task}/status") as f:
                    status = f.read()
            except OSError:
                continue
            stat = thread_stat(task)
            if stat is None:
                continue
            vol = int(status.split("\nvoluntary_ctxt_switches:")[1].split()[0])
            inv = int(status.split("nonvoluntary_ctxt_switches:")[1].split()[0])
            got[(p, int(t))] = (*stat, vol, inv)
    return got


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--wait", type=float, default=0.0, help="s to wait before the window")
    p.add_argument("--window", type=float, default=10.0, help="s to sample over")
    a = p.parse_args(argv)
    time.sleep(a.wait)
    roles = _services()
    if not roles:
        print("threads.py: no crowdtrack tracker, merger or ingest process is running; "
              "start the pipeline first (or give --wait)", file=sys.stderr)
        return 1
    before, t0 = _sample(roles), time.monotonic()
    time.sleep(a.window)
    after, dt = _sample(roles), time.monotonic() - t0
    hz = os.sysconf("SC_CLK_TCK")
    rows: dict[tuple[str, str], list] = defaultdict(lambda: [0.0, 0, 0, 0])
    for key, (name, cpu, vol, inv) in after.items():
        if key not in before:
            continue
        row = rows[(roles[key[0]], "MAIN" if key[0] == key[1] else name)]
        row[0] += (cpu - before[key][1]) / hz
        row[1] += vol - before[key][2]
        row[2] += inv - before[key][3]
        row[3] += 1
    counts = defaultdict(int)
    for role in roles.values():
        counts[role] += 1
    print(f"{dt:.1f} s; processes: " + ", ".join(f"{n} {r}" for r, n in sorted(counts.items())))
    print(f"{'role':<8} {'thread':<20} {'threads':>7} {'CPU s':>7} {'voluntary':>9} "
          f"{'involuntary':>11}")
    for (role, name), (cpu, vol, inv, n) in sorted(rows.items(), key=lambda kv: -kv[1][0]):
        print(f"{role:<8} {name:<20} {n:7d} {cpu:7.2f} {vol:9d} {inv:11d}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
