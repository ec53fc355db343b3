"""Frame k goes out at t0 + delay + k / fps on a monotonic clock: no drift over a long take.

Each wait is computed from t0, never by adding up sleeps, so an overslept frame does not push
the frames after it later. A frame that becomes ready after its time goes out at once and is
counted as late.
"""

from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass, field


@dataclass
class PacingReport:
    frames: int = 0
    late: int = 0                   # frames that were ready only after their time
    max_late_s: float = 0.0
    offsets_s: list = field(default_factory=list)   # send time minus schedule, per frame


class Pacer:
    def __init__(self, fps: float, *, delay_s: float = 0.0, clock=time.monotonic, sleep=time.sleep):
        if not fps > 0:
            raise ValueError(f"fps must be positive, got {fps}")
        self.fps, self.delay_s, self.clock, self.sleep = float(fps), float(delay_s), clock, sleep
        self.t0: float | None = None
        self.report = PacingReport()

    def start(self, t0: float | None = None) -> float:
        self.t0 = self.clock() if t0 is None else t0
        return self.t0

    def due(self, k: int) -> float:
        return self.t0 + self.delay_s + k / self.fps

    def wait(self, k: int) -> None:
        """Return at frame k's time (at once when it has passed)."""
        if self.t0 is None:
            self.start()
        target = self.due(k)
        now = self.clock()
        if target > now:
            self.sleep(target - now)
        offset = self.clock() - target
        self.report.frames += 1
        self.report.offsets_s.append(offset)
        if target < now:
            self.report.late += 1
            self.report.max_late_s = max(self.report.max_late_s, now - target)


class PacedSending:
    """A thread that sends queued frames on the pacer's schedule to every sender."""

    def __init__(self, senders, pacer: Pacer, *, max_queue: int = 100000):
        self.senders, self.pacer = list(senders), pacer
        self._q: queue.Queue = queue.Queue(max_queue)
        self._thread = threading.Thread(target=self._run, name="emodiffusion-pacer", daemon=True)
        self._error: BaseException | None = None
        self._next = 0

    def start(self, t0: float | None = None) -> "PacedSending":
        self.pacer.start(t0)
        self._thread.start()
        return self

    def put(self, values, rotations=None) -> None:
        """Queue frames [n, 51] (and rotations [n, 9]) in order."""
        if self._error is not None:
            raise RuntimeError(f"sending failed: {self._error}") from self._error
        for i in range(len(values)):
            self._q.put((self._next, values[i], None if rotations is None else rotations[i]))
            self._next += 1

    def finish(self) -> PacingReport:
        self._q.put(None)
        self._thread.join()
        if self._error is not None:
            raise RuntimeError(f"sending failed: {self._error}") from self._error
        return self.pacer.report

    def _run(self) -> None:
        try:
            while (item := self._q.get()) is not None:
                k, row, rot = item
                self.pacer.wait(k)
                for s in self.senders:
                    s.send(k, row, rot)
        except BaseException as exc:   # handed to the producer thread by put()/finish()
            self._error = exc
