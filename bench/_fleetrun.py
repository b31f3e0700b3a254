"""Shared by the scale, latency and speedup benchmarks: fly `fleetctl mission` as a user would,
sample the CPU and memory of every process it starts (from /proc), and read the run folder.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
CLK_TCK = os.sysconf("SC_CLK_TCK")
PAGE = os.sysconf("SC_PAGE_SIZE")
PSS_EVERY = 5  # PSS / USS every this many samples
sys.path.insert(0, str(REPO))

from comms.degradation import LatencyHistogram  # noqa: E402


def _children(pid: int) -> list[int]:
    """Every descendant of ``pid`` (the supervisor's children run in their own sessions, but
    they stay its children)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        try:
            for tid in os.listdir(f"/proc/{p}/task"):
                kids = Path(f"/proc/{p}/task/{tid}/children").read_text().split()
                out += [int(k) for k in kids]
                todo += [int(k) for k in kids]
        except OSError:
            continue
    return out


def _pss_uss(pid: int) -> tuple[int, int] | None:
    """(PSS, USS) [bytes] of one process (psutil, from /proc/<pid>/smaps_rollup), None if it is
    gone or unreadable. RSS counts the pages shared between the boats' processes (the
    interpreter, numpy, zenoh's library) once in every process; PSS shares them out, USS is
    what the process alone holds (what ending it would free)."""
    import psutil

    try:
        m = psutil.Process(pid).memory_full_info()
        return int(m.pss), int(m.uss)
    except (psutil.Error, AttributeError, OSError):
        return None


def _cpu_rss(pid: int) -> tuple[float, int] | None:
    """(utime + stime [s], RSS [bytes]) of one process, None if it is gone."""
    try:
        f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(f[11]) + int(f[12])) / CLK_TCK, int(f[21]) * PAGE
    except (OSError, IndexError, ValueError):
        return None


@dataclass
class ProcSampler:
    """Samples the supervisor and its descendants every ``every_s`` (wall)."""

    root: int
    cpu_s: dict[int, float] = field(default_factory=dict)  # last seen CPU time per pid
    rss_peak_b: int = 0  # peak of the summed RSS of the children (the boats' processes)
    root_cpu_s: float = 0.0
    root_rss_peak_b: int = 0
    pss_peak_b: int = 0  # peaks of the summed PSS and USS of the children (every PSS_EVERY-th sample:
    uss_peak_b: int = 0  # reading smaps costs a few ms a process)
    samples: int = 0

    def sample(self) -> None:
        total_rss = total_pss = total_uss = 0
        smaps = self.samples % PSS_EVERY == 0
        self.samples += 1
        for pid in _children(self.root):
            got = _cpu_rss(pid)
            if got is not None:
                self.cpu_s[pid] = got[0]
                total_rss += got[1]
            mem = _pss_uss(pid) if smaps else None
            if mem is not None:
                total_pss += mem[0]
                total_uss += mem[1]
        self.rss_peak_b = max(self.rss_peak_b, total_rss)
        self.pss_peak_b, self.uss_peak_b = max(self.pss_peak_b, total_pss), max(self.uss_peak_b, total_uss)
        got = _cpu_rss(self.root)
        if got is not None:
            self.root_cpu_s, self.root_rss_peak_b = got[0], max(self.root_rss_peak_b, got[1])

    @property
    def children_cpu_s(self) -> float:
        return sum(self.cpu_s.values())


def loadavg() -> float:
    return float(Path("/proc/loadavg").read_text().split()[0])


def fly(mission: Path, out: Path, *args: str, timeout_s: float = 900) -> tuple[dict, ProcSampler, float]:
    """`fleetctl mission MISSION --out OUT ARGS...`; returns (summary, sampler, wall s)."""
    t0 = time.perf_counter()
    p = subprocess.Popen([sys.executable, "-m", "fleetctl", "mission", str(mission), "--out", str(out), *args],
                         cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    sampler = ProcSampler(p.pid)
    end = time.time() + timeout_s
    while p.poll() is None and time.time() < end:
        sampler.sample()
        time.sleep(1.0)
    if p.poll() is None:
        p.kill()
    tail = p.communicate()[0][-1500:]
    wall = time.perf_counter() - t0
    f = out / "summary.json"
    if not f.exists():
        raise RuntimeError(f"no summary from {mission}: {tail}")
    return json.loads(f.read_text()), sampler, wall


def histogram(out: Path, key: str, n: int) -> LatencyHistogram:
    """The agents' ``key`` latency histograms, merged over boats 1..n."""
    h = LatencyHistogram()
    for i in range(1, n + 1):
        f = out / f"agent_{i}.stats.json"
        if f.exists():
            h.merge(LatencyHistogram.from_dict(json.loads(f.read_text()).get(key, {})))
    return h


def share_above(h: LatencyHistogram, limit_ms: float) -> float:
    """Share of a histogram's samples above ``limit_ms`` (bin resolution ±1.2 %)."""
    k = LatencyHistogram.OFFSET + 1 + math.floor(math.log10(limit_ms) * LatencyHistogram.BINS_PER_DECADE)
    total = h.total
    return float(h.counts[k + 1 :].sum()) / total if total else float("nan")
