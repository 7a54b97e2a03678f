"""The long-job queue: resumable commands in processes of at most a segment's length, one lane per core.

    scripts/queue/lowprio.sh python scripts/queue/run_queue.py scripts/queue/jobs.json

jobs.json: {"segment_s": 840, "lanes": [[job, ...], ...], "pinned": N}, a job being
{"label": "...", "cmd": ["netaif", "rl-grid", ...], "stop": "flag" | "timeout"}. Each lane runs
its jobs in order; the first `pinned` lanes (default: all) each on its own core (`taskset -c
LANE`: two single-core processes train more per second than two that share both cores), the
rest unpinned. A job runs as a sequence of processes: with "stop": "flag" (the default) each
is given `--stop-after-s segment_s`, and exit 75 means "stopped after an epoch, run me again";
with "timeout" (a command whose stages survive a kill, such as `netaif reproduce`) each is
killed after segment_s (exit 124 means "run me again"). 0 means done; anything else is a
failure (retried twice, then the lane moves on). A job marked done in runs/queue/done/ is
skipped, so the queue itself resumes. Touch runs/queue/STOP to end every lane after its
current process.

Every process appends one line to docs/cpu_ledger.tsv: label, start, end, wall s, CPU s (its
user + system time, all threads), exit status. That file is the CPU ledger's raw record.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import threading
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
LEDGER = os.path.join(ROOT, "docs", "cpu_ledger.tsv")
STATE = os.path.join(ROOT, "runs", "queue")
STOPPED = 75
_lock = threading.Lock()


def _ledger(label: str, start: float, end: float, cpu_s: float, code: int) -> None:
    with _lock:
        new = not os.path.exists(LEDGER)
        with open(LEDGER, "a") as f:
            if new:
                f.write("label\tstart\tend\twall_s\tcpu_s\texit\n")
            f.write(f"{label}\t{time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime(start))}\t"
                    f"{time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime(end))}\t{end - start:.0f}\t{cpu_s:.0f}\t{code}\n")


def _process(cmd, core, log_path: str):
    """Runs one process (pinned to `core` unless None); returns (exit status, its CPU seconds)."""
    pin = [] if core is None else ["taskset", "-c", str(core)]
    with open(log_path, "a") as log:
        proc = subprocess.Popen(pin + cmd, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
        _, status, usage = os.wait4(proc.pid, 0)   # this child's own rusage, whatever other lanes do
    code = os.waitstatus_to_exitcode(status)
    return code, usage.ru_utime + usage.ru_stime


def lane(core, jobs, segment_s: float) -> None:
    for job in jobs:
        label = job["label"]
        done_file = os.path.join(STATE, "done", label)
        if os.path.exists(done_file):
            continue
        failures = 0
        while not os.path.exists(os.path.join(STATE, "STOP")):
            start = time.time()
            by_timeout = job.get("stop", "flag") == "timeout"
            cmd = (["timeout", "--signal=TERM", "--kill-after=30", str(int(segment_s))] + job["cmd"] if by_timeout
                   else job["cmd"] + ["--stop-after-s", str(segment_s)])
            code, cpu_s = _process(cmd, core, os.path.join(STATE, "logs", f"{label}.log"))
            _ledger(label, start, time.time(), cpu_s, code)
            if code == 0:
                open(done_file, "w").close()
                break
            if code != (124 if by_timeout else STOPPED):
                failures += 1
                if failures > 2:
                    print(f"[queue] {label}: failed 3 times (exit {code}); see runs/queue/logs", flush=True)
                    break


def main(path: str, lanes=None) -> int:
    """Runs the lanes of the jobs file at `path` (only those indexed in `lanes`, if given: a lane
    restarted from newer code beside a queue still running the others)."""
    with open(path) as f:
        spec = json.load(f)
    os.makedirs(os.path.join(STATE, "done"), exist_ok=True)
    os.makedirs(os.path.join(STATE, "logs"), exist_ok=True)
    cores = sorted(os.sched_getaffinity(0))
    pinned = int(spec.get("pinned", len(spec["lanes"])))
    threads = [threading.Thread(target=lane, args=(cores[i % len(cores)] if i < pinned else None, jobs,
                                                   float(spec.get("segment_s", 840))))
               for i, jobs in enumerate(spec["lanes"]) if lanes is None or i in lanes]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return 0


if __name__ == "__main__":
    import argparse
    parser = argparse.ArgumentParser(description="the long-job queue (see the module's docstring)")
    parser.add_argument("jobs", help="the jobs file (scripts/queue/jobs.json)")
    parser.add_argument("--lanes", type=int, nargs="*", default=None, help="run only these lanes (indices)")
    args = parser.parse_args()
    sys.exit(main(args.jobs, args.lanes))
