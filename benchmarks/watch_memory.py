"""Claim: how much memory the processes of a long job hold at their peak (e.g. a training build's caching
processes). Run it beside the job; it samples every matching process's anonymous memory (what the page cache
cannot take back) and the machine's available memory, and on Ctrl-C, or when no process has matched for
--idle seconds after one did, prints each process's peak and the lowest available memory seen.
  .venv/bin/python benchmarks/watch_memory.py --match "vlalens train-embedded" [--every 20] [--idle 600]
Linux only (/proc).
"""

import argparse
import os
import time
from pathlib import Path


def kb(path: Path, field: str) -> int:
    for line in path.read_text().splitlines():
        if line.startswith(field):
            return int(line.split()[1])
    raise RuntimeError(f"no {field} line in {path} (Linux only)")


def matching(pattern: str) -> dict[int, str]:
    out = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and int(d.name) != os.getpid():
            try:
                cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
            except OSError:
                continue
            if pattern in cmd and "watch_memory.py" not in cmd:  # not this watcher, nor a wrapper naming it
                out[int(d.name)] = cmd
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--match", required=True, help="a substring of the command lines to watch")
    ap.add_argument("--every", type=float, default=20.0, help="seconds between samples")
    ap.add_argument("--idle", type=float, default=600.0, help="stop this long after the last match went away")
    a = ap.parse_args()
    peak, cmds, low, last_seen = {}, {}, None, None
    try:
        while True:
            for pid, cmd in matching(a.match).items():
                try:
                    anon = kb(Path(f"/proc/{pid}/smaps_rollup"), "Anonymous:")
                except (OSError, RuntimeError):
                    continue
                peak[pid], cmds[pid], last_seen = max(peak.get(pid, 0), anon), cmd, time.time()
            avail = kb(Path("/proc/meminfo"), "MemAvailable:")
            low = avail if low is None else min(low, avail)
            if last_seen is not None and time.time() - last_seen > a.idle:
                break
            time.sleep(a.every)
    except KeyboardInterrupt:
        pass
    for pid in sorted(peak):
        print(f"pid {pid}: peak anonymous memory {peak[pid] / 2**20:.2f} GB  ({cmds[pid][:160]})")
    print(f"lowest available memory: {(low or 0) / 2**20:.2f} GB (sampled every {a.every:g} s)")


if __name__ == "__main__":
    main()
