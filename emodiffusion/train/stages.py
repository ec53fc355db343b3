"""The three training stages of the paper: each a small object holding its loss module, what it
trains, its datasets and how it exports the result (``build_stage(name, ...)``).

    vae       the dual VAE on blendshapes (MSE + KL)                 -> <out>/vae/model
    adapter   F_apt on ground-truth upper-face motion (labelled clips) -> <out>/adapter/model
    denoiser  tau_theta + one denoiser per part; VAE and adapter frozen (except, with
              mouth_decoder_audio, the mouth decoder, trained on the decoded z_0 estimates);
              upper: L_upper = lambda_lat L_lat + lambda_apt L_apt, mouth: L_lat
                                                                      -> <out>/emodiffusion (the whole model)
"""

from __future__ import annotations

import warnings
from contextlib import contextmanager
from pathlib import Path

import torch
from torch import nn

from emodiffusion.audio.augment import augment_clip
from emodiffusion.blendshapes import NUM_CHANNELS, FaceRegions
from emodiffusion.checkpoint import load_module, save_module
from emodiffusion.data.corpus import CorpusError
from emodiffusion.data.dataset import ClipDataset, collate_clips
from emodiffusion.models.adapter import EmotionAdapter
from emodiffusion.models.emodiffusion import EmoDiffusion
from emodiffusion.models.layers import freeze
from emodiffusion.models.losses import audio_motion_loss, latent_loss, upper_denoiser_loss
from emodiffusion.models.vae import DualVAE
from emodiffusion.timing import samples_per_frame
from emodiffusion.train.config import RunConfig

KIND_VAE, KIND_ADAPTER, KIND_MODEL = "dual_vae", "emotion_adapter", "emodiffusion"


def stage_model_path(out_dir: Path, stage: str) -> Path:
    return out_dir / "emodiffusion" if stage == "denoiser" else out_dir / stage / "model"


def save_vae_stage(out_dir: Path, vae: DualVAE, model_cfg, extra: dict | None = None) -> Path:
    """The VAE stage's file (what the denoiser stage loads), ``extra`` added to its sidecar."""
    return save_module(stage_model_path(out_dir, "vae"), vae, kind=KIND_VAE, config=model_cfg.vae.to_json(),
                       extra={"model_config": model_cfg.to_json(), **(extra or {})}, overwrite=True)


def save_adapter_stage(out_dir: Path, adapter: EmotionAdapter, model_cfg, upper_names, extra: dict | None = None) -> Path:
    """The adapter stage's file, ``extra`` added to its sidecar."""
    return save_module(stage_model_path(out_dir, "adapter"), adapter, kind=KIND_ADAPTER, config=model_cfg.adapter.to_json(),
                       extra={"upper_names": list(upper_names), **(extra or {})}, overwrite=True)


class VAELoss(nn.Module):
    def __init__(self, vae: DualVAE):
        super().__init__()
        self.vae = vae

    def forward(self, batch: dict, generator: torch.Generator) -> dict:
        return self.vae.loss(batch["blendshapes"], batch["mask"], generator=generator)


class AdapterLoss(nn.Module):
    def __init__(self, adapter: EmotionAdapter, vae_cfg_regions):
        super().__init__()
        self.adapter = adapter
        self.regions = vae_cfg_regions

    def forward(self, batch: dict, generator: torch.Generator) -> dict:
        upper, _ = self.regions.split(batch["blendshapes"])
        out = self.adapter.loss(upper, batch["mask"], batch["emotion"])
        return {"total": out["loss"], "accuracy": out["accuracy"], "labelled": out["count"].float()}


class DenoiserLoss(nn.Module):
    """Trains the audio encoder's trainable part and every part's denoiser."""

    def __init__(self, model: EmoDiffusion, lambda_lat: float, lambda_apt: float, apt_weighting: str = "uniform",
                 lambda_rec: float = 0.0, lambda_audio_motion: float = 0.0, lambda_mouth_decoder: float = 0.0):
        super().__init__()
        self.model = model
        self.lambda_lat, self.lambda_apt, self.apt_weighting = lambda_lat, lambda_apt, apt_weighting
        self.lambda_rec, self.lambda_audio_motion = lambda_rec, lambda_audio_motion
        self.lambda_mouth_decoder = lambda_mouth_decoder
        # training only (not exported): makes the audio embedding carry each frame's motion
        self.audio_motion_head = (nn.Linear(model.cfg.audio.out_dim, NUM_CHANNELS) if lambda_audio_motion > 0
                                  else None)
        freeze(model.vae)
        freeze(model.adapter)
        self.mouth_decoder = None
        if lambda_mouth_decoder > 0:
            self.mouth_decoder = mouth_decoder_modules(model)
            for p in self.mouth_decoder.parameters():
                p.requires_grad_(True)

    def train(self, mode: bool = True):
        super().train(mode)
        self.model.vae.eval()      # frozen parts never run dropout
        self.model.adapter.eval()
        return self

    def forward(self, batch: dict, generator: torch.Generator) -> dict:
        m = self.model
        mask, frames = batch["mask"], batch["blendshapes"]
        enc = m.audio_encoder
        if "features" in batch:  # frozen features from the dataset's cache
            feats, audio_mask = batch["features"], mask
        else:
            spf = round(samples_per_frame(enc.sample_rate, enc.fps))
            feats, audio_mask = enc.encode_frozen(batch["audio"], batch["lengths"] * spf, num_frames=mask.shape[1],
                                                  phones=batch.get("phones"))  # the dataset's cached track, if any
        cond = enc.project(feats, audio_mask)
        regions = m.vae.split(frames)
        out: dict[str, torch.Tensor] = {}
        total = frames.new_zeros(())
        if self.audio_motion_head is not None:
            guess = m.vae.split(self.audio_motion_head(cond))  # standardised units, per region
            target = {p: m.vae.parts[p].standardize(regions[p]) for p in m.vae.part_names}
            out["audio_motion"] = audio_motion_loss(guess, target, mask)
            total = total + self.lambda_audio_motion * out["audio_motion"]
        with torch.no_grad():
            z0 = {part: m.latent_norm[part].normalize(z) for part, z in m.vae.encode(frames, mask).items()}
        emotion, intensity = batch["emotion"], batch["intensity"]
        for part, denoiser in m.denoisers.items():
            t, noise, z_t = m.schedule.training_targets(z0[part], generator=generator)
            cond_emotion = denoiser.drop_conditions(emotion, generator=generator) if denoiser.emotion is not None else None
            eps = denoiser(z_t, t, cond, audio_mask, cond_emotion, intensity)
            if part in ("upper", "full") and self.lambda_apt > 0:
                upper_channels = list(m.vae.regions.upper) if part == "full" else None
                losses = upper_denoiser_loss(schedule=m.schedule, eps_pred=eps, noise=noise, z_t=z_t, t=t,
                                             upper_vae=m.vae.parts[part], adapter=m.adapter, mask=mask,
                                             emotion=emotion, lambda_lat=self.lambda_lat, lambda_apt=self.lambda_apt,
                                             upper_channels=upper_channels,
                                             to_vae_latent=m.latent_norm[part].denormalize,
                                             apt_weighting=self.apt_weighting, z0=z0[part])
                out[f"{part}/lat"], out[f"{part}/apt"] = losses["lat"], losses["apt"]
                part_total = losses["total"]
            else:
                lat = latent_loss(m.schedule, eps, noise, z0[part])
                out[f"{part}/lat"] = lat
                part_total = self.lambda_lat * lat
            if self.lambda_rec > 0:
                rec = self.decoded_motion_loss(part, z_t, t, eps, regions[part], mask)
                out[f"{part}/rec"] = rec
                part_total = part_total + self.lambda_rec * rec
            if part == "mouth" and self.mouth_decoder is not None:
                dec = self.decoded_motion_loss(part, z_t, t, eps, regions[part], mask, audio=cond)
                out["mouth/decoder"] = dec
                part_total = part_total + self.lambda_mouth_decoder * dec
            total = total + part_total
        out["total"] = total
        return out

    def decoded_motion_loss(self, part: str, z_t, t, output, target, mask, audio=None) -> torch.Tensor:
        """The VAE's reconstruction loss of the motion decoded (with gradient) from the denoiser's
        z_0 estimate: it scores the estimate where the metrics do, in motion space, so an uncertain
        estimate settles on the mean motion, not on the mean latent (whose decoding can be far from
        any face). With ``audio`` the decoder reads it (the trained audio-aware mouth decoder:
        trained on the estimates it will decode at inference, not on the encoder's z)."""
        m = self.model
        vae = m.vae.parts[part]
        z0_hat = m.latent_norm[part].denormalize(m.schedule.output_to_z0(z_t, t, output))
        return vae.reconstruction_loss(vae.decode(z0_hat, mask, audio), target, mask)


@torch.no_grad()
def mouth_decoder_modules(model: EmoDiffusion) -> nn.ModuleList:
    """The parts of the mouth VAE that decode (audio input, queries' transformer, output), which
    the denoiser stage trains with mouth_decoder_audio; its encoder stays frozen (it makes the
    denoiser's targets)."""
    if not model.vae.cfg.mouth_decoder_audio:
        raise ValueError("train.denoiser.lambda_mouth_decoder > 0 needs model.vae.mouth_decoder_audio")
    mouth = model.vae.parts["mouth"]
    return nn.ModuleList([mouth.audio_in, mouth.decoder, mouth.output_proj]
                         + ([mouth.unpack] if mouth.unpack is not None else []))


@contextmanager
def cropping(dataset: ClipDataset, mode: str):
    """The dataset with another crop mode for a measuring pass, restored afterwards."""
    saved = dataset.crop
    dataset.crop = mode
    try:
        yield dataset
    finally:
        dataset.crop = saved


@torch.no_grad()
def fit_channel_stats(vae: DualVAE, dataset: ClipDataset, batch_size: int = 64) -> None:
    """Fit the VAE's per-channel standardisation to every training clip (all valid frames)."""
    with cropping(dataset, "none"):
        frames = []
        for i in range(0, len(dataset), batch_size):
            batch = collate_clips([dataset[j] for j in range(i, min(i + batch_size, len(dataset)))])
            frames.append(batch["blendshapes"][batch["mask"]])
    vae.set_channel_stats(torch.cat(frames)[None])


def fit_latent_normalizers(model: EmoDiffusion, dataset: ClipDataset, device, batch_size: int = 64) -> None:
    """Measure the frozen VAE's latents of every training clip (first ``max_frames`` frames,
    deterministic) and fit each part's normaliser to them."""
    model.vae.eval()
    with cropping(dataset, "start"):
        per_part: dict[str, list[torch.Tensor]] = {p: [] for p in model.vae.part_names}
        for i in range(0, len(dataset), batch_size):
            batch = collate_clips([dataset[j] for j in range(i, min(i + batch_size, len(dataset)))])
            z = model.vae.encode(batch["blendshapes"].to(device), batch["mask"].to(device))
            for part, value in z.items():
                per_part[part].append(value)
    for part, values in per_part.items():
        model.latent_norm[part].fit(torch.cat(values))


@torch.no_grad()
def adapter_reads_reconstructions(model: EmoDiffusion, dataset: ClipDataset, device, max_clips: int = 256) -> dict:
    """The frozen adapter's accuracy on ground-truth upper-face motion and on the frozen VAE's
    reconstruction of it. L_apt only makes sense if the adapter can read decoded motion."""
    labelled = [i for i, r in enumerate(dataset.records) if r.emotion is not None][:max_clips]
    if not labelled:
        return {}
    with cropping(dataset, "start"):
        hits_gt = hits_rec = 0
        for i in range(0, len(labelled), 64):
            batch = collate_clips([dataset[j] for j in labelled[i:i + 64]])
            x, mask, emo = batch["blendshapes"].to(device), batch["mask"].to(device), batch["emotion"].to(device)
            rec = model.vae.decode(model.vae.encode(x, mask), mask)
            def hits(motion):
                return int((model.adapter(model.vae.regions.split(motion)[0], mask).argmax(-1) == emo).sum())
            hits_gt += hits(x)
            hits_rec += hits(rec)
    n = len(labelled)
    return {"clips": n, "accuracy_ground_truth": hits_gt / n, "accuracy_vae_reconstruction": hits_rec / n}


def make_datasets(run: RunConfig, *, feature_encoder=None, cache_dir: Path | None = None, phones: bool = False):
    """(train, val or None); wav2vec2 features come from the on-disk cache unless augmenting, and
    with ``phones`` each clip's phone track too (decoding every crop would be too slow)."""
    kw = {}
    if feature_encoder is not None:
        kw = dict(feature_fn=feature_encoder.feature_fn(), feature_key=feature_encoder.feature_key, cache_dir=cache_dir)
    if phones:
        kw.update(phones=True, cache_dir=cache_dir or feature_cache_dir(run))
    d = run.data
    if not d.corpus:
        raise ValueError("data.corpus is not set: pass data.corpus=/path/to/corpus")
    train = ClipDataset(d.corpus, d.train_split, max_frames=d.max_frames, crop="random", seed=run.train.seed, **kw)
    try:
        val = ClipDataset(d.corpus, d.val_split, max_frames=d.max_frames, crop="start", seed=run.train.seed, **kw)
    except CorpusError:
        val = None  # no validation clips
    return train, val


def feature_cache_dir(run: RunConfig) -> Path:
    return Path(run.data.cache_dir) if run.data.cache_dir else Path(run.train.out_dir) / "feature-cache"


def augmenter(run: RunConfig, sample_rate: int, samples_per_frame: int):
    cfg = run.train.augment

    def prepare(items: list[dict], g: torch.Generator) -> list[dict]:
        out = []
        for it in items:
            # a phone track rides with the blendshapes, so speed perturbation stretches both alike
            C = it["blendshapes"].shape[1]
            frames = it["blendshapes"] if "phones" not in it else torch.cat([it["blendshapes"], it["phones"]], 1)
            audio, frames = augment_clip(it["audio"], frames, cfg, g, sample_rate=sample_rate,
                                         samples_per_frame=samples_per_frame)
            out.append({**it, "audio": audio, "blendshapes": frames[:, :C],
                        **({"phones": frames[:, C:]} if "phones" in it else {})})
        return out
    return prepare


class Stage:
    """One training stage: ``loss`` (the module the Trainer steps), ``trainable`` (its parameters),
    ``datasets`` (train, val or None), ``prepare`` (per-batch augmentation or None), ``export()``."""

    name = ""
    prepare = None

    def __init__(self, run: RunConfig, out_dir: Path, device: torch.device):
        self.run, self.out_dir, self.device = run, out_dir, device

    def export(self) -> Path:
        raise NotImplementedError


class VAEStage(Stage):
    name = "vae"

    def __init__(self, run: RunConfig, out_dir: Path, device: torch.device):
        super().__init__(run, out_dir, device)
        self.vae = DualVAE(run.model.vae, audio_dim=run.model.audio.out_dim)
        self.datasets = make_datasets(run)
        fit_channel_stats(self.vae, self.datasets[0])
        self.vae.to(device)
        self.loss, self.trainable = VAELoss(self.vae), self.vae

    def export(self) -> Path:
        return save_vae_stage(self.out_dir, self.vae, self.run.model)


class AdapterStage(Stage):
    name = "adapter"

    def __init__(self, run: RunConfig, out_dir: Path, device: torch.device):
        super().__init__(run, out_dir, device)
        mc = run.model
        self.regions = FaceRegions.from_upper_names(mc.vae.upper_names)
        self.adapter = EmotionAdapter(len(self.regions.upper), mc.adapter).to(device)
        train, val = make_datasets(run)
        if not any(r.emotion is not None for r in train.records):
            raise CorpusError(f"{run.data.corpus}: no training clip has an emotion label, so the Emotion Adapter "
                              "cannot be trained (set train.denoiser.lambda_apt=0 to train without it)")
        self.datasets = (train, val)
        self.loss, self.trainable = AdapterLoss(self.adapter, self.regions), self.adapter

    def export(self) -> Path:
        return save_adapter_stage(self.out_dir, self.adapter, self.run.model, self.regions.upper_names)


class DenoiserStage(Stage):
    """The denoisers (and the audio encoder's trainable part) over the frozen VAE and adapter."""

    name = "denoiser"

    def __init__(self, run: RunConfig, out_dir: Path, device: torch.device):
        super().__init__(run, out_dir, device)
        mc, sc = run.model, run.train.denoiser
        model = self.model = EmoDiffusion(mc)
        needed = [("vae", model.vae, KIND_VAE)] + ([("adapter", model.adapter, KIND_ADAPTER)] if sc.lambda_apt > 0 else [])
        for name, module, kind in needed:
            path = stage_model_path(out_dir, name)
            if not path.with_suffix(".json").exists():
                raise FileNotFoundError(f"{path}.safetensors: not found; train the {name} stage first "
                                        f"(emodiffusion train {name} ...) with the same out_dir")
            load_module(path, module, kind=kind)
        model.to(device)
        self.datasets = make_datasets(run, phones=mc.audio.phones)
        fit_latent_normalizers(model, self.datasets[0], device)
        if sc.lambda_apt > 0:
            warn_if_adapter_cannot_read(adapter_reads_reconstructions(model, self.datasets[0], device))
        self.loss = DenoiserLoss(model, sc.lambda_lat, sc.lambda_apt, sc.apt_weighting, sc.lambda_rec,
                                 sc.lambda_audio_motion, sc.lambda_mouth_decoder).to(device)
        self.trainable = nn.ModuleDict({"audio_encoder": model.audio_encoder, "denoisers": model.denoisers})
        if self.loss.mouth_decoder is not None:
            self.trainable["mouth_decoder"] = self.loss.mouth_decoder
        if self.loss.audio_motion_head is not None:
            self.trainable["audio_motion_head"] = self.loss.audio_motion_head
        enc = model.audio_encoder
        if mc.audio.kind == "wav2vec2" and not run.train.augment.enabled:  # frozen features from a disk cache
            self.datasets = make_datasets(run, feature_encoder=enc, cache_dir=feature_cache_dir(run))
        if run.train.augment.enabled:
            self.prepare = augmenter(run, enc.sample_rate, round(samples_per_frame(enc.sample_rate, enc.fps)))

    def export(self) -> Path:
        # the training window goes with the model: inference cuts audio into windows of that length
        return save_module(stage_model_path(self.out_dir, "denoiser"), self.model, kind=KIND_MODEL,
                           config=self.run.model.to_json(), extra={"window_frames": self.run.data.max_frames},
                           overwrite=True)


def warn_if_adapter_cannot_read(check: dict) -> None:
    if not check:
        return
    print(f"emotion adapter on {check['clips']} training clips: accuracy {check['accuracy_ground_truth']:.2f} "
          f"on ground truth, {check['accuracy_vae_reconstruction']:.2f} on the VAE's reconstructions "
          f"(chance {1 / 9:.2f})")
    if check["accuracy_vae_reconstruction"] < 0.5 * check["accuracy_ground_truth"]:
        warnings.warn("the Emotion Adapter cannot tell emotions apart in the VAE's reconstructions, so "
                      "L_apt will push the denoiser away from good noise estimates; train the VAE longer "
                      "or set train.denoiser.lambda_apt=0", stacklevel=3)


STAGES = {cls.name: cls for cls in (VAEStage, AdapterStage, DenoiserStage)}


def build_stage(stage: str, run: RunConfig, out_dir: Path, device: torch.device) -> Stage:
    if stage not in STAGES:
        raise ValueError(f"unknown stage {stage!r}; expected vae, adapter or denoiser")
    return STAGES[stage](run, out_dir, device)
