"""Data: the corpus format (corpus.py), validation and summaries, the PyTorch dataset,
importers of real captures (importers/) and the synthetic corpus (synth/)."""
