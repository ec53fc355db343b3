"""Frame-time drift of the Live Link sender over a long take (issue 15: less than one frame).

    .venv/bin/python benchmarks/stream_pacing.py [--seconds 60] [--fps 60] [--naive]
        [--out benchmarks/results/stream_pacing]

Replays a random animation through emodiffusion.senders.playout.replay to a UDP socket on
127.0.0.1 and records when each packet arrives (monotonic clock). Drift of frame k is
(arrival_k - arrival_0) - k / fps; reported: its maximum and its value over the last second.
``--naive`` also runs a sender that sleeps 1 / fps after each frame (what the pacer avoids), for
comparison. Writes JSON and Markdown.
"""

from __future__ import annotations

import argparse
import os
import platform
import socket
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from emodiffusion import fileio  # noqa: E402
from emodiffusion.animation import Animation  # noqa: E402
from emodiffusion.senders.livelink import LiveLinkSender  # noqa: E402
from emodiffusion.senders.playout import replay  # noqa: E402


def receive(frames: int, run) -> np.ndarray:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(2.0)
    times = []
    def rx():
        while len(times) < frames:
            try:
                sock.recv(2048)
            except socket.timeout:
                return
            times.append(time.monotonic())
    t = threading.Thread(target=rx)
    t.start()
    run(sock.getsockname()[1])
    t.join()
    sock.close()
    return np.array(times)


def drift_stats(times: np.ndarray, fps: float, frames: int) -> dict:
    k = np.arange(len(times))
    drift = (times - times[0]) - k / fps
    last = drift[k >= len(times) - int(fps)]
    return {"received": int(len(times)), "sent": frames, "max_abs_drift_ms": float(np.abs(drift).max() * 1000),
            "last_second_drift_ms": float(last.mean() * 1000), "p95_abs_jitter_ms":
            float(np.percentile(np.abs(drift - np.median(drift)), 95) * 1000), "frame_ms": 1000 / fps}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--fps", type=float, default=60.0)
    ap.add_argument("--naive", action="store_true")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/stream_pacing"))
    a = ap.parse_args()
    frames = int(a.seconds * a.fps)
    anim = Animation(np.random.default_rng(0).uniform(0, 1, (frames, 51)).astype(np.float32), a.fps)
    rows = {}
    def paced(port):
        s = LiveLinkSender("127.0.0.1", port, fps=a.fps)
        replay(anim, [s])
        s.close()
    rows["pacer (t0 + k/fps)"] = drift_stats(receive(frames, paced), a.fps, frames)
    if a.naive:
        def naive(port):
            s = LiveLinkSender("127.0.0.1", port, fps=a.fps)
            for k in range(frames):
                s.send(k, anim.values[k])
                time.sleep(1 / a.fps)
            s.close()
        rows["naive sleep(1/fps)"] = drift_stats(receive(frames, naive), a.fps, frames)
    load = os.getloadavg()
    result = {"seconds": a.seconds, "fps": a.fps, "rows": rows, "machine": platform.processor() or platform.machine(),
              "cpus": os.cpu_count(), "loadavg_after": load, "command": " ".join(sys.argv)}
    lines = [f"Live Link sender, {a.seconds:g} s at {a.fps:g} fps to 127.0.0.1 ({os.cpu_count()} CPUs, load average "
             f"{load[0]:.2f} after the run); one frame = {1000 / a.fps:.1f} ms.", "",
             "| sender | packets received | max abs drift (ms) | drift over the last second (ms) | p95 jitter (ms) |",
             "|---|---|---|---|---|"]
    for name, r in rows.items():
        lines.append(f"| {name} | {r['received']}/{r['sent']} | {r['max_abs_drift_ms']:.2f} | "
                     f"{r['last_second_drift_ms']:.2f} | {r['p95_abs_jitter_ms']:.2f} |")
    md = "\n".join(lines) + "\n"
    a.out.parent.mkdir(parents=True, exist_ok=True)
    fileio.write_json(a.out.with_suffix(".json"), result, overwrite=True)
    fileio.write_text(a.out.with_suffix(".md"), md, overwrite=True)
    print(md)


if __name__ == "__main__":
    main()
