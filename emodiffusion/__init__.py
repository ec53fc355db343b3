"""EmoDiffusion: speech -> per-frame ARKit blendshapes with emotion in the upper face."""

__version__ = "0.1.0"
