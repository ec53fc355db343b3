"""A pipeline folder's inference settings (``pipeline.json``) and the folder's reading and writing.

A pipeline folder holds ``emodiffusion.safetensors`` + ``emodiffusion.json`` (the model) and
``pipeline.json`` (``PipelineSettings``). ``EmoDiffusionPipeline.from_pretrained`` /
``save_pretrained`` (emodiffusion.pipeline) are the public API; they call the helpers here, which
run before or after inference, never during it.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from emodiffusion import fileio
from emodiffusion.schedulers import SAMPLERS
from emodiffusion.timing import WINDOW_FRAMES, default_overlap

PIPELINE_JSON = "pipeline.json"
MODEL_STEM = "emodiffusion"
#: The pipeline folders shipped inside the package, by name (README, "Which model").
SHIPPED_PIPELINES = Path(__file__).resolve().parent / "weights"
#: The one `animate` and the service load unless told (trained on the synthetic corpus; see README).
DEFAULT_CHECKPOINT = SHIPPED_PIPELINES / "default"


def shipped_pipeline_names() -> list[str]:
    if not SHIPPED_PIPELINES.is_dir():
        return []
    return sorted(d.name for d in SHIPPED_PIPELINES.iterdir() if (d / PIPELINE_JSON).is_file())


def pipeline_folder(folder: str | Path) -> Path:
    """A pipeline folder given as a path, or as the bare name of a shipped one ("default", "phones"):
    a pipeline folder at the path wins over a shipped one of the same name."""
    path = Path(folder)
    if (path / PIPELINE_JSON).is_file() or (path / f"{MODEL_STEM}.json").is_file():
        return path
    if len(path.parts) == 1 and path.name in shipped_pipeline_names():
        return SHIPPED_PIPELINES / path.name
    if path.is_dir():
        return path  # not a pipeline folder: loading it says what is missing
    raise FileNotFoundError(f"{folder}: no such pipeline folder, nor the name of a shipped pipeline "
                            f"({', '.join(shipped_pipeline_names())})")


@dataclass
class PipelineSettings:
    window_frames: int = WINDOW_FRAMES  # the training crop length
    overlap_frames: int | None = None   # crossfade between windows; None: timing.default_overlap(window)
    steps: int = 50                     # sampling steps
    sampler: str = "ddim"               # "ddim" or "dpmpp" (DPM-Solver++(2M)): schedulers.SAMPLERS
    temperature: float = 1.0            # scale of the starting noise (0: one central animation)
    average: int = 1                    # > 1: the frame-wise mean of this many samples (the central animation)
    silence_gate: bool = True
    silence_floor_db: float = -50.0
    batch_windows: int = 16             # windows generated together
    # Classifier-free guidance on the emotion when one is given or read (None: the checkpoint's
    # diffusion.guidance_scale). Above 1 the condition outweighs what the audio alone suggests.
    guidance_scale: float | None = None
    trained_on: dict = field(default_factory=dict)   # corpus, command, date: for the record

    def __post_init__(self):
        if self.overlap_frames is None:
            self.overlap_frames = default_overlap(self.window_frames)

    @classmethod
    def from_json(cls, d: dict, where: str) -> "PipelineSettings":
        unknown = set(d) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}")
        s = cls(**d)
        if not (s.window_frames > 0 and 0 <= s.overlap_frames < s.window_frames):
            raise ValueError(f"{where}: need window_frames > 0 and 0 <= overlap_frames < window_frames")
        if s.sampler not in SAMPLERS:
            raise ValueError(f"{where}: sampler must be one of {', '.join(SAMPLERS)}, got {s.sampler!r}")
        if not (isinstance(s.average, int) and s.average >= 1):
            raise ValueError(f"{where}: average must be an integer >= 1, got {s.average!r}")
        return s


def read_settings(folder: Path) -> PipelineSettings:
    """``folder/pipeline.json`` (the defaults where the folder has none)."""
    path = folder / PIPELINE_JSON
    if not path.exists():
        return PipelineSettings()
    try:
        return PipelineSettings.from_json(json.loads(path.read_text()), str(path))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None


def write_pipeline_folder(folder: Path, model, settings: PipelineSettings, *, overwrite: bool = False) -> Path:
    """The model (safetensors + its config, with the training window) and ``pipeline.json``."""
    from emodiffusion.checkpoint import save_module

    folder.mkdir(parents=True, exist_ok=True)
    save_module(folder / MODEL_STEM, model, kind="emodiffusion", config=model.cfg.to_json(),
                extra={"window_frames": settings.window_frames}, overwrite=overwrite)
    fileio.write_json(folder / PIPELINE_JSON, asdict(settings), overwrite=overwrite)
    return folder
