"""Which kernels run a denoiser step fastest, and what each changes in the output.

    nice -n 10 .venv/bin/python benchmarks/denoiser_kernels.py [--runs 20] [--threads 1] [--compile] [--onnx]
        [--out benchmarks/results/denoiser_kernels.json]

One sampling step of the shipped checkpoint (both regions, the 7 windows of 10 s of speech),
timed in interleaved rounds (median per variant; ratios to the current default in the same
process, load average recorded):
  default        nn.TransformerEncoderLayer's fused fast path with the all-valid mask passed
                 (the code: dropping the mask changes the output in the last bits)
  mask_dropped   the same with an all-valid mask dropped (faster; not bit-identical)
  sdpa           the same layers run as torch.nn.functional.scaled_dot_product_attention
  bf16           default under torch.autocast(bfloat16) (AMX / AVX512-BF16 where the CPU has them)
  vmap_regions   both regions in one torch.func.vmap over stacked weights
  compiled       torch.compile(default) (--compile; compile time reported apart)
  onnxruntime    the denoiser exported to ONNX, run by ONNX Runtime (--onnx; needs onnx, onnxruntime)
  prefix_alone   the stack over the 6 prefix tokens only (not a model output): 1 minus its ratio is
                 the share of a step spent on the audio tokens
  audio_only     two same-size denoisers with audio_attention "audio_only": one step with cached audio,
                 region after region, and both regions in one pass (audio_cache.RegionPair)
                 (needs a retrain, so random weights: speed only)
and the max abs difference of each variant's output from the default; for bf16 also the
whole pipeline's max abs blendshape difference (DPM-Solver++ 10 steps, 10 s).
"""

from __future__ import annotations

import argparse
import copy
import os
import platform
import tempfile
import time
from pathlib import Path

import torch

from emodiffusion import fileio
from emodiffusion.models.audio_cache import prefix_through_stack
from emodiffusion.models.denoiser import LatentDenoiser
from emodiffusion.pipeline import DEFAULT_CHECKPOINT, EmoDiffusionPipeline
from animate_speed import test_signal
from interleaved import interleaved_times


def cpu_flags() -> list[str]:
    try:
        flags = next(l for l in Path("/proc/cpuinfo").read_text().splitlines() if l.startswith("flags")).split()
    except (OSError, StopIteration):
        return []
    return [f for f in ("avx512f", "avx512_bf16", "amx_bf16", "amx_tile") if f in flags]


@torch.no_grad()
def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT)
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--compile", action="store_true")
    p.add_argument("--onnx", action="store_true")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/denoiser_kernels.json"))
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    pipe = EmoDiffusionPipeline.from_pretrained(a.checkpoint)
    m = pipe.model
    audio = test_signal(10.0)
    W = pipe.settings.window_frames
    from emodiffusion.windows import plan_windows
    windows = plan_windows(250, W, pipe.settings.overlap_frames)  # 10 s at 25 fps
    B = len(windows)
    chunk = torch.stack([torch.from_numpy(audio[w.start * 640:w.stop * 640].copy()) for w in windows])
    cond, mask = m.audio_encoder(chunk, None, W)
    dens = list(m.denoisers.values())
    v = m.cfg.vae.vae
    g = torch.Generator().manual_seed(0)
    z = torch.randn(len(dens), B, v.latent_tokens, v.latent_dim, generator=g)
    t = torch.full((B,), 500)
    prepared = [d.prepare(cond, mask) for d in dens]

    def default():
        return torch.stack([d.denoise(z[i], t, prepared[i]) for i, d in enumerate(dens)])

    def mask_dropped():
        return torch.stack([d.denoise(z[i], t, type(prepared[i])(prepared[i].tokens, None)) for i, d in enumerate(dens)])

    def sdpa():
        outs = []
        for i, d in enumerate(dens):  # the joint sequence through the cache path with no cached audio
            prefix = [d.latent_proj(z[i]), d.timestep(t)]
            if d.emotion is not None:
                prefix.append(d.emotion(torch.full((B,), -1), None))
            seq = torch.cat([d.pos(torch.cat(prefix, 1)), prepared[i].tokens], 1)
            empty = seq.new_zeros(B, 0, seq.shape[-1])
            n_blocks = len(d.transformer.input_blocks) * 2 + (d.transformer.middle_block is not None)
            h = prefix_through_stack(d.transformer, seq, [(empty, empty)] * n_blocks, None)
            outs.append(d.output_proj(h[:, :d.latent_tokens]))
        return torch.stack(outs)

    def bf16():
        with torch.autocast("cpu", dtype=torch.bfloat16):
            return default().float()

    from torch.func import functional_call, stack_module_state
    params, bufs = stack_module_state(dens)
    base = copy.deepcopy(dens[0]).to("meta")
    tokens = torch.stack([pp.tokens for pp in prepared])

    wrapped = _Denoise(base)

    def base_denoise(pr, bu, zz, tok):
        state = {f"d.{k}": x for k, x in pr.items()} | {f"d.{k}": x for k, x in bu.items()}
        return functional_call(wrapped, state, (zz, tok))

    def vmap_regions():
        return torch.vmap(base_denoise)(params, bufs, z, tokens)

    def prefix_alone():  # the stack over the z / timestep / emotion tokens only: a step without its audio
        outs = []
        for i, d in enumerate(dens):
            prefix = [d.latent_proj(z[i]), d.timestep(t)]
            if d.emotion is not None:
                prefix.append(d.emotion(torch.full((B,), -1), None))
            outs.append(d.output_proj(d.transformer(d.pos(torch.cat(prefix, 1)))[:, :d.latent_tokens]))
        return torch.stack(outs)

    variants = {"default": default, "prefix_alone (cost without audio tokens)": prefix_alone, "mask_dropped": mask_dropped, "sdpa": sdpa, "bf16": bf16, "vmap_regions": vmap_regions}
    notes = {}
    if a.compile:
        t0 = time.perf_counter()
        comp = [torch.compile(d.denoise) for d in dens]
        compiled = lambda: torch.stack([c(z[i], t, prepared[i]) for i, c in enumerate(comp)])
        try:
            compiled()
            notes["compile_seconds"] = time.perf_counter() - t0
            variants["compiled"] = compiled
        except Exception as exc:  # reported, not hidden
            notes["compile_error"] = f"{type(exc).__name__}: {str(exc)[:300]}"
    if a.onnx:
        try:
            variants["onnxruntime"] = onnx_variant(dens, z, t, prepared, notes)
        except Exception as exc:
            notes["onnx_error"] = f"{type(exc).__name__}: {str(exc)[:300]}"
    cached, paired = audio_only_variant(dens[0], cond, mask, z[0], t)
    variants["audio_only (random weights, cached)"] = cached
    variants["audio_only, both regions in one pass (RegionPair)"] = paired
    ref = default()
    diffs = {}
    for name, fn in variants.items():
        if not name.startswith(("audio_only", "prefix_alone")):
            diffs[name] = float((fn() - ref).abs().max())
    times, med = interleaved_times(variants, a.runs)
    # bf16 through the whole pipeline: the change in the blendshapes
    fp32 = pipe(audio, 16000, seed=0, sampler="dpmpp", steps=10).values
    with torch.autocast("cpu", dtype=torch.bfloat16):
        half = pipe(audio, 16000, seed=0, sampler="dpmpp", steps=10).values
    result = {"step_ms": {k: 1e3 * x for k, x in med.items()}, "ratio_to_default": {k: x / med["default"] for k, x in med.items()},
              "max_abs_diff_from_default": diffs, "bf16_pipeline_max_abs_blendshape_diff": float(abs(half - fp32).max()),
              "notes": notes, "threads": a.threads, "cpu_flags": cpu_flags(), "load_average": os.getloadavg(),
              "machine": f"{platform.machine()}, {os.cpu_count()} cores; torch {torch.__version__}"}
    fileio.write_json(a.out, result, overwrite=True)
    for k in variants:
        print(f"{k:40s} {1e3 * med[k]:8.2f} ms  x{med[k] / med['default']:.2f}  max diff {diffs.get(k, float('nan')):.2e}")
    print(f"bf16 pipeline max abs blendshape diff: {result['bf16_pipeline_max_abs_blendshape_diff']:.4f}; "
          f"{notes}; load {result['load_average']}")
    return 0


class _Denoise(torch.nn.Module):
    """denoise(z, t, prepared tokens) as a module call, for torch.func over stacked weights."""

    def __init__(self, d: LatentDenoiser):
        super().__init__()
        self.d = d

    def forward(self, z, tokens):
        from emodiffusion.models.denoiser import PreparedAudio
        return self.d.denoise(z, torch.full((z.shape[0],), 500), PreparedAudio(tokens, None))


def audio_only_variant(den: LatentDenoiser, cond, mask, z, t):
    """Two random audio-only denoisers (the regions), cached: one region after the other, and both
    in one pass (audio_cache.RegionPair, what EmoDiffusion.generate runs for such a model)."""
    from emodiffusion.models.audio_cache import RegionPair

    cfg = copy.deepcopy(den.cfg)
    cfg.audio_attention = "audio_only"
    torch.manual_seed(0)
    others = [LatentDenoiser(den.latent_tokens, den.latent_dim, cond.shape[-1], cfg).eval() for _ in range(2)]
    prepared = [o.prepare(cond, mask) for o in others]
    pair = RegionPair(others)
    paired, zz = pair.prepare(prepared), torch.stack([z, z], dim=1)
    return (lambda: torch.stack([o.denoise(z, t, pr) for o, pr in zip(others, prepared)]),
            lambda: pair.denoise(zz, t, paired))


def onnx_variant(dens, z, t, prepared, notes):
    import onnxruntime as ort

    sessions = []
    tmp = tempfile.mkdtemp()
    for i, d in enumerate(dens):
        path = Path(tmp) / f"den{i}.onnx"
        wrapper = _Denoise(d).eval()
        with torch.enable_grad():  # grad on: the layers take their exportable path, not the fused op
            torch.onnx.export(wrapper, (z[i], prepared[i].tokens), str(path), dynamo=False,
                              input_names=["z", "tokens"], output_names=["out"])
        so = ort.SessionOptions()
        so.intra_op_num_threads = torch.get_num_threads()
        sessions.append(ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"]))
    feeds = [{"z": z[i].numpy(), "tokens": prepared[i].tokens.numpy()} for i in range(len(dens))]
    notes["onnx"] = f"torch.onnx.export (TorchScript exporter), onnxruntime {ort.__version__}"
    return lambda: torch.stack([torch.from_numpy(s.run(None, f)[0]) for s, f in zip(sessions, feeds)])


if __name__ == "__main__":
    raise SystemExit(main())
