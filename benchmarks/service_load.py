"""Load on the HTTP service: requests/s and latency at 1, 4 and 16 clients; memory over 1,000 requests.

    .venv/bin/python benchmarks/service_load.py [--steps N] [--workers 2] [--memory-requests 1000]
        [--out benchmarks/results/service_load]

Starts ``emodiffusion serve`` as its own process on a free loopback port (queue 32, so no 503 at
16 clients), then: for 1, 4 and 16 concurrent clients, each posting a 10 s clip of LJ Speech
(format npy) in a loop, ``--per-client`` requests each, it reports requests/s and latency
p50/p95/p99. Then ``--memory-requests`` short requests (0.5 s clips, 1 step, 4 clients) and the
server's resident memory after the first 10 and after all of them. Writes JSON and Markdown.
"""

from __future__ import annotations

import argparse
import asyncio
import io
import os
import platform
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import soundfile as sf

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from emodiffusion import fileio  # noqa: E402
from emodiffusion.audio.loading import SAMPLE_RATE, load_audio  # noqa: E402

LJ = ROOT.parent / "shared" / "data" / "real" / "speech" / "ljspeech"


def wav(seconds: float) -> bytes:
    clips = sorted(LJ.glob("*.wav"))
    if not clips:
        sys.exit(f"{LJ}: no LJ Speech clips (the shared data is absent)")
    x = np.concatenate([load_audio(p, SAMPLE_RATE) for p in clips[:8]])[: int(seconds * SAMPLE_RATE)]
    buf = io.BytesIO()
    sf.write(buf, x, SAMPLE_RATE, format="WAV", subtype="PCM_16")
    return buf.getvalue()


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS")


async def clients(url: str, n: int, per_client: int, audio: bytes, steps: int | None, *,
                  total: int | None = None) -> tuple[list[float], list[int], float]:
    """``n`` clients posting in a loop, ``per_client`` requests each (or ``total`` spread over them)."""
    lat, codes = [], []
    counts = [per_client] * n if total is None else [total // n + (i < total % n) for i in range(n)]
    async with httpx.AsyncClient(base_url=url, timeout=600) as c:
        async def one(count):
            for _ in range(count):
                t = time.perf_counter()
                r = await c.post("/v1/animate", files={"audio": ("clip.wav", audio, "audio/wav")},
                                 data={"format": "npy", **({} if steps is None else {"steps": str(steps)})})
                lat.append(time.perf_counter() - t)
                codes.append(r.status_code)
        t0 = time.perf_counter()
        await asyncio.gather(*[one(k) for k in counts])
        return lat, codes, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=None, help="sampling steps per request (default: the checkpoint's)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--per-client", type=int, default=2)
    ap.add_argument("--clients", default="1,4,16")
    ap.add_argument("--memory-requests", type=int, default=1000)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/service_load"))
    a = ap.parse_args()
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    server = subprocess.Popen([sys.executable, "-c", "from emodiffusion.cli import main; main()", "serve", "--port",
                               str(port), "--workers", str(a.workers), "--queue", "32", "--timeout", "600"],
                              env=env, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    try:
        for _ in range(600):
            try:
                if httpx.get(url + "/healthz", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                time.sleep(0.2)
        else:
            sys.exit("the server did not start")
        clip = wav(10.0)
        rows = []
        for n in [int(x) for x in a.clients.split(",")]:
            lat, codes, wall = asyncio.run(clients(url, n, a.per_client, clip, a.steps))
            ms = np.array(lat) * 1000
            rows.append({"clients": n, "requests": len(lat), "ok": codes.count(200), "rps": len(lat) / wall,
                         "p50_ms": float(np.percentile(ms, 50)), "p95_ms": float(np.percentile(ms, 95)),
                         "p99_ms": float(np.percentile(ms, 99)), "loadavg": os.getloadavg()[0]})
            print(rows[-1], flush=True)
        short = wav(0.5)
        asyncio.run(clients(url, 1, 10, short, 1))
        after10 = rss_mb(server.pid)
        lat, codes, wall = asyncio.run(clients(url, 4, 0, short, 1, total=a.memory_requests - 10))
        after_all = rss_mb(server.pid)
        memory = {"after_10_mb": after10, "after_all_mb": after_all, "requests": 10 + len(lat),
                  "ok": 10 + codes.count(200), "growth_pct": (after_all / after10 - 1) * 100}
        print(memory, flush=True)
    finally:
        server.terminate()
        server.wait(30)
    lines = [f"`emodiffusion serve` ({a.workers} workers, one torch thread each, queue 32) on 127.0.0.1, clients in "
             f"another process on the same {os.cpu_count()}-CPU machine ({platform.machine()}) shared with other jobs. "
             "10 s clips of LJ Speech, npy output, " + ("the checkpoint's sampler and steps" if a.steps is None else
                                                         f"{a.steps} steps of the checkpoint's sampler")
             + f", {a.per_client} requests per client; load average at the end of each row.", "",
             "| clients | requests (200) | requests/s | p50 (ms) | p95 (ms) | p99 (ms) | load avg |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['clients']} | {r['requests']} ({r['ok']}) | {r['rps']:.2f} | {r['p50_ms']:.0f} | "
                     f"{r['p95_ms']:.0f} | {r['p99_ms']:.0f} | {r['loadavg']:.1f} |")
    lines += ["", f"Memory (server RSS) with {memory['requests']} short requests (0.5 s clips, 1 step, 4 clients; "
              f"{memory['ok']} answered 200): {memory['after_10_mb']:.0f} MB after 10, {memory['after_all_mb']:.0f} MB "
              f"after all, {memory['growth_pct']:+.1f} %."]
    md = "\n".join(lines) + "\n"
    a.out.parent.mkdir(parents=True, exist_ok=True)
    fileio.write_json(a.out.with_suffix(".json"), {"rows": rows, "memory": memory, "command": " ".join(sys.argv)},
                      overwrite=True)
    fileio.write_text(a.out.with_suffix(".md"), md, overwrite=True)
    print(md)


if __name__ == "__main__":
    main()
