"""The soak figures of a long `follow-sim run --soak`: memory of every process after warm-up and at the end,
and the unhandled exceptions in their logs.

RSS is read from /proc/<pid>/status (VmRSS, kB), Linux only, as the SIL itself is. An unhandled exception is a
"Traceback (most recent call last)" in a process's log: the processes log handled trouble as key=value lines,
so a traceback means something escaped a handler (or a thread died of it).
"""

from __future__ import annotations

from pathlib import Path

TRACEBACK = "Traceback (most recent call last)"


def rss_kb(pid: int) -> int | None:
    """Resident set size of a live process, kB; None when it is gone."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return None


def tracebacks(run_dir: Path) -> dict[str, int]:
    """Per log file in the run folder: how many tracebacks it holds."""
    return {p.name: p.read_text(errors="replace").count(TRACEBACK) for p in sorted(run_dir.glob("*.log"))}


def memory_growth(warm: dict[str, int | None], end: dict[str, int | None]) -> dict[str, dict]:
    """Per process: RSS after warm-up and at the end (MB) and the growth in percent of the warm value."""
    out = {}
    for name, before in warm.items():
        after = end.get(name)
        growth = None if before is None or after is None else round(100.0 * (after - before) / before, 2)
        out[name] = {
            "warm_mb": None if before is None else round(before / 1024, 1),
            "end_mb": None if after is None else round(after / 1024, 1),
            "growth_pct": growth,
        }
    return out
