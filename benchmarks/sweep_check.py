"""The sweep's measurements: wall time serial and on a LocalCluster of 1 and 2 workers, a run
killed half way and resumed, and every table compared with the serial one, bit for bit per cell.

    PYTHONPATH=src:benchmarks python benchmarks/sweep_check.py [--spec examples/sweeps/paper-512.toml]

Prints a table (docs/tuning-sweeps.md records it). Runs ``sshc sweep`` as subprocesses; the kill
is a SIGKILL of the run's process group (the command and its Dask workers) once half the cells
are written.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def _sweep(spec: Path, out: Path, *extra: str) -> float:
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "sshc", "sweep", str(spec), "--out", str(out), "--quiet", *extra],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    return time.perf_counter() - start


def _cells(out: Path) -> dict[str, Path]:
    return {p.stem: p for p in (out / "cells").glob("*.parquet")}


def _values(path: Path) -> tuple[list[str], list[int], np.ndarray]:
    import pyarrow.parquet as pq

    t = pq.read_table(path, columns=["metric", "seed", "value"]).to_pydict()
    return t["metric"], t["seed"], np.asarray(t["value"], dtype=np.float64).view(np.int64)


def _same(a: Path, b: Path) -> int:
    """Cells whose rows (metric, seed, value bits) differ between two sweeps (both complete)."""
    ca, cb = _cells(a), _cells(b)
    if set(ca) != set(cb):
        raise SystemExit(f"{a} and {b} hold different cells")
    bad = 0
    for key in ca:
        ma, sa, va = _values(ca[key])
        mb, sb, vb = _values(cb[key])
        bad += not (ma == mb and sa == sb and np.array_equal(va, vb))
    return bad


def _spin(queue: Any) -> None:
    start_cpu, start = time.process_time(), time.time()
    while time.time() - start < 8.0:
        pass
    queue.put(time.process_time() - start_cpu)


def cpu_share() -> str:
    """CPU seconds that 1 and 2 processes of this command get in 8 s of wall time (does a second
    worker get a core of its own here?)."""
    import multiprocessing as mp

    out = []
    for n in (1, 2):
        queue: Any = mp.Queue()
        procs = [mp.Process(target=_spin, args=(queue,)) for _ in range(n)]
        for p in procs:
            p.start()
        for p in procs:
            p.join()
        cpu = [queue.get() for _ in procs]
        out.append(f"{n} process(es): {' + '.join(f'{c:.2f}' for c in cpu)} CPU s in 8 s")
    return "; ".join(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--spec", type=Path, default=Path("examples/sweeps/paper-512.toml"))
    parser.add_argument("--work", type=Path, default=None, help="folder for the runs (a temporary one)")
    args = parser.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="sshc-sweep-check-"))
    runs = {name: work / name for name in ("serial", "workers1", "workers2", "killed")}
    for path in runs.values():
        shutil.rmtree(path, ignore_errors=True)
    times = {
        "serial": _sweep(args.spec, runs["serial"], "--serial"),
        "workers1": _sweep(args.spec, runs["workers1"], "--workers", "1"),
        "workers2": _sweep(args.spec, runs["workers2"], "--workers", "2"),
    }
    total = len(_cells(runs["serial"]))
    # Killed half way: SIGKILL the command and its workers once half the cells are on disk.
    cmd = [
        sys.executable,
        "-m",
        "sshc",
        "sweep",
        str(args.spec),
        "--out",
        str(runs["killed"]),
        "--quiet",
        "--workers",
        "2",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, start_new_session=True)
    while len(_cells(runs["killed"])) < total // 2 and proc.poll() is None:
        time.sleep(0.05)
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    time.sleep(1.0)
    before = {k: (p.stat().st_mtime_ns, p.stat().st_ino) for k, p in _cells(runs["killed"]).items()}
    partial = list((runs["killed"] / "cells").glob(".*.tmp"))
    start = time.perf_counter()
    out = subprocess.run(cmd, check=True, capture_output=True, text=True)
    times["resume"] = time.perf_counter() - start
    after = _cells(runs["killed"])
    rewritten = sum(
        (p.stat().st_mtime_ns, p.stat().st_ino) != before[k] for k, p in after.items() if k in before
    )
    print(f"cells: {total}; spec {args.spec}; work folder {work}")
    print(
        f"killed after {len(before)} cells ({len(partial)} partial files left, removed by the rerun); "
        f"the rerun wrote {len(after) - len(before)}, rewrote {rewritten} of the finished ones"
    )
    print(out.stdout.strip().splitlines()[0])
    print("| run | wall time, s | cells differing from the serial run (bit for bit) |")
    print("| --- | --- | --- |")
    print(f"| serial (no Dask) | {times['serial']:.1f} | - |")
    for name, label in (("workers1", "LocalCluster, 1 worker"), ("workers2", "LocalCluster, 2 workers")):
        print(f"| {label} | {times[name]:.1f} | {_same(runs['serial'], runs[name])} of {total} |")
    print(
        f"| killed half way, rerun (2 workers) | {times['resume']:.1f} (the rerun) | "
        f"{_same(runs['serial'], runs['killed'])} of {total} |"
    )
    print(f"CPU share on this machine now: {cpu_share()}")


if __name__ == "__main__":
    main()
