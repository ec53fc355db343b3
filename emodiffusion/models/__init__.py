"""The EmoDiffusion networks. Import from the submodules:

- ``config``        every setting (ModelConfig and one dataclass per component)
- ``layers``        positional encodings, skip transformer encoder/decoder
- ``audio_encoder`` the audio encoders (tau_theta) over emodiffusion.audio.features
- ``vae``           MotionVAE, DualVAE
- ``adapter``       EmotionAdapter (F_apt)
- ``losses``        every training loss (L_lat, L_upper, the VAE's, the adapter's, the baselines')
- ``denoiser``      LatentDenoiser (epsilon_theta, one per face region) and classifier-free guidance
- ``emodiffusion``  EmoDiffusion, the whole model with ``generate``
- ``evaluator``     the separate emotion classifier that judges results
- ``baselines/``    the comparison models
"""
