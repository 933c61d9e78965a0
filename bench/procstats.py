"""Processes and the machine: CPU time and memory from /proc, a background sampler, child output.

``cpu_s`` / ``rss_mb`` read ``/proc/PID/stat`` and ``/proc/PID/status`` of a process and its
descendants; :class:`Sampler` polls them (and the machine's busy time) on a thread so a row can
report the CPU % of a client and the load of everything else over its measuring window.
"""

from __future__ import annotations

import json
import math
import os
import platform
import signal
import subprocess
import sys
import threading
import time

__all__ = ["Sampler", "cpu_s", "json_objects", "log", "machine", "rss_mb", "stop_process",
           "system_busy_s", "wait_quiet"]

CLK_TCK = os.sysconf("SC_CLK_TCK")


def _tree(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        try:
            for tid in os.listdir(f"/proc/{p}/task"):
                with open(f"/proc/{p}/task/{tid}/children") as f:
                    todo.extend(int(c) for c in f.read().split())
        except OSError:
            pass
    return out


def cpu_s(pid: int, tree: bool = True) -> float:
    """utime + stime [s] of a process (and its descendants)."""
    total = 0
    for p in (_tree(pid) if tree else [pid]):
        try:
            with open(f"/proc/{p}/stat") as f:
                fields_ = f.read().rsplit(")", 1)[1].split()
            total += int(fields_[11]) + int(fields_[12])
        except (OSError, IndexError, ValueError):
            pass
    return total / CLK_TCK


def rss_mb(pid: int, tree: bool = True) -> float:
    total = 0
    for p in (_tree(pid) if tree else [pid]):
        try:
            with open(f"/proc/{p}/status") as f:
                for line in f:
                    if line.startswith("VmRSS:"):
                        total += int(line.split()[1])
        except OSError:
            pass
    return total / 1024.0


def system_busy_s() -> float:
    """Busy CPU time of the whole machine [s] (all cores; /proc/stat, idle and iowait excluded)."""
    with open("/proc/stat") as f:
        v = [int(x) for x in f.readline().split()[1:]]
    return (sum(v[:8]) - v[3] - v[4]) / CLK_TCK


def wait_quiet(max_wait_s: float, threshold_pct: float = 25.0) -> float:
    """Wait (up to ``max_wait_s``) until the rest of the machine uses < threshold % of one core
    over 1 s; returns the last measured background load [%]. A shared machine's other jobs only
    ever add latency, so the closed-loop runs start in a quiet second when there is one."""
    t_end = time.monotonic() + max_wait_s
    me = os.getpid()
    while True:
        b0, c0, t0 = system_busy_s(), cpu_s(me), time.monotonic()
        time.sleep(1.0)
        load = 100.0 * ((system_busy_s() - b0) - (cpu_s(me) - c0)) / (time.monotonic() - t0)
        if load < threshold_pct or time.monotonic() >= t_end:
            return load
        log(f"  waiting for a quiet machine (other load {load:.0f} % of a core)")


class Sampler:
    """Polls (wall ns, cpu s of the tree, rss MB, machine busy s, cpu s of ``others``) every ``every_s``.

    ``others``: our own processes besides the measured one (the emulator, this harness), so that
    the CPU used by anything else on the machine during a run can be reported (background load).
    """

    def __init__(self, pid: int, every_s: float = 0.25, others: tuple[int, ...] = ()) -> None:
        self.pid, self.every_s, self.others = pid, every_s, others
        self.samples: list[tuple[int, float, float, float, float]] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            own = sum(cpu_s(p) for p in self.others)
            self.samples.append((time.time_ns(), cpu_s(self.pid), rss_mb(self.pid), system_busy_s(), own))
            self._stop.wait(self.every_s)

    def stop(self) -> None:
        self._stop.set()
        self._t.join(2.0)

    def _span(self, t0_ns: int, t1_ns: int):
        s = [x for x in self.samples if t0_ns <= x[0] <= t1_ns]
        if len(s) < 2 or s[-1][0] == s[0][0]:
            return None
        return s[0], s[-1], (s[-1][0] - s[0][0]) * 1e-9

    def cpu_pct(self, t0_ns: int, t1_ns: int) -> float:
        sp = self._span(t0_ns, t1_ns)
        return math.nan if sp is None else 100.0 * (sp[1][1] - sp[0][1]) / sp[2]

    def background_pct(self, t0_ns: int, t1_ns: int) -> float:
        """CPU % (of one core) used by processes other than the measured ones in the window."""
        sp = self._span(t0_ns, t1_ns)
        if sp is None:
            return math.nan
        a, b, dt = sp
        return max(0.0, 100.0 * ((b[3] - a[3]) - (b[1] - a[1]) - (b[4] - a[4])) / dt)


def machine() -> dict:
    """CPU, cores, memory, OS, Python, host name and load average of this machine."""
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    mem_gb = math.nan
    try:
        with open("/proc/meminfo") as f:
            mem_gb = int(f.readline().split()[1]) / 1024 / 1024
    except (OSError, ValueError, IndexError):
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "memory_gb": round(mem_gb, 1),
            "os": f"{platform.system()} {platform.release()}", "python": platform.python_version(),
            "hostname": platform.node(), "loadavg_at_start": [round(x, 2) for x in os.getloadavg()]}


def json_objects(text: str) -> list[dict]:
    """Every JSON object printed on ``text``: one per line, or one pretty-printed document."""
    try:
        obj = json.loads(text)
        return [obj] if isinstance(obj, dict) else []
    except ValueError:
        pass
    out: list[dict] = []
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        if lines[i].startswith("{"):
            for j in range(i, len(lines)):
                if lines[j].startswith("}") or (j == i and lines[i].rstrip().endswith("}")):
                    try:
                        out.append(json.loads("\n".join(lines[i:j + 1])))
                        i = j
                    except ValueError:
                        pass
                    break
        i += 1
    return out


def log(msg: str) -> None:
    sys.stderr.write(f"[bench {time.strftime('%H:%M:%S')}] {msg}\n")
    sys.stderr.flush()


def stop_process(p: subprocess.Popen, timeout_s: float = 5.0) -> None:
    """SIGINT, then SIGKILL after ``timeout_s`` [s]."""
    if p.poll() is not None:
        return
    try:
        p.send_signal(signal.SIGINT)
        p.wait(timeout_s)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait(5.0)
    except ProcessLookupError:
        pass
