"""A bounded load test of ``bagreg serve`` on loopback.

    .venv/bin/python benchmarks/bm_service.py [--clients 8] [--seconds 60] [--workers 1,2]

For each worker count, starts a server process, then ``--clients`` threads post the same
one-sack 640x480 scene (PLY, about 300k points) to ``/v1/locate`` for ``--seconds``. Reports
throughput, p50/p95/p99 latency, errors (target: zero) and the server's resident memory
before and after (no growth expected).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from datetime import UTC, datetime
from pathlib import Path


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def load(body: bytes, workers: int, clients: int, seconds: float) -> dict:
    """Starts a server with ``workers`` threads and drives it with ``clients`` clients."""
    import httpx

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cfg = Path(tempfile.mkdtemp()) / "service.yaml"
    cfg.write_text(f"workers: {workers}\ntimeout_s: 120\n")
    proc = subprocess.Popen(
        [sys.executable, "-m", "bagreg.cli", "serve", "--port", str(port), "--config", str(cfg)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        for _ in range(240):
            try:
                if httpx.get(f"{base}/readyz", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            time.sleep(0.5)
        url = f"{base}/v1/locate"
        params = {"template": "cement_25kg"}
        httpx.post(url, params=params, content=body, timeout=120)  # warm-up
        before = rss_mb(proc.pid)
        latencies: list[float] = []
        errors: list[str] = []
        lock = threading.Lock()
        stop = time.time() + seconds

        def client() -> None:
            with httpx.Client(timeout=300) as c:
                while time.time() < stop:
                    t = time.perf_counter()
                    try:
                        r = c.post(url, params=params, content=body)
                        err = None if r.status_code == 200 else f"{r.status_code}: {r.text[:100]}"
                    except httpx.HTTPError as e:
                        err = repr(e)
                    with lock:
                        if err:
                            errors.append(err)
                        else:
                            latencies.append((time.perf_counter() - t) * 1000)

        t0 = time.time()
        threads = [threading.Thread(target=client) for _ in range(clients)]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        wall = time.time() - t0
        after = rss_mb(proc.pid)
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    q = statistics.quantiles(latencies, n=100) if len(latencies) > 1 else [float("nan")] * 99
    return {
        "workers": workers,
        "clients": clients,
        "seconds": round(wall, 1),
        "requests": len(latencies),
        "errors": len(errors),
        "error_samples": errors[:3],
        "throughput_per_s": len(latencies) / wall,
        "p50_ms": q[49],
        "p95_ms": q[94],
        "p99_ms": q[98],
        "rss_before_mb": before,
        "rss_after_mb": after,
    }


def main() -> None:
    from bagreg.data.scenes import SceneConfig, render_scene, write_scene

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clients", type=int, default=8)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--workers", default="1,2", help="server worker threads to compare")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    scene = render_scene(
        1, SceneConfig(bags=(1, 1), second_layer_probability=0.0, templates=("cement_25kg",))
    )
    write_scene(scene, tmp, "s")
    body = (tmp / "s.ply").read_bytes()
    rows = []
    for w in (int(x) for x in args.workers.split(",")):
        rows.append(load(body, w, args.clients, args.seconds))
        print(json.dumps(rows[-1]), flush=True)
    res = {
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "cpus": os.cpu_count(),
        "scene": "one 25 kg sack, 640x480 frame, PLY body",
        "body_bytes": len(body),
        "rows": rows,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bm_service.json").write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
