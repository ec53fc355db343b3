"""WebSocket /v1/stream of the HTTP service: PCM chunks in, frames out as they are final.

    connect  ws://HOST:PORT/v1/stream?seed=0&steps=6&rate=16000&encoding=s16le&lookahead_ms=200
             (&emotion=happy&intensity=0.8)
    server   {"type": "start", "fps": 25, "names": [51 names], "lookahead_ms": 200}
    client   binary messages: mono PCM (s16le or f32le) at ``rate``, any size
    server   {"type": "frames", "start": k, "values": [[51 floats], ...]} when frames become final
    client   text "end" (or {"type": "end"}): the audio is complete
    server   {"type": "end", "frames": N, "clamped": n}, then closes (1000)

Errors arrive as {"type": "error", "status": 422 | 413 | 503, "detail": "..."} before the close.
The frames are emodiffusion.stream's for the same audio and seed, whatever the chunking.
"""

from __future__ import annotations

import json

import numpy as np
from fastapi import WebSocket, WebSocketDisconnect   # the live extra; FastAPI reads the annotation

from emodiffusion.audio.loading import SAMPLE_RATE
from emodiffusion.blendshapes import MODEL_51

ENCODINGS = {"s16le": ("<i2", 32768.0), "f32le": ("<f4", 1.0)}
MAX_MESSAGE_BYTES = 1 << 20


def add_stream_route(app, pipeline, admission, run, cfg, *, busy_detail) -> None:
    from emodiffusion.senders.playout import PcmResampler
    from emodiffusion.stream import DEFAULT_STREAM_STEPS, StreamGenerator

    @app.websocket("/v1/stream")
    async def stream(ws: WebSocket, seed: int = 0, steps: int = DEFAULT_STREAM_STEPS, rate: int = SAMPLE_RATE,
                     encoding: str = "s16le", lookahead_ms: float = 200.0, emotion: str | None = None,
                     intensity: float | None = None):
        await ws.accept()

        async def fail(status: int, detail: str, code: int = 1008):
            await ws.send_json({"type": "error", "status": status, "detail": detail})
            await ws.close(code)

        if not admission.try_acquire():
            return await fail(503, busy_detail(), 1013)
        try:
            if encoding not in ENCODINGS:
                return await fail(422, f"encoding {encoding!r} is not one of {', '.join(ENCODINGS)}")
            if not 1 <= steps <= cfg.max_steps:
                return await fail(422, f"steps must be in 1..{cfg.max_steps}, got {steps}")
            if not 8000 <= rate <= 192000:
                return await fail(422, f"rate must be in 8000..192000 Hz, got {rate}")
            try:
                gen = StreamGenerator(pipeline, seed=seed, steps=steps, emotion=emotion, intensity=intensity,
                                      lookahead_ms=lookahead_ms)
            except ValueError as exc:
                return await fail(422, str(exc))
            dtype, scale = ENCODINGS[encoding]
            width = np.dtype(dtype).itemsize
            resampler, odd, sent = PcmResampler(rate), b"", 0
            await ws.send_json({"type": "start", "fps": 25.0, "names": list(MODEL_51),
                                "lookahead_ms": gen.lookahead_samples * 1000 / SAMPLE_RATE})

            async def send(values):
                nonlocal sent
                if len(values):
                    await ws.send_text(json.dumps({"type": "frames", "start": sent, "values": values.tolist()}))
                    sent += len(values)

            while True:
                msg = await ws.receive()
                if msg["type"] == "websocket.disconnect":
                    return
                if msg.get("bytes") is not None:
                    data = odd + msg["bytes"]
                    if len(msg["bytes"]) > MAX_MESSAGE_BYTES:
                        return await fail(413, f"a message is over {MAX_MESSAGE_BYTES} bytes", 1009)
                    n = len(data) // width * width
                    data, odd = data[:n], data[n:]
                    x = np.frombuffer(data, dtype=dtype).astype(np.float32) / scale
                    if not np.isfinite(x).all():
                        return await fail(422, "the PCM holds NaN or infinite samples")
                    if gen.heard + len(x) * SAMPLE_RATE / rate > cfg.max_stream_s * SAMPLE_RATE:
                        return await fail(413, f"the stream is over this service's limit of {cfg.max_stream_s:g} s", 1009)
                    await send(await run(lambda x=x: gen.push(resampler.push(x)), admitted=True))
                elif (msg.get("text") or "").strip() in ("end", '{"type": "end"}', '{"type":"end"}'):
                    if odd:
                        return await fail(422, f"the PCM ended in part of a sample ({encoding}: {width} bytes a sample)")
                    if gen.heard == 0:
                        return await fail(422, "no audio arrived before end")
                    await send(await run(gen.flush, admitted=True))
                    await ws.send_json({"type": "end", "frames": sent, "clamped": gen.clamped})
                    return await ws.close(1000)
                else:
                    return await fail(422, 'expected binary PCM messages and then the text "end"', 1003)
        except WebSocketDisconnect:
            return
        finally:
            admission.release()
