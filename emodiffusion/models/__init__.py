"""The EmoDiffusion networks. Import from the submodules:

- ``config``   every setting (ModelConfig and one dataclass per component)
- ``layers``   positional encodings, skip transformer encoder/decoder
- ``vae``      MotionVAE, DualVAE
- ``denoiser`` LatentDenoiser (epsilon_theta)
- ``adapter``  EmotionAdapter (F_apt) and the L_upper loss
- ``pipeline`` EmoDiffusion, the whole model with ``generate``

(Nothing is imported here, so ``emodiffusion.schedulers`` can depend on ``models.config`` without
a cycle.)
"""
