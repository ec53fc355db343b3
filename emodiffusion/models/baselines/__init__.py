"""Baselines trained and tested on exactly the same splits as EmoDiffusion (see docs/baselines.md)."""
