"""Audio: loading and resampling (loading.py), the model's features on the animation grid
(features.py), prosody tracks and window features for the emotion reader (prosody.py, pitch.py,
prosody_features.py), the phone recogniser (phones.py), and training augmentation (augment.py,
voice_shift.py). The encoders are in models/."""
