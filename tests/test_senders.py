"""Live Link Face UDP and VMC/OSC senders, received on 127.0.0.1 and decoded byte by byte."""

from __future__ import annotations

import os
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from emodiffusion.blendshapes import APPLE_52, MODEL_51
from emodiffusion.cli import app
from emodiffusion.senders import parse_address
from emodiffusion.senders.pacing import Pacer

ROOT = Path(__file__).resolve().parents[1]
ROTATIONS = ["HeadYaw", "HeadPitch", "HeadRoll", "LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll",
             "RightEyeYaw", "RightEyePitch", "RightEyeRoll"]


class Receiver:
    """A UDP socket bound on 127.0.0.1 (a free port) collecting datagrams in a thread."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.packets: list[bytes] = []
        self.times: list[float] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self):
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65536)
            except socket.timeout:
                continue
            self.times.append(time.monotonic())
            self.packets.append(data)

    def wait(self, n: int, timeout: float = 30.0) -> list[bytes]:
        end = time.monotonic() + timeout
        while len(self.packets) < n and time.monotonic() < end:
            time.sleep(0.02)
        time.sleep(0.1)   # nothing more should arrive
        self._stop.set()
        self._t.join()
        self.sock.close()
        return self.packets


def decode_livelink(p: bytes) -> dict:
    """Formats.md's table, field by field."""
    assert p[0] == 6, "packet version"
    (l1,) = struct.unpack(">i", p[1:5])
    device = p[5:5 + l1].decode("utf-8")
    o = 5 + l1
    (l2,) = struct.unpack(">i", p[o:o + 4])
    subject = p[o + 4:o + 4 + l2].decode("utf-8")
    o += 4 + l2
    frame, sub, num, den = struct.unpack(">ifii", p[o:o + 16])
    count = p[o + 16]
    values = struct.unpack(">61f", p[o + 17:o + 17 + 244])
    assert len(p) == 270 + l1 + l2, "packet length"
    return dict(device=device, subject=subject, frame=frame, sub=sub, rate=(num, den), count=count, values=values)


def decode_osc_bundle(b: bytes) -> list[tuple[str, list]]:
    def string(buf, o):
        end = buf.index(b"\0", o)
        return buf[o:end].decode(), (end + 4) & ~3

    assert b[:8] == b"#bundle\0" and len(b[8:16]) == 8
    o, msgs = 16, []
    while o < len(b):
        (size,) = struct.unpack(">i", b[o:o + 4])
        m, o = b[o + 4:o + 4 + size], o + 4 + size
        addr, q = string(m, 0)
        tags, q = string(m, q)
        args = []
        for t in tags[1:]:
            if t == "s":
                s, q = string(m, q)
                args.append(s)
            elif t == "f":
                args.append(struct.unpack(">f", m[q:q + 4])[0])
                q += 4
            else:
                raise AssertionError(f"unexpected OSC type {t}")
        assert q == len(m)
        msgs.append((addr, args))
    return msgs


def apple_row(values51, rotations=None) -> np.ndarray:
    """What the 61 floats must be: by name, tongueOut 0, rotations or 0."""
    row = [float(values51[MODEL_51.index(n)]) if n in MODEL_51 else 0.0 for n in APPLE_52]
    rot = [0.0] * 9 if rotations is None else [float(r) for r in rotations]
    return np.array(row + rot, np.float32)


def anim_values(frames: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0, 1, (frames, 51)).astype(np.float32)


def test_livelink_replay_every_packet(tmp_path):
    values = anim_values(30)
    np.save(tmp_path / "a.npy", values)
    rx = Receiver()
    res = CliRunner().invoke(app, ["stream", str(tmp_path / "a.npy"), "--fps", "60", "--livelink",
                                   f"127.0.0.1:{rx.port}", "--subject", "Face1"])
    assert res.exit_code == 0, res.output
    packets = rx.wait(30)
    assert len(packets) == 30
    for k, p in enumerate(packets):
        d = decode_livelink(p)
        assert d["subject"] == "Face1" and len(d["device"]) == 36
        assert d["frame"] == k and d["sub"] == 0.0 and d["rate"] == (60, 1) and d["count"] == 61
        np.testing.assert_array_equal(np.array(d["values"], np.float32), apple_row(values[k]))
    assert "30 frames at 60 fps" in res.output   # timing itself: benchmarks/stream_pacing.py


def test_livelink_carries_rotations_from_a_csv(tmp_path):
    from emodiffusion.export.files import export_animation
    from emodiffusion.export.readers import read_animation

    values, rot = anim_values(12, 1), np.random.default_rng(2).uniform(-0.5, 0.5, (12, 9)).astype(np.float32)
    export_animation(values, 25.0, tmp_path / "take.csv", rotations=rot, out_fps=30)
    anim = read_animation(tmp_path / "take.csv")
    rx = Receiver()
    res = CliRunner().invoke(app, ["stream", str(tmp_path / "take.csv"), "--livelink", f"127.0.0.1:{rx.port}"])
    assert res.exit_code == 0, res.output
    packets = rx.wait(anim.frames)
    assert len(packets) == anim.frames
    for k, p in enumerate(packets):
        np.testing.assert_array_equal(np.array(decode_livelink(p)["values"], np.float32),
                                      apple_row(anim.values[k], anim.rotations[k]))


def test_vmc_replay_every_bundle(tmp_path):
    values = anim_values(20, 3)
    np.save(tmp_path / "a.npy", values)
    rx = Receiver()
    res = CliRunner().invoke(app, ["stream", str(tmp_path / "a.npy"), "--fps", "50", "--vmc", f"127.0.0.1:{rx.port}"])
    assert res.exit_code == 0, res.output
    bundles = rx.wait(20)
    assert len(bundles) == 20
    for k, b in enumerate(bundles):
        msgs = decode_osc_bundle(b)
        assert len(msgs) == 53 and msgs[-1] == ("/VMC/Ext/Blend/Apply", [])
        got = {args[0]: args[1] for addr, args in msgs[:-1] if addr == "/VMC/Ext/Blend/Val"}
        assert len(got) == 52
        for name in APPLE_52:
            want = float(values[k, MODEL_51.index(name)]) if name in MODEL_51 else 0.0
            assert got[name[0].upper() + name[1:]] == np.float32(want), (k, name)


def _speech(seconds: float) -> np.ndarray:
    from tests.test_stream import speechlike

    return speechlike(seconds, seed=7)


def _stream_reference(audio, **kw):
    from emodiffusion.pipeline import DEFAULT_CHECKPOINT
    from emodiffusion.pipeline import EmoDiffusionPipeline
    from emodiffusion.stream import stream_frames

    return stream_frames(EmoDiffusionPipeline.from_pretrained(DEFAULT_CHECKPOINT), audio, 4000, **kw)


def test_audio_file_streamed_to_both_senders(tmp_path):
    import soundfile as sf

    audio = _speech(1.2)
    sf.write(tmp_path / "s.wav", audio, 16000, subtype="FLOAT")
    want = _stream_reference(audio, steps=2, seed=4)
    ll, vm = Receiver(), Receiver()
    t = time.monotonic()
    res = CliRunner().invoke(app, ["stream", str(tmp_path / "s.wav"), "--steps", "2", "--seed", "4",
                                   "--livelink", f"127.0.0.1:{ll.port}", "--vmc", f"127.0.0.1:{vm.port}"])
    assert res.exit_code == 0, res.output
    assert time.monotonic() - t >= 1.2, "an audio file is streamed at real-time pace"
    packets, bundles = ll.wait(len(want)), vm.wait(len(want))
    assert len(packets) == len(bundles) == len(want) == 30
    for k in range(len(want)):
        d = decode_livelink(packets[k])
        assert d["frame"] == k and d["rate"] == (25, 1)
        np.testing.assert_array_equal(np.array(d["values"], np.float32), apple_row(want[k]))
        vals = {a[0]: a[1] for _, a in decode_osc_bundle(bundles[k])[:-1]}
        assert vals["JawOpen"] == want[k, MODEL_51.index("jawOpen")]


def _run_stdin(pcm: bytes, *args, port: int) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-c", "from emodiffusion.cli import main; main()", "stream", "-", "--steps", "2",
                           "--livelink", f"127.0.0.1:{port}", *args], input=pcm, capture_output=True,
                          env=env, cwd=ROOT, timeout=120)


def test_raw_pcm_on_stdin_through_a_real_pipe():
    audio = _speech(1.0)
    pcm = (np.clip(audio, -1, 32767 / 32768) * 32768).astype("<i2")
    want = _stream_reference(pcm.astype(np.float32) / 32768.0, steps=2, seed=0)
    rx = Receiver()
    proc = _run_stdin(pcm.tobytes(), port=rx.port)
    assert proc.returncode == 0, proc.stderr.decode()
    packets = rx.wait(len(want))
    assert len(packets) == len(want) == 25
    for k, p in enumerate(packets):
        np.testing.assert_array_equal(np.array(decode_livelink(p)["values"], np.float32), apple_row(want[k]))


def test_stdin_rate_option_and_bad_input():
    audio = _speech(1.0)
    pcm24 = (np.interp(np.arange(24000) / 24000, np.arange(16000) / 16000, audio) * 32000).astype("<i2")
    rx = Receiver()
    proc = _run_stdin(pcm24.tobytes(), "--rate", "24000", port=rx.port)
    assert proc.returncode == 0, proc.stderr.decode()
    assert len(rx.wait(25)) == 25
    proc = _run_stdin(b"\x01\x02\x03", port=9)
    assert proc.returncode == 2 and b"half a sample" in proc.stderr


@pytest.mark.parametrize("args, message", [
    (["a.npy"], "name at least one receiver"),
    (["a.npy", "--livelink", "127.0.0.1:99999"], "1..65535"),
    (["a.npy", "--vmc", "127.0.0.1:x"], "must be a number"),
    (["missing.npy", "--vmc", "127.0.0.1"], "no such file"),
    (["missing.wav", "--vmc", "127.0.0.1"], "no such audio file"),
])
def test_cli_errors_name_the_problem(tmp_path, args, message):
    np.save(tmp_path / "a.npy", anim_values(3))
    res = CliRunner().invoke(app, ["stream", *[str(tmp_path / a) if a.endswith((".npy", ".wav")) else a for a in args]])
    assert res.exit_code == 2 and message in res.output, res.output


def test_parse_address():
    assert parse_address("localhost", 11111, "--livelink") == ("localhost", 11111)
    assert parse_address("127.0.0.1:5000", 11111, "--livelink") == ("127.0.0.1", 5000)
    assert parse_address("[::1]:7", 11111, "--vmc") == ("::1", 7)
    with pytest.raises(ValueError, match="--vmc ':5': no host"):
        parse_address(":5", 1, "--vmc")


def test_pacer_schedules_from_t0_without_accumulating():
    """A sleep that always overshoots by 30 % must not push later frames later."""
    now = [0.0]
    clock = lambda: now[0]
    def sleep(s):
        now[0] += s * 1.3
    pacer = Pacer(60.0, clock=clock, sleep=sleep)
    pacer.start(0.0)
    for k in range(3600):   # a minute at 60 fps
        pacer.wait(k)
    offsets = np.array(pacer.report.offsets_s)
    assert offsets.max() < 0.3 / 60 + 1e-9, "one overshoot at most, never a sum of them"
    assert abs(now[0] - 3599 / 60) < 1 / 60
