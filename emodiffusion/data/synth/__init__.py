"""The synthetic emotional talking-face corpus: eSpeak NG (and, for English, Festival and flite)
speech in nine emotions, with ground-truth ARKit blendshapes from a documented performer (see
docs/performer.md).

Entry points: ``generate.generate_corpus`` (the whole corpus, also ``emodiffusion corpus
synth``), ``clip.render_clip`` (one clip), ``performer.perform`` (a face for given phonemes
and audio).
"""
